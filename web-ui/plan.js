// Before and after a mission: drawing an area on the map, the rehearsal
// estimate of a draft, downloads that carry the token, and the replay of
// an ended mission with a time slider.

/* global L */

// --------------------------------------------------------------- formats
export function mmss(s) {
  if (s == null || !Number.isFinite(s)) return '–';
  const t = Math.max(0, Math.round(s));
  const h = Math.floor(t / 3600), m = Math.floor((t % 3600) / 60), x = t % 60;
  const two = (n) => String(n).padStart(2, '0');
  return h ? `${h}:${two(m)}:${two(x)}` : `${two(m)}:${two(x)}`;
}

// ---------------------------------------------------------------- drawing
// Click the map to place corners (each a draggable marker, so the outline
// is edited in place); "add keep-out" starts a ring inside it.
export function drawer(ctx) {
  const { map, $ } = ctx;
  const lmap = map.leaflet;
  let rings = null; // [[latlng...], ...]: [0] the outline, then keep-outs
  let editing = null; // {id, spec}: a draft whose area is being edited
  let layer = null, markers = [];
  const buttons = ['#drawhole', '#drawundo', '#drawdone', '#drawcancel'];
  const show = (on) => {
    for (const b of buttons) $(b).classList.toggle('hidden', !on);
    $('#draw').classList.toggle('hidden', on);
    $('#drawhint').classList.toggle('hidden', !on);
    lmap.getContainer().classList.toggle('drawing', on);
  };
  const redraw = () => {
    if (layer) lmap.removeLayer(layer);
    for (const mk of markers) lmap.removeLayer(mk);
    markers = [];
    layer = L.layerGroup().addTo(lmap);
    rings.forEach((r, ri) => {
      if (r.length > 1) layer.addLayer((r.length > 2 ? L.polygon : L.polyline)(r, { color: ri ? '#6b5428' : '#1f5f99', weight: 2, dashArray: ri ? '4 3' : null, fillOpacity: 0.15 }));
      r.forEach((p, pi) => {
        const mk = L.circleMarker(p, { radius: 6, color: '#1f5f99', fillColor: '#fff', fillOpacity: 1, weight: 2 });
        // circle markers cannot be dragged: a marker with a small icon can
        const handle = L.marker(p, { draggable: true, icon: L.divIcon({ className: 'vertex', iconSize: [12, 12] }), keyboard: false });
        handle.on('drag', (e) => { r[pi] = e.latlng; mk.setLatLng(e.latlng); });
        // the release of a drag is no click that adds a corner
        handle.on('dragend', () => { draggedAt = performance.now(); redraw(); });
        markers.push(handle.addTo(lmap));
        layer.addLayer(mk);
      });
    });
    const n = rings[0].length, k = rings.length - 1;
    $('#drawhint').textContent = k
      ? `keep-out ${k}: ${rings[k].length} corners — click inside the outline; "create" when done`
      : `${n} corner${n === 1 ? '' : 's'} — click the map to add, drag to move${n >= 3 ? '; "create" to upload' : ''}`;
  };
  let draggedAt = -1e9;
  const onClick = (e) => {
    if (!rings || performance.now() - draggedAt < 300) return;
    rings[rings.length - 1].push(e.latlng); redraw();
  };
  lmap.on('click', onClick);
  const stop = () => {
    rings = null; editing = null; show(false);
    $('#drawdone').textContent = 'create';
    if (layer) { lmap.removeLayer(layer); layer = null; }
    for (const mk of markers) lmap.removeLayer(mk);
    markers = [];
  };
  $('#draw').addEventListener('click', () => { rings = [[]]; show(true); redraw(); });
  $('#drawhole').addEventListener('click', () => { if (rings && rings[0].length >= 3) { rings.push([]); redraw(); } });
  $('#drawundo').addEventListener('click', () => { if (!rings) return; const r = rings[rings.length - 1]; if (r.length) r.pop(); else if (rings.length > 1) rings.pop(); redraw(); });
  $('#drawcancel').addEventListener('click', stop);
  $('#drawdone').addEventListener('click', async () => {
    if (!rings || rings[0].length < 3) { ctx.toast('an area needs at least 3 corners'); return; }
    const ring = (r) => { const c = r.map((p) => [p.lng, p.lat]); c.push(c[0]); return c; };
    const keep = rings.slice(1).filter((r) => r.length >= 3).map((r) => ({ type: 'polygon', coordinates: ring(r) }));
    if (editing) {
      // the draft keeps all else it says; its circles stay as they were
      const spec = structuredClone(editing.spec);
      const circles = (spec.area.keep_out || []).filter((k) => k.type === 'circle');
      spec.area.coordinates = ring(rings[0]);
      spec.area.keep_out = [...keep, ...circles];
      const id = editing.id;
      try { await ctx.call('PUT', `/missions/${Number(id)}`, spec); ctx.toast(`mission ${id}: area saved`, true); stop(); } catch { /* toast shown */ }
      return;
    }
    const f = $('#newmission').elements;
    const spec = {
      name: f.namedItem('name').value || 'Drawn area',
      method: f.method.value,
      area: { type: 'polygon', coordinates: ring(rings[0]), keep_out: keep },
    };
    try { const m = await ctx.call('POST', '/missions', spec); ctx.toast(`mission ${m.id} created from the drawn area`, true); stop(); } catch { /* toast shown */ }
  });
  // a polygon draft's outline and keep-out polygons, to move and save back
  const edit = (id, spec) => {
    const open = (r) => { const c = r.slice(); const [a, b] = [c[0], c[c.length - 1]]; if (c.length > 1 && a[0] === b[0] && a[1] === b[1]) c.pop(); return c.map(([lon, lat]) => L.latLng(lat, lon)); };
    rings = [open(spec.area.coordinates), ...(spec.area.keep_out || []).filter((k) => k.type === 'polygon').map((k) => open(k.coordinates))];
    editing = { id, spec };
    show(true);
    $('#drawdone').textContent = 'save';
    lmap.fitBounds(L.latLngBounds(rings[0]), { padding: [40, 40], animate: false });
    redraw();
  };
  return { active: () => rings != null, edit };
}

