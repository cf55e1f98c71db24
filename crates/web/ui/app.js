// planeforge labelling and review UI: plain JavaScript over the JSON API (see API.md).
'use strict';

const COLOURS = [[230,25,75],[60,180,75],[255,225,25],[0,130,200],[245,130,48],[145,30,180],[70,240,240],[240,50,230],[210,245,60],[250,190,212]];
const CLASSES = ['road', 'sidewalk', 'kerb', 'facade', 'window', 'door', 'ramp', 'roof', 'wall', 'ground', 'other'];
// The depth colour map's stops, near to far (the server's render::DEPTH_STOPS).
const DEPTH_STOPS = [[215,40,40],[245,140,40],[240,225,60],[80,200,90],[50,190,210],[50,100,220],[70,40,140]];
const CLOSE_PX = 9;        // screen distance that snaps to the first vertex / grabs a vertex
const HANDLE_CAP = 400;    // at most this many vertex handles are drawn at once
const HANDLE_GAP_PX = 6;   // handles are drawn only where vertices are at least this far apart on screen
const REVIEW_STATES = ['needs_review', 'propagated'];
const $ = (id) => document.getElementById(id);
const colour = (id, a = 1) => { const c = COLOURS[Math.abs(id) % COLOURS.length]; return `rgba(${c[0]},${c[1]},${c[2]},${a})`; };

const S = {
  info: null, frames: [], index: 0,
  doc: null, etag: null, dirty: false,
  planes: new Map(),          // plane_id -> { visible, cls }
  current: 1,                 // current plane id
  mode: 'draw', drawing: null,
  // An open proposal: { kind: 'fit' | 'propose', items: [{ answer, cls, target }], index, prompt }.
  proposal: null,
  undo: [], redo: [],
  view: { scale: 1, ox: 0, oy: 0, auto: true },
  img: null, overlays: { prop: null, propOutline: null, depth: null, normals: null },
  depthRange: null, depthValues: null,
  fits: new Map(), quality: null,
  seq: [],                    // planes labelled anywhere in the sequence: [{ plane_id, class, frames, plane_world }]
  drag: null, pan: null, hover: null, selected: null, mouse: null,
  brush: 12, stroke: null,
  busy: 0,
};
window.pf = S;   // for scripts and tests

const canvas = $('canvas');
const ctx = canvas.getContext('2d');

function status(msg) { $('status').textContent = msg; $('status').title = msg; }

// The server refuses changes without its token (served in the page) and a JSON content type.
const TOKEN = document.querySelector('meta[name="planeforge-token"]')?.content || '';

