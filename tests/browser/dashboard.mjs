// Browser test of the operator console: starts `usv-gcs serve --sim 5` on
// free ports with a temporary database and an MBTiles background the test
// makes, loads the console in headless Chromium (Debian's /usr/bin/chromium
// through playwright-core) and drives it as an operator would: the map with
// its tiles, legend and scale; an area drawn on the map with a keep-out
// zone; the rehearsal estimate; start; a go-to that takes a boat out and a
// rejoin; a low battery (small simulated batteries); stop all and resume;
// abort and the replay with its slider; a download that carries the token;
// a hostile name shown as text. Then the same page at phone (390×844) and
// tablet (1024×768) sizes, screenshots to docs/, and the page's figures:
// first paint and WebSocket bytes per second per client with 5 and 50
// boats. Prints "N passed, M failed" at the end.
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync, statSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { until } from './until.mjs';

const here = dirname(fileURLToPath(import.meta.url));
const root = join(here, '..', '..');
const bin = process.env.USV_GCS_BIN || join(root, 'target', 'debug', 'usv-gcs');
const dir = mkdtempSync(join(tmpdir(), 'usv-gcs-browser-'));
const LAT = 22.5, LON = 113.9;
let passed = 0, failed = 0;
const check = (name, ok, detail = '') => {
  if (ok) { passed++; console.log(`ok   ${name}`); } else { failed++; console.log(`FAIL ${name} ${detail}`); }
};
const figures = [];

const tiles = join(dir, 'lake.mbtiles');
execFileSync('python3', [join(here, 'make-mbtiles.py'), tiles, String(LAT), String(LON)]);

