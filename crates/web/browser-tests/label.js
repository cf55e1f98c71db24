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

    // Draw a facade polygon with clicks and close it on its first vertex.
    const poly = [[20, 20], [90, 22], [88, 60], [22, 58]];
    for (const [x, y] of poly) await click(x, y);
    await click(poly[0][0], poly[0][1]);
    check((await nShapes()) === 1, 'polygon not closed');
    await page.click('#btn-undo');
    check((await nShapes()) === 0, 'undo did not remove the polygon');
    await page.keyboard.press('Control+y');
    check((await nShapes()) === 1, 'redo did not restore the polygon');
    await page.click('#btn-save');
    await page.waitForFunction(() => document.getElementById('status').textContent.startsWith('saved'));
    await page.screenshot({ path: path.join(shots, '1-drawn-saved.png') });

    await page.reload();
    await ready();
    const pts = await page.evaluate(() => window.pf.doc.shapes.map((s) => s.points));
    check(pts.length === 1, `after reload: ${pts.length} shapes`);
    const maxErr = Math.max(...pts[0].map((p, i) => Math.hypot(p[0] - poly[i][0], p[1] - poly[i][1])));
    check(maxErr < 1.0, `reloaded vertices off by ${maxErr} px`);
    result.reload_vertex_error_px = maxErr;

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
    await page.screenshot({ path: path.join(shots, '2-click-to-fit-proposal.png') });
    await page.keyboard.press('a');
    check((await nShapes()) >= 2, 'proposal not accepted');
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
    await page.screenshot({ path: path.join(shots, '3-propagated-strip.png') });

    // Open a propagated frame: overlay and quality; reject it.
    await page.click(`#strip .cell[data-stem="${spec.review_stem}"]`);
    await page.waitForFunction((s) => window.pf.frames[window.pf.index].stem === s && window.pf.busy === 0 && window.pf.quality, spec.review_stem);
    const q = await page.textContent('#quality');
    check(q.includes('depth-consistent'), 'quality not shown');
    await page.screenshot({ path: path.join(shots, '4-propagated-frame.png') });
    await page.click('#btn-reject');
    await page.waitForFunction((s) => document.querySelector(`#strip .cell[data-stem="${s}"]`).dataset.state === 'rejected', spec.review_stem);
    await page.keyboard.press('?');
    await page.screenshot({ path: path.join(shots, '5-rejected-help.png') });
    check(errors.length === 0, `page errors: ${errors.join('; ')}`);
    console.log(JSON.stringify({ ok: true, ...result }));
  } finally {
    await ctx.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

main().catch((e) => { console.error(`browser test failed: ${e.stack || e}`); process.exit(1); });
