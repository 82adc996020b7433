// Browser test of the dashboard: starts `usv-gcs serve --sim 5` on free
// ports with a temporary database, loads the dashboard in headless Chromium
// (Debian's /usr/bin/chromium through playwright-core), and checks that the
// boats appear in the table and on the map, that a mission created through
// the form starts, and that coverage rises on the chart. Saves a screenshot
// to target/dashboard.png. Prints "N passed, M failed" at the end.
import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { until } from './until.mjs';

const root = join(dirname(fileURLToPath(import.meta.url)), '..', '..');
const bin = process.env.USV_GCS_BIN || join(root, 'target', 'debug', 'usv-gcs');
const dir = mkdtempSync(join(tmpdir(), 'usv-gcs-browser-'));
let passed = 0, failed = 0;
const check = (name, ok, detail = '') => {
  if (ok) { passed++; console.log(`ok   ${name}`); } else { failed++; console.log(`FAIL ${name} ${detail}`); }
};

const server = spawn(bin, ['serve', '--sim', '5', '--speedup', '5', '--http', '127.0.0.1:0', '--mavlink', 'udpin:127.0.0.1:0',
  '--db', join(dir, 'test.db'), '--no-default-mission'], { stdio: ['ignore', 'pipe', 'pipe'] });
let out = '';
server.stdout.on('data', (d) => { out += d; });
server.stderr.on('data', () => {});
let browser;
try {
  const url = await until('the server to print its URL', () => (out.match(/dashboard: (http:\/\/[0-9.:]+)\//) || [])[1], 60000);
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
  const page = await browser.newPage({ viewport: { width: 1400, height: 850 } });
  const token = await until('the server to print its new API token', () => (out.match(/API token \(new[^:]*: ([0-9a-f]{64})/) || [])[1], 10000);
  page.on('dialog', (d) => (d.type() === 'prompt' ? d.accept(token) : d.accept()));
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  const cspViolations = [];
  page.on('console', (m) => { if (/Content Security Policy/i.test(m.text())) cspViolations.push(m.text()); });
  const resp = await page.goto(url + '/');
  const csp = resp.headers()['content-security-policy'] || '';
  check('the page is served with a strict Content-Security-Policy',
    /script-src 'self'/.test(csp) && !/unsafe-inline/.test(csp) && /frame-ancestors 'none'/.test(csp)
      && resp.headers()['x-content-type-options'] === 'nosniff', csp);
  check('the dashboard asks for the token and then connects', await until('live', async () => (await page.locator('#conn').innerText()) === 'live', 20000).catch(() => false));
  await until('5 boats in the table', async () => (await page.locator('#fleet tbody tr').count()) === 5, 30000);
  check('boats appear in the fleet table', true);
  const onMap = await until('boats on the map', () => page.evaluate(() => {
    const s = window.usvState;
    return s && s.fleet.size === 5 && [...s.fleet.values()].every((v) => v.lat != null) && s.frame != null;
  }), 30000).catch(() => false);
  check('boats are positioned on the map', onMap);
  // the map canvas has drawn boats (orange/grey pixels differ from the water)
  const drawn = await page.evaluate(() => {
    const c = document.querySelector('#map');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 0) n++;
    return n;
  });
  check('the map canvas is drawn', drawn > 1000, `(${drawn} px)`);
  // create a mission through the form: a small static square to cover quickly
  await page.fill('#newmission input[name=name]', 'browser test');
  await page.fill('#newmission input[name=initial]', '30');
  await page.fill('#newmission input[name=final]', '30');
  await page.fill('#newmission input[name=growth]', '0');
  await page.click('#newmission button[type=submit]');
  const row = page.locator('#missions tbody tr', { hasText: 'browser test' });
  await until('the new draft in the mission list', async () => (await row.count()) === 1, 20000);
  check('a mission is created through the form', (await row.innerText()).includes('draft'));
  await row.locator('button[data-act=start]').click();
  await until('the mission running', async () => (await row.innerText()).includes('running'), 30000);
  check('the mission starts', true);
  const pct = async () => {
    const t = await page.locator('#ptext').innerText();
    const m = t.match(/coverage ([0-9.]+) %/);
    return m ? parseFloat(m[1]) : -1;
  };
  const first = await until('coverage on the chart', async () => { const p = await pct(); return p >= 0 ? p : false; }, 20000);
  const later = await until('coverage rising', async () => { const p = await pct(); return p > first + 10 ? p : false; }, 60000).catch(() => -1);
  check('coverage rises on the chart', later > first, `(${first} -> ${later})`);
  const history = await page.evaluate(() => { const m = [...window.usvState.live.values()][0]; return m ? m.history.length : 0; });
  check('the chart has a coverage history', history > 3, `(${history} points)`);
  // a hostile mission name (as a GeoJSON's properties.name or a dropped
  // file's name would bring it) is shown as text and runs nothing
  const hostile = '<img src=x onerror="window.__xss=1"><script>window.__xss=2</script>';
  const created = await page.evaluate(async ({ token, hostile }) => {
    const d = 0.0002;
    const ring = [[113.9, 22.5], [113.9 + d, 22.5], [113.9 + d, 22.5 + d], [113.9, 22.5 + d], [113.9, 22.5]];
    const r = await fetch('/api/v1/missions', { method: 'POST', headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' },
      body: JSON.stringify({ type: 'Feature', properties: { name: hostile }, geometry: { type: 'Polygon', coordinates: [ring] } }) });
    return r.status;
  }, { token, hostile });
  const hostileRow = page.locator('#missions tbody tr', { hasText: 'onerror' });
  await until('the hostile draft listed', async () => (await hostileRow.count()) === 1, 20000).catch(() => {});
  const shown = (await hostileRow.count()) === 1 ? await hostileRow.locator('td.mname').innerText() : '';
  const ran = await page.evaluate(() => window.__xss);
  const imgs = await page.locator('#missions img, #missions script').count();
  check('a hostile mission name renders as text and runs no script', created === 201 && shown === hostile && ran === undefined && imgs === 0,
    `(status ${created}, shown ${JSON.stringify(shown)}, __xss ${ran}, elements ${imgs})`);
  check('the dashboard breaks no rule of its own policy', cspViolations.length === 0, cspViolations.join('; '));
  await page.screenshot({ path: join(root, 'target', 'dashboard.png') });
  check('no script errors on the page', errors.length === 0, errors.join('; '));
} catch (e) {
  failed++;
  console.log(`FAIL ${e.message}`);
  if (browser) {
    try {
      const p = browser.contexts()[0].pages()[0];
      console.log('toast:', await p.locator('#toast').innerText(), '| missions:', await p.locator('#missions').innerText());
      await p.screenshot({ path: join(root, 'target', 'dashboard-failure.png') });
    } catch { /* best effort */ }
  }
} finally {
  if (browser) await browser.close();
  server.kill('SIGINT');
  await new Promise((r) => setTimeout(r, 500));
  server.kill('SIGKILL');
  rmSync(dir, { recursive: true, force: true });
}
console.log(`${passed} passed, ${failed} failed`);
process.exit(failed ? 1 : 0);
