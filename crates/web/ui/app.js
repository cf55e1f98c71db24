// planeforge labelling and review UI: plain JavaScript over the JSON API (see API.md).
'use strict';

const COLOURS = [[230,25,75],[60,180,75],[255,225,25],[0,130,200],[245,130,48],[145,30,180],[70,240,240],[240,50,230],[210,245,60],[250,190,212]];
const CLASSES = ['road', 'sidewalk', 'kerb', 'facade', 'window', 'door', 'ramp', 'roof', 'wall', 'ground', 'other'];
const CLOSE_PX = 9;    // screen distance that snaps to the first vertex / grabs a vertex
const $ = (id) => document.getElementById(id);
const colour = (id, a = 1) => { const c = COLOURS[Math.abs(id) % COLOURS.length]; return `rgba(${c[0]},${c[1]},${c[2]},${a})`; };

const S = {
  info: null, frames: [], index: 0,
  doc: null, etag: null, dirty: false,
  planes: new Map(),          // plane_id -> { visible }
  current: 1,                 // current plane id
  mode: 'draw', drawing: null, proposal: null,
  undo: [], redo: [],
  view: { scale: 1, ox: 0, oy: 0 },
  img: null, overlays: { prop: null, depth: null, normals: null },
  fits: new Map(), quality: null,
  seq: [],                    // planes labelled anywhere in the sequence: [{ plane_id, class, frames }]
  drag: null, pan: null, hover: null, selected: null, mouse: null,
  busy: 0,
};
window.pf = S;   // for scripts and tests

const canvas = $('canvas');
const ctx = canvas.getContext('2d');

function status(msg) { $('status').textContent = msg; }

// The server refuses changes without its token (served in the page) and a JSON content type.
const TOKEN = document.querySelector('meta[name="planeforge-token"]')?.content || '';

async function api(method, url, body, headers = {}) {
  const opts = { method, headers: { ...headers } };
  if (method !== 'GET') { opts.headers['X-Planeforge-Token'] = TOKEN; opts.headers['Content-Type'] = 'application/json'; }
  if (body !== undefined) { opts.body = typeof body === 'string' ? body : JSON.stringify(body); }
  S.busy++;
  try {
    const r = await fetch(url, opts);
    const ct = r.headers.get('content-type') || '';
    const data = ct.includes('json') ? await r.json() : null;
    return { ok: r.ok, status: r.status, data, etag: r.headers.get('etag') };
  } finally { S.busy--; }
}

function loadImage(url) {
  return new Promise((resolve) => {
    const im = new Image();
    im.onload = () => resolve(im);
    im.onerror = () => resolve(null);
    im.src = url;
  });
}

const frame = () => S.frames[S.index];
const stemUrl = (suffix) => `/api/frames/${encodeURIComponent(frame().stem)}/${suffix}`;

// ---- shapes and planes ------------------------------------------------------------------------

const shapes = () => (S.doc ? S.doc.shapes : []);
const planeOf = (s) => (s.plane_id ?? s.group_id ?? 0);
const isHole = (s) => s.role === 'hole';

function planeIds() {
  const ids = new Set(shapes().map(planeOf));
  for (const id of S.planes.keys()) ids.add(id);
  return [...ids].filter((i) => Number.isInteger(i) && i >= 0).sort((a, b) => a - b);
}
// A plane nobody has named yet is 'unassigned' (never silently 'road'): its first polygon opens the class picker.
const UNASSIGNED = 'unassigned';
function classOf(id) { const s = shapes().find((x) => planeOf(x) === id && !isHole(x)) || shapes().find((x) => planeOf(x) === id); return s ? s.label : (S.planes.get(id)?.cls || UNASSIGNED); }
function visible(id) { return S.planes.get(id)?.visible !== false; }
// Plane ids name a surface across the whole sequence: a new plane takes the next id no key frame uses.
function nextPlaneId() { return Math.max(-1, ...planeIds(), ...S.seq.map((p) => p.plane_id)) + 1; }

