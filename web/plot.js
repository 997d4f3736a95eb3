// The figure of trajectory.png, drawn on the page's canvases, with axes, ticks and units: the
// top view of the estimate (x right across, z forward up, as trajectory.png) with
// 1-sigma position ellipses (at most 40, evenly spaced, and the last), and below it each pair's
// translation std. `data` is Session.plot_json(): poses (t, 3x3 position covariance) and
// pair_std.

const MAX_ELLIPSES = 40;

// Tick values of an axis from lo to hi: 1, 2 or 5 times a power of ten apart, about n of them.
function ticks(lo, hi, n = 5) {
  const span = hi - lo;
  if (!(span > 0) || !Number.isFinite(span)) return [lo];
  const raw = span / n, p = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map(m => m * p).find(s => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

// A tick label with the decimals its step needs.
const tickLabel = (v, all) => {
  const step = all.length > 1 ? Math.abs(all[1] - all[0]) : 1;
  return v.toFixed(Math.max(0, -Math.floor(Math.log10(step))));
};

// Axis lines, ticks and labels around the plotting box [left, top, right, bottom] for the data
// ranges [x0, x1] across and [y0, y1] up, `px` mapping data to pixels.
function drawAxes(g, box, [x0, x1], [y0, y1], px, xName, yName) {
  const [left, top, right, bottom] = box;
  g.strokeStyle = '#888'; g.lineWidth = 1; g.fillStyle = '#222';
  g.beginPath(); g.moveTo(left, top); g.lineTo(left, bottom); g.lineTo(right, bottom); g.stroke();
  const xs = ticks(x0, x1), ys = ticks(y0, y1);
  g.textAlign = 'center';
  for (const v of xs) {
    const [x] = px([v, y0]);
    g.beginPath(); g.moveTo(x, bottom); g.lineTo(x, bottom + 4); g.stroke();
    g.fillText(tickLabel(v, xs), x, bottom + 16);
  }
  g.textAlign = 'right';
  for (const v of ys) {
    const [, y] = px([x0, v]);
    g.beginPath(); g.moveTo(left - 4, y); g.lineTo(left, y); g.stroke();
    g.fillText(tickLabel(v, ys), left - 6, y + 4);
  }
  g.textAlign = 'center';
  g.fillText(xName, (left + right) / 2, bottom + 32);
  g.save(); g.translate(14, (top + bottom) / 2); g.rotate(-Math.PI / 2); g.fillText(yName, 0, 0); g.restore();
  g.textAlign = 'left';
}

// Points on the 1-sigma ellipse of the 2x2 covariance [[a, b], [b, c]] around m; null when it
// has no extent or is not finite (as sigma_ellipse: a rank-1 covariance, 2 samples, is a line).
function sigmaEllipse(m, a, b, c) {
  const half = (a + c) / 2, d = Math.sqrt(((a - c) / 2) ** 2 + b * b);
  const r1 = Math.sqrt(Math.max(half + d, 0)), r2 = Math.sqrt(Math.max(half - d, 0));
  if (!(r1 > 0) || !Number.isFinite(r1) || !m.every(Number.isFinite)) return null;
  const theta = 0.5 * Math.atan2(2 * b, a - c);
  const out = [];
  for (let i = 0; i <= 48; i++) {
    const u = (2 * Math.PI * i) / 48;
    const x = r1 * Math.cos(u), y = r2 * Math.sin(u);
    out.push([m[0] + x * Math.cos(theta) - y * Math.sin(theta), m[1] + x * Math.sin(theta) + y * Math.cos(theta)]);
  }
  return out;
}

// The top view of the first camera's frame, as trajectory.png: x (right) across, z (forward) up.
const [AX, AY] = [0, 2];

export function drawTopView(canvas, data) {
  const g = canvas.getContext('2d');
  const W = canvas.width, H = canvas.height;
  const box = [70, 34, W - 20, H - 50];
  g.clearRect(0, 0, W, H);
  g.font = '12px sans-serif';
  const finite = t => t.every(Number.isFinite);
  const poses = data.poses.filter(p => finite(p.t));
  const ts = poses.map(p => p.t);
  if (ts.length === 0) return;
  const pts = ts.map(t => [t[AX], t[AY]]);
  const all = poses.map(p => sigmaEllipse([p.t[AX], p.t[AY]], p.cov[AX][AX], p.cov[AX][AY], p.cov[AY][AY]))
    .filter(Boolean);
  const stride = Math.max(1, Math.ceil(all.length / MAX_ELLIPSES));
  const ellipses = all.filter((e, i) => i % stride === 0 || i + 1 === all.length);
  // The view holds the trajectory, and the ellipses unless they dwarf it.
  const bounds = ps => ps.reduce(([x0, y0, x1, y1], [x, y]) =>
    [Math.min(x0, x), Math.min(y0, y), Math.max(x1, x), Math.max(y1, y)], [Infinity, Infinity, -Infinity, -Infinity]);
  let [x0, y0, x1, y1] = bounds(pts);
  const span = Math.max(x1 - x0, y1 - y0, 1e-6);
  const [ex0, ey0, ex1, ey1] = bounds(ellipses.flat());
  if (ellipses.length && Math.max(ex1 - ex0, ey1 - ey0) < 3 * span) [x0, y0, x1, y1] = [Math.min(x0, ex0), Math.min(y0, ey0), Math.max(x1, ex1), Math.max(y1, ey1)];
  // Equal scale on both axes: the shorter one is widened around its middle.
  const [bw, bh] = [box[2] - box[0], box[3] - box[1]];
  const scale = Math.min(bw / Math.max(x1 - x0, 1e-6), bh / Math.max(y1 - y0, 1e-6));
  const [cx, cy] = [(x0 + x1) / 2, (y0 + y1) / 2];
  [x0, x1, y0, y1] = [cx - bw / scale / 2, cx + bw / scale / 2, cy - bh / scale / 2, cy + bh / scale / 2];
  const px = ([x, y]) => [box[0] + (x - x0) * scale, box[3] - (y - y0) * scale];
  g.strokeStyle = '#e69f00'; g.lineWidth = 1;
  for (const e of ellipses) {
    g.beginPath(); e.map(px).forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y))); g.stroke();
  }
  g.strokeStyle = '#0072b2'; g.lineWidth = 2; g.beginPath();
  pts.map(px).forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y))); g.stroke();
  g.fillStyle = '#0072b2';
  const [lx, ly] = px(pts[pts.length - 1]); g.fillRect(lx - 3, ly - 3, 6, 6);
  drawAxes(g, box, [x0, x1], [y0, y1], px, 'x (right) [model units]', 'z (forward) [model units]');
  g.fillStyle = '#222';
  g.fillText('estimate, top view of the first camera\'s frame (unscaled); orange: 1-sigma position', box[0], 18);
}

export function drawPairStd(canvas, data) {
  const g = canvas.getContext('2d');
  const W = canvas.width, H = canvas.height;
  const box = [70, 24, W - 20, H - 42];
  g.clearRect(0, 0, W, H);
  g.font = '12px sans-serif';
  const s = data.pair_std;
  g.fillStyle = '#222';
  g.fillText('per-pair translation std (norm of the samples\' std)', box[0], 14);
  if (s.length === 0) return;
  const top = Math.max(...s, 1e-12) * 1.05;
  const last = Math.max(s.length - 1, 1);
  const px = ([i, v]) => [box[0] + (i / last) * (box[2] - box[0]), box[3] - (v / top) * (box[3] - box[1])];
  g.strokeStyle = '#009e73'; g.lineWidth = 1.5; g.beginPath();
  s.forEach((v, i) => {
    const [x, y] = px([s.length === 1 ? 0.5 : i, v]);
    i ? g.lineTo(x, y) : g.moveTo(x, y);
  });
  g.stroke();
  drawAxes(g, box, [0, last], [0, top], px, 'pair', 'std [model units]');
}
