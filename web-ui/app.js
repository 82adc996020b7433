// usv-gcs operator console: a live map of the fleet over the water, the
// fleet's state and controls, missions from plan to replay, fed by the
// WebSocket stream /api/v1/ws; actions go through the REST API.

import { createMap, makeFrame } from './map.js';
import { drawer, estimate, replayer, download, DOWNLOADS, mmss } from './plan.js';

const $ = (s) => document.querySelector(s);
const api = (path) => `/api/v1${path}`;

// ---------------------------------------------------------------- state
const S = {
  fleet: new Map(),        // id -> compact vehicle
  trails: new Map(),       // id -> [[lat, lon], ...]
  missions: [],            // list rows
  live: new Map(),         // mission id -> {meta, status, times, conf, history}
  frame: null,             // local frame of the mission shown
  estimates: new Map(),    // mission id -> estimate
  gotoFor: null,
  lastLive: null,          // the live mission last shown (replayed when it ends)
  eta: null,               // {t, rate, lo, hi}
  batteryLow: 25,
  wsBytes: 0,              // WebSocket payload received (the page's measure)
  wsSince: performance.now(),
  info: null,
};

// ---------------------------------------------------------------- helpers
function toast(msg, info = false) {
  const t = $('#toast');
  t.textContent = msg;
  t.className = info ? 'info' : '';
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => t.classList.add('hidden'), 6000);
}

function banner(msg) {
  $('#bannertext').textContent = msg;
  $('#banner').classList.remove('hidden');
}
$('#bannerclose').addEventListener('click', () => $('#banner').classList.add('hidden'));

// Everything from the server (names, modes, errors) reaches the page as
// text: elements are built here, never parsed from strings.
function h(tag, props = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (v == null) continue;
    if (k === 'class') e.className = v;
    else if (k === 'title') e.title = v;
    else if (k === 'data') Object.assign(e.dataset, v);
    else e.setAttribute(k, v);
  }
  for (const c of children.flat()) if (c != null) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

// event times: the date, the time and the zone they are shown in
const stamp = new Intl.DateTimeFormat(undefined, { year: 'numeric', month: '2-digit', day: '2-digit', hour: '2-digit', minute: '2-digit', second: '2-digit', timeZoneName: 'short' });
$('#tzname').textContent = `(times in ${Intl.DateTimeFormat().resolvedOptions().timeZone})`;

// ---------------------------------------------------------------- token
// The API token is asked for once and kept in this tab only.
let TOKEN = sessionStorage.getItem('usv-gcs-token') || '';
const authHeaders = () => (TOKEN ? { Authorization: `Bearer ${TOKEN}` } : {});
async function ensureToken() {
  for (;;) {
    if (!TOKEN) {
      // health is open: it says whether reads need the token, without a 401
      const hs = await fetch(api('/health')).then((r) => r.json()).catch(() => null);
      if (!hs) { await new Promise((res) => setTimeout(res, 2000)); continue; }
      if (hs.public_reads) return;
      const t = prompt('usv-gcs API token (printed by the server at its first start; kept in the api-token file beside its database):');
      if (t === null) { await new Promise((res) => setTimeout(res, 3000)); continue; }
      TOKEN = t.trim();
    }
    const r = await fetch(api('/vessels'), { headers: authHeaders() }).catch(() => null);
    if (!r) { await new Promise((res) => setTimeout(res, 2000)); continue; }
    if (r.status !== 401) { sessionStorage.setItem('usv-gcs-token', TOKEN); return; }
    TOKEN = ''; sessionStorage.removeItem('usv-gcs-token');
  }
}

async function call(method, path, body, raw = false, retried = false) {
  const opts = { method, headers: authHeaders() };
  if (body !== undefined) {
    opts.body = raw ? body : JSON.stringify(body);
    opts.headers['Content-Type'] = 'application/json';
  }
  const r = await fetch(api(path), opts);
  if (r.status === 401 && !retried) {
    TOKEN = ''; sessionStorage.removeItem('usv-gcs-token');
    await ensureToken();
    return call(method, path, body, raw, true);
  }
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!r.ok) {
    const m = data && data.error ? data.error.message : `${r.status} ${text}`;
    toast(`${method} ${path}: ${m}`);
    throw new Error(m);
  }
  return data;
}