function snapshot() { return JSON.stringify(shapes()); }
function edit(fn) {
  S.undo.push(snapshot());
  if (S.undo.length > 200) S.undo.shift();
  S.redo = [];
  fn();
  S.dirty = true;
  refreshSide();
  draw();
}
function undo() {
  if (S.asking) closePicker();
  if (S.drawing && S.drawing.points.length) { S.drawing.points.pop(); if (!S.drawing.points.length) S.drawing = null; draw(); return; }
  if (!S.undo.length) return;
  S.redo.push(snapshot());
  S.doc.shapes = JSON.parse(S.undo.pop());
  S.dirty = true; refreshSide(); draw();
}
function redo() {
  if (!S.redo.length) return;
  S.undo.push(snapshot());
  S.doc.shapes = JSON.parse(S.redo.pop());
  S.dirty = true; refreshSide(); draw();
}

function newShape(points, planeId, hole, cls) {
  return { label: cls, points, group_id: planeId, description: '', shape_type: 'polygon', flags: {}, mask: null,
    plane_id: planeId, role: hole ? 'hole' : 'region' };
}

function closePolygon() {
  const d = S.drawing;
  if (!d || d.points.length < 3) return;
  const pts = d.points.map((p) => [round2(p[0]), round2(p[1])]);
  const id = S.current;
  const fresh = !shapes().some((s) => planeOf(s) === id);
  const cls = classOf(id);
  edit(() => S.doc.shapes.push(newShape(pts, id, d.hole, cls)));
  S.drawing = null;
  status(`${d.hole ? 'hole' : 'polygon'} with ${pts.length} vertices added to plane ${id}`);
  draw();
  if (fresh && cls === UNASSIGNED && !d.hole) askClass(id, pts);
}

// ---- class picker: asked when a plane gets its first polygon ----------------------------------

function setClass(id, cls) {
  S.planes.set(id, { ...(S.planes.get(id) || {}), cls });
  for (const s of shapes()) if (planeOf(s) === id) s.label = cls;
  S.dirty = true;
}

// The plane's shapes become those of plane `to` of the sequence (same surface, other key frame).
function joinPlane(id, to, cls) {
  for (const s of shapes()) if (planeOf(s) === id) { s.plane_id = to; s.group_id = to; s.label = cls; }
  S.planes.delete(id);
  S.current = to;
  S.dirty = true;
}

// Offers the classes for a new plane (the one its normal suggests preselected: ground-like →
// road, upright → facade; Enter takes it, 1–9 pick) and the planes other key frames already
// label, for when this polygon is one of those surfaces seen again. Without a fit at hand the
// polygon is fitted meanwhile.
async function askClass(id, pts, planeCam) {
  const box = $('class-picker');
  S.asking = { id, suggested: null };
  box.textContent = '';
  const title = document.createElement('div');
  title.textContent = `class of plane #${id}?`;
  box.appendChild(title);
  CLASSES.forEach((c, k) => {
    const b = document.createElement('button');
    b.dataset.class = c;
    b.textContent = k < 9 ? `${k + 1} ${c}` : c;
    b.onclick = () => pickClass(c);
    box.appendChild(b);
  });
  const others = S.seq.filter((p) => p.plane_id !== id && p.frames.some((f) => f !== frame().stem));
  if (others.length) {
    const t = document.createElement('div');
    t.textContent = 'or the same plane as';
    box.appendChild(t);
    const list = document.createElement('div');
    list.className = 'seq';
    for (const p of others) {
      const b = document.createElement('button');
      b.dataset.plane = p.plane_id;
      b.dataset.cls = p.class;
      b.textContent = `#${p.plane_id} ${p.class}`;
      b.title = `labelled in ${p.frames.join(', ')}`;
      b.style.borderLeft = `6px solid ${colour(p.plane_id)}`;
      b.onclick = () => pickPlane(p.plane_id, p.class);
      list.appendChild(b);
    }
    box.appendChild(list);
  }
  const [sx, sy] = toScreen(pts[0][0], pts[0][1]);
  const r = canvas.getBoundingClientRect();
  box.hidden = false;
  const bw = box.offsetWidth, bh = box.offsetHeight;
  box.style.left = `${Math.min(Math.max(0, r.left + sx), window.innerWidth - bw - 4)}px`;
  box.style.top = `${Math.min(Math.max(0, r.top + sy + 12), window.innerHeight - bh - 4)}px`;
  if (!planeCam) {
    const fit = await api('POST', stemUrl('fit'), { regions: [pts] });
    if (fit.ok) planeCam = fit.data.plane_cam;
  }
  if (S.asking && S.asking.id === id && planeCam) {
    const c = guessClass(planeCam);
    S.asking.suggested = c;
    for (const b of box.querySelectorAll('button')) b.classList.toggle('suggested', b.dataset.class === c);
    // Planes of the suggested class first among the sequence's.
    const list = box.querySelector('.seq');
    if (list) for (const b of [...list.children].filter((x) => x.dataset.cls === c).reverse()) list.prepend(b);
  }
}

