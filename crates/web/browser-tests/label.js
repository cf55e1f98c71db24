// Drives the labelling UI in headless Chromium: draw, close, undo/redo, save, reload; click-to-fit
// against a ground-truth normal; propagate and watch the strip; open a propagated frame and reject it.
// Usage: node label.js URL SHOTS_DIR '{"stem":..,"seed":[x,y],"gt_normal":[..],"review_stem":..}'
'use strict';
const { chromium } = require('playwright-core');
const fs = require('fs');
const os = require('os');
const path = require('path');

const [url, shots, specJson] = process.argv.slice(2);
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
    const ready = () => page.waitForFunction(() => window.pf && window.pf.ready === true && window.pf.busy === 0);
    const at = (x, y) => page.evaluate(([x, y]) => window.pf.imageToPage(x, y), [x, y]);
    const click = async (x, y) => { const [px, py] = await at(x, y); await page.mouse.click(px, py); };
    const nShapes = () => page.evaluate(() => window.pf.doc.shapes.length);

    await page.goto(`${url}?frame=${spec.stem}`);
    await ready();

    // Draw a facade polygon with clicks and close it on its first vertex: the class picker opens.
    const poly = [[20, 20], [90, 22], [88, 60], [22, 58]];
    for (const [x, y] of poly) await click(x, y);
    await click(poly[0][0], poly[0][1]);
    check((await nShapes()) === 1, 'polygon not closed on its first vertex');
    await page.waitForSelector('#class-picker:not([hidden])');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'unassigned', 'a new plane got a class nobody chose');
    const newId = await page.evaluate(() => window.pf.doc.shapes[0].plane_id);
    check(newId === spec.first_free_plane, `new plane got id ${newId}, the sequence's next free one is ${spec.first_free_plane}`);
    await page.waitForSelector('#class-picker button.suggested');
    await page.screenshot({ path: path.join(shots, '1-closed-class-picker.png') });
    await page.click('#class-picker button[data-class="facade"]');
    check(await page.isHidden('#class-picker'), 'class picker still open');
    check((await page.evaluate(() => window.pf.doc.shapes[0].label)) === 'facade', 'picked class not applied');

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
    await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('saved'));
    await page.screenshot({ path: path.join(shots, '2-drawn-saved.png') });

    // Reload: the same polygons come back from the server.
    await page.reload();
    await ready();
    const back2 = await page.evaluate(() => window.pf.doc.shapes.map((s) => ({ points: s.points, role: s.role, label: s.label })));
    check(back2.length === 2, `after reload: ${back2.length} shapes`);
    check(back2[0].label === 'facade' && back2[1].role === 'hole', `after reload: ${JSON.stringify(back2.map((s) => [s.label, s.role]))}`);
    const maxErr = Math.max(...back2[0].points.map((p, i) => Math.hypot(p[0] - poly[i][0], p[1] - poly[i][1])),
      ...back2[1].points.map((p, i) => Math.hypot(p[0] - hole[i][0], p[1] - hole[i][1])));
    check(maxErr < 1.0, `reloaded vertices off by ${maxErr} px`);
    check((await page.textContent('#plane-list')).includes('2 poly'), 'plane list does not show the reloaded plane');
    result.reload_vertex_error_px = maxErr;
    await page.screenshot({ path: path.join(shots, '3-reloaded.png') });

    // Click-to-fit on the road.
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
    await page.screenshot({ path: path.join(shots, '4-click-to-fit-proposal.png') });
    await page.keyboard.press('a');
    check((await nShapes()) >= 3, 'proposal not accepted');
    // Asked what it is: the fit suggests road; it is the road plane other key frames label.
    await page.waitForSelector('#class-picker button.suggested[data-class="road"]');
    await page.screenshot({ path: path.join(shots, '5-accepted-same-plane-as.png') });
    await page.click(`#class-picker button[data-plane="${spec.road_plane}"]`);
    const accepted = await page.evaluate(() => window.pf.doc.shapes.slice(2).map((s) => [s.plane_id, s.label]));
    check(accepted.length >= 1 && accepted.every(([id, l]) => id === spec.road_plane && l === 'road'), `accepted proposal: ${JSON.stringify(accepted)}`);
    await page.click('#btn-save');
    await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('saved'));

    // Propagate: the strip shows propagated frames.
    const count = () => page.evaluate(() => [...document.querySelectorAll('#strip .cell')]
      .filter((c) => c.dataset.state === 'propagated' || c.dataset.state === 'needs_review').length);
    const before = await count();
    await page.click('#btn-propagate');
    await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('propagated'), null, { timeout: 60000 });
    const after = await count();
    check(after > before, `strip did not update: ${before} → ${after} propagated`);
    result.propagated_cells = after;
    await page.screenshot({ path: path.join(shots, '6-propagated-strip.png') });

    // Open a propagated frame: overlay and quality; reject it.
    await page.click(`#strip .cell[data-stem="${spec.review_stem}"]`);
    await page.waitForFunction((s) => window.pf.frames[window.pf.index].stem === s && window.pf.busy === 0 && window.pf.quality, spec.review_stem);
    const q = await page.textContent('#quality');
    check(q.includes('depth-consistent'), 'quality not shown');
    await page.screenshot({ path: path.join(shots, '7-propagated-frame.png') });
    await page.click('#btn-reject');
    await page.waitForFunction((s) => document.querySelector(`#strip .cell[data-stem="${s}"]`).dataset.state === 'rejected', spec.review_stem);
    await page.keyboard.press('?');
    await page.screenshot({ path: path.join(shots, '8-rejected-help.png') });
    await page.keyboard.press('?');

    // Two tabs on the key frame: the second one's save is stale, refused, and the tab reloads.
    await page.goto(`${url}?frame=${spec.stem}`);
    await ready();
    const tab2 = await ctx.newPage();
    tab2.on('pageerror', (e) => errors.push(String(e)));
    await tab2.goto(`${url}?frame=${spec.stem}`);
    await tab2.waitForFunction(() => window.pf && window.pf.ready === true && window.pf.busy === 0);
    const sel = `#plane-list li[data-plane="${spec.first_free_plane}"] select`;
    await page.selectOption(sel, 'wall');
    await page.click('#btn-save');
    await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('saved'));
    await tab2.selectOption(sel, 'roof');
    await tab2.click('#btn-save');
    await tab2.waitForFunction(() => document.getElementById('status').textContent.includes('changed elsewhere'));
    await tab2.waitForFunction(() => window.pf.busy === 0);
    const tab2Label = await tab2.evaluate((id) => window.pf.doc.shapes.find((s) => s.plane_id === id).label, spec.first_free_plane);
    check(tab2Label === 'wall', `the stale tab shows ${tab2Label}, not the saved labels`);
    await tab2.screenshot({ path: path.join(shots, '9-stale-tab-reloaded.png') });
    await tab2.close();
    check(errors.length === 0, `page errors: ${errors.join('; ')}`);
    console.log(JSON.stringify({ ok: true, ...result }));
  } finally {
    await ctx.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

main().catch((e) => { console.error(`browser test failed: ${e.stack || e}`); process.exit(1); });