// ---------------------------------------------------------------- estimate
export async function estimate(ctx, id) {
  const box = ctx.$('#estimate');
  box.classList.remove('hidden');
  box.replaceChildren(ctx.h('div', { class: 'dim' }, `rehearsing mission ${id} from where the boats are…`));
  let e;
  try { e = await ctx.call('POST', `/missions/${Number(id)}/estimate`); } catch (err) {
    box.replaceChildren(ctx.h('div', { class: 'warn' }, `no estimate: ${err.message}`));
    return null;
  }
  const h = ctx.h;
  const t = (r) => (r && r.t99_s ? `${mmss(r.t99_s.median)} (${mmss(r.t99_s.min)}–${mmss(r.t99_s.max)})` : 'not within an hour');
  const rows = [
    h('div', { class: 'ehead' }, `Estimate for mission ${Number(id)}: ${e.plan.runs} rehearsals from the boats' positions`),
    h('div', {}, `to 99 %: `, h('b', {}, t(e.plan)), ` with ${e.plan.method}`),
    h('div', {}, `path: ${Math.round(e.plan.path_total_m.median)} m in all; per boat `,
      e.boats.map((b, i) => `#${b} ${Math.round(e.plan.path_m[i])} m`).join(', ')),
  ];
  if (e.lawnmower) rows.push(h('div', { class: 'dim' }, `lawnmower: ${t(e.lawnmower)}, ${Math.round(e.lawnmower.path_total_m.median)} m`));
  for (const w of e.warnings) rows.push(h('div', { class: 'warn' }, w));
  box.replaceChildren(...rows);
  return e;
}

// ---------------------------------------------------------------- downloads
// The API needs the token: a link cannot carry it, so each download is a
// fetch with the header, saved from a blob.
export const DOWNLOADS = [
  ['report', 'report', 'report.json'],
  ['coverage.png', 'coverage PNG', 'coverage.png'],
  ['coverage.tif', 'GeoTIFF', 'coverage.tif'],
  ['coverage.geojson', 'covered cells (GeoJSON)', 'coverage-cells.geojson'],
  ['tracks', 'tracks (GeoJSON)', 'tracks.geojson'],
  ['tracks.gpx', 'tracks (GPX)', 'tracks.gpx'],
];