function activeMission() {
  for (const m of S.live.values()) return m;
  return null;
}

// ---------------------------------------------------------------- stream
async function connect() {
  await ensureToken();
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  // a browser cannot send headers with a WebSocket: the token rides as a subprotocol
  const ws = new WebSocket(`${proto}://${location.host}/api/v1/ws`, ['usv-gcs', `bearer.${TOKEN}`]);
  ws.onopen = () => { $('#conn').textContent = 'live'; $('#conn').className = 'pill ok'; connect.backoff = 500; };
  ws.onclose = () => {
    $('#conn').textContent = 'reconnecting…'; $('#conn').className = 'pill bad';
    setTimeout(connect, connect.backoff = Math.min((connect.backoff || 500) * 2, 8000));
  };
  ws.onmessage = (e) => {
    S.wsBytes += e.data.length;
    const m = JSON.parse(e.data);
    if (m.type === 'snapshot') onSnapshot(m);
    else if (m.type === 'tick') onTick(m);
    else if (m.type === 'event') onEvent(m);
  };
}

function setFleet(list) {
  S.fleet = new Map(list.map((v) => [v.id, v]));
  for (const v of list) {
    if (v.lat == null || v.link === 'lost') continue;
    const tr = S.trails.get(v.id) || [];
    const last = tr[tr.length - 1];
    if (!last || Math.abs(last[0] - v.lat) + Math.abs(last[1] - v.lon) > 4e-6) tr.push([v.lat, v.lon]);
    if (tr.length > 600) tr.shift();
    S.trails.set(v.id, tr);
  }
  const lost = list.filter((v) => v.link === 'lost').map((v) => v.id);
  const w = $('#linkwarn');
  if (lost.length) { w.textContent = `link lost: boat ${lost.join(', ')}`; w.classList.remove('hidden'); }
  else w.classList.add('hidden');
}

function addMission(entry) {
  const meta = entry.meta;
  const n = meta.nx * meta.ny;
  const live = { meta, status: entry.status, times: new Float32Array(n).fill(NaN), conf: new Float32Array(n).fill(NaN), history: entry.history || [], dirty: true };
  S.live.set(meta.id, live);
  if (replay.active()) replay.close();
  if (!S.lastLive || S.lastLive !== meta.id) { S.trails.clear(); S.eta = null; }
  S.lastLive = meta.id;
  S.frame = makeFrame(meta.origin.lat, meta.origin.lon);
  map.showMission(meta);
  applyCells(live, entry.cells, entry.times, entry.conf);
}

function applyCells(live, cells, times, conf) {
  for (let i = 0; i < cells.length; i++) {
    live.times[cells[i]] = times[i];
    const c = conf && conf[i];
    if (c != null) live.conf[cells[i]] = Number(c);
  }
  if (cells.length) live.dirty = true;
}

function onSnapshot(m) {
  S.live.clear();
  setFleet(m.fleet);
  for (const a of m.active) addMission(a);
  S.missions = m.missions;
  renderMissions();
  renderStore(m.store);
  $('#events').replaceChildren();
  for (const e of m.events) logEvent(`${e.kind}${e.sysid != null ? ' #' + e.sysid : ''}`, e.time_ms);
  fillFormCentre();
}

function onTick(m) {
  setFleet(m.fleet);
  const seen = new Set();
  for (const a of m.active) {
    seen.add(a.id);
    if (a.meta) addMission(a);
    const live = S.live.get(a.id);
    if (!live) continue;
    live.status = a.status;
    applyCells(live, a.cells, a.times, a.conf);
    live.history.push(...a.history);
  }
  for (const id of [...S.live.keys()]) {
    if (seen.has(id)) continue;
    S.live.delete(id);
    // the mission ended: it stays on the map, as its replay at the end
    S.trails.clear();
    replay.open(id);
  }
  if (m.missions) { S.missions = m.missions; renderMissions(); }
  if (m.store) renderStore(m.store);
  renderFleet();
}