function closePicker() { S.asking = null; $('class-picker').hidden = true; }

function pickClass(cls) {
  if (!S.asking) return;
  const { id } = S.asking;
  closePicker();
  if (cls) setClass(id, cls);
  refreshSide(); draw();
  if (cls) status(`plane ${id}: ${cls}`);
}

function pickPlane(to, cls) {
  if (!S.asking) return;
  const { id } = S.asking;
  closePicker();
  joinPlane(id, to, cls);
  refreshSide(); draw();
  status(`the polygon is plane ${to} (${cls}), as labelled in other key frames`);
}
const round2 = (v) => Math.round(v * 100) / 100;

// ---- view -------------------------------------------------------------------------------------

function resize() {
  const r = canvas.parentElement.getBoundingClientRect();
  canvas.width = Math.max(1, Math.floor(r.width * devicePixelRatio));
  canvas.height = Math.max(1, Math.floor(r.height * devicePixelRatio));
  draw();
}
function fitView() {
  if (!frame()) return;
  const w = canvas.width / devicePixelRatio, h = canvas.height / devicePixelRatio;
  const s = Math.min(w / frame().width, h / frame().height) * 0.98;
  S.view = { scale: s, ox: (w - frame().width * s) / 2, oy: (h - frame().height * s) / 2 };
  draw();
}
function toScreen(x, y) { return [x * S.view.scale + S.view.ox, y * S.view.scale + S.view.oy]; }
function toImage(sx, sy) { return [(sx - S.view.ox) / S.view.scale, (sy - S.view.oy) / S.view.scale]; }
// Page coordinates of image pixel (x, y), for scripted clicks.
S.imageToPage = (x, y) => { const r = canvas.getBoundingClientRect(); const [sx, sy] = toScreen(x, y); return [r.left + sx, r.top + sy]; };

// ---- drawing ----------------------------------------------------------------------------------

function tracePath(points) {
  ctx.beginPath();
  points.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
  ctx.closePath();
}

function draw() {
  const dpr = devicePixelRatio;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const f = frame();
  if (!f) return;
  const [x0, y0] = toScreen(0, 0);
  const w = f.width * S.view.scale, h = f.height * S.view.scale;
  ctx.imageSmoothingEnabled = S.view.scale < 2;
  if (S.img) ctx.drawImage(S.img, x0, y0, w, h);
  if (S.overlays.depth && $('ov-depth').checked) ctx.drawImage(S.overlays.depth, x0, y0, w, h);
  if (S.overlays.normals && $('ov-normals').checked) ctx.drawImage(S.overlays.normals, x0, y0, w, h);
  if (S.overlays.prop && $('ov-prop').checked) ctx.drawImage(S.overlays.prop, x0, y0, w, h);
  // Regions filled per plane with holes cut out (even-odd per plane, as the rasteriser does).
  for (const id of planeIds()) {
    if (!visible(id)) continue;
    const mine = shapes().filter((s) => planeOf(s) === id);
    ctx.beginPath();
    for (const s of mine) {
      s.points.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
      ctx.closePath();
    }
    ctx.fillStyle = colour(id, id === S.current ? 0.38 : 0.25);
    ctx.fill('evenodd');
    for (const s of mine) {
      tracePath(s.points);
      ctx.setLineDash(isHole(s) ? [5, 4] : []);
      ctx.lineWidth = s === S.selected ? 3 : 1.5;
      ctx.strokeStyle = colour(id, 1);
      ctx.stroke();
      ctx.setLineDash([]);
      if (id === S.current || s === S.selected) {
        for (const p of s.points) { const [x, y] = toScreen(p[0], p[1]); ctx.fillStyle = '#fff'; ctx.fillRect(x - 2.5, y - 2.5, 5, 5); }
      }
    }
  }
  if (S.proposal) {
    for (const p of S.proposal) {
      for (const poly of p.polygons) {
        tracePath(poly);
        ctx.fillStyle = 'rgba(255,255,255,0.18)'; ctx.fill();
        ctx.setLineDash([6, 4]); ctx.lineWidth = 2; ctx.strokeStyle = '#fff'; ctx.stroke(); ctx.setLineDash([]);
      }
      if (p.seed) {
        // Where the person clicked.
        const [x, y] = toScreen(p.seed[0], p.seed[1]);
        ctx.strokeStyle = '#ff0'; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.moveTo(x - 7, y); ctx.lineTo(x + 7, y); ctx.moveTo(x, y - 7); ctx.lineTo(x, y + 7); ctx.stroke();
      }
    }
  }
  if (S.drawing) {
    const pts = S.drawing.points;
    ctx.beginPath();
    pts.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    if (S.mouse) ctx.lineTo(S.mouse[0], S.mouse[1]);
    ctx.setLineDash(S.drawing.hole ? [5, 4] : []);
    ctx.strokeStyle = S.drawing.hole ? '#ff0' : colour(S.current); ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
    pts.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); ctx.fillStyle = i === 0 ? '#ff0' : '#fff'; ctx.fillRect(x - 3, y - 3, 6, 6); });
  }
  if (S.hover) { const p = S.hover.shape.points[S.hover.vertex]; const [x, y] = toScreen(p[0], p[1]); ctx.strokeStyle = '#ff0'; ctx.lineWidth = 2; ctx.strokeRect(x - 5, y - 5, 10, 10); }
}

