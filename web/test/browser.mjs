// Opens web/dist's page in headless Chromium and prints what it ended with, for
// tests/browser.rs: node browser.mjs CONFIG.json, where CONFIG holds
//   dist: the built page (web/dist), data: a folder served at /data/,
//   query: the page's query string, flags: Chromium's extra flags, timeout_s, and
//   optionally screenshot: a PNG file to write of the page as it ended.
// Both folders are served by this script on 127.0.0.1 only. Prints one JSON line:
// {"state": "done"|"error"|"timeout", "result": ..., "error": ..., "progress": ..., "form": {...},
// "console": [...]}.
import { createServer } from 'node:http';
import { readFile } from 'node:fs/promises';
import { extname, join, normalize } from 'node:path';
import puppeteer from 'puppeteer-core';

const config = JSON.parse(await readFile(process.argv[2], 'utf8'));
const TYPES = { '.html': 'text/html', '.js': 'text/javascript', '.css': 'text/css',
  '.wasm': 'application/wasm', '.png': 'image/png', '.jpg': 'image/jpeg', '.txt': 'text/plain' };

const server = createServer(async (req, res) => {
  const path = normalize(decodeURIComponent(new URL(req.url, 'http://x').pathname));
  const file = path.startsWith('/data/') ? join(config.data, path.slice(6))
    : join(config.dist, path === '/' ? 'index.html' : path);
  try {
    const body = await readFile(file);
    res.writeHead(200, { 'content-type': TYPES[extname(file)] ?? 'application/octet-stream' });
    res.end(body);
  } catch {
    res.writeHead(404);
    res.end();
  }
});
await new Promise(resolve => server.listen(0, '127.0.0.1', resolve));
const origin = `http://127.0.0.1:${server.address().port}`;

const browser = await puppeteer.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  headless: true,
  // The page's run may take minutes on a CPU adapter: no protocol call ends before it.
  protocolTimeout: (config.timeout_s + 60) * 1000,
  args: ['--no-sandbox', '--enable-unsafe-webgpu', ...config.flags],
});
const consoleLines = [];
let outcome;
try {
  const page = await browser.newPage();
  page.on('console', m => consoleLines.push(`${m.type()}: ${m.text()}`));
  page.on('pageerror', e => consoleLines.push(`pageerror: ${e.message}`));
  await page.goto(`${origin}/?${config.query}`);
  try {
    await page.waitForSelector('body[data-state="done"], body[data-state="error"]',
      { timeout: config.timeout_s * 1000 });
  } catch {
    // Timed out: report what the page showed.
  }
  outcome = await page.evaluate(() => ({
    state: document.body.dataset.state ?? 'timeout',
    result: document.getElementById('result').textContent,
    error: document.getElementById('error').textContent,
    progress: document.getElementById('progress-text').textContent,
    device: document.getElementById('device').textContent,
    stages: document.getElementById('stages').textContent,
    // The form's fields, as the query string filled them.
    form: Object.fromEntries(['weights-url', 'fx', 'fy', 'cx', 'cy', 'samples', 'seed', 'kernels']
      .map(id => [id, document.getElementById(id).value])),
    // Whether the error box is on the first screen (the page's top 800 pixels).
    error_top: document.getElementById('error').getBoundingClientRect().top + window.scrollY,
  }));
  if (outcome.state === 'running') outcome.state = 'timeout';
  if (config.screenshot) await page.screenshot({ path: config.screenshot, fullPage: true });
} finally {
  await browser.close();
  server.close();
}
console.log(JSON.stringify({ ...outcome, console: consoleLines }));