function onEvent(m) {
  const e = m.event;
  if (m.source === 'link') {
    const id = e.system_id;
    if (e.event === 'suppressed') logEvent(`${e.count} more ${e.kind} reports held back from ${e.sources}${e.sources_at_least ? '+' : ''} sources in ${Math.round(e.window_s)} s`);
    else if (e.event === 'route_moved') { logEvent(`boat #${id} now heard from ${e.to} (was ${e.from})`); toast(`boat ${id} is now heard from another address: ${e.to}`); }
    else logEvent(`${e.event} #${id}${e.text ? ': ' + e.text : ''}${e.name ? ' ' + e.name : ''}`);
    if (e.event === 'lost') toast(`link lost with boat ${id}`);
    return;
  }
  const d = e.detail || {};
  const where = e.mission_id != null ? `mission ${e.mission_id}: ` : '';
  let text = `${where}${e.kind}${e.sysid != null ? ' #' + e.sysid : ''}`;
  if (e.kind === 'vessel_released') text += ` (${d.reason})`;
  if (e.kind === 'operator') text += ` ${d.action || ''}`;
  if (e.kind === 'battery_low') {
    text += ` ${d.remaining_pct} %${d.sent_home ? ', sent home' : ''}`;
    S.batteryLow = Number(d.threshold_pct) || S.batteryLow;
    banner(`Battery low: boat ${e.sysid} at ${d.remaining_pct} %${d.sent_home ? ' — taken out of its mission and sent home (RTL)' : ' — bring it home (RTL on its row)'}`);
  }
  logEvent(text);
  if (e.kind === 'completed') toast(`mission ${e.mission_id} completed`, true);
  if (e.kind === 'vessel_released') toast(`boat ${e.sysid} left mission ${e.mission_id}: ${d.reason}`, /^operator/.test(d.reason || ''));
  if (e.kind === 'stalled') toast(`mission ${e.mission_id} is not progressing: ${d.cause}`);
  if (e.kind === 'start_waiting') {
    const w = d.waiting || [];
    $('#ptext').textContent = `starting: waiting for ${w.map((x) => `boat ${x.sysid} (${x.why})`).join(', ')}`;
  }
  if (e.kind === 'failed' || e.kind === 'error') toast(`${where}${e.kind} ${JSON.stringify(d)}`);
  if (e.kind === 'fence_not_restored') toast(`boat ${e.sysid}: its own fence is not back (${d.error}); tried again whenever it is heard`);
  if (['fence_not_restored', 'fence_restored', 'obligation_waived'].includes(e.kind)) refreshOwed();
}

async function refreshOwed() {
  try { S.owed = await call('GET', '/obligations'); renderFleet(); } catch { /* toast shown */ }
}

function logEvent(text, ms = Date.now()) {
  const li = document.createElement('li');
  li.textContent = `${stamp.format(new Date(ms))} ${text}`;
  const ul = $('#events');
  ul.prepend(li);
  while (ul.children.length > 200) ul.lastChild.remove();
}

function renderStore(hs) {
  const el = $('#storehealth');
  if (!hs || hs.ok) { el.textContent = 'store ok'; el.className = 'pill ok'; }
  else { el.textContent = `store error: ${hs.last_error}`; el.className = 'pill bad'; }
}

// ---------------------------------------------------------------- fleet table
function releasedIn(id) {
  // the running mission a boat has left, and why
  for (const m of S.live.values()) {
    const v = (m.status && m.status.vessels || []).find((x) => x.sysid === id);
    if (v && v.released) return { mission: m.meta.id, why: v.released };
  }
  return null;
}

function batteryClass(pct) {
  if (pct == null || pct < 0) return '';
  if (pct <= S.batteryLow) return 'batlow';
  if (pct <= S.batteryLow + 25) return 'batmid';
  return 'batok';
}

