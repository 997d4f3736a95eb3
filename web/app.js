// The page: reads the inputs (the form, or the query string for scripts and tests), streams
// the frames through a posefm Session on the browser's WebGPU, draws the figure as the motions
// arrive, and offers the outputs posefm run writes.
//
// Query (all URLs fetched from the page's origin or a CORS-enabled one):
//   ?weights=URL&frames=URL,URL,...&intrinsics=fx,fy,cx,cy&samples=m&seed=s
//   optional: calib=URL (instead of intrinsics), kernels=gpu|portable|cpu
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

let stopRequested = false;

function setState(state) { document.body.dataset.state = state; }

function fail(e) {
  const message = e instanceof Error ? e.message : String(e);
  $('error').textContent = message;
  setState('error');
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
  video.src = URL.createObjectURL(file);
  const ready = new Promise((resolve, reject) => {
    video.onloadedmetadata = resolve;
    video.onerror = () => reject(new Error(`${file.name}: this browser cannot decode the video`));
  });
  let count = null;
  const frame = i => async () => {
    await ready;
    await new Promise(resolve => { video.onseeked = resolve; video.currentTime = i / fps; });
    const canvas = new OffscreenCanvas(video.videoWidth, video.videoHeight);
    const g = canvas.getContext('2d');
    g.drawImage(video, 0, 0);
    const pixels = g.getImageData(0, 0, canvas.width, canvas.height);
    return { rgba: new Uint8Array(pixels.data.buffer), width: canvas.width, height: canvas.height };
  };
  return {
    async list() {
      await ready;
      count = Math.max(0, Math.floor(video.duration * fps));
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
    camera: async () => calib
      ? { text: new TextDecoder().decode(await fetchBytes(calib)), name: baseName(calib) }
      : { text: query.get('intrinsics') ?? '', name: undefined },
    frames: async () => urls.map(url => ({ name: baseName(url), load: async () => ({ bytes: await fetchBytes(url) }) })),
    samples: Number(query.get('samples') ?? 10),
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
      if (k.some(v => v === '')) throw new Error('give the camera: fx, fy, cx and cy, or a calibration file');
      return { text: k.join(','), name: undefined };
    },
    frames: async () => {
      if (video) return videoFrames(video, Number($('video-fps').value)).list();
      const files = images.filter(f => IMAGE.test(f.name) && !f.name.startsWith('.'));
      files.sort((a, b) => naturalOrder(a.webkitRelativePath || a.name, b.webkitRelativePath || b.name));
      return files.map(f => ({ name: f.webkitRelativePath || f.name, load: async () => ({ bytes: new Uint8Array(await f.arrayBuffer()) }) }));
    },
    samples: Number($('samples').value),
    seed: $('seed').value || '0',
    kernels: $('kernels').value,
  };
}

const median = xs => {
  const s = [...xs].sort((a, b) => a - b);
  return s.length ? (s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2) : NaN;
};

// What each stage of a frame is (the page has only the CPU's clock: WebGPU's timestamps are
// behind a flag).
const STAGE_NAMES = {
  read: 'read (file or fetch)',
  decode: 'decode (PNG/JPEG, in wasm)',
  upload: 'upload (queue writes)',
  submit: 'record, submit, pose math',
  readback: 'GPU work and readback (the wait)',
};

function showStages(stages) {
  const rows = Object.entries(stages).map(([name, ms]) => `<tr><th>${STAGE_NAMES[name]}</th><td>${median(ms).toFixed(1)} ms</td></tr>`);
  $('stages').innerHTML = '<tr><th>stage (median per frame, CPU clock)</th><td></td></tr>' + rows.join('');
}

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

async function run(inputs) {
  stopRequested = false;
  setState('running');
  $('error').textContent = '';
  $('result').textContent = '';
  $('run').disabled = true;
  $('stop').disabled = false;
  let session = null;
  try {
    if (!navigator.gpu) throw new Error(NO_WEBGPU);
    const [weights, camera, frames] = await Promise.all([inputs.weights(), inputs.camera(), inputs.frames()]);
    if (frames.length < 2) throw new Error(`${frames.length} frames: at least 2 are needed`);
    if (!/^\d+$/.test(String(inputs.seed))) throw new Error(`--seed '${inputs.seed}': expected a whole number`);
    // The browser's own words for its adapter (wgpu's name of it is empty on the web).
    const gpu = await navigator.gpu.requestAdapter();
    const info = gpu?.info ?? {};
    const browserAdapter = [info.vendor, info.architecture, info.device, info.description].filter(Boolean).join(' ');
    $('progress-text').textContent = 'building the engine...';
    session = await Session.open(weights.bytes, weights.name, camera.text, camera.name,
      inputs.samples, BigInt(inputs.seed), inputs.kernels);
    $('device').textContent = `${browserAdapter || session.adapter}, ${session.kernels} kernels`;
    const stages = { read: [], decode: [], upload: [], submit: [], readback: [] };
    const start = performance.now();
    let first = null;
    for (const [i, frame] of frames.entries()) {
      if (stopRequested) break;
      const t0 = performance.now();
      const data = await frame.load();
      stages.read.push(performance.now() - t0);
      const json = await (data.bytes ? session.push(data.bytes, frame.name)
        : session.push_rgba(data.rgba, data.width, data.height, frame.name));
      if (first === null) first = performance.now();
      if (json) {
        const motion = JSON.parse(json);
        for (const [k, ms] of Object.entries(motion.ms)) stages[k].push(ms);
        console.log(`pair ${motion.pair}: ${JSON.stringify(motion.ms)} ms`);
        const plot = JSON.parse(session.plot_json());
        drawTopView($('top-view'), plot);
        drawPairStd($('pair-std'), plot);
      }
      const pairs = i;
      const seconds = (performance.now() - first) / 1e3;
      $('progress').value = (i + 1) / frames.length;
      $('progress-text').textContent = `frame ${i + 1} of ${frames.length}` +
        (pairs > 0 && seconds > 0 ? `, ${(pairs / seconds).toFixed(2)} FPS` : '');
      showStages(stages);
    }
    const pairs = JSON.parse(session.motions_json());
    const result = {
      adapter: browserAdapter || session.adapter,
      kernels: session.kernels,
      frames: pairs.length + 1,
      seconds_per_pair: pairs.length ? (performance.now() - first) / 1e3 / pairs.length : null,
      seconds_total: (performance.now() - start) / 1e3,
      ms: Object.fromEntries(Object.entries(stages).map(([k, v]) => [k, median(v)])),
      motions: pairs,
    };
    $('result').textContent = JSON.stringify(result);
    setState('done');
  } catch (e) {
    fail(e);
  } finally {
    // What finished stays downloadable, also after an error or a stop.
    if (session) offerDownloads(session);
    $('run').disabled = false;
    $('stop').disabled = true;
  }
}

async function main() {
  if (!navigator.gpu) {
    $('nowebgpu').textContent = NO_WEBGPU;
    $('nowebgpu').hidden = false;
  }
  await init();
  $('inputs').addEventListener('submit', e => { e.preventDefault(); run(fromForm()); });
  $('stop').addEventListener('click', () => { stopRequested = true; });
  const scripted = fromQuery(new URLSearchParams(location.search));
  if (scripted) await run(scripted);
  else setState('ready');
}

main().catch(fail);
