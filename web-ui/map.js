// The console's map: Leaflet (vendored, web-ui/vendor/leaflet) with an
// optional tile background from the server's settings; without tiles the
// mission's own water (shoreline, islands, keep-out zones) is the map.
// Over it: the area, the coverage shaded by time (amber where a claim was
// unsure), targets, trails, communication lines and the boats. Every label
// is set as text: nothing from outside is parsed as HTML.

/* global L */

// ------------------------------------------------------ WGS-84 tangent plane
export function makeFrame(lat0, lon0) {
  const a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f);
  const phi = lat0 * Math.PI / 180, s = Math.sin(phi), w = Math.sqrt(1 - e2 * s * s);
  const mLat = a * (1 - e2) / (w * w * w), mLon = (a / w) * Math.cos(phi);
  return {
    lat0, lon0,
    toLocal: (lat, lon) => [((lon - lon0) * Math.PI / 180) * mLon, ((lat - lat0) * Math.PI / 180) * mLat],
    toGlobal: (x, y) => [lat0 + (y / mLat) * 180 / Math.PI, lon0 + (x / mLon) * 180 / Math.PI],
  };
}

// below this a cell's claim is drawn as low confidence (the server's LOW_CONFIDENCE)
export const LOW_CONFIDENCE = 0.95;
const EARLY = [198, 219, 239], LATE = [8, 48, 107], UNSURE = [230, 126, 34];

// Leaflet's attribution control writes HTML: the server's attribution text
// is escaped to text first.
const escapeText = (s) => String(s).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text != null) e.textContent = String(text);
  return e;
}

function legend() {
  const c = L.control({ position: 'bottomright' });
  c.onAdd = () => {
    const box = el('div', 'legend leaflet-bar');
    const row = (swatch, text) => { const r = el('div', 'lrow'); r.append(el('span', `sw ${swatch}`), el('span', '', text)); box.append(r); };
    const title = el('button', 'ltitle', 'legend');
    title.type = 'button';
    title.title = 'show or hide the legend';
    // folded on a narrow screen, where it would cover the water
    if (window.innerWidth < 600) box.classList.add('folded');
    title.addEventListener('click', (e) => { e.stopPropagation(); box.classList.toggle('folded'); });
    L.DomEvent.disableClickPropagation(box);
    box.append(title);
    row('boat', 'boat (orange armed, grey lost)');
    row('ring', 'position accuracy (2σ)');
    row('target', 'the boat\'s virtual target');
    row('comm', 'boats within comm. range');
    row('trail', 'trail');
    row('early', 'covered early');
    row('late', 'covered late');
    row('unsure', 'claimed, under 95 % sure');
    row('area', 'area now (dashed)');
    row('land', 'island / keep-out');
    return box;
  };
  return c;
}

function north() {
  const c = L.control({ position: 'topright' });
  c.onAdd = () => { const d = el('div', 'north leaflet-bar', 'N'); d.title = 'north is up'; return d; };
  return c;
}

function boatIcon(v) {
  const wrap = el('div', 'boat');
  const arrow = el('div', `arrow ${v.link === 'lost' ? 'lost' : v.armed ? 'armed' : ''}`);
  arrow.style.transform = `rotate(${Number(v.hdg ?? 0)}deg)`;
  wrap.append(arrow, el('span', 'blabel', Number(v.id)));
  return L.divIcon({ html: wrap, className: 'boaticon', iconSize: [24, 24], iconAnchor: [12, 12] });
}

