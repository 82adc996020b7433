// The README's lake pictures: `usv-gcs serve` with `usv-gcs sim` boats on a
// lake uploaded as exported, started, and the dashboard photographed at a
// coverage to docs/; the mission's figures at 99 % are printed.
//
//   cargo build && node tests/browser/lake-screenshot.mjs          # the island lake
//   LAKE=osm cargo build && LAKE=osm node tests/browser/lake-screenshot.mjs
//
// The island lake (tests/fixtures, a GeoJSON MultiPolygon with the island
// as a hole): four boats in its western part, at 70 %, docs/real-lake.png.
// LAKE=osm: the OpenStreetMap lake (tests/fixtures/exported, way 54228760),
// eight boats at its vertex centroid, at 50 %, docs/osm-lake.png.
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
const osm = process.env.LAKE === 'osm';
const lakes = {
  island: {
    file: join('tests', 'fixtures', 'island-lake.geojson'), name: 'Island%20lake', boats: 4,
    // the lake's vertex centroid is the mission frame; the boats start 45 m
    // west and 8 m north of it, in open water clear of the island
    origin: '47.362072,8.555403', shot: 0.7, png: 'real-lake.png', speedup: '10',
  },
  osm: {
    file: join('tests', 'fixtures', 'exported', 'osm-ballaleshwar-lake.geojson'), name: 'Ballaleshwar%20Lake',
    boats: 8, origin: '18.993354,73.111196', shot: 0.5, png: 'osm-lake.png', speedup: '5',
  },
};
const lake = osm ? lakes.osm : lakes.island;
const speedup = lake.speedup;

const server = spawn(bin, ['serve', '--speedup', speedup, '--http', '127.0.0.1:0', '--mavlink', 'udpin:127.0.0.1:0',
  '--db', join(dir, 'lake.db'), '--no-default-mission'], { stdio: ['ignore', 'pipe', 'inherit'] });
let out = '';
server.stdout.on('data', (d) => { out += d; });
let boats, browser;
try {
  const url = await until('the dashboard URL', () => (out.match(/dashboard: (http:\/\/[0-9.:]+)\//) || [])[1], 60000);
  const mav = await until('the MAVLink address', () => (out.match(/MAVLink: ([0-9.:]+)/) || [])[1], 10000);
  const token = await until('the API token', () => (out.match(/API token \(new[^:]*: ([0-9a-f]{64})/) || [])[1], 10000);
  boats = spawn(bin, ['sim', '--boats', String(lake.boats), '--speedup', speedup, '--gcs', mav, '--prearm', '0',
    '--origin', lake.origin], { stdio: 'ignore' });
  const api = async (method, path, body) => {
    const r = await fetch(`${url}/api/v1${path}`, {
      method, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' }, body,
    });
    const text = await r.text();
    if (!r.ok) throw new Error(`${method} ${path}: ${r.status} ${text}`);
    return text ? JSON.parse(text) : null;
  };
  await until(`${lake.boats} boats with a position`, async () => {
    const v = await api('GET', '/vessels');
    const list = Array.isArray(v) ? v : v.vessels || [];
    return list.length === lake.boats && list.every((b) => b.position);
  }, 60000);
  const m = await api('POST', `/missions?name=${lake.name}`, readFileSync(join(root, lake.file)));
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
  await until(`${lake.shot * 100} % coverage`, async () => ((await status()).status?.coverage?.current ?? 0) >= lake.shot, 900000);
  await page.screenshot({ path: join(root, 'docs', lake.png) });
  console.log(`wrote docs/${lake.png}`);
  const done = await until('the mission completed', async () => {
    const s = await status();
    return s.state === 'completed' && s;
  }, 1800000);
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