// ---- side panel, strip ------------------------------------------------------------------------

function fmtFit(fit) { return fit ? `inliers ${(fit.inlier_ratio * 100).toFixed(1)} % · RMS ${(fit.rms_m * 100).toFixed(1)} cm` : ''; }

function refreshSide() {
  const ul = $('plane-list');
  ul.textContent = '';
  for (const id of planeIds()) {
    const li = document.createElement('li');
    li.dataset.plane = id;
    if (id === S.current) li.className = 'current';
    const sw = document.createElement('span'); sw.className = 'swatch'; sw.style.background = colour(id); li.appendChild(sw);
    const vis = document.createElement('input'); vis.type = 'checkbox'; vis.checked = visible(id); vis.title = 'visible';
    vis.onclick = (e) => { e.stopPropagation(); S.planes.set(id, { ...(S.planes.get(id) || {}), visible: vis.checked }); draw(); };
    li.appendChild(vis);
    const name = document.createElement('span'); name.textContent = `#${id}`; li.appendChild(name);
    const sel = document.createElement('select');
    const cls = classOf(id);
    for (const c of new Set([...CLASSES, cls])) { const o = document.createElement('option'); o.value = o.textContent = c; if (c === cls) o.selected = true; sel.appendChild(o); }
    sel.onclick = (e) => e.stopPropagation();
    sel.onchange = () => { S.planes.set(id, { ...(S.planes.get(id) || {}), cls: sel.value }); edit(() => shapes().forEach((s) => { if (planeOf(s) === id) s.label = sel.value; })); };
    li.appendChild(sel);
    const n = shapes().filter((s) => planeOf(s) === id).length;
    const info = document.createElement('span'); info.className = 'fit';
    const fit = S.fits.get(id);
    info.textContent = `${n} poly ${fit ? (fit.error ? '· ' + fit.error : '· ' + fmtFit(fit.fit)) : ''}`;
    li.appendChild(info);
    li.onclick = () => { S.current = id; refreshSide(); draw(); };
    ul.appendChild(li);
  }
  const f = frame();
  const q = S.quality;
  $('quality').textContent = q ? [
    `source key frames: ${(q.quality.source_key_frames || []).join(', ')}`,
    `key distance: ${q.quality.key_distance}`,
    `planar fraction: ${(q.quality.planar_fraction * 100).toFixed(1)} %`,
    `depth-consistent: ${(q.quality.depth_consistent_fraction * 100).toFixed(1)} %`,
    `mean |residual|: ${(q.quality.mean_abs_residual_m * 100).toFixed(1)} cm`,
    `review: ${q.quality.review ? 'yes — ' + (q.quality.review_reasons || []).join('; ') : 'no'}`,
    ...q.labels.map((l) => `plane ${l.plane_id} ${l.class || ''}: ${l.pixels} px, inliers ${(l.inlier_ratio * 100).toFixed(0)} %`),
  ].join('\n') : (f && f.key ? 'key frame' : '–');
  $('btn-accept-proposal').disabled = !S.proposal;
  $('btn-discard-proposal').disabled = !S.proposal;
  for (const [m, b] of [['draw', 'btn-mode-draw'], ['hole', 'btn-mode-hole'], ['fit', 'btn-mode-fit']]) $(b).classList.toggle('active', S.mode === m);
}