function renderFleet() {
  const tb = $('#fleet tbody');
  const vs = [...S.fleet.values()].sort((a, b) => a.id - b.id);
  const out = new Map(vs.map((v) => [v.id, releasedIn(v.id)]));
  const owedOf = (id) => (S.owed || []).filter((o) => o.sysid === id);
  const key = JSON.stringify(vs.map((v) => [v.id, v.mode, v.armed, v.link, Math.round(v.age), v.spd, v.bat, v.volt, v.fix, v.sats, v.acc, v.ready, v.why, v.stale, out.get(v.id), owedOf(v.id)]));
  if (tb.dataset.key === key) return;
  tb.dataset.key = key;
  tb.replaceChildren(...vs.map((v) => {
    const lost = v.link === 'lost';
    const fix = v.fix == null ? '–' : v.fix >= 3 ? `3D ${v.sats ?? ''}` : v.fix === 2 ? '2D' : 'no fix';
    const acc = v.acc == null ? ' ±?' : ` ±${Number(v.acc) < 0.1 ? Number(v.acc).toFixed(2) : Number(v.acc).toFixed(1)} m`;
    const gpsTitle = v.acc == null
      ? 'the receiver does not report its accuracy: the planner assumes a plain receiver\'s and claims less water'
      : 'position accuracy (1σ) as the receiver reports it; a boat claims water as seen only within its sensor range less 1.5 times this (coverage_k)';
    const btn = (act, label, title, data = {}) => h('button', { data: { act, ...data }, title }, label);
    // a lost boat's values are the last ones heard, not its state now
    const last = (x) => (lost || v.stale ? h('span', { class: 'stale', title: 'last heard, not current' }, `${x}`) : x);
    const ready = v.ready == null ? h('td', { class: 'dim' }, '?')
      : v.ready ? h('td', {}, 'yes') : h('td', { class: 'warn', title: v.why || 'pre-arm checks failing' }, `no: ${v.why || 'pre-arm'}`);
    const o = out.get(v.id);
    const acts = h('td', { class: 'acts' },
      btn('goto', 'go to', 'click the map to send it there (it leaves its mission until rejoined)'),
      btn('HOLD', 'hold', 'HOLD where it is (it leaves its mission until rejoined)'),
      btn('RTL', 'RTL', 'return to launch (it leaves its mission until rejoined)'),
      btn('GUIDED', 'guided', 'GUIDED mode'),
      btn(v.armed ? 'disarm' : 'arm', v.armed ? 'disarm' : 'arm'));
    if (o) acts.prepend(btn('rejoin', 'rejoin', `back into mission ${o.mission} (out: ${o.why})`, { mission: String(o.mission) }));
    // what a mission still owes this boat (its own fence, its mode): tried
    // whenever it is heard; an operator may waive it
    const owed = owedOf(v.id).map((ob) => h('div', { class: 'owed', title: ob.last_error || 'not tried yet' },
      `owed: ${ob.kind === 'fence' ? 'its own fence back' : 'its mode put back'} (mission ${ob.mission_id ?? '–'}, ${ob.tries} tries${ob.last_error ? ': ' + ob.last_error : ''}) `,
      btn('waive', 'waive', 'give it up: you have seen to the boat yourself', { obligation: String(ob.id) })));
    const bat = v.bat == null ? '–' : `${v.bat} %`;
    const linkText = lost ? `lost · last seen ${Number(v.age).toFixed(0)} s ago` : `${v.link} ${Number(v.age).toFixed(0)}s`;
    return h('tr', { class: [lost ? 'lost' : '', o ? 'out' : ''].join(' ').trim(), data: { id: String(v.id) },
      title: o ? `out of mission ${o.mission}: ${o.why}` : (lost ? 'link lost: values are the last heard' : null) },
    h('td', {}, h('b', {}, v.id), o ? h('div', { class: 'outwhy' }, `out: ${o.why}`) : null, ...owed),
    h('td', {}, last(v.mode)), h('td', {}, last(v.armed ? 'ARMED' : 'no')),
    h('td', {}, linkText),
    h('td', {}, v.spd == null ? '–' : last(`${Number(v.spd).toFixed(1)} m/s`)),
    h('td', { class: lost ? '' : batteryClass(v.bat), title: `alarm at ${S.batteryLow} %` }, last(`${bat}${v.volt ? ' ' + Number(v.volt).toFixed(1) + ' V' : ''}`)),
    h('td', { title: gpsTitle, class: v.acc != null && Number(v.acc) >= 1 ? 'warn' : '' }, last(fix + (v.fix >= 3 ? acc : ''))), ready, acts);
  }));
}

