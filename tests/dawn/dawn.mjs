// Dawn (Chrome's WebGPU implementation) through its Node binding, the npm package `webgpu`
// pinned in package-lock.json: what check.mjs and replay.mjs share.
import { readFileSync } from 'node:fs';
import { create, globals } from 'webgpu';

Object.assign(globalThis, globals);

// Dawn's backends the scripts use: `null` compiles with Tint against WebGPU's default limits
// and runs nothing; `vulkan` compiles to SPIR-V for the Vulkan driver (lavapipe here) and runs.
export const BACKENDS = ['null', 'vulkan'];

// Every instance and adapter opened, kept referenced until the process exits: Dawn's node
// binding crashes when they are garbage collected under a live device.
const opened = [];

// A device of `backend` with WebGPU's default limits (no requiredLimits) and subgroups where the
// adapter has them (the cpu kernel set's subgroup kernels need them; f16 is not needed: the
// kernels unpack f16 weights with unpack2x16float).
export async function openDevice(backend) {
  const gpu = create([`backend=${backend}`]);
  const adapter = await gpu.requestAdapter();
  if (!adapter) {
    throw new Error(`Dawn's ${backend} backend has no adapter`);
  }
  const requiredFeatures = adapter.features.has('subgroups') ? ['subgroups'] : [];
  const device = await adapter.requestDevice({ requiredFeatures });
  const info = adapter.info;
  const name = [info.vendor, info.architecture, info.device, info.description]
    .filter((s) => s)
    .join(' ');
  opened.push(gpu, adapter);
  return { device, name: name || backend, features: requiredFeatures };
}

// The JSON file at `path`.
export function readJson(path) {
  return JSON.parse(readFileSync(path, 'utf8'));
}

// The shader module of `wgsl`. Its errors are left to getCompilationInfo(): the error scope
// keeps Dawn from printing them a second time as uncaptured errors.
export async function createModule(device, label, wgsl) {
  device.pushErrorScope('validation');
  const module = device.createShaderModule({ label, code: wgsl });
  await device.popErrorScope();
  return module;
}

// The messages of getCompilationInfo() (errors and warnings; info is not a failure), each as
// `line:column: type: text` with the offending source line.
export async function compilationProblems(module, wgsl) {
  const lines = wgsl.split('\n');
  const info = await module.getCompilationInfo();
  return info.messages
    .filter((m) => m.type !== 'info')
    .map((m) => ({
      type: m.type,
      text: `${m.lineNum}:${m.linePos}: ${m.type}: ${m.message.trim()}` +
        (m.lineNum > 0 ? `\n      | ${lines[m.lineNum - 1].trim()}` : ''),
    }));
}

// The compute pipeline of a kernel as the catalog (`posefm kernels --json`) or a capture
// describes it; rejects with Dawn's message.
export async function createPipeline(device, kernel, module) {
  return device.createComputePipelineAsync({
    label: kernel.name,
    layout: 'auto',
    compute: { module, entryPoint: kernel.entry, constants: kernel.constants },
  });
}
