// node replay.mjs DIR...: runs each capture of a posefm plan (gpu::Capture: capture.json, one
// .bin per buffer, expected.bin) through Dawn's Vulkan backend (lavapipe here) at WebGPU's
// default limits: Tint's code for posefm's kernels, on the captured inputs, against a reference
// from the committed goldens. One line per case: max abs error, max |reference|, their ratio;
// exit 1 when any case is over its tolerance or Dawn refuses it.
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { compilationProblems, createModule, createPipeline, openDevice, readJson } from './dawn.mjs';

const dirs = process.argv.slice(2);
if (dirs.length === 0) {
  console.error('usage: node replay.mjs CAPTURE_DIR... (written by tests/dawn.rs)');
  process.exit(2);
}
const { device, name } = await openDevice('vulkan');
console.log(`vulkan: ${name}, default limits`);

// The capture's pipelines, in the order of its kernel list.
async function pipelines(capture) {
  const out = [];
  for (const kernel of capture.kernels) {
    const module = await createModule(device, kernel.name, kernel.wgsl);
    const problems = await compilationProblems(module, kernel.wgsl);
    if (problems.length > 0) {
      throw new Error(`${kernel.name}:\n  ${problems.map((p) => p.text).join('\n  ')}`);
    }
    out.push(await createPipeline(device, kernel, module));
  }
  return out;
}

// The capture's buffers, filled with their captured contents.
function buffers(dir, capture) {
  return capture.buffers.map((b) => {
    const usage = b.usage === 'uniform' ? GPUBufferUsage.UNIFORM : GPUBufferUsage.STORAGE;
    const buffer = device.createBuffer({
      size: b.size,
      usage: usage | GPUBufferUsage.COPY_SRC,
      mappedAtCreation: true,
    });
    new Uint8Array(buffer.getMappedRange()).set(readFileSync(join(dir, b.file)));
    buffer.unmap();
    return buffer;
  });
}

// Runs the dispatches in order in one compute pass; the checked range of values, read back.
async function run(dir, capture) {
  const pipes = await pipelines(capture);
  const bufs = buffers(dir, capture);
  const { expected } = capture;
  const bytes = 4 * expected.values;
  const readback = device.createBuffer({
    size: bytes,
    usage: GPUBufferUsage.MAP_READ | GPUBufferUsage.COPY_DST,
  });
  device.pushErrorScope('validation');
  const encoder = device.createCommandEncoder();
  const pass = encoder.beginComputePass();
  for (const d of capture.dispatches) {
    const pipeline = pipes[d.kernel];
    pass.setPipeline(pipeline);
    pass.setBindGroup(
      0,
      device.createBindGroup({
        label: d.label,
        layout: pipeline.getBindGroupLayout(0),
        entries: d.bindings.map((b) => ({
          binding: b.binding,
          resource: { buffer: bufs[b.buffer], offset: b.offset, size: b.size },
        })),
      }),
    );
    pass.dispatchWorkgroups(...d.workgroups);
  }
  pass.end();
  encoder.copyBufferToBuffer(bufs[expected.buffer], expected.offset, readback, 0, bytes);
  device.queue.submit([encoder.finish()]);
  const error = await device.popErrorScope();
  if (error) {
    throw new Error(error.message.trim());
  }
  await readback.mapAsync(GPUMapMode.READ);
  const got = new Float32Array(readback.getMappedRange().slice(0));
  readback.unmap();
  bufs.forEach((b) => b.destroy());
  return got;
}

// tests/kernels.rs's rule: max |got - want| against the tolerance, of max |want| or absolute.
function compare(got, want, expected) {
  let maxAbs = 0;
  let maxRef = 0;
  let finite = true;
  for (let i = 0; i < want.length; i++) {
    const d = Math.abs(got[i] - want[i]);
    finite &&= Number.isFinite(d);
    maxAbs = Math.max(maxAbs, d);
    maxRef = Math.max(maxRef, Math.abs(want[i]));
  }
  const allowed = expected.of_max_reference
    ? expected.tolerance * Math.max(maxRef, 1e-30)
    : expected.tolerance;
  const rule = expected.of_max_reference
    ? `${expected.tolerance} x max|ref|`
    : `${expected.tolerance} absolute`;
  const ok = finite && maxAbs <= allowed;
  const e = (v) => v.toExponential(3);
  return {
    ok,
    line: `max abs ${e(maxAbs)}  max|ref| ${e(maxRef)}  ratio ${e(maxAbs / maxRef)}  ` +
      `(tolerance ${rule})${finite ? '' : ', non-finite values'}`,
  };
}

let failed = 0;
for (const dir of dirs) {
  const capture = readJson(join(dir, 'capture.json'));
  const { expected } = capture;
  const label = `${expected.name} (${capture.dispatches.length} dispatches)`;
  try {
    const got = await run(dir, capture);
    // Copied: a Float32Array needs a 4-byte aligned start, which Node's file buffer may lack.
    const want = new Float32Array(new Uint8Array(readFileSync(join(dir, expected.file))).buffer);
    const { ok, line } = compare(got, want, expected);
    console.log(`  ${label}: ${line}${ok ? '' : '  OVER TOLERANCE'}`);
    failed += ok ? 0 : 1;
  } catch (e) {
    console.log(`  ${label}: ${e.message.replace(/\n/g, '\n    ')}`);
    failed++;
  }
}
console.log(`replay: ${dirs.length} cases, ${failed} failed`);
// Dawn keeps the event loop alive after its devices are gone.
process.exit(failed > 0 ? 1 : 0);
