// The page: reads the inputs (the form, or the query string for scripts and tests), streams
// the frames through a posefm Session on the browser's WebGPU, draws the figure as the motions
// arrive, and offers the outputs posefm run writes.
//
// Query (all URLs fetched from the page's origin or a CORS-enabled one):
//   ?weights=URL&frames=URL,URL,...&intrinsics=fx,fy,cx,cy&samples=m&seed=s
//   optional: calib=URL (instead of intrinsics), camera=camN (of a Kalibr camchain),
//   kernels=gpu|portable|cpu
// When done, #result holds {"adapter", "kernels", "frames", "seconds_per_pair", "ms", "motions"}
// as JSON; on failure #error holds the message (the CLI's for the same input). body's
// data-state is then "done" or "error".
import init, { Session } from './posefm_web.js';
import { drawTopView, drawPairStd } from './plot.js';

const $ = id => document.getElementById(id);

const NO_WEBGPU = `This browser has no WebGPU (navigator.gpu is missing), so posefm cannot run here.
- Chrome or Edge 113 and newer have it on Windows, macOS and ChromeOS. On Linux, start Chrome
  with --enable-unsafe-webgpu --enable-features=Vulkan, or turn on
  chrome://flags/#enable-unsafe-webgpu and restart.
- Firefox has it on Windows from version 141; elsewhere set dom.webgpu.enabled in about:config.
- Safari has it from version 26; before, Develop > Feature Flags > WebGPU.
- The page must come from https:// or from localhost (WebGPU needs a secure context).`;

// navigator.gpu is there, but the browser gives the page no adapter (WebGPU turned off, or the
// GPU on the browser's blocklist): the native hint about Mesa does not apply here.
const NO_ADAPTER = `This browser has WebGPU but gives the page no GPU adapter, so posefm cannot run here.
- Chrome and Edge: chrome://gpu says whether WebGPU is enabled and why not; a GPU on the
  blocklist runs with --enable-unsafe-webgpu (on Linux also --enable-features=Vulkan).
- Without a GPU, Chrome can run WebGPU on the CPU: --enable-unsafe-webgpu
  --use-webgpu-adapter=swiftshader (slow: minutes a pair).`;

let stopRequested = false;
// Rejected when the wasm module traps (a panic is a bug: its message is on the console): every
// wait of a run races it, so a run always ends.
let abortRun = () => {};
let aborted = Promise.resolve();
// Rejected with STOP by the Stop button: a frame's load (a video seek may never end) races it;
// a push in flight is let finish, so that its pair is kept.
const STOP = new Error('stopped');
let stopRun = () => {};
let stopped = Promise.resolve();
function newRun() {
  aborted = new Promise((_, reject) => { abortRun = reject; });
  stopped = new Promise((_, reject) => { stopRun = reject; });
  aborted.catch(() => {});
  stopped.catch(() => {});
}
const guarded = promise => Promise.race([promise, aborted]);
const trapped = why => abortRun(new Error(`posefm stopped: ${why} (a bug, reported on the console); reload the page to run again`));
window.addEventListener('error', e => trapped(e.message));
window.addEventListener('unhandledrejection', e => trapped(e.reason?.message ?? String(e.reason)));
// The last run's session: freed (its GPU device and weights) when the next run starts.
let lastSession = null;

function setState(state) { document.body.dataset.state = state; }

function fail(e) {
  const message = e instanceof Error ? e.message : String(e);
  $('error').textContent = message;
  $('progress-text').textContent = 'stopped by an error (below the Run button)';
  setState('error');
  $('error').scrollIntoView?.({ block: 'nearest' });
}