function refreshStrip() {
  const strip = $('strip');
  strip.textContent = '';
  S.frames.forEach((f, i) => {
    const c = document.createElement('div');
    c.className = `cell state-${f.state}` + (i === S.index ? ' current' : '') + (f.suggested_key && !f.key ? ' suggested' : '');
    c.dataset.stem = f.stem; c.dataset.state = f.state;
    c.title = `${f.name}: ${f.state.replace('_', ' ')}${f.suggested_key && !f.key ? ' (suggested key frame)' : ''}`;
    c.textContent = f.stem.slice(-4);
    c.onclick = () => selectFrame(i);
    strip.appendChild(c);
  });
  const cur = strip.children[S.index];
  if (cur) cur.scrollIntoView({ block: 'nearest', inline: 'nearest' });
}

async function loadFrames() {
  const [r, planes] = await Promise.all([api('GET', '/api/frames'), api('GET', '/api/planes')]);
  if (r.ok) {
    S.frames = r.data;
    refreshStrip();
    const f = frame();
    if (f) $('frame-name').textContent = `${f.name} (${f.state.replace('_', ' ')})`;
  }
  if (planes.ok) S.seq = planes.data;
}

// ---- frames -----------------------------------------------------------------------------------

async function loadLabels() {
  const r = await api('GET', stemUrl('labels'));
  if (!r.ok) { status(`labels: ${r.data?.error || r.status}`); return; }
  closePicker();
  S.doc = r.data; S.etag = r.etag; S.dirty = false; S.undo = []; S.redo = []; S.drawing = null; S.proposal = null; S.selected = null;
  S.planes = new Map(); S.fits = new Map();
  const ids = planeIds();
  S.current = ids.length ? ids[0] : nextPlaneId();
}

async function selectFrame(i) {
  if (S.dirty && !confirm('Discard unsaved changes?')) return;
  S.index = i;
  const f = frame();
  $('frame-name').textContent = `${f.name} (${f.state.replace('_', ' ')})`;
  const [img, prop, q] = await Promise.all([
    loadImage(stemUrl('image')),
    f.propagated ? loadImage(stemUrl('overlay.png') + `?t=${Date.now()}`) : Promise.resolve(null),
    f.propagated ? api('GET', stemUrl('quality')) : Promise.resolve(null),
    loadLabels(),
  ]);
  S.img = img; S.overlays = { prop, depth: null, normals: null }; S.quality = q && q.ok ? q.data : null;
  await loadMapOverlays();
  refreshStrip(); refreshSide();
  if (!S.view.fitted) { fitView(); S.view.fitted = true; } else draw();
  status(`${f.name}: ${f.state.replace('_', ' ')}`);
}

async function loadMapOverlays() {
  if ($('ov-depth').checked && !S.overlays.depth) S.overlays.depth = await loadImage(stemUrl('depth.png'));
  if ($('ov-normals').checked && !S.overlays.normals) S.overlays.normals = await loadImage(stemUrl('normals.png'));
  draw();
}

async function save() {
  if (S.drawing) closePolygon();
  const r = await api('PUT', stemUrl('labels'), S.doc, { 'If-Match': S.etag || '*' });
  if (r.status === 409) {
    status('the labels changed elsewhere since they were loaded: reloaded them (your edit was not saved)');
    S.dirty = false;
    await loadLabels(); refreshSide(); draw();
    return false;
  }
  if (!r.ok) { status(`save failed: ${r.data?.error || r.status}`); return false; }
  S.etag = r.etag || r.data.etag; S.dirty = false;
  S.fits = new Map((r.data.fits || []).map((f) => [f.plane_id, f]));
  const msg = (r.data.fits || []).map((f) => `#${f.plane_id} ${f.class}: ${f.error ? f.error : fmtFit(f.fit)}`).join(' | ');
  const unnamed = planeIds().filter((id) => classOf(id) === UNASSIGNED);
  status(`saved ${shapes().length} shape(s)${msg ? ' — ' + msg : ''}${unnamed.length ? ` — plane(s) ${unnamed.map((i) => '#' + i).join(', ')} still have no class` : ''}`);
  await loadFrames();
  refreshSide();
  return true;
}