function serve(n, db, extra = []) {
  const p = spawn(bin, ['serve', '--sim', String(n), '--speedup', '5', '--http', '127.0.0.1:0', '--mavlink', 'udpin:127.0.0.1:0',
    '--db', join(dir, db), '--no-default-mission', '--origin', `${LAT},${LON}`, ...extra], { stdio: ['ignore', 'pipe', 'pipe'] });
  p.out = '';
  p.stdout.on('data', (d) => { p.out += d; });
  p.stderr.on('data', () => {});
  return p;
}
const urlOf = (p) => until('the server to print its URL', () => (p.out.match(/dashboard: (http:\/\/[0-9.:]+)\//) || [])[1], 60000);
const tokenOf = (p) => until('the server to print its new API token', () => (p.out.match(/API token \(new[^:]*: ([0-9a-f]{64})/) || [])[1], 20000);

// small batteries: under way they fall under the 50 % alarm within the test
const server = serve(5, 'test.db', ['--tiles', tiles, '--sim-battery-mah', '400', '--battery-low', '50', '--sim-prearm', '0']);
let big = null;
let browser;
try {
  const url = await urlOf(server);
  const token = await tokenOf(server);
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
  const context = await browser.newContext({ viewport: { width: 1400, height: 850 }, acceptDownloads: true });
  const page = await context.newPage();
  page.on('dialog', (d) => (d.type() === 'prompt' ? d.accept(token) : d.accept()));
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  const cspViolations = [];
  const consoleErrors = [];
  page.on('console', (m) => {
    if (/Content Security Policy/i.test(m.text())) cspViolations.push(m.text());
    else if (m.type() === 'error') consoleErrors.push(m.text());
  });
  const resp = await page.goto(url + '/');
  const csp = resp.headers()['content-security-policy'] || '';
  check('the page is served with a strict Content-Security-Policy',
    /script-src 'self'/.test(csp) && !/unsafe-inline/.test(csp) && /frame-ancestors 'none'/.test(csp)
      && resp.headers()['x-content-type-options'] === 'nosniff', csp);
  check('the console asks for the token and then connects', await until('live', async () => (await page.locator('#conn').innerText()) === 'live', 20000).catch(() => false));
  const paint = await page.evaluate(() => {
    const p = performance.getEntriesByName('first-contentful-paint')[0];
    return p ? p.startTime : null;
  });
  figures.push(`first contentful paint: ${paint == null ? '?' : paint.toFixed(0) + ' ms'}`);
  await until('5 boats in the table', async () => (await page.locator('#fleet tbody tr').count()) === 5, 30000);
  check('boats appear in the fleet table', true);
  const onMap = await until('5 boats on the map', async () => (await page.locator('.leaflet-marker-pane .boaticon').count()) === 5, 30000).catch(() => false);
  check('boats are drawn on the map with their ids', onMap && (await page.locator('.boaticon .blabel').first().innerText()).match(/^\d$/) != null);
  const tilesDrawn = await until('tiles drawn', () => page.evaluate(() => [...document.querySelectorAll('.leaflet-tile-pane img')]
    .filter((i) => i.complete && i.naturalWidth === 256 && i.src.includes('/tiles/')).length), 20000).catch(() => 0);
  check('the MBTiles background is drawn from /tiles', tilesDrawn > 0, `(${tilesDrawn} tiles)`);
  const attribution = await page.locator('.leaflet-control-attribution').innerText();
  check('the tiles\' attribution is shown as text', attribution.includes('<b>not bold</b>') && (await page.locator('.leaflet-control-attribution b').count()) === 0, attribution);
  check('a legend, a scale bar and north are on the map',
    (await page.locator('.legend .lrow').count()) >= 8 && (await page.locator('.leaflet-control-scale').count()) === 1 && (await page.locator('.north').count()) === 1);
  check('the favicon is served', (await page.request.get(url + '/favicon.svg')).ok());

  // draw an area on the map around the boats, with a keep-out zone
  const px = (lat, lon) => page.evaluate(([a, b]) => { const p = window.usvConsole.map.leaflet.latLngToContainerPoint([a, b]); return [p.x, p.y]; }, [lat, lon]);
  const box = await page.locator('#map').boundingBox();
  const clickAt = async (lat, lon) => { const [x, y] = await px(lat, lon); await page.mouse.click(box.x + x, box.y + y); };
  await page.evaluate(([a, b]) => window.usvConsole.map.leaflet.setView([a, b], 18), [LAT, LON]);
  // large enough that the mission is still running at the go-to and STOP ALL steps
  const d = 45 / 111320, e = d / Math.cos(LAT * Math.PI / 180);
  await page.fill('#newmission input[name=name]', 'drawn on the map');
  await page.click('#draw');
  for (const [a, b] of [[-d, -e], [-d, e], [d, e], [d, -e]]) await clickAt(LAT + a, LON + b);
  await page.click('#drawhole');
  const k = d / 6, ke = e / 6;
  for (const [a, b] of [[d * 0.6 - k, e * 0.6 - ke], [d * 0.6 - k, e * 0.6 + ke], [d * 0.6 + k, e * 0.6 + ke], [d * 0.6 + k, e * 0.6 - ke]]) await clickAt(LAT + a, LON + b);
  await page.click('#drawdone');
  const row = page.locator('#missions tbody tr', { hasText: 'drawn on the map' });
  await until('the drawn draft in the mission list', async () => (await row.count()) === 1, 20000);
  check('an area drawn on the map (with a keep-out zone) becomes a draft', (await row.innerText()).includes('draft'));
  const id = Number(await row.locator('td').first().innerText());
  const spec = await page.evaluate(async (i) => (await window.usvConsole.call('GET', `/missions/${i}`)).spec, id);
  check('the drawn draft has the outline and the keep-out zone', spec.area.type === 'polygon' && spec.area.coordinates.length === 5 && spec.area.keep_out.length === 1, JSON.stringify(spec.area));

  // edit it on the map: drag a corner, save
  await row.locator('button[data-act=edit]').click();
  const vtx = page.locator('.leaflet-marker-pane .vertex').first();
  await vtx.waitFor({ timeout: 10000 });
  const vb = await vtx.boundingBox();
  await page.mouse.move(vb.x + vb.width / 2, vb.y + vb.height / 2);
  await page.mouse.down();
  await page.mouse.move(vb.x + vb.width / 2 - 30, vb.y + vb.height / 2 + 20, { steps: 5 });
  await page.mouse.up();
  await page.click('#drawdone');
  const moved = await until('the edited corner saved', async () => {
    const sp = await page.evaluate(async (i) => (await window.usvConsole.call('GET', `/missions/${i}`)).spec, id);
    return sp.area.coordinates[0][0] !== spec.area.coordinates[0][0] && sp.area.keep_out.length === 1 ? sp : false;
  }, 10000).catch(() => false);
  check('a draft\'s area is edited on the map (a corner dragged and saved)', moved !== false,
    `toast: ${await page.locator('#toast').innerText()} | hint: ${await page.locator('#drawhint').innerText()}`);
  if (moved === false) await page.click('#drawcancel').catch(() => {});
  // the rehearsal estimate
  await row.locator('button[data-act=estimate]').click();
  const est = await until('the estimate', async () => { const t = await page.locator('#estimate').innerText(); return /to 99 %: \d\d:\d\d/.test(t) ? t : false; }, 60000).catch(() => '');
  check('the rehearsal estimate shows time to 99 % and paths per boat', /#1 \d+ m/.test(est) && /rehearsals/.test(est), est);

  // start
  await row.locator('button[data-act=start]').click();
  await until('the mission running', async () => (await row.innerText()).includes('running'), 30000);
  check('the mission starts', true);
  const pct = async () => { const m = (await page.locator('#ptext').innerText()).match(/coverage ([0-9.]+) %/); return m ? parseFloat(m[1]) : -1; };
  const first = await until('coverage on the chart', async () => { const p = await pct(); return p >= 0 ? p + 0.001 : false; }, 20000);
  const later = await until('coverage rising', async () => { const p = await pct(); return p > first + 10 ? p : false; }, 60000).catch(() => -1);
  check('coverage rises, drawn over the map', later > first && (await page.locator('img.coverage').count()) === 1, `(${first} -> ${later})`);
  const etaText = await until('an estimate in mm:ss', async () => { const t = await page.locator('#ptext').innerText(); return /to 99 %: \d\d:\d\d/.test(t) ? t : false; }, 30000).catch(() => '');
  check('the time to 99 % is shown in mm:ss with its range', /to 99 %: \d\d:\d\d \(\d\d:\d\d–\d\d:\d\d\)/.test(etaText), etaText);

  // a go-to takes boat 2 out of the mission; a rejoin brings it back
  const boatRow = page.locator('#fleet tbody tr[data-id="2"]');
  await boatRow.locator('button[data-act=goto]').click();
  // a point of the area away from every boat (nothing on the map over it)
  const spot = await page.evaluate(([c, dd, ee]) => {
    const boats = [...window.usvState.fleet.values()];
    const far = (p) => Math.min(...boats.map((b) => Math.hypot((b.lat - p[0]) / dd, (b.lon - p[1]) / ee)));
    const cands = [[-0.5, -0.5], [-0.5, 0.5], [0.5, -0.5], [-0.5, 0], [0, -0.5], [0, 0.5]].map(([a, b]) => [c[0] + a * dd, c[1] + b * ee]);
    return cands.sort((p, q) => far(q) - far(p))[0];
  }, [[LAT, LON], d, e]);
  await clickAt(spot[0], spot[1]);
  const out = await until('boat 2 out of the mission', async () => ((await boatRow.innerText()).includes('out: operator: go-to') ? true : false), 10000).catch(() => false);
  check('a go-to takes the boat out of its mission, shown on its row', out, `toast: ${await page.locator('#toast').innerText()}`);
  const evs = await page.locator('#events').innerText();
  check('the go-to is an event', /vessel_released #2 \(operator: go-to\)/.test(evs), evs.slice(0, 300));
  await boatRow.locator('button[data-act=rejoin]').click();
  const back = await until('boat 2 back', async () => ((await boatRow.locator('button[data-act=rejoin]').count()) === 0 ? true : false), 10000).catch(() => false);
  check('rejoin puts it back', back);

  // a low battery: an alarm banner and a red battery cell
  const bannerText = await until('the battery banner', async () => { const b = page.locator('#banner'); return (await b.isVisible()) ? b.innerText() : false; }, 90000).catch(() => '');
  check('a low battery raises a banner and colours the cell', /Battery low: boat \d at \d+ %/.test(bannerText) && (await page.locator('#fleet td.batlow').count()) >= 1, bannerText);

  // stop all: every boat HOLDs, the mission pauses; resume
  await page.click('#stopall');
  const stopped = await until('the mission paused, boats holding', async () => (await row.innerText()).includes('paused')
    && (await page.locator('#fleet tbody tr', { hasText: 'HOLD' }).count()) === 5, 15000).catch(() => false);
  check('STOP ALL holds every boat and pauses the mission in one click', stopped);
  await row.locator('button[data-act=resume]').click();
  await until('running again', async () => (await row.innerText()).includes('running'), 20000);
  check('the mission resumes after a stop', true);
  await page.screenshot({ path: join(root, 'docs', 'console-desktop.png') });

  // abort: the mission stays on the map as a replay with a slider
  // (a fast run may have completed by now: the end is the end either way)
  const abort = row.locator('button[data-act=abort]');
  if (await abort.count()) await abort.click().catch(() => {});
  const bar = await until('the replay bar', async () => (await page.locator('#replaybar').isVisible()), 20000).catch(() => false);
  check('an ended mission stays on the map, with a replay bar', bar);
  const endText = await page.locator('#replaytime').innerText();
  await page.locator('#replayslider').fill('300');
  const midText = await page.locator('#replaytime').innerText();
  const pctOf = (t) => parseFloat((t.match(/· ([0-9.]+) %/) || [])[1]);
  check('the slider replays it: less covered earlier', pctOf(midText) < pctOf(endText), `${midText} | ${endText}`);
  // a download that carries the token
  const [dl] = await Promise.all([
    page.waitForEvent('download', { timeout: 20000 }),
    row.locator('select[data-act=download]').selectOption('coverage.tif'),
  ]);
  const file = join(dir, 'dl.tif');
  await dl.saveAs(file);
  check('a download carries the token (GeoTIFF saved)', statSync(file).size > 100 && dl.suggestedFilename() === `mission-${id}-coverage.tif`, dl.suggestedFilename());
  await row.locator('button[data-act=archive]').click();
  await until('archived out of the list', async () => (await row.count()) === 0, 10000);
  check('an ended mission can be archived', true);

  // a hostile mission name is shown as text and runs nothing
  const hostile = '<img src=x onerror="window.__xss=1"><script>window.__xss=2</script>';
  const created = await page.evaluate(async ({ token, hostile }) => {
    const dd = 0.0002;
    const ring = [[113.9, 22.5], [113.9 + dd, 22.5], [113.9 + dd, 22.5 + dd], [113.9, 22.5 + dd], [113.9, 22.5]];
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

  // WebSocket bytes per second per client, 5 boats
  const rate = async (p) => {
    const a = await p.evaluate(() => [window.usvState.wsBytes, performance.now()]);
    await new Promise((r) => setTimeout(r, 10000));
    const b = await p.evaluate(() => [window.usvState.wsBytes, performance.now()]);
    return ((b[0] - a[0]) / (b[1] - a[1])) * 1000;
  };
  figures.push(`WebSocket, 5 boats, no mission: ${(await rate(page) / 1024).toFixed(1)} KiB/s per client`);

  // phone and tablet sizes: the map and the controls fit
  for (const [w, hgt, name] of [[390, 844, 'phone'], [1024, 768, 'tablet']]) {
    await page.setViewportSize({ width: w, height: hgt });
    await page.waitForTimeout(500);
    const fit = await page.evaluate(() => {
      const m = document.querySelector('#map').getBoundingClientRect();
      const s = document.querySelector('#stopall').getBoundingClientRect();
      const rb = document.querySelector('#replaybar').getBoundingClientRect();
      return { over: document.documentElement.scrollWidth - window.innerWidth, mw: m.width, mh: m.height, stop: s.right <= window.innerWidth && s.bottom <= window.innerHeight && s.width > 0,
        replay: rb.width > 0 && rb.left >= 0 && rb.right <= window.innerWidth };
    });
    check(`at ${w}×${hgt} the map is usable, nothing overflows, STOP ALL and the replay bar are in view`, fit.over <= 0 && fit.mw >= w * 0.9 * (w < 900 ? 1 : 0.5) && fit.mh >= 300 && fit.stop && fit.replay, JSON.stringify(fit));
    if (name === 'phone') {
      await page.screenshot({ path: join(root, 'docs', 'console-phone.png') });
      // the controls work by touch-sized clicks here too: STOP ALL, a boat's hold
      await page.click('#stopall');
      const t = await until('the stop-all answer', async () => { const x = await page.locator('#toast').innerText(); return /STOP ALL: 5 boats holding/.test(x) ? x : false; }, 10000).catch(() => '');
      check('STOP ALL works at phone size', t !== '', t);
      await page.locator('#fleet tbody tr[data-id="1"] button[data-act=GUIDED]').click();
      const g = await until('boat 1 GUIDED', async () => ((await page.locator('#fleet tbody tr[data-id="1"]').innerText()).includes('GUIDED') ? true : false), 10000).catch(() => false);
      check('a boat\'s mode button works at phone size', g);
    }
  }
  check('the console breaks no rule of its own policy', cspViolations.length === 0, cspViolations.join('; '));
  check('no script errors on the page', errors.length === 0, errors.join('; '));
  check('no errors in the console', consoleErrors.length === 0, consoleErrors.join('; '));

  // 50 boats: bytes per second per client
  big = serve(50, 'big.db', ['--sim-prearm', '0']);
  const bigUrl = await urlOf(big);
  // the same directory, the same api-token file: the same token
  const bigToken = token;
  const p50 = await context.newPage();
  p50.on('dialog', (dd) => (dd.type() === 'prompt' ? dd.accept(bigToken) : dd.accept()));
  await p50.goto(bigUrl + '/');
  await until('50 boats', async () => (await p50.locator('#fleet tbody tr').count()) === 50, 60000);
  figures.push(`WebSocket, 50 boats, no mission: ${(await rate(p50) / 1024).toFixed(1)} KiB/s per client`);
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
  for (const s of [server, big]) if (s) s.kill('SIGINT');
  await new Promise((r) => setTimeout(r, 500));
  for (const s of [server, big]) if (s) s.kill('SIGKILL');
  rmSync(dir, { recursive: true, force: true });
}
for (const f of figures) console.log(`figure: ${f}`);
console.log(`${passed} passed, ${failed} failed`);
process.exit(failed ? 1 : 0);