// The one way to the server. `as`: 'json' (default: parsed when the answer is JSON), 'blob' or
// 'arrayBuffer'.
async function api(method, url, body, headers = {}, as = 'json') {
  const opts = { method, headers: { ...headers } };
  if (method !== 'GET') { opts.headers['X-Planeforge-Token'] = TOKEN; opts.headers['Content-Type'] = 'application/json'; }
  if (body !== undefined) { opts.body = typeof body === 'string' ? body : JSON.stringify(body); }
  S.busy++;
  try {
    const r = await fetch(url, opts);
    const ct = r.headers.get('content-type') || '';
    let data = null;
    if (as === 'json' || ct.includes('json')) data = ct.includes('json') ? await r.json() : null;
    else if (r.ok) data = as === 'blob' ? await r.blob() : await r.arrayBuffer();
    return { ok: r.ok, status: r.status, data, etag: r.headers.get('etag'), headers: r.headers };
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
const stemUrl = (suffix, f = frame()) => `/api/frames/${encodeURIComponent(f.stem)}/${suffix}`;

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
// The frame's planes as the server's proposal and brush routes take them.
function planeRegions(id) {
  const mine = shapes().filter((s) => planeOf(s) === id);
  return { plane_id: id, class: classOf(id), regions: mine.filter((s) => !isHole(s)).map((s) => s.points), holes: mine.filter(isHole).map((s) => s.points) };
}

function snapshot() { return JSON.stringify(shapes()); }
function setDirty(v) {
  S.dirty = v;
  $('frame-name').classList.toggle('dirty', v);
  $('btn-save').classList.toggle('dirty', v);
  document.title = `${v ? '• ' : ''}planeforge label${frame() ? ' · ' + frame().name : ''}`;
}
function edit(fn) {
  S.undo.push(snapshot());
  if (S.undo.length > 200) S.undo.shift();
  S.redo = [];
  fn();
  setDirty(true);
  refreshSide();
  draw();
}
function undo() {
  if (S.asking) closePicker();
  if (S.drawing && S.drawing.points.length) { S.drawing.points.pop(); if (!S.drawing.points.length) S.drawing = null; draw(); return; }
  if (!S.undo.length) return;
  S.redo.push(snapshot());
  S.doc.shapes = JSON.parse(S.undo.pop());
  setDirty(true); refreshSide(); draw();
}
function redo() {
  if (!S.redo.length) return;
  S.undo.push(snapshot());
  S.doc.shapes = JSON.parse(S.redo.pop());
  setDirty(true); refreshSide(); draw();
}

function newShape(points, planeId, hole, cls) {
  return { label: cls, points, group_id: planeId, description: '', shape_type: 'polygon', flags: {}, mask: null,
    plane_id: planeId, role: hole ? 'hole' : 'region' };
}
const round2 = (v) => Math.round(v * 100) / 100;
const roundPts = (pts) => pts.map((p) => [round2(p[0]), round2(p[1])]);

function closePolygon() {
  const d = S.drawing;
  if (!d || d.points.length < 3) return;
  const pts = roundPts(d.points);
  const id = S.current;
  const fresh = !shapes().some((s) => planeOf(s) === id);
  const cls = classOf(id);
  edit(() => S.doc.shapes.push(newShape(pts, id, d.hole, cls)));
  S.drawing = null;
  status(`${d.hole ? 'hole' : 'polygon'} with ${pts.length} vertices added to plane ${id}`);
  draw();
  if (fresh && cls === UNASSIGNED && !d.hole) askClass(id, [pts]);
}

// ---- class picker: asked when a plane gets its first polygon ----------------------------------

function setClass(id, cls) {
  S.planes.set(id, { ...(S.planes.get(id) || {}), cls });
  for (const s of shapes()) if (planeOf(s) === id) s.label = cls;
  setDirty(true);
}

// The plane's shapes become those of plane `to` of the sequence (same surface, other key frame).
function joinPlane(id, to, cls) {
  for (const s of shapes()) if (planeOf(s) === id) { s.plane_id = to; s.group_id = to; s.label = cls; }
  S.planes.delete(id);
  S.current = to;
  setDirty(true);
}

// Two world planes are the same surface when their normals agree within 8° and their offsets
// within 0.5 m + 5 %.
function samePlane(a, b) {
  if (!a || !b) return false;
  let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const sign = dot < 0 ? -1 : 1;
  dot = Math.min(1, Math.abs(dot));
  const angle = (Math.acos(dot) * 180) / Math.PI;
  return angle <= 8 && Math.abs(a[3] - sign * b[3]) <= 0.5 + 0.05 * Math.abs(a[3]);
}

// Offers the classes for a new plane (the one its normal suggests marked; 1–9 pick) and the
// planes other key frames label, for when this polygon is one of those surfaces seen again; the
// highlighted choice (Enter) is such a plane when its class and plane agree, else the suggested
// class. Without a fit at hand the polygon is fitted meanwhile. The picker sits beside the
// plane, not on it.
async function askClass(id, polys, planeCam, planeWorld) {
  const box = $('class-picker');
  S.asking = { id, suggested: null, chosen: 0 };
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
  const hint = document.createElement('div');
  hint.className = 'hint';
  hint.textContent = '↑ ↓ choose · Enter take · Esc leave unassigned';
  box.appendChild(hint);
  box.hidden = false;
  placePicker(box, polys);
  if (!planeCam) {
    const fit = await api('POST', stemUrl('fit'), { regions: polys });
    if (fit.ok) { planeCam = fit.data.plane_cam; planeWorld = fit.data.plane_world; }
  }
  if (!S.asking || S.asking.id !== id) return;
  const buttons = pickerButtons();
  let chosen = -1;
  if (planeCam) {
    const c = guessClass(planeCam);
    S.asking.suggested = c;
    for (const b of buttons) b.classList.toggle('suggested', b.dataset.class === c);
    // Planes of the suggested class first among the sequence's.
    const list = box.querySelector('.seq');
    if (list) for (const b of [...list.children].filter((x) => x.dataset.cls === c).reverse()) list.prepend(b);
    const match = others.find((p) => p.class === c && samePlane(planeWorld, p.plane_world));
    const all = pickerButtons();
    chosen = match ? all.findIndex((b) => b.dataset.plane === String(match.plane_id)) : all.findIndex((b) => b.dataset.class === c);
  }
  choosePicker(chosen);
}

function pickerButtons() { return [...$('class-picker').querySelectorAll('button')]; }
function choosePicker(k) {
  const all = pickerButtons();
  if (!S.asking) return;
  S.asking.chosen = all.length ? (k + all.length) % all.length : -1;
  all.forEach((b, i) => b.classList.toggle('chosen', i === S.asking.chosen && k >= 0));
  if (k < 0) S.asking.chosen = -1;
  const b = all[S.asking.chosen];
  if (b) b.scrollIntoView({ block: 'nearest' });
}

// Beside the polygons' screen box: right, left, below or above, whichever fits; else the stage's
// corner farthest from them.
function placePicker(box, polys) {
  const r = canvas.getBoundingClientRect();
  const pts = polys.flat().map((p) => toScreen(p[0], p[1]));
  const xs = pts.map((p) => r.left + p[0]), ys = pts.map((p) => r.top + p[1]);
  const bb = { l: Math.min(...xs), r: Math.max(...xs), t: Math.min(...ys), b: Math.max(...ys) };
  const bw = box.offsetWidth, bh = box.offsetHeight, m = 8;
  const fitsAt = (x, y) => x >= r.left && y >= r.top && x + bw <= r.right && y + bh <= r.bottom;
  const cy = Math.min(Math.max(r.top, (bb.t + bb.b) / 2 - bh / 2), r.bottom - bh);
  const cx = Math.min(Math.max(r.left, (bb.l + bb.r) / 2 - bw / 2), r.right - bw);
  const options = [[bb.r + m, cy], [bb.l - m - bw, cy], [cx, bb.b + m], [cx, bb.t - m - bh]];
  let at = options.find(([x, y]) => fitsAt(x, y));
  if (!at) {
    const corners = [[r.left + m, r.top + m], [r.right - bw - m, r.top + m], [r.left + m, r.bottom - bh - m], [r.right - bw - m, r.bottom - bh - m]];
    const mid = [(bb.l + bb.r) / 2, (bb.t + bb.b) / 2];
    at = corners.sort((a, b) => Math.hypot(b[0] + bw / 2 - mid[0], b[1] + bh / 2 - mid[1]) - Math.hypot(a[0] + bw / 2 - mid[0], a[1] + bh / 2 - mid[1]))[0];
  }
  box.style.left = `${Math.max(0, Math.min(at[0], window.innerWidth - bw - 4))}px`;
  box.style.top = `${Math.max(0, Math.min(at[1], window.innerHeight - bh - 4))}px`;
}

function closePicker() { S.asking = null; $('class-picker').hidden = true; }

function pickClass(cls) {
  if (!S.asking) return;
  const { id } = S.asking;
  closePicker();
  if (cls) setClass(id, cls);
  refreshSide(); draw();
  status(cls ? `plane ${id}: ${cls}` : `plane ${id} left unassigned: pick its class in the plane list (or 1–9) before saving`);
}

function pickPlane(to, cls) {
  if (!S.asking) return;
  const { id } = S.asking;
  closePicker();
  joinPlane(id, to, cls);
  refreshSide(); draw();
  status(`the polygon is plane ${to} (${cls}), as labelled in other key frames`);
}

function pickChosen() {
  const b = pickerButtons()[S.asking.chosen];
  if (!b) { pickClass(null); return; }
  if (b.dataset.plane !== undefined) pickPlane(Number(b.dataset.plane), b.dataset.cls);
  else pickClass(b.dataset.class);
}

// ---- view -------------------------------------------------------------------------------------

// Keeps the image fitted when the window changes, unless the person zoomed or panned.
function resize() {
  const r = canvas.parentElement.getBoundingClientRect();
  const before = { w: canvas.width / devicePixelRatio, h: canvas.height / devicePixelRatio };
  canvas.width = Math.max(1, Math.floor(r.width * devicePixelRatio));
  canvas.height = Math.max(1, Math.floor(r.height * devicePixelRatio));
  if (S.view.auto) fitView();
  else {
    // Keep the point at the old centre in the centre.
    S.view.ox += (r.width - before.w) / 2; S.view.oy += (r.height - before.h) / 2;
    draw();
  }
  layoutToolbar();
}
function fitView() {
  if (!frame()) return;
  const w = canvas.width / devicePixelRatio, h = canvas.height / devicePixelRatio;
  const s = Math.min(w / frame().width, h / frame().height) * 0.98;
  S.view = { scale: s, ox: (w - frame().width * s) / 2, oy: (h - frame().height * s) / 2, auto: true };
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
const opacity = () => Number($('ov-opacity').value) / 100;
const outlineOnly = () => $('ov-outline').checked;

// Vertex handles of `list` (shapes) where they are at least HANDLE_GAP_PX apart on screen, at most
// HANDLE_CAP of them; the rest are reachable by zooming in.
function drawHandles(list) {
  let n = 0;
  S.handlesDrawn = 0;
  const w = canvas.width / devicePixelRatio, h = canvas.height / devicePixelRatio;
  ctx.lineWidth = 1;
  for (const s of list) {
    let last = null;
    for (const p of s.points) {
      const [x, y] = toScreen(p[0], p[1]);
      if (x < -4 || y < -4 || x > w + 4 || y > h + 4) continue;
      if (last && Math.hypot(x - last[0], y - last[1]) < HANDLE_GAP_PX) continue;
      if (++n > HANDLE_CAP) return;
      S.handlesDrawn = n;
      last = [x, y];
      ctx.fillStyle = '#fff'; ctx.strokeStyle = '#000';
      ctx.fillRect(x - 2, y - 2, 4, 4); ctx.strokeRect(x - 2.5, y - 2.5, 5, 5);
    }
  }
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
  const a = opacity();
  ctx.globalAlpha = a;
  if (S.overlays.depth && $('ov-depth').checked && !$('ov-depth').disabled) ctx.drawImage(S.overlays.depth, x0, y0, w, h);
  if (S.overlays.normals && $('ov-normals').checked && !$('ov-normals').disabled) ctx.drawImage(S.overlays.normals, x0, y0, w, h);
  const prop = outlineOnly() ? S.overlays.propOutline : S.overlays.prop;
  if (prop && $('ov-prop').checked) { ctx.globalAlpha = outlineOnly() ? 1 : a; ctx.drawImage(prop, x0, y0, w, h); }
  ctx.globalAlpha = 1;
  // Regions filled per plane with holes cut out (even-odd per plane, as the rasteriser does).
  const handles = [];
  for (const id of planeIds()) {
    if (!visible(id)) continue;
    const mine = shapes().filter((s) => planeOf(s) === id);
    if (!outlineOnly()) {
      ctx.beginPath();
      for (const s of mine) {
        s.points.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
        ctx.closePath();
      }
      ctx.fillStyle = colour(id, (id === S.current ? 0.7 : 0.45) * a);
      ctx.fill('evenodd');
    }
    for (const s of mine) {
      tracePath(s.points);
      ctx.setLineDash(isHole(s) ? [5, 4] : []);
      ctx.lineWidth = s === S.selected ? 3 : (outlineOnly() ? 2 : 1.5);
      ctx.strokeStyle = colour(id, 1);
      ctx.stroke();
      ctx.setLineDash([]);
      if (id === S.current || s === S.selected) handles.push(s);
    }
  }
  if (S.mode !== 'brush' && S.mode !== 'erase') drawHandles(handles);
  drawProposal();
  if (S.drawing) {
    const pts = S.drawing.points;
    ctx.beginPath();
    pts.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    if (S.mouse) ctx.lineTo(S.mouse[0], S.mouse[1]);
    ctx.setLineDash(S.drawing.hole ? [5, 4] : []);
    ctx.strokeStyle = S.drawing.hole ? '#ff0' : colour(S.current); ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
    pts.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); ctx.fillStyle = i === 0 ? '#ff0' : '#fff'; ctx.fillRect(x - 3, y - 3, 6, 6); });
  }
  if (S.stroke) {
    ctx.strokeStyle = S.stroke.erase ? 'rgba(0,0,0,0.55)' : colour(S.current, 0.6);
    ctx.lineWidth = 2 * S.brush * S.view.scale; ctx.lineCap = 'round'; ctx.lineJoin = 'round';
    ctx.beginPath();
    S.stroke.points.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    if (S.stroke.points.length === 1) { const [x, y] = toScreen(...S.stroke.points[0]); ctx.lineTo(x + 0.01, y); }
    ctx.stroke(); ctx.lineCap = 'butt'; ctx.lineJoin = 'miter';
  }
  if ((S.mode === 'brush' || S.mode === 'erase') && S.mouse) {
    ctx.strokeStyle = S.mode === 'erase' ? '#f66' : '#fff'; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.arc(S.mouse[0], S.mouse[1], S.brush * S.view.scale, 0, 2 * Math.PI); ctx.stroke();
  }
  if (S.hover) { const p = S.hover.shape.points[S.hover.vertex]; const [x, y] = toScreen(p[0], p[1]); ctx.strokeStyle = '#ff0'; ctx.lineWidth = 2; ctx.strokeRect(x - 5, y - 5, 10, 10); }
}