async function fetchBytes(url) {
  let response;
  try {
    response = await fetch(url);
  } catch (e) {
    throw new Error(`${url}: cannot fetch: ${e.message}`);
  }
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status} ${response.statusText}`);
  return new Uint8Array(await response.arrayBuffer());
}

const baseName = path => decodeURIComponent(path.split('?')[0].split('/').pop() || path);

// Natural order regardless of case (img2 before IMG10), as posefm run --images sorts.
const naturalOrder = (a, b) => a.localeCompare(b, undefined, { numeric: true, sensitivity: 'base' });
const IMAGE = /\.(png|jpe?g)$/i;

// The frames of a video, `fps` per second, as RGBA pixels.
function videoFrames(file, fps) {
  const video = document.createElement('video');
  video.muted = true;
  video.preload = 'auto';
  video.src = URL.createObjectURL(file);
  const cannot = () => new Error(`${file.name}: this browser cannot decode the video`);
  const ready = new Promise((resolve, reject) => {
    video.onloadedmetadata = resolve;
    video.onerror = () => reject(cannot());
  });
  const frame = i => async () => {
    await guarded(ready);
    await guarded(new Promise((resolve, reject) => {
      video.onseeked = resolve;
      video.onerror = () => reject(cannot());
      video.currentTime = i / fps;
    }));
    const canvas = new OffscreenCanvas(video.videoWidth, video.videoHeight);
    const g = canvas.getContext('2d');
    g.drawImage(video, 0, 0);
    const pixels = g.getImageData(0, 0, canvas.width, canvas.height);
    return { rgba: new Uint8Array(pixels.data.buffer), width: canvas.width, height: canvas.height };
  };
  return {
    async list() {
      await guarded(ready);
      if (!Number.isFinite(video.duration)) {
        throw new Error(`${file.name}: the video states no duration (a live recording?): convert it, or give its frames as images`);
      }
      if (!(fps > 0)) throw new Error(`video frames per second '${fps}': expected a number above 0`);
      const count = Math.floor(video.duration * fps);
      return Array.from({ length: count }, (_, i) => ({ name: `${file.name}#${i}`, load: frame(i) }));
    },
  };
}

// The run's inputs from the query string (null when it names no weights and frames).
function fromQuery(query) {
  if (!query.has('weights') || !query.has('frames')) return null;
  const urls = query.get('frames').split(',').filter(s => s.length > 0);
  const calib = query.get('calib');
  return {
    weights: async () => ({ bytes: await fetchBytes(query.get('weights')), name: baseName(query.get('weights')) }),
    camera: async () => {
      if (calib) return { text: new TextDecoder().decode(await fetchBytes(calib)), name: baseName(calib) };
      const k = query.get('intrinsics');
      if (!k) throw new Error('give the camera: intrinsics=fx,fy,cx,cy or calib=URL in the query (the form\'s fx, fy, cx and cy fields, or its calibration file)');
      return { text: k, name: undefined };
    },
    cameraId: query.get('camera') ?? '',
    frames: async () => urls.map(url => ({ name: baseName(url), load: async () => ({ bytes: await fetchBytes(url) }) })),
    samples: query.get('samples') ?? '10',
    seed: query.get('seed') ?? '0',
    kernels: query.get('kernels') ?? '',
  };
}