async function propagate() {
  if (S.dirty && !(await save())) return;
  status('propagating…');
  const r = await api('POST', stemUrl('propagate'));
  if (!r.ok) { status(`propagate: ${r.data?.error || r.status}`); return; }
  await loadFrames();
  status(`propagated to ${r.data.targets.length} frame(s): ${r.data.frames_written} written, ${r.data.frames_for_review} for review`);
}

async function setReview(state) {
  const f = frame();
  if (!f.propagated) { status('only propagated frames are reviewed'); return; }
  const r = await api('PUT', stemUrl('review'), { state });
  if (!r.ok) { status(`review: ${r.data?.error || r.status}`); return; }
  await loadFrames();
  status(`${f.name}: ${state}`);
}

async function fix() {
  const f = frame();
  if (!f.propagated) { status('nothing propagated to fix on this frame'); return; }
  const r = await api('GET', stemUrl('propagated-labels'));
  if (!r.ok) { status(`fix: ${r.data?.error || r.status}`); return; }
  edit(() => { S.doc.shapes = r.data.shapes; });
  const ids = planeIds(); S.current = ids.length ? ids[0] : 1;
  $('ov-prop').checked = false;
  refreshSide(); draw();
  status('propagated planes loaded as polygons: edit, save (the frame becomes a key frame), then propagate');
}

// ---- assisted labelling -----------------------------------------------------------------------

async function fitAt(x, y) {
  status('fitting…');
  const t0 = performance.now();
  const r = await api('POST', stemUrl('fit'), { seed: [x, y] });
  if (!r.ok) { status(`no plane here: ${r.data?.error || r.status}`); return; }
  S.proposal = [{ ...r.data, seed: [x, y] }];
  S.lastFit = r.data;
  status(`proposed plane (${(performance.now() - t0).toFixed(0)} ms): ${fmtFit(r.data)} · n = [${r.data.plane_world.slice(0, 3).map((v) => v.toFixed(3)).join(', ')}] — A accepts, Esc discards`);
  refreshSide(); draw();
}

async function proposeAll() {
  status('proposing planes…');
  const r = await api('POST', stemUrl('propose'), { max_planes: 8 });
  if (!r.ok) { status(`propose: ${r.data?.error || r.status}`); return; }
  S.proposal = r.data.planes;
  status(`${r.data.planes.length} plane(s) proposed — A accepts all, Esc discards`);
  refreshSide(); draw();
}

function acceptProposal() {
  if (!S.proposal) return;
  const props = S.proposal;
  let first = null;
  edit(() => {
    for (const p of props) {
      const id = nextPlaneId();
      const cls = guessClass(p.plane_cam);
      for (const poly of p.polygons) S.doc.shapes.push(newShape(poly.map((q) => [round2(q[0]), round2(q[1])]), id, false, cls));
      S.current = id;
      first = first || { id, p };
    }
  });
  S.proposal = null;
  refreshSide(); draw();
  status(`accepted ${props.length} plane(s)${props.length > 1 ? ' with guessed classes: correct them in the plane list' : ''}`);
  // One plane (click-to-fit): ask what it is, its guess preselected.
  if (props.length === 1 && first.p.polygons.length) askClass(first.id, first.p.polygons[0], first.p.plane_cam);
}

// A camera-frame normal pointing up/down (y axis) is ground, otherwise a facade; the person corrects it.
function guessClass(planeCam) { return Math.abs(planeCam[1]) > 0.8 ? 'road' : 'facade'; }

// ---- mouse and keys ---------------------------------------------------------------------------