function drawProposal() {
  const P = S.proposal;
  if (!P) return;
  P.items.forEach((item, k) => {
    const cur = k === P.index;
    const all = [...item.answer.polygons.map((p) => [p, false]), ...(item.answer.holes || []).map((p) => [p, true])];
    ctx.beginPath();
    for (const [poly] of all) poly.forEach((p, i) => { const [x, y] = toScreen(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.fillStyle = cur ? 'rgba(255,255,255,0.28)' : 'rgba(255,255,255,0.08)';
    ctx.fill('evenodd');
    for (const [poly, hole] of all) {
      tracePath(poly);
      ctx.setLineDash(hole ? [3, 3] : [6, 4]); ctx.lineWidth = cur ? 2.5 : 1; ctx.strokeStyle = cur ? '#fff' : 'rgba(255,255,255,0.5)'; ctx.stroke(); ctx.setLineDash([]);
    }
  });
  const pr = P.prompt;
  if (pr) {
    const mark = (p, c, plus) => {
      const [x, y] = toScreen(p[0], p[1]);
      ctx.fillStyle = c; ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI); ctx.fill();
      ctx.strokeStyle = '#000'; ctx.lineWidth = 1.5; ctx.stroke();
      ctx.strokeStyle = '#fff'; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(x - 4, y); ctx.lineTo(x + 4, y);
      if (plus) { ctx.moveTo(x, y - 4); ctx.lineTo(x, y + 4); }
      ctx.stroke();
    };
    const [sx, sy] = toScreen(pr.seed[0], pr.seed[1]);
    ctx.strokeStyle = '#ff0'; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(sx - 7, sy); ctx.lineTo(sx + 7, sy); ctx.moveTo(sx, sy - 7); ctx.lineTo(sx, sy + 7); ctx.stroke();
    pr.clicks.forEach((c) => mark(c.at, c.positive ? '#2a2' : '#c22', c.positive));
  }
}

// ---- side panel, strip ------------------------------------------------------------------------

function fmtFit(fit) { return fit ? `inliers ${(fit.inlier_ratio * 100).toFixed(1)} % · RMS ${(fit.rms_m * 100).toFixed(1)} cm` : ''; }
// After a control of the side panel or the footer is used, the keys belong to the canvas again.
function backToCanvas() { if (document.activeElement && document.activeElement !== canvas) document.activeElement.blur(); canvas.focus({ preventScroll: true }); }

function refreshSide() {
  const ul = $('plane-list');
  ul.textContent = '';
  const ids = planeIds();
  $('plane-count').textContent = ids.length ? `(${ids.length})` : '';
  for (const id of ids) {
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
    sel.onchange = () => { S.current = id; S.planes.set(id, { ...(S.planes.get(id) || {}), cls: sel.value }); edit(() => shapes().forEach((s) => { if (planeOf(s) === id) s.label = sel.value; })); backToCanvas(); };
    li.appendChild(sel);
    const mine = shapes().filter((s) => planeOf(s) === id);
    const info = document.createElement('span'); info.className = 'fit';
    const fit = S.fits.get(id);
    const holes = mine.filter(isHole).length;
    info.textContent = `${mine.length - holes} poly${holes ? ` · ${holes} hole${holes > 1 ? 's' : ''}` : ''} ${fit ? (fit.error ? '· ' + fit.error : '· ' + fmtFit(fit.fit)) : ''}`;
    li.appendChild(info);
    li.onclick = () => { S.current = id; refreshSide(); draw(); backToCanvas(); };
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
    `flagged for review: ${q.quality.review ? 'yes — ' + (q.quality.review_reasons || []).join('; ') : 'no'}`,
    ...q.labels.map((l) => `plane ${l.plane_id} ${l.class || ''}: ${l.pixels} px, inliers ${(l.inlier_ratio * 100).toFixed(0)} %`),
  ].join('\n') : (f && f.key ? 'key frame' : (f ? 'not propagated yet' : '–'));
  for (const [m, b] of [['draw', 'btn-mode-draw'], ['hole', 'btn-mode-hole'], ['fit', 'btn-mode-fit'], ['brush', 'btn-mode-brush'], ['erase', 'btn-mode-erase']]) $(b).classList.toggle('active', S.mode === m);
  refreshProposal();
  refreshButtons();
}

// Actions that do not apply to this frame are disabled, with the reason in their tooltip.
function refreshButtons() {
  const f = frame();
  const propagated = !!(f && f.propagated);
  const why = (b, off, reason) => { const el = $(b); el.disabled = off; el.dataset.why = off ? reason : ''; };
  why('btn-undo', !S.undo.length && !(S.drawing && S.drawing.points.length), 'nothing to undo');
  why('btn-redo', !S.redo.length, 'nothing to redo');
  why('btn-propagate', !(f && (f.key || shapes().length)), 'label this frame first: only key frames propagate');
  for (const b of ['btn-accept', 'btn-reject', 'btn-fix']) why(b, !propagated, 'this frame has not been propagated');
  why('btn-next-review', !S.frames.some((g, i) => i !== S.index && REVIEW_STATES.includes(g.state)), 'no other frame needs review');
  why('btn-propose', !(S.info && S.info.maps && S.info.maps.depth), 'the project has no depth maps');
  why('btn-mode-fit', !(S.info && S.info.maps && S.info.maps.depth), 'the project has no depth maps');
}

function refreshProposal() {
  const P = S.proposal;
  const box = $('proposal-box');
  box.hidden = !(P && P.kind === 'propose' && P.items.length);
  if (box.hidden) return;
  const item = P.items[P.index];
  const a = item.answer;
  $('proposal-pos').textContent = `${P.index + 1} of ${P.items.length}`;
  const target = item.target !== null && item.target !== undefined ? `joins plane #${item.target} (${classOf(item.target)})` : 'a new plane';
  $('proposal-info').textContent = `${a.pixels.toLocaleString()} px · ${fmtFit(a)} · ${target}`;
  const sel = $('proposal-class');
  sel.textContent = '';
  CLASSES.forEach((c, k) => { const o = document.createElement('option'); o.value = c; o.textContent = k < 9 ? `${k + 1} ${c}` : c; if (c === item.cls) o.selected = true; sel.appendChild(o); });
}

const GLYPH = { key: 'K', propagated: '·', needs_review: '!', accepted: '✓', rejected: '✗', unlabelled: '' };

function refreshStrip() {
  const strip = $('strip');
  strip.textContent = '';
  S.frames.forEach((f, i) => {
    const c = document.createElement('div');
    c.className = `cell state-${f.state}` + (i === S.index ? ' current' : '') + (f.suggested_key && !f.key ? ' suggested' : '');
    c.dataset.stem = f.stem; c.dataset.state = f.state; c.dataset.index = i;
    c.title = `${f.name}: ${f.state.replace('_', ' ')}${f.suggested_key && !f.key ? ' (suggested key frame)' : ''}`;
    const t = document.createElement('span'); t.textContent = f.stem.slice(-4); c.appendChild(t);
    const g = document.createElement('span'); g.className = 'glyph'; g.textContent = GLYPH[f.state] || ''; c.appendChild(g);
    c.onclick = () => { hideThumb(); selectFrame(i); };
    c.onmouseenter = () => showThumb(i, c.getBoundingClientRect());
    c.onmouseleave = hideThumb;
    strip.appendChild(c);
  });
  const cur = strip.children[S.index];
  if (cur) cur.scrollIntoView({ block: 'nearest', inline: 'nearest' });
  const sc = $('scrubber');
  sc.max = Math.max(0, S.frames.length - 1); sc.value = S.index;
  refreshButtons();
}

function showThumb(i, rect) {
  const f = S.frames[i];
  if (!f) return;
  const pop = $('thumb-pop');
  $('thumb-img').src = stemUrl('thumb.jpg', f);
  $('thumb-name').textContent = `${f.name} · ${f.state.replace('_', ' ')}`;
  pop.hidden = false;
  // Anchored by its bottom edge above the cell: it grows upwards when the image arrives.
  const w = pop.offsetWidth || 164;
  pop.style.left = `${Math.max(2, Math.min(rect.left + rect.width / 2 - w / 2, window.innerWidth - w - 2))}px`;
  pop.style.bottom = `${Math.max(2, window.innerHeight - rect.top + 6)}px`;
}
function hideThumb() { $('thumb-pop').hidden = true; }

async function loadFrames() {
  const [r, planes] = await Promise.all([api('GET', '/api/frames'), api('GET', '/api/planes')]);
  if (r.ok) {
    S.frames = r.data;
    refreshStrip();
    showFrameName();
  }
  if (planes.ok) S.seq = planes.data;
}
function showFrameName() {
  const f = frame();
  if (!f) return;
  $('frame-name').textContent = `${f.name} (${f.state.replace('_', ' ')})`;
  $('frame-name').title = `${f.name}: ${f.state.replace('_', ' ')} (● = unsaved changes)`;
}

// ---- frames -----------------------------------------------------------------------------------

async function loadLabels() {
  const r = await api('GET', stemUrl('labels'));
  if (!r.ok) { status(`labels: ${r.data?.error || r.status}`); return; }
  closePicker();
  S.doc = r.data; S.etag = r.etag; S.undo = []; S.redo = []; S.drawing = null; S.proposal = null; S.selected = null; S.stroke = null;
  setDirty(false);
  S.planes = new Map(); S.fits = new Map();
  const ids = planeIds();
  S.current = ids.length ? ids[0] : nextPlaneId();
}

// The saved planes' fit statistics (the server keeps them by the label file's version).
async function loadFits() {
  const f = frame();
  if (!f || !f.key) return;
  const r = await api('GET', stemUrl('fits'));
  if (r.ok && frame() === f) { S.fits = new Map(r.data.fits.map((x) => [x.plane_id, x])); refreshSide(); }
}

async function selectFrame(i) {
  if (S.dirty && !confirm('Discard unsaved changes?')) return;
  S.index = i;
  const f = frame();
  showFrameName();
  const [img, prop, q] = await Promise.all([
    loadImage(stemUrl('image')),
    f.propagated ? loadImage(stemUrl('overlay.png') + `?t=${Date.now()}`) : Promise.resolve(null),
    f.propagated ? api('GET', stemUrl('quality')) : Promise.resolve(null),
    loadLabels(),
  ]);
  S.img = img; S.overlays = { prop, propOutline: prop ? outlineImage(prop) : null, depth: null, normals: null };
  S.depthRange = null; S.depthValues = null;
  S.quality = q && q.ok ? q.data : null;
  setDirty(false);
  refreshOverlays();
  await loadMapOverlays();
  refreshStrip(); refreshSide();
  if (S.view.auto || !S.view.fitted) { fitView(); S.view.fitted = true; } else draw();
  status(`${f.name}: ${f.state.replace('_', ' ')}`);
  loadFits();
}

// The propagated overlay as its planes' boundaries only.
function outlineImage(im) {
  const c = document.createElement('canvas');
  c.width = im.naturalWidth; c.height = im.naturalHeight;
  const g = c.getContext('2d');
  g.drawImage(im, 0, 0);
  const src = g.getImageData(0, 0, c.width, c.height);
  const out = g.createImageData(c.width, c.height);
  const w = c.width, h = c.height, s = src.data, o = out.data;
  const key = (i) => (s[i * 4 + 3] ? (s[i * 4] << 16) | (s[i * 4 + 1] << 8) | s[i * 4 + 2] : -1);
  for (let y = 0; y < h; y++) {
    for (let x = 0; x < w; x++) {
      const i = y * w + x, k = key(i);
      if (k < 0) continue;
      const edge = x === 0 || y === 0 || x === w - 1 || y === h - 1 || key(i - 1) !== k || key(i + 1) !== k || key(i - w) !== k || key(i + w) !== k;
      if (edge) { o[i * 4] = s[i * 4]; o[i * 4 + 1] = s[i * 4 + 1]; o[i * 4 + 2] = s[i * 4 + 2]; o[i * 4 + 3] = 255; }
    }
  }
  g.putImageData(out, 0, 0);
  return c;
}

// Overlays the project or the frame does not have are disabled, with a note why.
function refreshOverlays() {
  const f = frame();
  const maps = (S.info && S.info.maps) || {};
  const set = (id, noteId, off, note) => {
    const el = $(id);
    el.disabled = off;
    el.parentElement.classList.toggle('disabled', off);
    $(noteId).textContent = note;
  };
  set('ov-prop', 'note-prop', !(f && f.propagated), f && f.propagated ? '' : '(not propagated)');
  set('ov-depth', 'note-depth', !maps.depth, maps.depth ? '' : '(no depth maps)');
  set('ov-normals', 'note-normals', !maps.normals, maps.normals === 'estimated' ? '(from depth)' : (maps.normals ? '' : '(no normal maps in this project)'));
  $('opacity-value').textContent = `${$('ov-opacity').value} %`;
  $('depth-legend').hidden = !($('ov-depth').checked && !$('ov-depth').disabled && S.depthRange);
}

async function loadMapOverlays() {
  const f = frame();
  if (!f) return;
  if ($('ov-depth').checked && !$('ov-depth').disabled && !S.overlays.depth) {
    const [png, vals] = await Promise.all([api('GET', stemUrl('depth.png'), undefined, {}, 'blob'), api('GET', stemUrl('depth.f32'), undefined, {}, 'arrayBuffer')]);
    if (frame() !== f) return;
    if (png.ok && png.data) {
      S.overlays.depth = await createImageBitmap(png.data);
      const range = (png.headers.get('x-depth-range') || '').split(' ').map(Number);
      S.depthRange = range.length === 2 && range.every(Number.isFinite) ? range : null;
      showDepthLegend();
    } else status(`depth: ${png.data?.error || png.status}`);
    if (vals.ok && vals.data) S.depthValues = { w: Number(vals.headers.get('x-width')), h: Number(vals.headers.get('x-height')), v: new Float32Array(vals.data) };
  }
  if ($('ov-normals').checked && !$('ov-normals').disabled && !S.overlays.normals) {
    S.overlays.normals = await loadImage(stemUrl('normals.png'));
    if (!S.overlays.normals) status('normals: this frame has no normal map');
  }
  refreshOverlays();
  draw();
}

function showDepthLegend() {
  const stops = DEPTH_STOPS.map((c, k) => `rgb(${c[0]},${c[1]},${c[2]}) ${(k * 100) / (DEPTH_STOPS.length - 1)}%`).join(', ');
  $('depth-bar').style.background = `linear-gradient(to right, ${stops})`;
  const [lo, hi] = S.depthRange || [0, 0];
  $('depth-lo').textContent = `${lo.toFixed(1)} m`;
  $('depth-mid').textContent = `${Math.sqrt(lo * hi).toFixed(1)} m`;
  $('depth-hi').textContent = `${hi.toFixed(0)} m`;
  $('depth-legend').title = 'near to far, log scale (2nd–98th percentile of the frame)';
}

function cursorInfo(x, y) {
  const f = frame();
  if (!f || x < 0 || y < 0 || x >= f.width || y >= f.height) { $('cursor-info').textContent = ''; return; }
  let txt = `x ${x.toFixed(0)} · y ${y.toFixed(0)}`;
  const d = S.depthValues;
  if (d && $('ov-depth').checked) {
    const c = Math.floor((x / f.width) * d.w), r = Math.floor((y / f.height) * d.h);
    const z = d.v[r * d.w + c];
    txt += z > 0 ? ` · depth ${z.toFixed(2)} m` : ' · no depth';
  }
  $('cursor-info').textContent = txt;
}

async function save() {
  if (S.drawing) closePolygon();
  const unnamed = planeIds().filter((id) => classOf(id) === UNASSIGNED && shapes().some((s) => planeOf(s) === id));
  const r = await api('PUT', stemUrl('labels'), S.doc, { 'If-Match': S.etag || '*' });
  if (r.status === 409) {
    status('the labels changed elsewhere since they were loaded: reloaded them (your edit was not saved)');
    setDirty(false);
    await loadLabels(); refreshSide(); draw();
    return false;
  }
  if (!r.ok) { status(`save failed: ${r.data?.error || r.status}`); return false; }
  S.etag = r.etag || r.data.etag; setDirty(false);
  S.fits = new Map((r.data.fits || []).map((f) => [f.plane_id, f]));
  const msg = (r.data.fits || []).map((f) => `#${f.plane_id} ${f.class}: ${f.error ? f.error : fmtFit(f.fit)}`).join(' | ');
  status(`saved ${shapes().length} shape(s)${msg ? ' — ' + msg : ''}${unnamed.length ? ` — plane(s) ${unnamed.map((i) => '#' + i).join(', ')} still have no class` : ''}`);
  await loadFrames();
  refreshSide();
  return true;
}

async function propagate() {
  const f = frame();
  if (!f || !(f.key || shapes().length)) { status('label this frame first: only key frames propagate'); return; }
  if (S.dirty && !(await save())) return;
  status('propagating…');
  const r = await api('POST', stemUrl('propagate'));
  if (!r.ok) { status(`propagate: ${r.data?.error || r.status}`); return; }
  await loadFrames();
  status(`propagated to ${r.data.targets.length} frame(s): ${r.data.frames_written} written, ${r.data.frames_for_review} flagged for review — R goes to the next frame to review`);
}

// The next (dir = 1) or previous frame that needs a look: flagged or propagated and not yet
// accepted or rejected.
function nextReviewIndex(dir = 1) {
  const n = S.frames.length;
  for (let k = 1; k <= n; k++) {
    const i = (S.index + dir * k + n * k) % n;
    if (i !== S.index && REVIEW_STATES.includes(S.frames[i].state)) return i;
  }
  return -1;
}
async function gotoReview(dir = 1) {
  const i = nextReviewIndex(dir);
  if (i < 0) { status('no frame left to review'); return false; }
  await selectFrame(i);
  return true;
}

async function setReview(state) {
  const f = frame();
  if (!f.propagated) { status('only propagated frames are reviewed'); return; }
  if (S.dirty && !confirm('Discard unsaved changes?')) return;
  setDirty(false);
  const r = await api('PUT', stemUrl('review'), { state });
  if (!r.ok) { status(`review: ${r.data?.error || r.status}`); return; }
  await loadFrames();
  const moved = await gotoReview(1);
  status(`${f.name}: ${state}${moved ? ` — now ${frame().name}` : ' — no frame left to review'}`);
}

async function fix() {
  const f = frame();
  if (!f.propagated) { status('nothing propagated to fix on this frame'); return; }
  const r = await api('GET', stemUrl('propagated-labels'));
  if (!r.ok) { status(`fix: ${r.data?.error || r.status}`); return; }
  edit(() => { S.doc.shapes = r.data.shapes; });
  const ids = planeIds(); S.current = ids.length ? ids[0] : 1;
  refreshSide(); draw();
  const nv = r.data.shapes.reduce((a, s) => a + s.points.length, 0);
  status(`propagated planes loaded as ${r.data.shapes.length} polygon(s), ${nv} vertices: edit, save (the frame becomes a key frame), then propagate`);
}

// ---- assisted labelling -----------------------------------------------------------------------

// A click-to-fit proposal from `prompt` ({ seed, clicks: [{ at, positive }] }, image pixels).
async function fitPrompt(prompt) {
  status('fitting…');
  const t0 = performance.now();
  const body = { seed: prompt.seed, positive: prompt.clicks.filter((c) => c.positive).map((c) => c.at), negative: prompt.clicks.filter((c) => !c.positive).map((c) => c.at) };
  const r = await api('POST', stemUrl('fit'), body);
  if (!r.ok) {
    status(`no plane here: ${r.data?.error || r.status}`);
    if (prompt.clicks.length) { prompt.clicks.pop(); draw(); }
    return;
  }
  S.proposal = { kind: 'fit', items: [{ answer: r.data, cls: r.data.suggested_class, target: null }], index: 0, prompt };
  S.lastFit = r.data;
  const off = (r.data.clicks || []).filter((c) => c.positive && c.off_plane).length;
  const nv = r.data.polygons.reduce((a, p) => a + p.length, 0);
  status(`proposed plane (${(performance.now() - t0).toFixed(0)} ms, ${r.data.polygons.length} polygon(s), ${nv} vertices): ${fmtFit(r.data)} · n = [${r.data.plane_world.slice(0, 3).map((v) => v.toFixed(3)).join(', ')}]${off ? ` · ${off} click(s) off this plane ignored` : ''} — Shift+click adds, Ctrl+click takes away, A keeps, Esc discards`);
  refreshSide(); draw();
}

function fitAt(x, y, e) {
  const P = S.proposal;
  if (P && P.kind === 'fit' && (e.shiftKey || e.ctrlKey || e.metaKey)) {
    P.prompt.clicks.push({ at: [round2(x), round2(y)], positive: e.shiftKey });
    draw();
    fitPrompt(P.prompt);
    return;
  }
  fitPrompt({ seed: [round2(x), round2(y)], clicks: [] });
}

async function proposeAll() {
  if (!(S.info && S.info.maps && S.info.maps.depth)) { status('the project has no depth maps'); return; }
  status('proposing planes…');
  const t0 = performance.now();
  const labelled = planeIds().map(planeRegions).filter((p) => p.regions.length);
  const r = await api('POST', stemUrl('propose'), { max_planes: 8, planes: labelled });
  if (!r.ok) { status(`propose: ${r.data?.error || r.status}`); return; }
  const items = r.data.planes.map((a) => {
    const target = a.merge_into ?? null;
    return { answer: a, target, cls: target !== null ? classOf(target) : a.suggested_class };
  });
  if (!items.length) { S.proposal = null; status('no further plane found where nothing is labelled'); refreshSide(); draw(); return; }
  S.proposal = { kind: 'propose', items, index: 0 };
  const joins = items.filter((i) => i.target !== null).length;
  status(`${items.length} proposal(s) in ${(performance.now() - t0).toFixed(0)} ms where nothing is labelled${joins ? ` (${joins} continue labelled planes)` : ''} — A keeps, Delete drops, 1–9 class, Tab next, Shift+A keeps the rest, Esc drops the rest`);
  refreshSide(); draw();
}

// Adds an item's polygons to its plane: the labelled plane it continues, or a new one.
function applyItem(item) {
  const id = item.target !== null ? item.target : nextPlaneId();
  const cls = item.cls;
  for (const poly of item.answer.polygons) S.doc.shapes.push(newShape(roundPts(poly), id, false, cls));
  for (const poly of item.answer.holes || []) S.doc.shapes.push(newShape(roundPts(poly), id, true, cls));
  if (item.target !== null) for (const s of shapes()) if (planeOf(s) === id) s.label = cls;
  S.planes.set(id, { ...(S.planes.get(id) || {}), cls });
  return id;
}

function keepProposal() {
  const P = S.proposal;
  if (!P) return;
  if (P.kind === 'fit') {
    const a = P.items[0].answer;
    const id = nextPlaneId();
    edit(() => {
      for (const poly of a.polygons) S.doc.shapes.push(newShape(roundPts(poly), id, false, UNASSIGNED));
      for (const poly of a.holes || []) S.doc.shapes.push(newShape(roundPts(poly), id, true, UNASSIGNED));
      S.current = id;
    });
    S.proposal = null;
    refreshSide(); draw();
    status(`plane ${id} added (${a.polygons.length} polygon(s)): what is it?`);
    if (a.polygons.length) askClass(id, a.polygons, a.plane_cam, a.plane_world);
    return;
  }
  const item = P.items[P.index];
  let id;
  edit(() => { id = applyItem(item); S.current = id; });
  P.items.splice(P.index, 1);
  afterStep(`kept: ${item.target !== null ? `joined plane #${id}` : `new plane #${id}`} (${item.cls})`);
}

function dropProposal() {
  const P = S.proposal;
  if (!P) return;
  if (P.kind === 'fit') { S.proposal = null; refreshSide(); draw(); status('proposal discarded'); return; }
  P.items.splice(P.index, 1);
  afterStep('dropped');
}

function keepRest() {
  const P = S.proposal;
  if (!P || P.kind !== 'propose') { keepProposal(); return; }
  const n = P.items.length;
  edit(() => { for (const item of P.items) S.current = applyItem(item); });
  P.items = [];
  afterStep(`kept ${n} proposal(s)`);
}

function dropRest() {
  const P = S.proposal;
  if (!P) return;
  const n = P.kind === 'propose' ? P.items.length : 1;
  S.proposal = null;
  refreshSide(); draw();
  status(`dropped ${n} proposal(s)`);
}

function afterStep(what) {
  const P = S.proposal;
  if (!P.items.length) { S.proposal = null; status(`${what} — no proposal left`); }
  else { P.index = Math.min(P.index, P.items.length - 1); status(`${what} — proposal ${P.index + 1} of ${P.items.length}`); }
  refreshSide(); draw();
}

function stepProposal(d) {
  const P = S.proposal;
  if (!P || P.kind !== 'propose') return;
  P.index = (P.index + d + P.items.length) % P.items.length;
  refreshSide(); draw();
}

function setProposalClass(cls) {
  const P = S.proposal;
  if (!P || P.kind !== 'propose') return;
  const item = P.items[P.index];
  item.cls = cls;
  // Another class than the labelled plane's: a plane of its own.
  if (item.target !== null && classOf(item.target) !== cls) item.target = null;
  refreshSide(); draw();
}

// A camera-frame normal pointing up/down (y axis) is ground, otherwise a facade; the person corrects it.
function guessClass(planeCam) { return Math.abs(planeCam[1]) > 0.8 ? 'road' : 'facade'; }

// ---- brush and eraser -------------------------------------------------------------------------

async function finishStroke() {
  const st = S.stroke;
  S.stroke = null;
  if (!st) return;
  const id = S.current;
  const before = planeRegions(id);
  if (st.erase && !before.regions.length) { draw(); status(`plane ${id} has nothing to erase`); return; }
  const r = await api('POST', stemUrl('paint'), { regions: before.regions, holes: before.holes, strokes: [{ points: roundPts(st.points), radius: S.brush, erase: st.erase }] });
  if (!r.ok) { status(`brush: ${r.data?.error || r.status}`); draw(); return; }
  const fresh = !before.regions.length;
  const cls = classOf(id);
  edit(() => {
    S.doc.shapes = S.doc.shapes.filter((s) => planeOf(s) !== id);
    for (const p of r.data.regions) S.doc.shapes.push(newShape(p, id, false, cls));
    for (const p of r.data.holes) S.doc.shapes.push(newShape(p, id, true, cls));
  });
  status(`plane ${id}: ${r.data.pixels.toLocaleString()} px in ${r.data.regions.length} polygon(s)`);
  if (fresh && cls === UNASSIGNED && r.data.regions.length) askClass(id, r.data.regions);
}

function setBrush(k) { S.brush = Math.max(1, Math.min(200, Math.round(S.brush * k))); status(`brush radius ${S.brush} px`); draw(); }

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
  canvas.focus({ preventScroll: true });
  hideHint();
  const [sx, sy] = local(e);
  if (e.button === 1 || e.button === 2 || (e.button === 0 && e.altKey)) { S.pan = { sx, sy, ox: S.view.ox, oy: S.view.oy }; return; }
  if (e.button !== 0) return;
  const [x, y] = toImage(sx, sy);
  if (S.mode === 'fit') { fitAt(x, y, e); return; }
  if (S.mode === 'brush' || S.mode === 'erase') { S.stroke = { points: [[x, y]], erase: S.mode === 'erase' }; draw(); return; }
  if (S.drawing) {
    const first = S.drawing.points[0];
    const [fx, fy] = toScreen(first[0], first[1]);
    if (S.drawing.points.length >= 3 && Math.hypot(fx - sx, fy - sy) < CLOSE_PX) { closePolygon(); return; }
    S.drawing.points.push([x, y]); refreshButtons(); draw(); return;
  }
  const v = vertexAt(sx, sy);
  if (v) { S.drag = { ...v, before: snapshot(), moved: false }; S.selected = v.shape; return; }
  const f = frame();
  if (x < 0 || y < 0 || x > f.width || y > f.height) return;
  S.selected = null;
  S.drawing = { points: [[x, y]], hole: S.mode === 'hole' };
  refreshButtons();
  draw();
});
canvas.addEventListener('mousemove', (e) => {
  const [sx, sy] = local(e);
  S.mouse = [sx, sy];
  const [x, y] = toImage(sx, sy);
  cursorInfo(x, y);
  if (S.pan) { S.view.ox = S.pan.ox + sx - S.pan.sx; S.view.oy = S.pan.oy + sy - S.pan.sy; S.view.auto = false; draw(); return; }
  if (S.stroke) { const last = S.stroke.points[S.stroke.points.length - 1]; if (Math.hypot(x - last[0], y - last[1]) * S.view.scale >= 2) S.stroke.points.push([x, y]); draw(); return; }
  if (S.drag) {
    S.drag.shape.points[S.drag.vertex] = [round2(x), round2(y)];
    S.drag.moved = true; draw(); return;
  }
  S.hover = S.drawing || S.mode === 'brush' || S.mode === 'erase' ? null : vertexAt(sx, sy);
  draw();
});
canvas.addEventListener('mouseleave', () => { S.mouse = null; $('cursor-info').textContent = ''; draw(); });
window.addEventListener('mouseup', () => {
  if (S.drag && S.drag.moved) { S.undo.push(S.drag.before); S.redo = []; setDirty(true); refreshSide(); }
  S.drag = null; S.pan = null;
  if (S.stroke) finishStroke();
});
canvas.addEventListener('dblclick', (e) => {
  if (S.drawing || S.mode !== 'draw' && S.mode !== 'hole') return;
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
  S.view.auto = false;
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

function setMode(m) { S.mode = m; if (S.drawing) S.drawing.hole = m === 'hole'; S.hover = null; refreshSide(); draw(); }
function newPlane() { const id = nextPlaneId(); S.planes.set(id, { visible: true }); S.current = id; refreshSide(); draw(); status(`plane ${id}: draw its polygons (its class is asked for when the first one closes)`); }
function setCurrentClass(cls) {
  const id = S.current;
  if (!shapes().some((s) => planeOf(s) === id)) { S.planes.set(id, { ...(S.planes.get(id) || {}), cls }); refreshSide(); status(`plane ${id}: ${cls}`); return; }
  edit(() => setClass(id, cls));
  status(`plane ${id}: ${cls}`);
}

window.addEventListener('keydown', (e) => {
  const k = e.key, ctrl = e.ctrlKey || e.metaKey;
  // Save works from anywhere, the browser's "save page" never.
  if (ctrl && (k === 's' || k === 'S')) { e.preventDefault(); backToCanvas(); save(); return; }
  const t = e.target;
  // A dropdown keeps its keys; sliders and check boxes keep the keys they move with, the rest
  // are shortcuts (and give the keys back to the canvas).
  if (t.tagName === 'SELECT') { if (k === 'Escape') backToCanvas(); return; }
  if (t.tagName === 'INPUT') {
    const own = t.type === 'checkbox' ? [' '] : ['ArrowLeft', 'ArrowRight', 'ArrowUp', 'ArrowDown', 'Home', 'End', 'PageUp', 'PageDown'];
    if (own.includes(k)) return;
    if (t.type !== 'checkbox' && t.type !== 'range') return;
    backToCanvas();
  }
  if (S.asking && !ctrl) {
    e.preventDefault();
    if (k === 'Enter') pickChosen();
    else if (k === 'Escape') pickClass(null);
    else if (k === 'ArrowDown') choosePicker(S.asking.chosen + 1);
    else if (k === 'ArrowUp') choosePicker(S.asking.chosen - 1);
    else if (/^[1-9]$/.test(k) && CLASSES[Number(k) - 1]) pickClass(CLASSES[Number(k) - 1]);
    return;
  }
  if (ctrl && (k === 'z' || k === 'Z')) { e.preventDefault(); if (e.shiftKey) redo(); else undo(); return; }
  if (ctrl && (k === 'y' || k === 'Y')) { e.preventDefault(); redo(); return; }
  if (ctrl) return;
  if (k === '?') { $('help').hidden = !$('help').hidden; return; }
  const P = S.proposal;
  if (k === 'Escape') {
    e.preventDefault();
    if (!$('help').hidden) $('help').hidden = true;
    else if (S.drawing) S.drawing = null;
    else if (P) dropRest();
    refreshSide(); draw(); return;
  }
  if (P) {
    // Stepping through proposals.
    if (k === 'Enter' || k === 'a' || k === 'A') { e.preventDefault(); if (e.shiftKey) keepRest(); else keepProposal(); return; }
    if (k === 'Delete' || (k === 'Backspace' && P.kind === 'propose')) { e.preventDefault(); dropProposal(); return; }
    if (k === 'Backspace' && P.kind === 'fit') {
      e.preventDefault();
      if (P.prompt.clicks.length) { P.prompt.clicks.pop(); fitPrompt(P.prompt); } else dropProposal();
      return;
    }
    if (k === 'Tab') { e.preventDefault(); stepProposal(e.shiftKey ? -1 : 1); return; }
    if (/^[1-9]$/.test(k) && P.kind === 'propose' && CLASSES[Number(k) - 1]) { e.preventDefault(); setProposalClass(CLASSES[Number(k) - 1]); return; }
  }
  if (k === 'Enter') { closePolygon(); return; }
  if (k === 'Delete' || k === 'Backspace') { e.preventDefault(); deleteUnderCursor(); return; }
  if (/^[1-9]$/.test(k) && CLASSES[Number(k) - 1]) { e.preventDefault(); setCurrentClass(CLASSES[Number(k) - 1]); return; }
  if (k === 'Tab') return;
  const map = { d: () => setMode('draw'), h: () => setMode('hole'), f: () => setMode('fit'), b: () => setMode('brush'), e: () => setMode('erase'),
    '[': () => setBrush(1 / 1.25), ']': () => setBrush(1.25), p: proposeAll, '+': newPlane, g: propagate,
    y: () => setReview('accepted'), n: () => setReview('rejected'), x: fix, r: () => gotoReview(e.shiftKey ? -1 : 1), '0': fitView,
    ArrowLeft: () => S.index > 0 && selectFrame(S.index - 1), ArrowRight: () => S.index + 1 < S.frames.length && selectFrame(S.index + 1) };
  const fn = map[k] || map[k.toLowerCase?.()];
  if (fn) { e.preventDefault(); hideHint(); fn(); }
});

// ---- toolbar: one row; groups that do not fit go into the ⋯ menu --------------------------------

function layoutToolbar() {
  const tools = $('tools'), menu = $('more-menu');
  const groups = [...document.querySelectorAll('#toolbar .group')];
  groups.forEach((g, i) => { if (g.dataset.order === undefined) g.dataset.order = i; });
  const ordered = groups.sort((a, b) => a.dataset.order - b.dataset.order);
  for (const g of ordered) tools.appendChild(g);
  $('toolbar').classList.remove('compact');
  if (tools.scrollWidth > tools.clientWidth) $('toolbar').classList.add('compact');
  while (tools.scrollWidth > tools.clientWidth) {
    const inBar = [...tools.children].filter((g) => g.classList.contains('group'));
    if (inBar.length <= 1) break;
    const lowest = inBar.reduce((a, b) => (Number(b.dataset.prio) < Number(a.dataset.prio) ? b : a));
    const after = [...menu.children].find((g) => Number(g.dataset.order) > Number(lowest.dataset.order));
    menu.insertBefore(lowest, after || null);
  }
  $('btn-more').hidden = !menu.children.length;
  if (!menu.children.length) menu.hidden = true;
}

// ---- first-run hint ---------------------------------------------------------------------------

const HINT_KEY = 'planeforge.hint.dismissed';
function showHint() {
  // Only while the project has no labels yet.
  if (S.frames.some((f) => f.key)) return;
  let dismissed = false;
  try { dismissed = localStorage.getItem(HINT_KEY) === '1'; } catch (_) { /* storage off */ }
  if (dismissed) return;
  $('hint-text').textContent = 'Click corners to draw a plane (click the first to close) · F then click a surface to fit its plane · P proposes planes · ? lists every key';
  $('hint').hidden = false;
}
function hideHint(forever) {
  if ($('hint').hidden) return;
  $('hint').hidden = true;
  if (forever) try { localStorage.setItem(HINT_KEY, '1'); } catch (_) { /* storage off */ }
}

// ---- buttons ----------------------------------------------------------------------------------

$('btn-save').onclick = save;
$('btn-undo').onclick = undo;
$('btn-redo').onclick = redo;
$('btn-mode-draw').onclick = () => setMode('draw');
$('btn-mode-hole').onclick = () => setMode('hole');
$('btn-mode-fit').onclick = () => setMode('fit');
$('btn-mode-brush').onclick = () => setMode('brush');
$('btn-mode-erase').onclick = () => setMode('erase');
$('btn-propose').onclick = proposeAll;
$('btn-keep').onclick = keepProposal;
$('btn-drop').onclick = dropProposal;
$('btn-keep-rest').onclick = keepRest;
$('btn-drop-rest').onclick = dropRest;
$('proposal-class').onchange = () => { setProposalClass($('proposal-class').value); backToCanvas(); };
$('btn-propagate').onclick = propagate;
$('btn-accept').onclick = () => setReview('accepted');
$('btn-reject').onclick = () => setReview('rejected');
$('btn-fix').onclick = fix;
$('btn-next-review').onclick = () => gotoReview(1);
$('btn-fitview').onclick = fitView;
$('btn-help').onclick = () => { $('help').hidden = !$('help').hidden; };
$('btn-more').onclick = (e) => { e.stopPropagation(); $('more-menu').hidden = !$('more-menu').hidden; };
$('btn-new-plane').onclick = (e) => { e.preventDefault(); newPlane(); };
$('hint-close').onclick = () => hideHint(true);
$('ov-prop').onchange = () => { draw(); backToCanvas(); };
$('ov-depth').onchange = async () => { backToCanvas(); await loadMapOverlays(); };
$('ov-normals').onchange = async () => { backToCanvas(); await loadMapOverlays(); };
$('ov-opacity').oninput = () => { refreshOverlays(); draw(); };
$('ov-opacity').onchange = backToCanvas;
$('ov-outline').onchange = () => { draw(); backToCanvas(); };
$('scrubber').oninput = () => { const i = Number($('scrubber').value); const cell = $('strip').children[i]; if (cell) showThumb(i, cell.getBoundingClientRect()); };
$('scrubber').onchange = () => { hideThumb(); const i = Number($('scrubber').value); backToCanvas(); if (i !== S.index) selectFrame(i); };
// Buttons give the keys back to the canvas once clicked (Enter and Space would press them again).
document.addEventListener('click', (e) => {
  if (e.target.closest && e.target.closest('button')) setTimeout(backToCanvas, 0);
  if (!e.target.closest || !e.target.closest('#more-wrap')) $('more-menu').hidden = true;
});
window.addEventListener('resize', resize);
window.addEventListener('beforeunload', (e) => { if (S.dirty) { e.preventDefault(); e.returnValue = ''; } });

(async function start() {
  const info = await api('GET', '/api/project');
  S.info = info.data;
  $('title').textContent = `planeforge · ${S.info?.project || ''}`;
  $('title').title = $('title').textContent;
  await loadFrames();
  resize();
  const want = new URLSearchParams(location.search).get('frame');
  const i = want ? S.frames.findIndex((f) => f.stem === want) : 0;
  if (S.frames.length) await selectFrame(Math.max(0, i));
  refreshSide();
  showHint();
  layoutToolbar();
  canvas.focus({ preventScroll: true });
  S.ready = true;
})();
