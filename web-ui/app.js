// usv-gcs operator dashboard: a live map, the fleet, missions and progress,
// fed by the WebSocket stream /api/v1/ws; actions go through the REST API.

const $ = (s) => document.querySelector(s);
const api = (path) => `/api/v1${path}`;

// ---------------------------------------------------------------- state
const S = {
  fleet: new Map(),        // id -> compact vehicle
  trails: new Map(),       // id -> [[x, y], ...] local metres
  missions: [],            // list rows
  live: new Map(),         // mission id -> {meta, status, times: Float32Array, history: []}
  frame: null,             // {lat0, lon0} local frame of the map
  view: { scale: 6, cx: 0, cy: 0, fitted: false },
  gotoFor: null,
  lostWarned: new Set(),
};

// ------------------------------------------------------ WGS-84 tangent plane
function makeFrame(lat0, lon0) {
  const a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f);
  const phi = lat0 * Math.PI / 180, s = Math.sin(phi), w = Math.sqrt(1 - e2 * s * s);
  const mLat = a * (1 - e2) / (w * w * w), mLon = (a / w) * Math.cos(phi);
  return {
    lat0, lon0,
    toLocal: (lat, lon) => [((lon - lon0) * Math.PI / 180) * mLon, ((lat - lat0) * Math.PI / 180) * mLat],
    toGlobal: (x, y) => [lat0 + (y / mLat) * 180 / Math.PI, lon0 + (x / mLon) * 180 / Math.PI],
  };
}

// ---------------------------------------------------------------- helpers
function toast(msg, info = false) {
  const t = $('#toast');
  t.textContent = msg;
  t.className = info ? 'info' : '';
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => t.classList.add('hidden'), 6000);
}

// ---------------------------------------------------------------- token
// The API token is asked for once and kept in this tab only.
let TOKEN = sessionStorage.getItem('usv-gcs-token') || '';
const authHeaders = () => (TOKEN ? { Authorization: `Bearer ${TOKEN}` } : {});
async function ensureToken() {
  for (;;) {
    const r = await fetch(api('/vessels'), { headers: authHeaders() }).catch(() => null);
    if (r && r.status !== 401) return;
    if (!r) { await new Promise((res) => setTimeout(res, 2000)); continue; }
    const t = prompt('usv-gcs API token (printed by the server at its first start; kept in the api-token file beside its database):');
    if (t === null) { await new Promise((res) => setTimeout(res, 3000)); continue; }
    TOKEN = t.trim();
    sessionStorage.setItem('usv-gcs-token', TOKEN);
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
    const m = JSON.parse(e.data);
    if (m.type === 'snapshot') onSnapshot(m);
    else if (m.type === 'tick') onTick(m);
    else if (m.type === 'event') onEvent(m);
  };
}