// The run's inputs from the form.
function fromForm() {
  const file = $('weights-file').files[0];
  const url = $('weights-url').value.trim();
  const calib = $('calib-file').files[0];
  const video = $('frames-video').files[0];
  const images = [...$('frames-folder').files, ...$('frames-files').files];
  return {
    weights: async () => {
      if (file) return { bytes: new Uint8Array(await file.arrayBuffer()), name: file.name };
      if (url) return { bytes: await fetchBytes(url), name: baseName(url) };
      throw new Error('pick a weights file (.safetensors) or give its URL');
    },
    camera: async () => {
      if (calib) return { text: await calib.text(), name: calib.name };
      const k = ['fx', 'fy', 'cx', 'cy'].map(id => $(id).value.trim());
      if (k.every(v => v === '')) throw new Error('give the camera: fx, fy, cx and cy, or a calibration file');
      const bad = ['fx', 'fy', 'cx', 'cy'].find((id, i) => !Number.isFinite(Number(k[i])) || k[i] === '');
      if (bad) throw new Error(`camera field ${bad}: '${$(bad).value}' is not a number (pixels)`);
      if (!(Number(k[0]) > 0 && Number(k[1]) > 0)) throw new Error('camera fields fx and fy: the focal lengths must be positive (pixels)');
      return { text: k.join(','), name: undefined };
    },
    cameraId: $('camera-id').value.trim(),
    frames: async () => {
      if (video) return videoFrames(video, Number($('video-fps').value)).list();
      // A folder's own files only, as posefm run --images reads one (webkitdirectory lists
      // the subfolders' too: EuRoC's mav0 would run cam0 then cam1).
      const direct = f => (f.webkitRelativePath.match(/\//g) ?? []).length <= 1;
      const files = images.filter(f => direct(f) && IMAGE.test(f.name) && !f.name.startsWith('.'));
      files.sort((a, b) => naturalOrder(a.webkitRelativePath || a.name, b.webkitRelativePath || b.name));
      return files.map(f => ({ name: f.webkitRelativePath || f.name, load: async () => ({ bytes: new Uint8Array(await f.arrayBuffer()) }) }));
    },
    samples: $('samples').value,
    seed: $('seed').value || '0',
    kernels: $('kernels').value,
  };
}

const median = xs => {
  const s = [...xs].sort((a, b) => a - b);
  return s.length ? (s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2) : NaN;
};

// What each stage of a frame is, by the CPU's clock.
const STAGE_NAMES = {
  read: 'read (file or fetch)',
  decode: 'decode (PNG/JPEG, in wasm)',
  upload: 'upload (queue writes)',
  submit: 'record, submit, pose math',
  readback: 'GPU work and readback (the wait)',
};

// The GPU's own stages of a pair, by its timestamps (where the adapter has timestamp queries):
// the engine's five compute passes.
const GPU_STAGE_NAMES = {
  preprocess: 'GPU: preprocess (resize, normalise)',
  pyramid: 'GPU: feature pyramid',
  decoder: 'GPU: flow decoder (cost volumes)',
  encoder: 'GPU: FMNet encoder',
  sampler: 'GPU: sampler (the ODE)',
};
const NO_GPU_STAGES = 'GPU stages (preprocess, pyramid, flow decoder, FMNet encoder, sampler): unavailable, this browser\'s WebGPU adapter has no timestamp queries (posefm bench gives them natively)';

function showStages(stages, gpuStages) {
  const row = (names) => ([name, ms]) => `<tr><th>${names[name] ?? name}</th><td>${median(ms).toFixed(1)} ms</td></tr>`;
  const gpu = Object.entries(gpuStages);
  $('stages').innerHTML = '<tr><th>stage (median per frame, CPU clock)</th><td></td></tr>' +
    Object.entries(stages).map(row(STAGE_NAMES)).join('') +
    (gpu.length
      ? '<tr><th>GPU stages (median per pair, timestamp queries)</th><td></td></tr>' + gpu.map(row(GPU_STAGE_NAMES)).join('')
      : `<tr><th colspan="2">${NO_GPU_STAGES}</th></tr>`);
}

// The rate of a run: frames per second, or seconds per pair below one frame a second.
const rate = (pairs, seconds) => (pairs / seconds >= 1
  ? `${(pairs / seconds).toFixed(2)} FPS`
  : `${(seconds / pairs).toFixed(1)} s per pair`);

function offerDownloads(session) {
  const files = [
    ['trajectory.tum', session.trajectory_tum()],
    ['motions.csv', session.motions_csv()],
    ['samples.csv', session.samples_csv()],
    ['covariances.csv', session.covariances_csv()],
  ];
  $('downloads').replaceChildren(...files.map(([name, text]) => {
    const a = document.createElement('a');
    a.href = URL.createObjectURL(new Blob([text], { type: 'text/plain' }));
    a.download = name;
    a.textContent = name;
    return a;
  }));
}

const MAX_SEED = 2n ** 64n - 1n;

function clearOutputs() {
  for (const a of $('downloads').querySelectorAll('a')) URL.revokeObjectURL(a.href);
  $('downloads').replaceChildren();
  for (const id of ['error', 'result', 'progress-text', 'device', 'stages']) $(id).textContent = '';
  $('progress').value = 0;
  for (const id of ['top-view', 'pair-std']) $(id).getContext('2d').clearRect(0, 0, $(id).width, $(id).height);
}

async function run(inputs) {
  stopRequested = false;
  newRun();
  setState('running');
  clearOutputs();
  lastSession?.free();
  lastSession = null;
  $('run').disabled = true;
  $('stop').disabled = false;
  let session = null;
  try {
    if (!navigator.gpu) throw new Error(NO_WEBGPU);
    if (!/^\d+$/.test(String(inputs.samples))) throw new Error(`--samples '${inputs.samples}': expected a whole number`);
    if (!/^\d+$/.test(String(inputs.seed)) || BigInt(inputs.seed) > MAX_SEED) {
      throw new Error(`--seed '${inputs.seed}': expected a whole number from 0 to ${MAX_SEED}`);
    }
    const [weights, camera, frames] = await guarded(Promise.all([inputs.weights(), inputs.camera(), inputs.frames()]));
    if (frames.length < 2) throw new Error(`${frames.length} frames: at least 2 are needed`);
    // The browser's own words for its adapter (wgpu's name of it is empty on the web).
    const gpu = await guarded(navigator.gpu.requestAdapter());
    if (!gpu) {
      $('nowebgpu').textContent = NO_ADAPTER;
      $('nowebgpu').hidden = false;
      throw new Error(NO_ADAPTER);
    }
    const info = gpu?.info ?? {};
    const browserAdapter = [info.vendor, info.architecture, info.device, info.description].filter(Boolean).join(' ');
    $('progress-text').textContent = 'building the engine...';
    // Above u32 it is refused as the CLI refuses it (the library checks the count).
    const samples = Math.min(Number(inputs.samples), 2 ** 32 - 1);
    session = await guarded(Session.open(weights.bytes, weights.name, camera.text, camera.name,
      inputs.cameraId || undefined, samples, BigInt(inputs.seed), inputs.kernels));
    lastSession = session;
    $('device').textContent = `${browserAdapter || session.adapter}, ${session.kernels} kernels`;
    const stages = { read: [], decode: [], upload: [], submit: [], readback: [] };
    const gpuStages = {};
    const start = performance.now();
    let first = null;
    for (const [i, frame] of frames.entries()) {
      if (stopRequested) break;
      const t0 = performance.now();
      let data;
      try {
        data = await Promise.race([guarded(frame.load()), stopped]);
      } catch (e) {
        if (e === STOP) break;
        throw e;
      }
      stages.read.push(performance.now() - t0);
      const json = await guarded(data.bytes ? session.push(data.bytes, frame.name)
        : session.push_rgba(data.rgba, data.width, data.height, frame.name));
      if (first === null) first = performance.now();
      if (json) {
        const motion = JSON.parse(json);
        for (const [k, ms] of Object.entries(motion.ms)) stages[k].push(ms);
        for (const [k, ms] of Object.entries(motion.gpu_ms ?? {})) (gpuStages[k] ??= []).push(ms);
        console.log(`pair ${motion.pair}: ${JSON.stringify(motion.ms)} ms`);
        const plot = JSON.parse(session.plot_json());
        drawTopView($('top-view'), plot);
        drawPairStd($('pair-std'), plot);
      }
      const pairs = i;
      const seconds = (performance.now() - first) / 1e3;
      $('progress').value = (i + 1) / frames.length;
      $('progress-text').textContent = `frame ${i + 1} of ${frames.length}` +
        (pairs > 0 && seconds > 0 ? `, ${rate(pairs, seconds)}` : '');
      showStages(stages, gpuStages);
    }
    const pairs = JSON.parse(session.motions_json());
    const result = {
      adapter: browserAdapter || session.adapter,
      kernels: session.kernels,
      frames: pairs.length + 1,
      seconds_per_pair: pairs.length ? (performance.now() - first) / 1e3 / pairs.length : null,
      seconds_total: (performance.now() - start) / 1e3,
      ms: Object.fromEntries(Object.entries(stages).map(([k, v]) => [k, median(v)])),
      gpu_ms: Object.keys(gpuStages).length
        ? Object.fromEntries(Object.entries(gpuStages).map(([k, v]) => [k, median(v)]))
        : null,
      motions: pairs,
    };
    $('result').textContent = JSON.stringify(result);
    setState('done');
  } catch (e) {
    fail(e);
  } finally {
    $('run').disabled = false;
    $('stop').disabled = true;
    // What finished stays downloadable, also after an error or a stop (not after a trap: the
    // module is gone then).
    try {
      if (session) offerDownloads(session);
    } catch (e) {
      console.error(e);
    }
  }
}

// The inputs a query string gives, shown in the form's fields (the frames, which have no URL
// field, in the progress line), so that the page says what it runs.
function showQueryInForm(query) {
  const set = (id, value) => { if (value !== null) $(id).value = value; };
  set('weights-url', query.get('weights'));
  const k = (query.get('intrinsics') ?? '').split(',');
  if (k.length >= 4) ['fx', 'fy', 'cx', 'cy'].forEach((id, i) => set(id, k[i]));
  set('camera-id', query.get('camera'));
  set('samples', query.get('samples'));
  set('seed', query.get('seed'));
  set('kernels', query.get('kernels'));
  const frames = query.get('frames');
  if (frames) $('progress-text').textContent = `frames from the query: ${frames.split(',').filter(Boolean).length}`;
}

async function main() {
  if (!navigator.gpu) {
    $('nowebgpu').textContent = NO_WEBGPU;
    $('nowebgpu').hidden = false;
  }
  // The form is wired before the module loads (Run stays disabled until it has), so a click
  // meanwhile never submits the form natively (a reload that loses the picked files).
  $('inputs').addEventListener('submit', e => { e.preventDefault(); if (!$('run').disabled) run(fromForm()); });
  $('stop').addEventListener('click', () => {
    stopRequested = true;
    stopRun(STOP);
  });
  await init();
  $('run').disabled = false;
  const query = new URLSearchParams(location.search);
  showQueryInForm(query);
  const scripted = fromQuery(query);
  if (scripted) await run(scripted);
  else setState('ready');
}

main().catch(fail);