export function createMap(container, info) {
  const map = L.map(container, { zoomSnap: 0.25, maxZoom: 24, attributionControl: true, worldCopyJump: false });
  map.attributionControl.setPrefix('Leaflet');
  const m = info && info.map;
  if (m && m.tiles) {
    L.tileLayer(m.tiles, {
      attribution: escapeText(m.attribution || ''),
      minZoom: 0, maxZoom: 24, maxNativeZoom: m.max_zoom, minNativeZoom: m.min_zoom,
    }).addTo(map);
    container.classList.add('tiled');
  }
  if (m && m.bounds) map.fitBounds([[m.bounds[1], m.bounds[0]], [m.bounds[3], m.bounds[2]]]);
  else map.setView([22.5, 113.9], 17);
  L.control.scale({ metric: true, imperial: false, maxWidth: 160 }).addTo(map);
  north().addTo(map);
  legend().addTo(map);

  const area = L.layerGroup().addTo(map);
  const coverage = { layer: null, canvas: document.createElement('canvas'), key: '' };
  const trails = L.layerGroup().addTo(map);
  const links = L.layerGroup().addTo(map);
  const targets = L.layerGroup().addTo(map);
  const boats = new Map(); // id -> {marker, ring}
  let nowRect = null, shownMission = null;

  const view = {
    leaflet: map,
    frame: null,

    // the mission's area: final outline, keep-out zones, navigable edge
    showMission(meta) {
      if (shownMission === meta.id + ':' + meta.outline.length) return;
      shownMission = meta.id + ':' + meta.outline.length;
      view.frame = makeFrame(meta.origin.lat, meta.origin.lon);
      area.clearLayers();
      const ll = (r) => r.map(([lon, lat]) => [lat, lon]);
      const water = L.polygon(ll(meta.outline), { className: 'water', color: '#8a6d3b', weight: 1.5, fillColor: '#cfe3f3', fillOpacity: container.classList.contains('tiled') ? 0.15 : 0.9 });
      area.addLayer(water);
      for (const r of meta.keep_out || []) area.addLayer(L.polygon(ll(r), { color: '#6b5428', weight: 1.5, fillColor: '#d8cfa8', fillOpacity: 0.95 }));
      for (const r of meta.navigable || []) area.addLayer(L.polygon(ll(r), { color: '#2e6da4', weight: 1, dashArray: '3 3', fill: false, interactive: false }));
      nowRect = null;
      coverage.key = '';
      if (coverage.layer) { map.removeLayer(coverage.layer); coverage.layer = null; }
      map.fitBounds(water.getBounds(), { padding: [30, 30] });
    },

    clearMission() {
      shownMission = null;
      area.clearLayers(); targets.clearLayers();
      if (coverage.layer) { map.removeLayer(coverage.layer); coverage.layer = null; }
      if (nowRect) { map.removeLayer(nowRect); nowRect = null; }
    },

    // the area now (a growing area's current rectangle), local metres
    setAreaNow(a) {
      const F = view.frame;
      if (!F || !a) return;
      const b = [F.toGlobal(a[0], a[1]), F.toGlobal(a[2], a[3])];
      if (!nowRect) nowRect = L.rectangle(b, { color: '#b03a2e', weight: 1.2, dashArray: '6 4', fill: false, interactive: false }).addTo(map);
      else nowRect.setBounds(b);
    },

    // coverage as an image over the grid: cells covered by `tCut` shaded
    // from early to late, unsure claims amber
    setCoverage(meta, times, conf, tMax, tCut = Infinity) {
      const F = view.frame;
      if (!F) return;
      const { nx, ny } = meta;
      const c = coverage.canvas;
      if (c.width !== nx || c.height !== ny) { c.width = nx; c.height = ny; }
      const g = c.getContext('2d');
      const img = g.createImageData(nx, ny);
      const span = Math.max(1, Math.min(tMax, tCut));
      for (let ix = 0; ix < nx; ix++) {
        for (let iy = 0; iy < ny; iy++) {
          const i = ix * ny + iy, t = times[i];
          if (!(t <= tCut)) continue; // NaN: not covered
          const o = ((ny - 1 - iy) * nx + ix) * 4;
          let rgb;
          if (conf[i] < LOW_CONFIDENCE) rgb = UNSURE;
          else { const f = Math.min(1, t / span); rgb = [0, 1, 2].map((k) => EARLY[k] + (LATE[k] - EARLY[k]) * f); }
          img.data[o] = rgb[0]; img.data[o + 1] = rgb[1]; img.data[o + 2] = rgb[2]; img.data[o + 3] = 225;
        }
      }
      g.putImageData(img, 0, 0);
      const bounds = [F.toGlobal(meta.x0_m, meta.y0_m), F.toGlobal(meta.x0_m + nx * meta.cell_m, meta.y0_m + ny * meta.cell_m)];
      const url = c.toDataURL();
      if (!coverage.layer) coverage.layer = L.imageOverlay(url, bounds, { className: 'coverage', interactive: false }).addTo(map);
      else { coverage.layer.setUrl(url); coverage.layer.setBounds(L.latLngBounds(bounds)); }
      area.eachLayer((l) => l.bringToFront && l.options.fillColor === '#d8cfa8' && l.bringToFront());
    },

    // boats: heading arrows with their ids, accuracy rings, comm lines
    setBoats(list, dc) {
      const seen = new Set();
      for (const v of list) {
        if (v.lat == null) continue;
        seen.add(v.id);
        let b = boats.get(v.id);
        const key = `${v.link}|${v.armed}|${Math.round(v.hdg ?? 0)}`;
        if (!b) {
          // a click on a boat reaches the map too (a go-to there is meant)
          b = { marker: L.marker([v.lat, v.lon], { icon: boatIcon(v), keyboard: false, bubblingMouseEvents: true }).addTo(map), ring: null, key };
          b.marker.bindTooltip(`boat ${Number(v.id)}`, { direction: 'top' });
          boats.set(v.id, b);
        }
        b.marker.setLatLng([v.lat, v.lon]);
        if (b.key !== key) { b.marker.setIcon(boatIcon(v)); b.key = key; }
        const r = v.acc != null ? 2 * Number(v.acc) : 0;
        if (r > 0.3) {
          if (!b.ring) b.ring = L.circle([v.lat, v.lon], { radius: r, color: '#c0392b', weight: 1, opacity: 0.6, fill: false, interactive: false }).addTo(map);
          b.ring.setLatLng([v.lat, v.lon]); b.ring.setRadius(r);
        } else if (b.ring) { map.removeLayer(b.ring); b.ring = null; }
      }
      for (const [id, b] of boats) if (!seen.has(id)) { map.removeLayer(b.marker); if (b.ring) map.removeLayer(b.ring); boats.delete(id); }
      links.clearLayers();
      const pts = list.filter((v) => v.lat != null && v.link !== 'lost');
      for (let i = 0; i < pts.length; i++) for (let j = i + 1; j < pts.length; j++) {
        const a = L.latLng(pts[i].lat, pts[i].lon), b = L.latLng(pts[j].lat, pts[j].lon);
        if (a.distanceTo(b) < dc) links.addLayer(L.polyline([a, b], { color: '#2e8540', weight: 1, opacity: 0.6, interactive: false }));
      }
    },

    setTargets(list) {
      targets.clearLayers();
      for (const t of list) targets.addLayer(L.circleMarker([t.lat, t.lon], { radius: 4, color: '#c0392b', weight: 2, fill: false, interactive: false }));
    },

    // trails: id -> [[lat, lon], ...]
    setTrails(byBoat) {
      trails.clearLayers();
      for (const pts of byBoat.values()) if (pts.length > 1) trails.addLayer(L.polyline(pts, { color: '#14324f', weight: 1.5, opacity: 0.45, interactive: false }));
    },

    boatCount: () => boats.size,
  };
  return view;
}