function setFleet(list) {
  S.fleet = new Map(list.map((v) => [v.id, v]));
  if (!S.frame) {
    const v = list.find((v) => v.lat != null);
    if (v) S.frame = makeFrame(v.lat, v.lon);
  }
  for (const v of list) {
    if (v.lat == null || !S.frame) continue;
    const p = S.frame.toLocal(v.lat, v.lon);
    const tr = S.trails.get(v.id) || [];
    const last = tr[tr.length - 1];
    if (!last || Math.hypot(p[0] - last[0], p[1] - last[1]) > 0.4) tr.push(p);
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
  const times = new Float32Array(n).fill(NaN);
  // how sure each cell's claim was (NaN: unknown)
  const conf = new Float32Array(n).fill(NaN);
  const live = { meta, status: entry.status, times, conf, history: entry.history || [], image: null, dirty: true };
  S.live.set(meta.id, live);
  S.frame = makeFrame(meta.origin.lat, meta.origin.lon);
  S.trails.clear();
  if (!S.view.fitted) fitTo(meta);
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
  for (const e of m.events) logEvent(`${e.kind}${e.sysid != null ? ' #' + e.sysid : ''}`, e.time_ms, e.detail);
  if (!S.frame) S.frame = makeFrame(22.5, 113.9);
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
  for (const id of [...S.live.keys()]) if (!seen.has(id)) S.live.delete(id);
  if (m.missions) { S.missions = m.missions; renderMissions(); }
  if (m.store) renderStore(m.store);
  renderFleet();
  renderProgress();
}

function onEvent(m) {
  const e = m.event;
  if (m.source === 'link') {
    const id = e.system_id;
    if (e.event === 'suppressed') logEvent(`${e.count} more ${e.kind} reports held back from ${e.sources}${e.sources_at_least ? '+' : ''} sources in ${Math.round(e.window_s)} s`);
    else if (e.event === 'route_moved') { logEvent(`boat #${id} now heard from ${e.to} (was ${e.from})`); toast(`boat ${id} is now heard from another address: ${e.to}`); }
    else logEvent(`${e.event} #${id}${e.text ? ': ' + e.text : ''}${e.name ? ' ' + e.name : ''}`);
    if (e.event === 'lost') toast(`link lost with boat ${id}`);
  } else {
    logEvent(`mission ${e.mission_id}: ${e.kind}${e.sysid != null ? ' #' + e.sysid : ''}`);
    if (e.kind === 'completed') toast(`mission ${e.mission_id} completed`, true);
    if (e.kind === 'vessel_released') toast(`boat ${e.sysid} left mission ${e.mission_id}: ${e.detail && e.detail.reason}`);
    if (e.kind === 'stalled') toast(`mission ${e.mission_id} is not progressing: ${e.detail && e.detail.cause}`);
    if (e.kind === 'start_waiting') {
      const w = (e.detail && e.detail.waiting) || [];
      $('#ptext').textContent = `starting: waiting for ${w.map((x) => `boat ${x.sysid} (${x.why})`).join(', ')}`;
    }
    if (e.kind === 'failed' || e.kind === 'error') toast(`mission ${e.mission_id}: ${e.kind} ${JSON.stringify(e.detail)}`);
  }
}

function logEvent(text, ms = Date.now()) {
  const li = document.createElement('li');
  li.textContent = `${new Date(ms).toLocaleTimeString()} ${text}`;
  const ul = $('#events');
  ul.prepend(li);
  while (ul.children.length > 200) ul.lastChild.remove();
}

function renderStore(h) {
  const el = $('#storehealth');
  if (!h || h.ok) { el.textContent = 'store ok'; el.className = 'pill ok'; }
  else { el.textContent = `store error: ${h.last_error}`; el.className = 'pill bad'; }
}

// ---------------------------------------------------------------- DOM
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
  for (const c of children) if (c != null) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

// ---------------------------------------------------------------- fleet table
function releasedIn(id) {
  // the running mission a boat has left, and why (someone else has it)
  for (const m of S.live.values()) {
    const v = (m.status && m.status.vessels || []).find((x) => x.sysid === id);
    if (v && v.released) return { mission: m.meta.id, why: v.released };
  }
  return null;
}

function renderFleet() {
  const tb = $('#fleet tbody');
  const vs = [...S.fleet.values()].sort((a, b) => a.id - b.id);
  const out = new Map(vs.map((v) => [v.id, releasedIn(v.id)]));
  const key = JSON.stringify(vs.map((v) => [v.id, v.mode, v.armed, v.link, Math.round(v.age), v.spd, v.bat, v.volt, v.fix, v.sats, v.acc, v.ready, v.why, v.stale, out.get(v.id)]));
  if (tb.dataset.key === key) return;
  tb.dataset.key = key;
  tb.replaceChildren(...vs.map((v) => {
    const fix = v.fix == null ? '–' : v.fix >= 3 ? `3D ${v.sats ?? ''}` : v.fix === 2 ? '2D' : 'no fix';
    // how well it knows where it is: what the water it claims is worth
    const acc = v.acc == null ? ' ±?' : ` ±${Number(v.acc) < 0.1 ? Number(v.acc).toFixed(2) : Number(v.acc).toFixed(1)} m`;
    const gpsTitle = v.acc == null
      ? 'the receiver does not report its accuracy: the planner assumes a plain receiver\'s and claims less water'
      : 'position accuracy (1σ) as the receiver reports it; a boat claims water as seen only within its sensor range less 1.5 times this (coverage_k)';
    const btn = (act, label, title, data = {}) => h('button', { data: { act, ...data }, title }, label);
    // a lost boat's values are the last ones heard, not its state now
    const last = (x) => (v.stale ? `(${x})` : x);
    const ready = v.ready == null ? h('td', { class: 'dim' }, '?')
      : v.ready ? h('td', {}, 'yes') : h('td', { class: 'warn', title: v.why || 'pre-arm checks failing' }, `no: ${v.why || 'pre-arm'}`);
    const acts = h('td', {}, btn('GUIDED', 'G', 'GUIDED'), btn('LOITER', 'L', 'LOITER'),
      btn(v.armed ? 'disarm' : 'arm', v.armed ? 'disarm' : 'arm'),
      btn('goto', 'go', 'go to a point clicked on the map'));
    const o = out.get(v.id);
    if (o) acts.append(btn('rejoin', 'rejoin', `out of mission ${o.mission}: ${o.why}`, { mission: String(o.mission) }));
    const row = h('tr', { class: [v.link === 'lost' ? 'lost' : '', o ? 'out' : ''].join(' ').trim(), data: { id: String(v.id) },
      title: o ? `out of mission ${o.mission}: ${o.why}` : (v.stale ? 'link lost: values are the last heard' : null) },
    h('td', {}, v.id), h('td', {}, last(v.mode)), h('td', {}, last(v.armed ? 'ARMED' : 'no')),
    h('td', {}, `${v.link} ${Number(v.age).toFixed(0)}s`),
    h('td', {}, v.spd == null ? '–' : last(`${Number(v.spd).toFixed(1)} m/s`)),
    h('td', {}, `${v.bat == null ? '–' : v.bat + ' %'}${v.volt ? ' ' + Number(v.volt).toFixed(1) + ' V' : ''}`),
    h('td', { title: gpsTitle, class: v.acc != null && Number(v.acc) >= 1 ? 'warn' : '' }, fix + (v.fix >= 3 ? acc : '')), ready, acts);
    return row;
  }));
}

$('#fleet').addEventListener('click', async (e) => {
  const b = e.target.closest('button');
  if (!b) return;
  const id = +b.closest('tr').dataset.id;
  const act = b.dataset.act;
  try {
    if (act === 'rejoin') { await call('POST', `/missions/${Number(b.dataset.mission)}/vessels/${id}/rejoin`); toast(`boat ${id} back in mission ${b.dataset.mission}`, true); return; }
    if (act === 'GUIDED' || act === 'LOITER') await call('POST', `/vessels/${id}/mode`, { mode: act });
    else if (act === 'arm' || act === 'disarm') {
      if (act === 'disarm' && !confirm(`Disarm boat ${id}?`)) return;
      await call('POST', `/vessels/${id}/${act}`);
    } else if (act === 'goto') { S.gotoFor = id; $('#gotohint').classList.remove('hidden'); return; }
    toast(`boat ${id}: ${act} done`, true);
  } catch { /* toast shown */ }
});

// ---------------------------------------------------------------- missions
function renderMissions() {
  const tb = $('#missions tbody');
  const btn = (id, act, label) => h('button', { data: { id: String(id), act } }, label);
  tb.replaceChildren(...S.missions.slice().reverse().map((m) => {
    let acts = [];
    if (m.state === 'draft') acts = [btn(m.id, 'start', 'start'), btn(m.id, 'delete', 'delete')];
    else if (m.state === 'running') acts = [btn(m.id, 'pause', 'pause'), btn(m.id, 'abort', 'abort')];
    else if (m.state === 'paused' || m.state === 'interrupted') acts = [btn(m.id, 'resume', 'resume'), btn(m.id, 'abort', 'abort')];
    else acts = [h('a', { href: api(`/missions/${Number(m.id)}/report`), target: '_blank', rel: 'noopener' }, 'report'), ' ',
      h('a', { href: api(`/missions/${Number(m.id)}/coverage.png`), target: '_blank', rel: 'noopener' }, 'png')];
    const state = h('td', {}, m.state);
    if (m.error) state.append(' ', h('span', { class: 'dim', title: m.error }, '(!)'));
    return h('tr', {}, h('td', {}, m.id), h('td', { class: 'mname' }, m.name), h('td', {}, m.method ?? ''), state, h('td', {}, ...acts));
  }));
}

$('#missions').addEventListener('click', async (e) => {
  const b = e.target.closest('button');
  if (!b) return;
  const { id, act } = b.dataset;
  const ask = { start: 'Start mission %? Every boat goes to GUIDED and arms.', abort: 'Abort mission %? Boats will LOITER.', delete: 'Delete draft %?' }[act];
  if (ask && !confirm(ask.replace('%', id))) return;
  try {
    if (act === 'delete') await call('DELETE', `/missions/${id}`);
    else await call('POST', `/missions/${id}/${act}`);
    toast(`mission ${id}: ${act}`, true);
  } catch { /* toast shown */ }
});

function fillFormCentre() {
  const f = $('#newmission').elements;
  if (!f.lat.value && S.frame) { f.lat.value = S.frame.lat0.toFixed(6); f.lon.value = S.frame.lon0.toFixed(6); }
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
const MILESTONES = [30, 45, 60, 75, 90, 99];
function renderProgress() {
  const m = activeMission();
  const c = $('#chart'), g = c.getContext('2d');
  const W = c.width = c.clientWidth || 420, H = c.height;
  g.clearRect(0, 0, W, H);
  if (!m) { $('#ptext').textContent = 'no mission running'; $('#mtitle').textContent = ''; return; }
  const st = m.status;
  $('#mtitle').textContent = `#${m.meta.id} ${m.meta.name} (${m.meta.method}${m.meta.safety ? ', safety filter on' : ''}, ${st.state})`;
  const hist = m.history;
  const tNow = st.mission_time;
  const tMax = Math.max(60, tNow * 1.1);
  const L = 30, B = 18, X = (t) => L + (t / tMax) * (W - L - 6), Y = (p) => H - B - (p / 100) * (H - B - 6);
  g.strokeStyle = '#d5dde5'; g.fillStyle = '#6b7a89'; g.font = '10px sans-serif';
  for (const p of MILESTONES) { g.beginPath(); g.moveTo(L, Y(p)); g.lineTo(W - 6, Y(p)); g.stroke(); g.fillText(`${p}%`, 2, Y(p) + 3); }
  for (let t = 0; t <= tMax; t += tMax > 300 ? 60 : 20) g.fillText(`${t}s`, X(t) - 6, H - 4);
  g.strokeStyle = '#1f5f99'; g.lineWidth = 2; g.beginPath();
  hist.forEach(([t, p], i) => (i ? g.lineTo(X(t), Y(p)) : g.moveTo(X(t), Y(p))));
  g.stroke(); g.lineWidth = 1;
  g.fillStyle = '#c0392b';
  Object.values(st.milestones).forEach((t, i) => { if (t != null) { g.beginPath(); g.arc(X(t), Y(MILESTONES[i]), 3, 0, 7); g.fill(); } });
  const pct = st.coverage.of_final * 100;
  let eta = '–';
  if (hist.length > 10 && pct < 99) {
    const [t0, p0] = hist[Math.max(0, hist.length - 10)], [t1, p1] = hist[hist.length - 1];
    const rate = (p1 - p0) / Math.max(1e-6, t1 - t0);
    if (rate > 1e-4) eta = `${Math.max(0, (99 - p1) / rate).toFixed(0)} s`;
  }
  $('#ptext').textContent = `coverage ${pct.toFixed(1)} % of the final area (${(st.coverage.current * 100).toFixed(1)} % of the current) · mission time ${tNow.toFixed(1)} s · to 99 %: ${eta} · tick p99 ${st.tick.late_p99_ms.toFixed(1)} ms${st.store_ok ? '' : ' · STORE ERROR'}`;
}

// ---------------------------------------------------------------- map
const map = $('#map');
const ctx = map.getContext('2d');

function fitTo(meta) {
  const w = meta.nx * meta.cell_m, h = meta.ny * meta.cell_m;
  S.view.cx = meta.x0_m + w / 2; S.view.cy = meta.y0_m + h / 2;
  S.view.scale = Math.min(map.clientWidth / (w * 1.3), map.clientHeight / (h * 1.3)) || 6;
  S.view.fitted = true;
}
const toPx = (x, y) => [map.width / 2 + (x - S.view.cx) * S.view.scale, map.height / 2 - (y - S.view.cy) * S.view.scale];
const toM = (px, py) => [S.view.cx + (px - map.width / 2) / S.view.scale, S.view.cy - (py - map.height / 2) / S.view.scale];

// below this a cell's claim is drawn as low confidence (the server's LOW_CONFIDENCE)
const LOW_CONFIDENCE = 0.95;

function coverageImage(live) {
  const { nx, ny } = live.meta;
  if (!live.image) { live.image = document.createElement('canvas'); live.image.width = nx; live.image.height = ny; }
  const g = live.image.getContext('2d');
  const img = g.createImageData(nx, ny);
  const tMax = Math.max(1, live.status.mission_time);
  const light = [198, 219, 239], dark = [8, 48, 107];
  for (let ix = 0; ix < nx; ix++) {
    for (let iy = 0; iy < ny; iy++) {
      const t = live.times[ix * ny + iy];
      if (Number.isNaN(t)) continue;
      const f = Math.min(1, t / tMax), o = ((ny - 1 - iy) * nx + ix) * 4;
      if (live.conf[ix * ny + iy] < LOW_CONFIDENCE) {
        // claimed with low confidence: at the edge of an uncertain footprint
        img.data[o] = 230; img.data[o + 1] = 126; img.data[o + 2] = 34; img.data[o + 3] = 235;
        continue;
      }
      img.data[o] = light[0] + (dark[0] - light[0]) * f;
      img.data[o + 1] = light[1] + (dark[1] - light[1]) * f;
      img.data[o + 2] = light[2] + (dark[2] - light[2]) * f;
      img.data[o + 3] = 235;
    }
  }
  g.putImageData(img, 0, 0);
  live.dirty = false;
  live.drawnAt = performance.now();
}

function draw() {
  const dpr = window.devicePixelRatio || 1;
  if (map.width !== Math.round(map.clientWidth * dpr) || map.height !== Math.round(map.clientHeight * dpr)) { map.width = Math.round(map.clientWidth * dpr); map.height = Math.round(map.clientHeight * dpr); }
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, map.width, map.height);
  const m = activeMission();
  const F = S.frame;
  if (m && F) {
    const meta = m.meta;
    // final outline
    ctx.fillStyle = '#f7f3e6'; ctx.strokeStyle = '#8a6d3b'; ctx.lineWidth = 1.5; ctx.beginPath();
    meta.outline.forEach(([lon, lat], i) => { const [px, py] = toPx(...F.toLocal(lat, lon)); i ? ctx.lineTo(px, py) : ctx.moveTo(px, py); });
    ctx.closePath(); ctx.fill(); ctx.stroke();
    // coverage, shaded by time
    if (m.dirty && (!m.drawnAt || performance.now() - m.drawnAt > 250)) coverageImage(m);
    if (m.image) {
      const [px, py] = toPx(meta.x0_m, meta.y0_m + meta.ny * meta.cell_m);
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(m.image, px, py, meta.nx * meta.cell_m * S.view.scale, meta.ny * meta.cell_m * S.view.scale);
    }
    // islands and keep-out zones: land, drawn over the coverage; the
    // navigable boundary (the shore margin) dashed
    const ring = (r) => { ctx.beginPath(); r.forEach(([lon, lat], i) => { const [px, py] = toPx(...F.toLocal(lat, lon)); i ? ctx.lineTo(px, py) : ctx.moveTo(px, py); }); ctx.closePath(); };
    ctx.fillStyle = '#d8cfa8'; ctx.strokeStyle = '#6b5428'; ctx.lineWidth = 1.5;
    for (const r of meta.keep_out || []) { ring(r); ctx.fill(); ctx.stroke(); }
    ctx.setLineDash([3, 3]); ctx.strokeStyle = '#2e6da4'; ctx.lineWidth = 1;
    for (const r of meta.navigable || []) { ring(r); ctx.stroke(); }
    ctx.setLineDash([]);
    // current area
    const a = m.status.area_now_m;
    const [ax, ay] = toPx(a[0], a[3]);
    ctx.setLineDash([6, 4]); ctx.strokeStyle = '#b03a2e'; ctx.strokeRect(ax, ay, (a[2] - a[0]) * S.view.scale, (a[3] - a[1]) * S.view.scale); ctx.setLineDash([]);
    // targets
    for (const v of m.status.vessels) {
      if (!v.target) continue;
      const [tx, ty] = toPx(...F.toLocal(v.target.lat, v.target.lon));
      ctx.strokeStyle = '#c0392b'; ctx.beginPath(); ctx.moveTo(tx - 5, ty - 5); ctx.lineTo(tx + 5, ty + 5); ctx.moveTo(tx + 5, ty - 5); ctx.lineTo(tx - 5, ty + 5); ctx.stroke();
    }
  }
  if (F) {
    const boats = [...S.fleet.values()].filter((v) => v.lat != null).map((v) => ({ v, p: F.toLocal(v.lat, v.lon) }));
    // communication range
    const dc = m ? m.meta.d_c_m : 20;
    ctx.strokeStyle = '#2e8540aa';
    for (let i = 0; i < boats.length; i++) for (let j = i + 1; j < boats.length; j++) {
      const [a, b] = [boats[i].p, boats[j].p];
      if (Math.hypot(a[0] - b[0], a[1] - b[1]) < dc) { ctx.beginPath(); ctx.moveTo(...toPx(...a)); ctx.lineTo(...toPx(...b)); ctx.stroke(); }
    }
    // trails
    ctx.strokeStyle = '#14324f66';
    for (const tr of S.trails.values()) { ctx.beginPath(); tr.forEach((p, i) => (i ? ctx.lineTo(...toPx(...p)) : ctx.moveTo(...toPx(...p)))); ctx.stroke(); }
    // boats with heading arrows
    for (const { v, p } of boats) {
      const [px, py] = toPx(...p);
      // where it may really be: a ring of twice its reported accuracy
      const r2 = 2 * Number(v.acc) * S.view.scale;
      if (v.acc != null && r2 > 3) {
        ctx.strokeStyle = '#c0392b88'; ctx.lineWidth = 1;
        ctx.beginPath(); ctx.arc(px, py, r2, 0, 2 * Math.PI); ctx.stroke();
      }
      const h = ((v.hdg ?? 0) * Math.PI) / 180;
      ctx.save(); ctx.translate(px, py); ctx.rotate(h);
      ctx.fillStyle = v.link === 'lost' ? '#999' : v.armed ? '#e67e22' : '#34495e';
      ctx.beginPath(); ctx.moveTo(0, -10); ctx.lineTo(6, 7); ctx.lineTo(0, 3); ctx.lineTo(-6, 7); ctx.closePath(); ctx.fill();
      ctx.restore();
      ctx.fillStyle = '#111'; ctx.font = '12px sans-serif'; ctx.fillText(String(v.id), px + 8, py - 8);
    }
    // scale bar
    const target = 100 / S.view.scale; const pow = 10 ** Math.floor(Math.log10(target));
    const len = [1, 2, 5, 10].map((k) => k * pow).find((l) => l >= target) || pow;
    const x0 = 12, y0 = map.height - 34;
    ctx.fillStyle = '#111'; ctx.fillRect(x0, y0, len * S.view.scale, 3); ctx.fillText(`${len} m`, x0, y0 - 4);
  }
  renderProgressThrottled();
  requestAnimationFrame(draw);
}
let lastProgress = 0;
function renderProgressThrottled() { const now = performance.now(); if (now - lastProgress > 500) { lastProgress = now; renderProgress(); } }

let drag = null;
map.addEventListener('mousedown', (e) => { drag = { x: e.offsetX, y: e.offsetY, cx: S.view.cx, cy: S.view.cy, moved: false }; });
map.addEventListener('mousemove', (e) => {
  const dpr = window.devicePixelRatio || 1;
  const [x, y] = toM(e.offsetX * dpr, e.offsetY * dpr);
  if (S.frame) { const [lat, lon] = S.frame.toGlobal(x, y); $('#readout').textContent = `${lat.toFixed(6)}, ${lon.toFixed(6)}  (${x.toFixed(1)} m E, ${y.toFixed(1)} m N)`; }
  if (drag) {
    const dx = (e.offsetX - drag.x) * dpr, dy = (e.offsetY - drag.y) * dpr;
    if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
    S.view.cx = drag.cx - dx / S.view.scale; S.view.cy = drag.cy + dy / S.view.scale;
  }
});
map.addEventListener('mouseup', async (e) => {
  const wasDrag = drag && drag.moved; drag = null;
  if (wasDrag || S.gotoFor == null || !S.frame) return;
  const dpr = window.devicePixelRatio || 1;
  const [lat, lon] = S.frame.toGlobal(...toM(e.offsetX * dpr, e.offsetY * dpr));
  const id = S.gotoFor; S.gotoFor = null; $('#gotohint').classList.add('hidden');
  try { await call('POST', `/vessels/${id}/goto`, { lat, lon }); toast(`boat ${id} going to ${lat.toFixed(6)}, ${lon.toFixed(6)}`, true); } catch { /* toast shown */ }
});
map.addEventListener('wheel', (e) => { e.preventDefault(); S.view.scale *= e.deltaY < 0 ? 1.15 : 1 / 1.15; }, { passive: false });
window.addEventListener('keydown', (e) => { if (e.key === 'Escape') { S.gotoFor = null; $('#gotohint').classList.add('hidden'); } });

window.usvState = S; // read by the browser test
connect();
requestAnimationFrame(draw);
