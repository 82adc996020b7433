// The README's real-lake picture: `usv-gcs serve` with four `usv-gcs sim`
// boats in the western part of the island lake (tests/fixtures), the lake
// uploaded as exported (GeoJSON MultiPolygon with the island as a hole),
// started, and the dashboard photographed at 70 % coverage to
// docs/real-lake.png; the mission's figures at 99 % are printed.
//
//   cargo build && node tests/browser/lake-screenshot.mjs
//
// Not part of the tests (tests/water.rs checks the same mission); it needs
// Chromium (/usr/bin/chromium, or CHROMIUM=…) and playwright-core, as the
// browser test does.
import { spawn } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { until } from './until.mjs';

const root = join(dirname(fileURLToPath(import.meta.url)), '..', '..');
const bin = process.env.USV_GCS_BIN || join(root, 'target', 'debug', 'usv-gcs');
const dir = mkdtempSync(join(tmpdir(), 'usv-gcs-lake-'));
const speedup = '10';

const server = spawn(bin, ['serve', '--speedup', speedup, '--http', '127.0.0.1:0', '--mavlink', 'udpin:127.0.0.1:0',
  '--db', join(dir, 'lake.db'), '--no-default-mission'], { stdio: ['ignore', 'pipe', 'inherit'] });
let out = '';
server.stdout.on('data', (d) => { out += d; });
let boats, browser;
try {
  const url = await until('the dashboard URL', () => (out.match(/dashboard: (http:\/\/[0-9.:]+)\//) || [])[1], 60000);
  const mav = await until('the MAVLink address', () => (out.match(/MAVLink: ([0-9.:]+)/) || [])[1], 10000);
  const token = await until('the API token', () => (out.match(/API token \(new[^:]*: ([0-9a-f]{64})/) || [])[1], 10000);
  // the lake's vertex centroid is the mission frame; the boats start 45 m
  // west and 8 m north of it, in open water clear of the island
  boats = spawn(bin, ['sim', '--boats', '4', '--speedup', speedup, '--gcs', mav, '--prearm', '0',
    '--origin', '47.362072,8.555403'], { stdio: 'ignore' });
  const api = async (method, path, body) => {
    const r = await fetch(`${url}/api/v1${path}`, {
      method, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' }, body,
    });
    const text = await r.text();
    if (!r.ok) throw new Error(`${method} ${path}: ${r.status} ${text}`);
    return text ? JSON.parse(text) : null;
  };
  await until('four boats with a position', async () => {
    const v = await api('GET', '/vessels');
    const list = Array.isArray(v) ? v : v.vessels || [];
    return list.length === 4 && list.every((b) => b.position);
  }, 60000);
  const lake = readFileSync(join(root, 'tests', 'fixtures', 'island-lake.geojson'));
  const m = await api('POST', '/missions?name=Island%20lake', lake);
  await api('POST', `/missions/${m.id}/start`, '{}');
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--no-first-run', '--disable-background-networking'],
  });
  const page = await browser.newPage({ viewport: { width: 1400, height: 850 } });
  page.on('dialog', (d) => (d.type() === 'prompt' ? d.accept(token) : d.accept()));
  await page.goto(`${url}/`);
  const status = () => api('GET', `/missions/${m.id}`);
  await until('70 % coverage', async () => ((await status()).status?.coverage?.current ?? 0) >= 0.7, 600000);
  await page.screenshot({ path: join(root, 'docs', 'real-lake.png') });
  console.log('wrote docs/real-lake.png');
  const done = await until('the mission completed', async () => {
    const s = await status();
    return s.state === 'completed' && s;
  }, 900000);
  const report = await api('GET', `/missions/${m.id}/report`);
  console.log(JSON.stringify({ state: done.state, report }, null, 1).slice(0, 4000));
} finally {
  if (browser) await browser.close();
  if (boats) boats.kill('SIGKILL');
  server.kill('SIGINT');
  await new Promise((r) => setTimeout(r, 1500));
  server.kill('SIGKILL');
  rmSync(dir, { recursive: true, force: true });
}
