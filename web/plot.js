// The figure of trajectory.png, drawn on the page's canvases: the top view of the estimate with
// 1-sigma position ellipses (at most 40, evenly spaced, and the last), and below it each pair's
// translation std. `data` is Session.plot_json(): poses (t, 3x3 position covariance) and
// pair_std.

const MAX_ELLIPSES = 40;

// The plane of the two axes that spread most; ties drop y, the camera frame's down axis (as
// trajectory.png chooses).
function viewAxes(points) {
  const spread = k => Math.max(...points.map(p => p[k])) - Math.min(...points.map(p => p[k]));
  const s = [spread(0), spread(1), spread(2)];
  const drop = [1, 0, 2].reduce((a, b) => (s[b] < s[a] ? b : a));
  return drop === 0 ? [2, 1] : drop === 1 ? [0, 2] : [0, 1];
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

const AXIS = ['x', 'y', 'z'];

export function drawTopView(canvas, data) {
  const g = canvas.getContext('2d');
  const W = canvas.width, H = canvas.height, pad = 40;
  g.clearRect(0, 0, W, H);
  g.font = '12px sans-serif';
  const finite = t => t.every(Number.isFinite);
  const poses = data.poses.filter(p => finite(p.t));
  const ts = poses.map(p => p.t);
  if (ts.length === 0) return;
  const [ax, ay] = viewAxes(ts);
  const pts = ts.map(t => [t[ax], t[ay]]);
  const all = poses.map(p => sigmaEllipse([p.t[ax], p.t[ay]], p.cov[ax][ax], p.cov[ax][ay], p.cov[ay][ay]))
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
  const scale = Math.min((W - 2 * pad) / Math.max(x1 - x0, 1e-6), (H - 2 * pad) / Math.max(y1 - y0, 1e-6));
  const px = ([x, y]) => [pad + (x - x0) * scale + ((W - 2 * pad) - (x1 - x0) * scale) / 2,
    H - pad - (y - y0) * scale - ((H - 2 * pad) - (y1 - y0) * scale) / 2];
  g.strokeStyle = '#e69f00'; g.lineWidth = 1;
  for (const e of ellipses) {
    g.beginPath(); e.map(px).forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y))); g.stroke();
  }
  g.strokeStyle = '#0072b2'; g.lineWidth = 2; g.beginPath();
  pts.map(px).forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y))); g.stroke();
  g.fillStyle = '#0072b2';
  const [lx, ly] = px(pts[pts.length - 1]); g.fillRect(lx - 3, ly - 3, 6, 6);
  g.fillStyle = '#222';
  g.fillText(`estimate (camera frame of frame 0, unscaled), ${AXIS[ax]} right, ${AXIS[ay]} up; orange: 1-sigma position`, pad, 20);
  g.fillText(`span ${(x1 - x0).toPrecision(3)} x ${(y1 - y0).toPrecision(3)}`, pad, H - 12);
}

export function drawPairStd(canvas, data) {
  const g = canvas.getContext('2d');
  const W = canvas.width, H = canvas.height, pad = 30;
  g.clearRect(0, 0, W, H);
  g.font = '12px sans-serif';
  const s = data.pair_std;
  g.fillStyle = '#222';
  g.fillText('per-pair translation std (norm of the samples\' std)', pad, 14);
  if (s.length === 0) return;
  const top = Math.max(...s, 1e-12);
  g.strokeStyle = '#009e73'; g.lineWidth = 1.5; g.beginPath();
  s.forEach((v, i) => {
    const x = pad + (s.length === 1 ? 0.5 : i / (s.length - 1)) * (W - 2 * pad);
    const y = H - pad - (v / top) * (H - 2 * pad - 10);
    i ? g.lineTo(x, y) : g.moveTo(x, y);
  });
  g.stroke();
  g.fillText(`max ${top.toPrecision(3)}`, W - pad - 80, 14);
  g.fillText('pair', W / 2, H - 8);
}