$('#fleet').addEventListener('click', async (e) => {
  const b = e.target.closest('button');
  if (!b) return;
  const id = +b.closest('tr').dataset.id;
  const act = b.dataset.act;
  try {
    if (act === 'rejoin') { await call('POST', `/missions/${Number(b.dataset.mission)}/vessels/${id}/rejoin`); toast(`boat ${id} back in mission ${b.dataset.mission}`, true); return; }
    if (act === 'waive') {
      if (!confirm(`Give up putting boat ${id} back as it was? Check its fence and mode yourself.`)) return;
      await call('POST', `/obligations/${Number(b.dataset.obligation)}/waive`);
      await refreshOwed();
      toast(`boat ${id}: obligation waived`, true);
      return;
    }
    if (act === 'goto') { S.gotoFor = id; $('#gotohint').textContent = `click the map to send boat ${id} there (Esc cancels)`; $('#gotohint').classList.remove('hidden'); return; }
    if (act === 'GUIDED' || act === 'HOLD' || act === 'RTL') await call('POST', `/vessels/${id}/mode`, { mode: act });
    else if (act === 'arm' || act === 'disarm') {
      if (act === 'disarm' && !confirm(`Disarm boat ${id}?`)) return;
      await call('POST', `/vessels/${id}/${act}`);
    }
    toast(`boat ${id}: ${act} done`, true);
  } catch { /* toast shown */ }
});

$('#stopall').addEventListener('click', async () => {
  try {
    const r = await call('POST', '/fleet/stop');
    const f = r.failed.length ? `; not reached: ${r.failed.map((x) => `#${x.sysid} (${x.error})`).join(', ')}` : '';
    toast(`STOP ALL: ${r.done.length} boats holding${r.paused.length ? `, mission ${r.paused.join(', ')} paused` : ''}${f}`, !r.failed.length);
  } catch { /* toast shown */ }
});
$('#rtlall').addEventListener('click', async () => {
  if (!confirm('Send every boat home (RTL)? They leave their missions until rejoined.')) return;
  try { const r = await call('POST', '/fleet/rtl'); toast(`RTL all: ${r.done.length} boats returning`, !r.failed.length); } catch { /* toast shown */ }
});

// ---------------------------------------------------------------- missions
function renderMissions() {
  const tb = $('#missions tbody');
  const btn = (id, act, label, title) => h('button', { data: { id: String(id), act }, title }, label);
  const showArchived = $('#showarchived').checked;
  const rows = S.missions.slice().reverse().filter((m) => showArchived || !m.archived_ms);
  tb.replaceChildren(...rows.map((m) => {
    let acts = [];
    if (m.state === 'draft') acts = [btn(m.id, 'estimate', 'estimate', 'rehearse it from where the boats are'), btn(m.id, 'edit', 'edit', 'move its corners and keep-out zones on the map (a polygon area)'), btn(m.id, 'start', 'start'), btn(m.id, 'delete', 'delete')];
    else if (m.state === 'running') acts = [btn(m.id, 'pause', 'pause'), btn(m.id, 'abort', 'abort')];
    else if (m.state === 'paused' || m.state === 'interrupted') acts = [btn(m.id, 'resume', 'resume'), btn(m.id, 'abort', 'abort')];
    else {
      const sel = h('select', { data: { id: String(m.id), act: 'download' }, title: 'download (with the token)' },
        h('option', { value: '' }, 'download…'), ...DOWNLOADS.map(([what, label]) => h('option', { value: what }, label)));
      acts = [btn(m.id, 'view', 'view', 'show it on the map with a time slider'), sel,
        m.archived_ms ? btn(m.id, 'unarchive', 'unarchive') : btn(m.id, 'archive', 'archive', 'keep it, out of the list'),
        btn(m.id, 'delete', 'delete', 'delete it with everything it recorded')];
    }
    const state = h('td', {}, m.state);
    if (m.error) state.append(' ', h('span', { class: 'dim', title: m.error }, '(!)'));
    return h('tr', { class: m.archived_ms ? 'archived' : null }, h('td', {}, m.id), h('td', { class: 'mname' }, m.name), h('td', {}, m.method ?? ''), state, h('td', { class: 'acts' }, ...acts));
  }));
}
$('#showarchived').addEventListener('change', async () => {
  if ($('#showarchived').checked) { try { S.missions = await call('GET', '/missions?archived=true'); } catch { /* toast shown */ } }
  renderMissions();
});

