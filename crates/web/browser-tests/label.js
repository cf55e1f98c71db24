// Drives the labelling UI in headless Chromium on two synthetic streets: a bare one (no labels, no
// normal maps) for the first screen, the overlays it lacks and the layout at 1024 px; and a
// labelled one for drawing, class picking, click-to-fit with clicks, brush and eraser, saving,
// proposals that respect the labels, propagation, review, fix, thumbnails, depth and two tabs.
// Usage: node label.js URL BARE_URL SHOTS_DIR '{"stem":..,"seed":[x,y],"gt_normal":[..],"review_stem":..,"key_stem":..}'
'use strict';
const { chromium } = require('playwright-core');
const fs = require('fs');
const os = require('os');
const path = require('path');

const [url, bareUrl, shots, specJson] = process.argv.slice(2);
const spec = JSON.parse(specJson);
const exe = process.env.PLANEFORGE_CHROMIUM || '/usr/bin/chromium';

function check(cond, msg) { if (!cond) throw new Error(msg); }

async function main() {
  fs.mkdirSync(shots, { recursive: true });
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'pf-chromium-'));
  const ctx = await chromium.launchPersistentContext(profile, {
    executablePath: exe,
    headless: true,
    viewport: { width: 1280, height: 800 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
  const result = {};
  try {
    const page = ctx.pages()[0] || (await ctx.newPage());
    page.on('dialog', (d) => d.accept());
    const errors = [];
    page.on('pageerror', (e) => errors.push(String(e)));
    const ready = (p = page) => p.waitForFunction(() => window.pf && window.pf.ready === true && window.pf.busy === 0);
    const idle = () => page.waitForFunction(() => window.pf.busy === 0);
    const at = (x, y) => page.evaluate(([x, y]) => window.pf.imageToPage(x, y), [x, y]);
    const click = async (x, y, mod) => {
      const [px, py] = await at(x, y);
      if (mod) await page.keyboard.down(mod);
      await page.mouse.click(px, py);
      if (mod) await page.keyboard.up(mod);
    };
    const nShapes = () => page.evaluate(() => window.pf.doc.shapes.length);
    const current = () => page.evaluate(() => window.pf.frames[window.pf.index].stem);
    const statusIs = (prefix) => page.waitForFunction((p) => document.getElementById('status').textContent.startsWith(p), prefix, { timeout: 60000 });
    const disabled = (id) => page.evaluate((id) => document.getElementById(id).disabled, id);

    // ---- the bare street: first screen, missing overlays, layout ------------------------------
    await page.goto(`${bareUrl}?frame=000001`);
    await ready();
    check(await page.isVisible('#hint'), 'no first-run hint on a project without labels');
    check((await page.textContent('#hint')).includes('?'), 'the hint does not point at the shortcuts');
    check(await disabled('ov-normals'), 'the normals overlay is offered on a project without normal maps');
    check((await page.textContent('#note-normals')).includes('no normal maps'), 'no note on the missing normal maps');
    check(await disabled('ov-prop'), 'the propagated overlay is offered on a frame that was never propagated');
    for (const b of ['btn-propagate', 'btn-accept', 'btn-reject', 'btn-fix']) check(await disabled(b), `${b} is enabled on an unlabelled frame`);
    const legend = await page.$$eval('#legend .chip', (cs) => cs.map((c) => [c.textContent, getComputedStyle(c).backgroundColor]));
    check(legend.length >= 6, `strip legend: ${JSON.stringify(legend)}`);
    const rgb = (s) => (s.match(/\d+/g) || []).slice(0, 3).map(Number);
    const bg = Object.fromEntries(legend.map(([t, c]) => [t, rgb(c)]));
    const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    check(dist(bg.accepted, bg.propagated) > 80 && dist(bg.key, bg.propagated) > 60, `state colours too close: ${JSON.stringify(bg)}`);
    await page.screenshot({ path: path.join(shots, '0-first-screen.png') });
    // 1024 px: one toolbar row, Accept next to Reject; the image refits.
    const scaleBefore = await page.evaluate(() => window.pf.view.scale);
    await page.setViewportSize({ width: 1024, height: 700 });
    await page.waitForTimeout(200);
    const row = await page.$$eval('#toolbar button', (bs) => bs.filter((b) => b.offsetParent).map((b) => [b.id, Math.round(b.getBoundingClientRect().top)]));
    check(new Set(row.map((r) => r[1])).size === 1, `toolbar wraps at 1024 px: ${JSON.stringify(row)}`);
    const ids = row.map((r) => r[0]);
    check(ids.includes('btn-accept') === ids.includes('btn-reject'), 'Accept and Reject split at 1024 px');
    const toolbarH = await page.evaluate(() => document.getElementById('toolbar').offsetHeight);
    check(toolbarH < 40, `toolbar ${toolbarH} px high at 1024 px`);
    const refit = await page.evaluate(() => {
      const S = window.pf, f = S.frames[S.index], c = document.getElementById('canvas');
      return { scale: S.view.scale, fits: f.width * S.view.scale <= c.clientWidth + 1 && f.height * S.view.scale <= c.clientHeight + 1 };
    });
    check(refit.fits && refit.scale < scaleBefore, `no refit on resize: ${JSON.stringify(refit)} (was ${scaleBefore})`);
    await page.screenshot({ path: path.join(shots, '0-1024px.png') });
    await page.setViewportSize({ width: 1280, height: 800 });
    await page.waitForTimeout(200);
    // The frame name has a fixed width: the tools do not move with it.
    const toolsLeft = () => page.evaluate(() => document.getElementById('tools').getBoundingClientRect().left);
    const left1 = await toolsLeft();
    await page.keyboard.press('ArrowRight');
    await idle();
    check(Math.abs((await toolsLeft()) - left1) < 0.5, 'the toolbar moves with the frame name');

    // ---- the labelled street: an unlabelled frame ---------------------------------------------
    await page.goto(`${url}?frame=${spec.stem}`);
    await ready();
    check(!(await page.isVisible('#hint')), 'the first-run hint shows on a labelled project');
    for (const b of ['btn-propagate', 'btn-accept', 'btn-reject', 'btn-fix']) check(await disabled(b), `${b} is enabled on an unlabelled frame`);

    // Draw a facade polygon with clicks and close it on its first vertex: the class picker opens,
    // beside the polygon.
    const poly = [[20, 20], [90, 22], [88, 60], [22, 58]];
    for (const [x, y] of poly) await click(x, y);
    await click(poly[0][0], poly[0][1]);
    check((await nShapes()) === 1, 'polygon not closed on its first vertex');
    await page.waitForSelector('#class-picker:not([hidden])');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'unassigned', 'a new plane got a class nobody chose');
    const newId = await page.evaluate(() => window.pf.doc.shapes[0].plane_id);
    check(newId === spec.first_free_plane, `new plane got id ${newId}, the sequence's next free one is ${spec.first_free_plane}`);
    await page.waitForSelector('#class-picker button.suggested');
    const box = await page.$eval('#class-picker', (b) => { const r = b.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; });
    const [pl, pt] = await at(20, 20), [pr, pb] = await at(90, 60);
    check(box[2] <= pl || box[0] >= pr || box[3] <= pt || box[1] >= pb, `the class picker ${box} covers the polygon ${[pl, pt, pr, pb]}`);
    check(await page.evaluate(() => document.getElementById('frame-name').classList.contains('dirty')), 'no unsaved marker after an edit');
    await page.screenshot({ path: path.join(shots, '1-closed-class-picker.png') });
    await page.click('#class-picker button[data-class="facade"]');
    check(await page.isHidden('#class-picker'), 'class picker still open');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'facade', 'picked class not applied');
    // Number keys set the current plane's class.
    await page.keyboard.press('9');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'wall', 'key 9 did not set the class');
    await page.keyboard.press('4');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'facade', 'key 4 did not set the class');
    await page.keyboard.press('Control+z');
    await page.keyboard.press('Control+z');

    // Undo removes the polygon, redo brings it back with its class.
    await page.click('#btn-undo');
    check((await nShapes()) === 0, 'undo did not remove the polygon');
    await page.keyboard.press('Control+y');
    check((await nShapes()) === 1, 'redo did not restore the polygon');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'facade', 'redo lost the class');

    // A hole in the same plane, closed with Enter (no class asked for a hole).
    await page.keyboard.press('h');
    const hole = [[40, 30], [60, 30], [60, 45], [40, 45]];
    for (const [x, y] of hole) await click(x, y);
    await page.keyboard.press('Enter');
    check((await nShapes()) === 2, 'hole not closed with Enter');
    const holeShape = await page.evaluate(() => window.pf.doc.shapes[1]);
    check(holeShape.role === 'hole' && holeShape.plane_id === newId && holeShape.label === 'facade', `hole: ${JSON.stringify(holeShape)}`);
    check(await page.isHidden('#class-picker'), 'class picker opened for a hole');
    await page.keyboard.press('d');

    // Drag a vertex; undo puts it back, redo moves it again.
    const [vx, vy] = await at(poly[2][0], poly[2][1]);
    const [tx, ty] = await at(poly[2][0] + 4, poly[2][1] + 3);
    await page.mouse.move(vx, vy); await page.mouse.down(); await page.mouse.move(tx, ty, { steps: 4 }); await page.mouse.up();
    const moved = await page.evaluate(() => window.pf.doc.shapes[0].points[2]);
    check(Math.hypot(moved[0] - poly[2][0] - 4, moved[1] - poly[2][1] - 3) < 0.5, `dragged vertex at ${moved}`);
    await page.keyboard.press('Control+z');
    const back = await page.evaluate(() => window.pf.doc.shapes[0].points[2]);
    check(Math.hypot(back[0] - poly[2][0], back[1] - poly[2][1]) < 0.5, `undo of the drag left ${back}`);
    await page.keyboard.press('Control+Shift+z');
    poly[2] = [poly[2][0] + 4, poly[2][1] + 3];

    await page.click('#btn-save');
    await statusIs('saved');
    check(!(await page.evaluate(() => document.getElementById('frame-name').classList.contains('dirty'))), 'unsaved marker after saving');
    await page.screenshot({ path: path.join(shots, '2-drawn-saved.png') });

    // Reload: the same polygons come back from the server, with their fit statistics.
    await page.reload();
    await ready();
    const back2 = await page.evaluate(() => window.pf.doc.shapes.map((s) => ({ points: s.points, role: s.role, label: s.label })));
    check(back2.length === 2, `after reload: ${back2.length} shapes`);
    check(back2[0].label === 'facade' && back2[1].role === 'hole', `after reload: ${JSON.stringify(back2.map((s) => [s.label, s.role]))}`);
    const maxErr = Math.max(...back2[0].points.map((p, i) => Math.hypot(p[0] - poly[i][0], p[1] - poly[i][1])),
      ...back2[1].points.map((p, i) => Math.hypot(p[0] - hole[i][0], p[1] - hole[i][1])));
    check(maxErr < 1.0, `reloaded vertices off by ${maxErr} px`);
    await page.waitForFunction(() => document.getElementById('plane-list').textContent.includes('inliers'), null, { timeout: 10000 });
    check((await page.textContent('#plane-list')).includes('1 poly · 1 hole'), 'plane list does not show the reloaded plane');
    result.reload_vertex_error_px = maxErr;
    await page.screenshot({ path: path.join(shots, '3-reloaded.png') });

    // Click-to-fit on the road; a negative click takes part of it away, Backspace undoes the click.
    await page.click('#btn-mode-fit');
    const t0 = Date.now();
    await click(spec.seed[0], spec.seed[1]);
    await page.waitForFunction(() => window.pf.proposal && window.pf.busy === 0, null, { timeout: 20000 });
    result.fit_roundtrip_ms = Date.now() - t0;
    const fit = await page.evaluate(() => window.pf.lastFit);
    const n = fit.plane_world.slice(0, 3), g = spec.gt_normal;
    const dot = Math.min(1, Math.abs(n[0] * g[0] + n[1] * g[1] + n[2] * g[2]));
    result.fit_normal_error_deg = (Math.acos(dot) * 180) / Math.PI;
    check(result.fit_normal_error_deg < 2, `click-to-fit normal off by ${result.fit_normal_error_deg}°`);
    check(fit.polygons.length <= 10 && fit.polygons.every((p) => p.length <= 200), `click-to-fit outline: ${fit.polygons.map((p) => p.length)}`);
    result.fit_vertices = fit.polygons.reduce((a, p) => a + p.length, 0);
    await page.screenshot({ path: path.join(shots, '4-click-to-fit-proposal.png') });
    await click(spec.negative[0], spec.negative[1], 'Control');
    await page.waitForFunction((px) => window.pf.lastFit.pixels < px && window.pf.busy === 0, fit.pixels, { timeout: 20000 });
    const cut = await page.evaluate(() => window.pf.lastFit);
    check(cut.clicks.length === 1 && !cut.clicks[0].positive && cut.clicks[0].pixels > 0, `negative click: ${JSON.stringify(cut.clicks)}`);
    result.negative_click_px = fit.pixels - cut.pixels;
    await page.screenshot({ path: path.join(shots, '4b-negative-click.png') });
    await page.keyboard.press('Backspace');
    await page.waitForFunction((px) => window.pf.lastFit.pixels === px && window.pf.busy === 0, fit.pixels, { timeout: 20000 });
    await page.keyboard.press('a');
    check((await nShapes()) >= 3, 'proposal not accepted');
    // Asked what it is: the fit suggests road, and the road plane other key frames label is
    // preselected (class and plane agree), so Enter makes it that plane.
    await page.waitForSelector('#class-picker button.suggested[data-class="road"]');
    check((await page.evaluate(() => window.pf.doc.shapes[2].label)) === 'unassigned', 'a click-to-fit plane got a class before the person chose');
    await page.waitForSelector(`#class-picker button.chosen[data-plane="${spec.road_plane}"]`);
    await page.screenshot({ path: path.join(shots, '5-accepted-same-plane-as.png') });
    await page.keyboard.press('Enter');
    const accepted = await page.evaluate(() => window.pf.doc.shapes.slice(2).map((s) => [s.plane_id, s.label]));
    check(accepted.length >= 1 && accepted.every(([id, l]) => id === spec.road_plane && l === 'road'), `accepted proposal: ${JSON.stringify(accepted)}`);

    // Another click-to-fit, kept and left unassigned with Esc, then undone.
    const before = await nShapes();
    await click(spec.facade_seed[0], spec.facade_seed[1]);
    await page.waitForFunction(() => window.pf.proposal && window.pf.busy === 0, null, { timeout: 20000 });
    await page.keyboard.press('a');
    await page.waitForSelector('#class-picker:not([hidden])');
    await page.keyboard.press('Escape');
    check(await page.isHidden('#class-picker'), 'Esc did not close the class picker');
    const left = await page.evaluate((k) => window.pf.doc.shapes.slice(k).map((s) => s.label), before);
    check(left.length > 0 && left.every((l) => l === 'unassigned'), `Esc did not leave the plane unassigned: ${left}`);
    await page.keyboard.press('Control+z');
    check((await nShapes()) === before, 'undo did not remove the kept proposal');

    // Brush a new plane, erase part of it, undo both.
    await page.keyboard.press('+');
    await page.keyboard.press('b');
    const [b0x, b0y] = await at(120, 30), [b1x, b1y] = await at(170, 30);
    await page.mouse.move(b0x, b0y); await page.mouse.down(); await page.mouse.move(b1x, b1y, { steps: 6 }); await page.mouse.up();
    await page.waitForFunction((k) => window.pf.doc.shapes.length > k && window.pf.busy === 0, before, { timeout: 10000 });
    await page.waitForSelector('#class-picker:not([hidden])');
    await page.keyboard.press('Escape');
    const area = () => page.evaluate((k) => window.pf.doc.shapes.slice(k).reduce((a, s) => {
      const p = s.points; let v = 0;
      for (let i = 0; i < p.length; i++) { const q = p[(i + 1) % p.length]; v += p[i][0] * q[1] - q[0] * p[i][1]; }
      return a + (s.role === 'hole' ? -1 : 1) * Math.abs(v) / 2;
    }, 0), before);
    const painted = await area();
    check(painted > 50 * 12, `brush painted ${painted} px²`);
    await page.keyboard.press('e');
    await click(145, 30);
    await page.waitForFunction(() => window.pf.busy === 0);
    const erased = await area();
    check(erased < painted - 100, `eraser: ${painted} → ${erased} px²`);
    result.brush_px = painted; result.erased_px = painted - erased;
    await page.keyboard.press('Control+z');
    await page.keyboard.press('Control+z');
    check((await nShapes()) === before, 'undo did not remove the brushed plane');
    await page.keyboard.press('d');

    // Shortcuts after the side panel: the class dropdown, then a key; Ctrl+S from the opacity slider.
    const sel = `#plane-list li[data-plane="${spec.first_free_plane}"] select`;
    await page.selectOption(sel, 'wall');
    await page.keyboard.press('4');
    check((await page.evaluate((id) => window.pf.doc.shapes.find((s) => s.plane_id === id).label, spec.first_free_plane)) === 'facade',
      'key 4 after the class dropdown did nothing');
    await page.focus('#ov-opacity');
    await page.keyboard.press('Control+s');
    await statusIs('saved');

    // Propagate (G): the strip shows propagated frames.
    const count = () => page.evaluate(() => [...document.querySelectorAll('#strip .cell')]
      .filter((c) => c.dataset.state === 'propagated' || c.dataset.state === 'needs_review').length);
    const beforeCells = await count();
    await page.keyboard.press('g');
    await statusIs('propagated');
    const after = await count();
    check(after > beforeCells, `strip did not update: ${beforeCells} → ${after} propagated`);
    result.propagated_cells = after;
    await page.screenshot({ path: path.join(shots, '6-propagated-strip.png') });

    // Thumbnails: hovering a cell, and the scrubber.
    await page.hover(`#strip .cell[data-stem="${spec.review_stem}"]`);
    await page.waitForFunction(() => { const i = document.getElementById('thumb-img'); return !document.getElementById('thumb-pop').hidden && i.complete && i.naturalWidth > 0; });
    const pop = await page.evaluate((s) => {
      const b = document.getElementById('thumb-pop').getBoundingClientRect();
      const c = document.querySelector(`#strip .cell[data-stem="${s}"]`).getBoundingClientRect();
      return { inside: b.top >= 0 && b.bottom <= window.innerHeight, above: b.bottom <= c.top };
    }, spec.review_stem);
    check(pop.inside && pop.above, `the thumbnail is off screen or covers its cell: ${JSON.stringify(pop)}`);
    await page.mouse.move(5, 5);

    // A propagated frame: overlay and quality; Fix gives polygons a person can edit and leaves
    // the overlay on; undone.
    await page.click(`#strip .cell[data-stem="${spec.review_stem}"]`);
    await page.waitForFunction((s) => window.pf.frames[window.pf.index].stem === s && window.pf.busy === 0 && window.pf.quality, spec.review_stem);
    check((await page.textContent('#quality')).includes('depth-consistent'), 'quality not shown');
    check(!(await disabled('btn-fix')) && !(await disabled('btn-accept')), 'review actions disabled on a propagated frame');
    await page.screenshot({ path: path.join(shots, '7-propagated-frame.png') });
    await page.keyboard.press('x');
    await page.waitForFunction(() => window.pf.doc.shapes.length > 0 && window.pf.busy === 0);
    const fixed = await page.evaluate(() => {
      const by = {};
      for (const s of window.pf.doc.shapes) (by[s.plane_id] = by[s.plane_id] || []).push(s.points.length);
      return by;
    });
    for (const [id, v] of Object.entries(fixed)) {
      check(v.length <= 10, `fix: plane ${id} has ${v.length} polygons`);
      check(Math.max(...v) <= 200, `fix: plane ${id} has a polygon of ${Math.max(...v)} vertices`);
    }
    result.fix_polygons = Object.values(fixed).reduce((a, v) => a + v.length, 0);
    result.fix_max_vertices = Math.max(...Object.values(fixed).flat());
    check(await page.isChecked('#ov-prop'), 'Fix unchecked the propagated overlay');
    check((await page.evaluate(() => window.pf.handlesDrawn)) <= 400, 'more vertex handles drawn than the cap');
    await page.screenshot({ path: path.join(shots, '8-fix.png') });
    await page.keyboard.press('Control+z');
    check((await nShapes()) === 0, 'undo of the fix left shapes');

    // Reject (N) and accept (Y) go on to the next frame to review; R steps there too.
    await page.keyboard.press('n');
    await page.waitForFunction((s) => document.querySelector(`#strip .cell[data-stem="${s}"]`).dataset.state === 'rejected' && window.pf.busy === 0, spec.review_stem);
    const next = await current();
    check(next !== spec.review_stem, 'N did not advance');
    check(['needs_review', 'propagated'].includes(await page.evaluate(() => window.pf.frames[window.pf.index].state)), 'N advanced to a frame that needs no review');
    await page.keyboard.press('y');
    await page.waitForFunction((s) => document.querySelector(`#strip .cell[data-stem="${s}"]`).dataset.state === 'accepted' && window.pf.busy === 0, next);
    check((await current()) !== next, 'Y did not advance');
    const here = await current();
    await page.keyboard.press('r');
    await idle();
    check((await current()) !== here || (await page.evaluate(() => window.pf.frames.filter((f) => ['needs_review', 'propagated'].includes(f.state)).length)) <= 1, 'R did not move to the next frame to review');
    await page.keyboard.press('?');
    await page.screenshot({ path: path.join(shots, '9-reviewed-help.png') });
    await page.keyboard.press('?');

    // The depth overlay: a colour map with its legend, and the depth under the cursor.
    await page.check('#ov-depth');
    await page.waitForFunction(() => !document.getElementById('depth-legend').hidden && window.pf.busy === 0);
    check(/\d m/.test(await page.textContent('#depth-ticks')), 'depth legend without metres');
    const [dx, dy] = await at(spec.seed[0], spec.seed[1]);
    await page.mouse.move(dx, dy);
    check(/depth \d+\.\d+ m/.test(await page.textContent('#cursor-info')), `no depth under the cursor: ${await page.textContent('#cursor-info')}`);
    await page.screenshot({ path: path.join(shots, '10-depth.png') });
    await page.uncheck('#ov-depth');
    const was = await page.evaluate(() => window.pf.index);
    await page.keyboard.press(was > 0 ? 'ArrowLeft' : 'ArrowRight');
    await idle();
    check((await page.evaluate(() => window.pf.index)) === (was > 0 ? was - 1 : was + 1), 'arrow keys dead after the depth checkbox');

    // The scrubber selects a frame.
    await page.evaluate((k) => { const s = document.getElementById('scrubber'); s.value = String(k); s.dispatchEvent(new Event('change')); }, spec.key_index);
    await page.waitForFunction((s) => window.pf.frames[window.pf.index].stem === s && window.pf.busy === 0, spec.key_stem);

    // Proposals on a key frame with only its road labelled (the rest taken away here, unsaved):
    // none duplicates the road; step through them.
    await page.evaluate((road) => { window.pf.doc.shapes = window.pf.doc.shapes.filter((s) => s.plane_id === road); }, spec.road_plane);
    await page.keyboard.press('p');
    await page.waitForFunction(() => window.pf.busy === 0 && /proposal|no further plane/.test(document.getElementById('status').textContent), null, { timeout: 20000 });
    const dup = await page.evaluate(() => {
      const S = window.pf, f = S.frames[S.index];
      if (!S.proposal) return { n: 0, dups: [], overlap: [] };
      const ids = new Set(S.doc.shapes.map((s) => s.plane_id));
      const mine = S.seq.filter((p) => ids.has(p.plane_id) && p.plane_world);
      const same = (a, b) => {
        let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; const sign = d < 0 ? -1 : 1; d = Math.min(1, Math.abs(d));
        return Math.acos(d) * 180 / Math.PI <= 2 && Math.abs(a[3] - sign * b[3]) <= 0.1 + 0.01 * Math.abs(a[3]);
      };
      const kind = (c) => (['road', 'sidewalk', 'kerb', 'ramp', 'ground'].includes(c) ? 'ground' : ['facade', 'wall', 'window', 'door'].includes(c) ? 'upright' : c);
      const dups = S.proposal.items.filter((it) => it.target === null && mine.some((p) => kind(p.class) === kind(it.cls) && same(p.plane_world, it.answer.plane_world)))
        .map((it) => [it.cls, it.answer.pixels, it.answer.plane_world]);
      // Pixels of each proposal that the labels cover already (pixel centres, even-odd).
      const raster = (polys) => {
        const c = document.createElement('canvas'); c.width = f.width; c.height = f.height;
        const g = c.getContext('2d'); g.beginPath();
        for (const p of polys) { p.forEach((q, i) => (i ? g.lineTo(q[0], q[1]) : g.moveTo(q[0], q[1]))); g.closePath(); }
        g.fill('evenodd');
        const d = g.getImageData(0, 0, f.width, f.height).data;
        return (i) => d[i * 4 + 3] > 127;
      };
      const labelled = raster(S.doc.shapes.map((s) => s.points));
      const overlap = S.proposal.items.map((it) => {
        const mine = raster([...it.answer.polygons, ...(it.answer.holes || [])]);
        let n = 0, both = 0;
        for (let i = 0; i < f.width * f.height; i++) if (mine(i)) { n++; if (labelled(i)) both++; }
        return both / Math.max(1, n);
      });
      return { n: S.proposal.items.length, dups, overlap, joins: S.proposal.items.filter((it) => it.target !== null).length };
    });
    check(dup.dups.length === 0, `proposals duplicate labelled planes: ${JSON.stringify(dup)}`);
    check(dup.overlap.every((v) => v <= 0.03), `proposals cover labelled pixels: ${JSON.stringify(dup.overlap)}`);
    check(dup.n >= 2, `no proposals where nothing is labelled: ${JSON.stringify(dup)}`);
    result.proposals_on_key_frame = dup;
    await page.screenshot({ path: path.join(shots, '11-proposals-on-labelled-frame.png') });
    await page.keyboard.press('Tab');
    check((await page.evaluate(() => window.pf.proposal.index)) === 1, 'Tab did not step to the next proposal');
    await page.keyboard.press('Delete');
    check((await page.evaluate(() => window.pf.proposal.items.length)) === dup.n - 1, 'Delete did not drop one proposal');
    const shapesBefore = await nShapes();
    await page.keyboard.press('3');
    check((await page.evaluate(() => window.pf.proposal.items[window.pf.proposal.index].cls)) === 'kerb', 'key 3 did not set the proposal\'s class');
    await page.keyboard.press('a');
    const kept = await page.evaluate((k) => window.pf.doc.shapes.slice(k).map((s) => s.label), shapesBefore);
    check(kept.length > 0 && kept.every((l) => l === 'kerb'), `kept proposal: ${JSON.stringify(kept)}`);
    await page.keyboard.press('Escape');
    check(!(await page.evaluate(() => window.pf.proposal)), 'Esc did not drop the remaining proposals');

    // Two tabs on the key frame: the second one's save is stale, refused, and the tab reloads.
    await page.goto(`${url}?frame=${spec.stem}`);
    await ready();
    const tab2 = await ctx.newPage();
    tab2.on('pageerror', (e) => errors.push(String(e)));
    await tab2.goto(`${url}?frame=${spec.stem}`);
    await ready(tab2);
    await page.selectOption(sel, 'wall');
    await page.click('#btn-save');
    await statusIs('saved');
    await tab2.selectOption(sel, 'roof');
    await tab2.click('#btn-save');
    await tab2.waitForFunction(() => document.getElementById('status').textContent.includes('changed elsewhere'));
    await tab2.waitForFunction(() => window.pf.busy === 0);
    const tab2Label = await tab2.evaluate((id) => window.pf.doc.shapes.find((s) => s.plane_id === id).label, spec.first_free_plane);
    check(tab2Label === 'wall', `the stale tab shows ${tab2Label}, not the saved labels`);
    await tab2.screenshot({ path: path.join(shots, '12-stale-tab-reloaded.png') });
    await tab2.close();
    check(errors.length === 0, `page errors: ${errors.join('; ')}`);
    console.log(JSON.stringify({ ok: true, ...result }));
  } finally {
    await ctx.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

main().catch((e) => { console.error(`browser test failed: ${e.stack || e}`); process.exit(1); });