export async function download(ctx, id, what, file) {
  const r = await fetch(`/api/v1/missions/${Number(id)}/${what}`, { headers: ctx.authHeaders() });
  if (!r.ok) { ctx.toast(`download ${what}: ${r.status}`); return; }
  const url = URL.createObjectURL(await r.blob());
  const a = document.createElement('a');
  a.href = url; a.download = `mission-${Number(id)}-${file}`;
  document.body.append(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

// ---------------------------------------------------------------- replay
// An ended mission again: its area, the cells covered by the slider's
// time, the tracks up to it and the boats where they were.
export function replayer(ctx) {
  const { $, map } = ctx;
  let R = null, playing = null;
  const lmap = map.leaflet;
  let tracks = L.layerGroup().addTo(lmap);
  const show = (T) => {
    if (!R) return;
    const n = R.meta.nx * R.meta.ny;
    if (!R.times) {
      R.times = new Float32Array(n).fill(NaN); R.conf = new Float32Array(n).fill(NaN);
      R.cells.forEach((c, i) => { R.times[c] = R.t[i]; R.conf[c] = R.k[i] == null ? NaN : R.k[i]; });
    }
    map.setCoverage(R.meta, R.times, R.conf, R.mission_time, T);
    tracks.clearLayers();
    const boats = [];
    for (const tr of R.tracks) {
      let k = 0;
      while (k < tr.t.length && tr.t[k] <= T) k++;
      const pts = [];
      for (let i = 0; i < k; i++) pts.push([tr.lat[i], tr.lon[i]]);
      if (pts.length > 1) tracks.addLayer(L.polyline(pts, { color: '#14324f', weight: 1.5, opacity: 0.6, interactive: false }));
      if (k) {
        const p = L.circleMarker(pts[pts.length - 1], { radius: 5, color: '#e67e22', fillOpacity: 0.9, weight: 1 });
        p.bindTooltip(`boat ${Number(tr.sysid)}`);
        tracks.addLayer(p);
        boats.push(tr.sysid);
      }
    }
    // coverage at T: the cells covered by then, of the area's cells at the end
    let covered = 0;
    for (const t of R.t) if (t <= T) covered++;
    const pct = R.active_cells ? (100 * covered) / R.active_cells : 0;
    $('#replaytime').textContent = `${mmss(T)} of ${mmss(R.mission_time)} · ${pct.toFixed(1)} % · ${boats.length} boats`;
    R.at = T;
  };
  const stopPlay = () => { if (playing) { clearInterval(playing); playing = null; $('#replayplay').textContent = '▶'; } };
  $('#replayslider').addEventListener('input', (e) => { stopPlay(); show((Number(e.target.value) / 1000) * (R ? R.mission_time : 0)); });
  $('#replayplay').addEventListener('click', () => {
    if (!R) return;
    if (playing) { stopPlay(); return; }
    if (R.at >= R.mission_time) R.at = 0;
    $('#replayplay').textContent = '❚❚';
    const step = R.mission_time / 150; // about 15 s a replay
    playing = setInterval(() => {
      const T = Math.min(R.mission_time, R.at + step);
      $('#replayslider').value = String(Math.round((T / R.mission_time) * 1000));
      show(T);
      if (T >= R.mission_time) stopPlay();
    }, 100);
  });
  const close = () => { stopPlay(); R = null; tracks.clearLayers(); $('#replaybar').classList.add('hidden'); ctx.replayClosed(); };
  $('#replayclose').addEventListener('click', close);
  return {
    active: () => R != null,
    id: () => (R ? R.meta.id : null),
    close,
    async open(id) {
      let data;
      try { data = await ctx.call('GET', `/missions/${Number(id)}/replay`); } catch { return false; }
      stopPlay();
      R = { ...data, t: data.times, k: data.conf, times: null, conf: null, at: data.mission_time };
      map.showMission(R.meta);
      $('#replaybar').classList.remove('hidden');
      $('#replayslider').max = '1000';
      $('#replayslider').value = '1000';
      show(R.mission_time);
      return true;
    },
    state: () => R,
  };
}