$('#missions').addEventListener('change', async (e) => {
  const s = e.target.closest('select[data-act=download]');
  if (!s || !s.value) return;
  const d = DOWNLOADS.find(([what]) => what === s.value);
  s.value = '';
  if (d) await download(ctx, s.dataset.id, d[0], d[2]);
});

$('#missions').addEventListener('click', async (e) => {
  const b = e.target.closest('button');
  if (!b) return;
  const { id, act } = b.dataset;
  const ask = { start: 'Start mission %? Every boat goes to GUIDED and arms.', abort: 'Abort mission %? Boats will LOITER.', delete: 'Delete mission % and everything it recorded?' }[act];
  if (ask && !confirm(ask.replace('%', id))) return;
  try {
    if (act === 'estimate') { const est = await estimate(ctx, id); if (est) S.estimates.set(Number(id), est); return; }
    if (act === 'view') { await replay.open(id); return; }
    if (act === 'edit') {
      const m = await call('GET', `/missions/${Number(id)}`);
      if (!m.spec || m.spec.area.type !== 'polygon') { toast(`mission ${id} is a rectangle: edit its numbers (PUT), or draw a polygon`); return; }
      draw.edit(Number(id), m.spec);
      return;
    }
    if (act === 'delete') await call('DELETE', `/missions/${id}`);
    else await call('POST', `/missions/${id}/${act}`);
    if (act === 'archive' || act === 'unarchive') { S.missions = await call('GET', `/missions${$('#showarchived').checked ? '?archived=true' : ''}`); renderMissions(); }
    toast(`mission ${id}: ${act}`, true);
  } catch { /* toast shown */ }
});

function fillFormCentre() {
  const f = $('#newmission').elements;
  if (f.lat.value) return;
  // where the boats are, else the map's centre
  const v = [...S.fleet.values()].find((b) => b.lat != null);
  const c = v ? { lat: v.lat, lng: v.lon } : map.leaflet.getCenter();
  f.lat.value = c.lat.toFixed(6); f.lon.value = c.lng.toFixed(6);
}

$('#newmission').addEventListener('submit', async (e) => {
  e.preventDefault();
  const f = e.target.elements; // (form.name would be the form's own name)
  const spec = {
    name: f.namedItem('name').value,
    origin: { lat: +f.lat.value, lon: +f.lon.value },
    area: { type: 'rectangle', initial: +f.initial.value, final: +f.final.value, growth: +f.growth.value },
    method: f.method.value,
  };
  try { const m = await call('POST', '/missions', spec); toast(`mission ${m.id} created`, true); } catch { /* toast shown */ }
});

async function upload(file) {
  const text = await file.text();
  const name = encodeURIComponent(file.name.replace(/\.(geo)?json$|\.plan$|\.kml$/i, ''));
  try { const m = await call('POST', `/missions?name=${name}`, text, true); toast(`mission ${m.id} created from ${file.name}`, true); } catch { /* toast shown */ }
}
const drop = $('#drop');
drop.addEventListener('dragover', (e) => { e.preventDefault(); drop.classList.add('over'); });
drop.addEventListener('dragleave', () => drop.classList.remove('over'));
drop.addEventListener('drop', (e) => { e.preventDefault(); drop.classList.remove('over'); if (e.dataTransfer.files[0]) upload(e.dataTransfer.files[0]); });
$('#file').addEventListener('change', (e) => { if (e.target.files[0]) upload(e.target.files[0]); });

