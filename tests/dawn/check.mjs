// node check.mjs CATALOG.json: compiles every kernel of `posefm kernels --json` with Dawn on
// its null backend (WebGPU's default limits, no driver) and its Vulkan backend (lavapipe).
// A kernel fails on any error or warning of getCompilationInfo(), or when its compute pipeline
// cannot be created (counted only where the module compiled: otherwise Dawn says no more than
// that the module is invalid). One line per failure, a summary per backend; exit 1 on any.
import {
  BACKENDS,
  compilationProblems,
  createModule,
  createPipeline,
  openDevice,
  readJson,
} from './dawn.mjs';

const path = process.argv[2];
if (!path) {
  console.error('usage: node check.mjs CATALOG.json (from posefm kernels --json)');
  process.exit(2);
}
const { adapter, kernels } = readJson(path);
console.log(`${kernels.length} kernels built by posefm on ${adapter}`);

let failed = false;
for (const backend of BACKENDS) {
  const { device, name, features } = await openDevice(backend);
  console.log(`${backend}: ${name}, default limits, features [${features.join(', ')}]`);
  const counts = { errors: 0, warnings: 0, pipelines: 0, kernels: 0 };
  for (const kernel of kernels) {
    const name = `${kernel.name} (${kernel.entry})`;
    const module = await createModule(device, kernel.name, kernel.wgsl);
    const problems = await compilationProblems(module, kernel.wgsl);
    for (const p of problems) {
      counts[p.type === 'error' ? 'errors' : 'warnings']++;
      console.log(`  ${name}: ${p.text}`);
    }
    let pipelineFailed = false;
    if (!problems.some((p) => p.type === 'error')) {
      try {
        await createPipeline(device, kernel, module);
      } catch (e) {
        pipelineFailed = true;
        counts.pipelines++;
        console.log(`  ${name}: pipeline: ${e.message.trim().replace(/\n/g, '\n    ')}`);
      }
    }
    counts.kernels += problems.length > 0 || pipelineFailed ? 1 : 0;
  }
  console.log(
    `${backend}: ${kernels.length} kernels, ${counts.errors} errors, ${counts.warnings} warnings, ` +
      `${counts.pipelines} pipeline failures (${counts.kernels} kernels fail)`,
  );
  failed ||= counts.kernels > 0;
  device.destroy();
}
// Dawn keeps the event loop alive after its devices are gone.
process.exit(failed ? 1 : 0);