function vertexAt(sx, sy) {
  let best = null, bd = CLOSE_PX;
  for (const s of shapes()) {
    if (!visible(planeOf(s))) continue;
    s.points.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); const d = Math.hypot(x - sx, y - sy); if (d < bd) { bd = d; best = { shape: s, vertex: i }; } });
  }
  return best;
}
function edgeAt(sx, sy) {
  let best = null, bd = CLOSE_PX;
  for (const s of shapes()) {
    const n = s.points.length;
    for (let i = 0; i < n; i++) {
      const [ax, ay] = toScreen(...s.points[i]); const [bx, by] = toScreen(...s.points[(i + 1) % n]);
      const dx = bx - ax, dy = by - ay, l2 = dx * dx + dy * dy || 1;
      const t = Math.max(0, Math.min(1, ((sx - ax) * dx + (sy - ay) * dy) / l2));
      const d = Math.hypot(ax + t * dx - sx, ay + t * dy - sy);
      if (d < bd) { bd = d; best = { shape: s, after: i }; }
    }
  }
  return best;
}
function pointInPoly(x, y, pts) {
  let inside = false;
  for (let i = 0, j = pts.length - 1; i < pts.length; j = i++) {
    const [xi, yi] = pts[i], [xj, yj] = pts[j];
    if ((yi > y) !== (yj > y) && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}
function local(e) { const r = canvas.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; }

canvas.addEventListener('contextmenu', (e) => e.preventDefault());
canvas.addEventListener('mousedown', (e) => {
  const [sx, sy] = local(e);
  if (e.button === 1 || e.button === 2 || (e.button === 0 && e.altKey)) { S.pan = { sx, sy, ox: S.view.ox, oy: S.view.oy }; return; }
  if (e.button !== 0) return;
  const [x, y] = toImage(sx, sy);
  if (S.mode === 'fit') { fitAt(x, y); return; }
  if (S.drawing) {
    const first = S.drawing.points[0];
    const [fx, fy] = toScreen(first[0], first[1]);
    if (S.drawing.points.length >= 3 && Math.hypot(fx - sx, fy - sy) < CLOSE_PX) { closePolygon(); return; }
    S.drawing.points.push([x, y]); draw(); return;
  }
  const v = vertexAt(sx, sy);
  if (v) { S.drag = { ...v, before: snapshot(), moved: false }; S.selected = v.shape; return; }
  const f = frame();
  if (x < 0 || y < 0 || x > f.width || y > f.height) return;
  S.selected = null;
  S.drawing = { points: [[x, y]], hole: S.mode === 'hole' };
  draw();
});
canvas.addEventListener('mousemove', (e) => {
  const [sx, sy] = local(e);
  S.mouse = [sx, sy];
  if (S.pan) { S.view.ox = S.pan.ox + sx - S.pan.sx; S.view.oy = S.pan.oy + sy - S.pan.sy; draw(); return; }
  if (S.drag) {
    const [x, y] = toImage(sx, sy);
    S.drag.shape.points[S.drag.vertex] = [round2(x), round2(y)];
    S.drag.moved = true; draw(); return;
  }
  S.hover = S.drawing ? null : vertexAt(sx, sy);
  draw();
});
window.addEventListener('mouseup', () => {
  if (S.drag && S.drag.moved) { S.undo.push(S.drag.before); S.redo = []; S.dirty = true; refreshSide(); }
  S.drag = null; S.pan = null;
});
canvas.addEventListener('dblclick', (e) => {
  if (S.drawing) return;
  const [sx, sy] = local(e);
  const hit = edgeAt(sx, sy);
  if (!hit) return;
  const [x, y] = toImage(sx, sy);
  edit(() => hit.shape.points.splice(hit.after + 1, 0, [round2(x), round2(y)]));
});
canvas.addEventListener('wheel', (e) => {
  e.preventDefault();
  const [sx, sy] = local(e);
  const k = Math.exp(-e.deltaY * 0.0015);
  const [x, y] = toImage(sx, sy);
  S.view.scale = Math.min(40, Math.max(0.05, S.view.scale * k));
  S.view.ox = sx - x * S.view.scale; S.view.oy = sy - y * S.view.scale;
  draw();
}, { passive: false });

function deleteUnderCursor() {
  if (S.hover) {
    const { shape, vertex } = S.hover;
    edit(() => {
      if (shape.points.length > 3) shape.points.splice(vertex, 1);
      else S.doc.shapes.splice(S.doc.shapes.indexOf(shape), 1);
    });
    S.hover = null; return;
  }
  if (S.selected) { const s = S.selected; edit(() => S.doc.shapes.splice(S.doc.shapes.indexOf(s), 1)); S.selected = null; return; }
  if (S.mouse) {
    const [x, y] = toImage(...S.mouse);
    const s = [...shapes()].reverse().find((q) => pointInPoly(x, y, q.points));
    if (s) edit(() => S.doc.shapes.splice(S.doc.shapes.indexOf(s), 1));
  }
}

function setMode(m) { S.mode = m; if (S.drawing) S.drawing.hole = m === 'hole'; refreshSide(); draw(); }
function newPlane() { const id = nextPlaneId(); S.planes.set(id, { visible: true }); S.current = id; refreshSide(); draw(); status(`plane ${id}: draw its polygons (its class is asked for when the first one closes)`); }

window.addEventListener('keydown', (e) => {
  if (e.target.tagName === 'SELECT' || e.target.tagName === 'INPUT') return;
  const k = e.key, ctrl = e.ctrlKey || e.metaKey;
  if (S.asking && !ctrl) {
    e.preventDefault();
    if (k === 'Enter') pickClass(S.asking.suggested);
    else if (k === 'Escape') pickClass(null);
    else if (/^[1-9]$/.test(k) && CLASSES[Number(k) - 1]) pickClass(CLASSES[Number(k) - 1]);
    return;
  }
  if (ctrl && (k === 'z' || k === 'Z')) { e.preventDefault(); if (e.shiftKey) redo(); else undo(); return; }
  if (ctrl && (k === 'y' || k === 'Y')) { e.preventDefault(); redo(); return; }
  if (ctrl && (k === 's' || k === 'S')) { e.preventDefault(); save(); return; }
  if (ctrl) return;
  if (k === '?') { $('help').hidden = !$('help').hidden; return; }
  if (k === 'Escape') { if (!$('help').hidden) $('help').hidden = true; else if (S.drawing) S.drawing = null; else S.proposal = null; refreshSide(); draw(); return; }
  if (k === 'Enter') { closePolygon(); return; }
  if (k === 'Delete' || k === 'Backspace') { e.preventDefault(); deleteUnderCursor(); return; }
  const map = { d: () => setMode('draw'), h: () => setMode('hole'), f: () => setMode('fit'), p: proposeAll, a: acceptProposal,
    '+': newPlane, g: propagate, y: () => setReview('accepted'), n: () => setReview('rejected'), x: fix, '0': fitView,
    ArrowLeft: () => S.index > 0 && selectFrame(S.index - 1), ArrowRight: () => S.index + 1 < S.frames.length && selectFrame(S.index + 1) };
  const fn = map[k] || map[k.toLowerCase?.()];
  if (fn) { e.preventDefault(); fn(); }
});

// ---- buttons ----------------------------------------------------------------------------------

$('btn-save').onclick = save;
$('btn-undo').onclick = undo;
$('btn-redo').onclick = redo;
$('btn-mode-draw').onclick = () => setMode('draw');
$('btn-mode-hole').onclick = () => setMode('hole');
$('btn-mode-fit').onclick = () => setMode('fit');
$('btn-propose').onclick = proposeAll;
$('btn-accept-proposal').onclick = acceptProposal;
$('btn-discard-proposal').onclick = () => { S.proposal = null; refreshSide(); draw(); };
$('btn-propagate').onclick = propagate;
$('btn-accept').onclick = () => setReview('accepted');
$('btn-reject').onclick = () => setReview('rejected');
$('btn-fix').onclick = fix;
$('btn-fitview').onclick = fitView;
$('btn-help').onclick = () => { $('help').hidden = !$('help').hidden; };
$('btn-new-plane').onclick = newPlane;
$('ov-prop').onchange = draw;
$('ov-depth').onchange = loadMapOverlays;
$('ov-normals').onchange = loadMapOverlays;
window.addEventListener('resize', resize);
window.addEventListener('beforeunload', (e) => { if (S.dirty) { e.preventDefault(); e.returnValue = ''; } });

(async function start() {
  const info = await api('GET', '/api/project');
  S.info = info.data;
  $('title').textContent = `planeforge · ${S.info?.project || ''}`;
  await loadFrames();
  resize();
  const want = new URLSearchParams(location.search).get('frame');
  const i = want ? S.frames.findIndex((f) => f.stem === want) : 0;
  if (S.frames.length) await selectFrame(Math.max(0, i));
  refreshSide();
  S.ready = true;
})();