// ---------------------------------------------------------------- progress
// Time to 99 %: the rate of the last 20 s of mission time, smoothed with a
// 30 s time constant (an exponential moving average over mission time, so
// it does not jump as lanes start and end); its range from the fastest and
// slowest 10-s rates of the last minute.
function at(hist, t) {
  let lo = 0, hi = hist.length - 1;
  if (hi < 0 || hist[0][0] > t) return null;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (hist[mid][0] <= t) lo = mid; else hi = mid - 1; }
  return hist[lo];
}
function rateOver(hist, t0, t1) {
  const a = at(hist, t0), b = at(hist, t1);
  return a && b && b[0] - a[0] > 3 ? (b[1] - a[1]) / (b[0] - a[0]) : null;
}
function eta(hist) {
  if (hist.length < 5) return null;
  const [tN, pN] = hist[hist.length - 1];
  if (pN >= 99) return null;
  const r = rateOver(hist, tN - 20, tN);
  if (r == null) return null;
  if (!S.eta || tN < S.eta.t) S.eta = { t: tN, rate: r };
  else { const a = 1 - Math.exp(-(tN - S.eta.t) / 30); S.eta = { t: tN, rate: S.eta.rate + a * (r - S.eta.rate) }; }
  const rs = [0, 1, 2, 3, 4, 5].map((k) => rateOver(hist, tN - 10 * (k + 1), tN - 10 * k)).filter((x) => x != null && x > 1e-4);
  const left = 99 - pN;
  const rate = S.eta.rate;
  if (!(rate > 1e-4)) return { s: null };
  return { s: left / rate, lo: rs.length ? left / Math.max(...rs) : null, hi: rs.length ? left / Math.min(...rs) : null };
}

const MILESTONES = [30, 45, 60, 75, 90, 99];
function renderProgress() {
  const m = activeMission();
  const c = $('#chart'), g = c.getContext('2d');
  const W = c.width = c.clientWidth || 420, H = c.height;
  g.clearRect(0, 0, W, H);
  const R = replay.state();
  if (!m) {
    $('#mtitle').textContent = R ? `#${R.meta.id} ${R.meta.name} (${R.state})` : '';
    if (!R) $('#ptext').textContent = 'no mission running';
    else $('#ptext').textContent = `replay of mission ${R.meta.id}: drag the slider under the map`;
    return;
  }
  const st = m.status;
  $('#mtitle').textContent = `#${m.meta.id} ${m.meta.name} (${m.meta.method}${m.meta.safety ? ', safety filter on' : ''}, ${st.state})`;
  const hist = m.history;
  const tNow = st.mission_time;
  const est = S.estimates.get(m.meta.id);
  const tEst = est && est.plan.curve.length ? est.plan.curve.length : 0;
  const tMax = Math.max(60, tNow * 1.1, tEst * 1.05);
  const L0 = 30, B = 18, X = (t) => L0 + (t / tMax) * (W - L0 - 6), Y = (p) => H - B - (p / 100) * (H - B - 6);
  g.strokeStyle = '#d5dde5'; g.fillStyle = '#6b7a89'; g.font = '10px sans-serif';
  for (const p of MILESTONES) { g.beginPath(); g.moveTo(L0, Y(p)); g.lineTo(W - 6, Y(p)); g.stroke(); g.fillText(`${p}%`, 2, Y(p) + 3); }
  const step = tMax > 1200 ? 300 : tMax > 300 ? 60 : 20;
  for (let t = 0; t <= tMax; t += step) g.fillText(mmss(t), X(t) - 10, H - 4);
  if (tEst) {
    // the rehearsal's curve, dashed
    g.strokeStyle = '#9aa7b4'; g.setLineDash([4, 3]); g.beginPath();
    est.plan.curve.forEach((p, i) => (i ? g.lineTo(X(i), Y(p)) : g.moveTo(X(i), Y(p))));
    g.stroke(); g.setLineDash([]);
  }
  g.strokeStyle = '#1f5f99'; g.lineWidth = 2; g.beginPath();
  hist.forEach(([t, p], i) => (i ? g.lineTo(X(t), Y(p)) : g.moveTo(X(t), Y(p))));
  g.stroke(); g.lineWidth = 1;
  g.fillStyle = '#c0392b';
  Object.values(st.milestones).forEach((t, i) => { if (t != null) { g.beginPath(); g.arc(X(t), Y(MILESTONES[i]), 3, 0, 7); g.fill(); } });
  const pct = st.coverage.of_final * 100;
  const e = pct < 99 ? eta(hist) : null;
  const etaText = !e ? '–' : e.s == null ? 'not progressing' : `${mmss(e.s)}${e.lo != null ? ` (${mmss(e.lo)}–${mmss(e.hi)})` : ''}`;
  const estText = tEst ? ` · rehearsed ${mmss(est.plan.t99_s && est.plan.t99_s.median)}` : '';
  const out = m.meta.unclaimable_m2;
  const outText = out > 0.5 ? ` · ${Math.round(out)} m² of water out of reach (shore margin and position error)` : '';
  $('#ptext').textContent = `coverage ${pct.toFixed(1)} % of the final area (${(st.coverage.current * 100).toFixed(1)} % of the current)${outText} · mission time ${mmss(tNow)} · to 99 %: ${etaText}${estText} · tick p99 ${st.tick.late_p99_ms.toFixed(1)} ms${st.store_ok ? '' : ' · STORE ERROR'}`;
}

// ---------------------------------------------------------------- map
let map;
const ctx = {
  $, h, call, toast, authHeaders,
  get map() { return map; },
  replayClosed: () => { if (!activeMission()) map.clearMission(); },
};
let replay, draw;

function refreshMap() {
  const m = activeMission();
  const boats = [...S.fleet.values()];
  map.setBoats(boats, m ? m.meta.d_c_m : 20);
  const placed = boats.filter((v) => v.lat != null);
  if (!S.fitted && !m && !replay.active() && placed.length) {
    // the first sight of the fleet: frame it
    S.fitted = true;
    map.leaflet.fitBounds(placed.map((v) => [v.lat, v.lon]), { padding: [60, 60], maxZoom: 19 });
  }
  if (m) S.fitted = true;
  if (m) {
    map.showMission(m.meta);
    map.setAreaNow(m.status.area_now_m);
    if (m.dirty) { map.setCoverage(m.meta, m.times, m.conf, Math.max(1, m.status.mission_time)); m.dirty = false; }
    map.setTargets(m.status.vessels.filter((v) => v.target).map((v) => v.target));
  } else map.setTargets([]);
  map.setTrails(replay.active() ? new Map() : S.trails);
  renderProgress();
}

async function start() {
  await ensureToken();
  S.info = await call('GET', '/console').catch(() => null);
  if (S.info) S.batteryLow = S.info.battery_low_pct;
  map = createMap($('#map'), S.info);
  replay = replayer(ctx);
  draw = drawer(ctx);
  const lm = map.leaflet;
  lm.on('mousemove', (e) => {
    const F = S.frame;
    const local = F ? (() => { const [x, y] = F.toLocal(e.latlng.lat, e.latlng.lng); return `  (${x.toFixed(1)} m E, ${y.toFixed(1)} m N)`; })() : '';
    $('#readout').textContent = `${e.latlng.lat.toFixed(6)}, ${e.latlng.lng.toFixed(6)}${local}`;
  });
  lm.on('click', async (e) => {
    if (S.gotoFor == null || draw.active()) return;
    const id = S.gotoFor; S.gotoFor = null; $('#gotohint').classList.add('hidden');
    const { lat, lng: lon } = e.latlng;
    try {
      await call('POST', `/vessels/${id}/goto`, { lat, lon });
      const o = releasedIn(id);
      toast(`boat ${id} going to ${lat.toFixed(6)}, ${lon.toFixed(6)}${o ? ` — out of mission ${o.mission} until rejoined` : ''}`, true);
    } catch { /* toast shown */ }
  });
  window.addEventListener('keydown', (e) => { if (e.key === 'Escape') { S.gotoFor = null; $('#gotohint').classList.add('hidden'); } });
  window.addEventListener('resize', () => lm.invalidateSize());
  setInterval(refreshMap, 250);
  refreshOwed();
  setInterval(refreshOwed, 10000);
  connect();
}

window.usvState = S; // read by the browser test
window.usvConsole = ctx;
start();
