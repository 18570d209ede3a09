// End-to-end test of the planning page (www/plan.html) in headless Chromium: starts
// `facetwin serve --workspace` on a free loopback port, opens the page with the printed token,
// creates a case, uploads a small synthetic CT (NIfTI-1, int16 HU), checks that the three slices
// are drawn and follow the window/level, places a landmark and saves it as .mrk.json (checked on
// disk: LPS, the clicked position), places a thread, starts a solve, which is refused with its
// reason while the case has no model, then uploads a small layered block model
// (tests/data/server/block.json), sees its skin in the 3D view, places a landmark by clicking on
// the 3D skin, draws a thread on it in one drag (first cone to end), turns it by its end's handle,
// sees it marked invalid when it is turned so that its cones leave the block and valid again, solves it as a
// background job with its progress streamed and sees the result; places a second thread off the block, sees it marked
// invalid with the scenario stage's reason and the training refused before anything runs; removes
// it, trains a ROM of the thread's force (0..2 N) as a background job with the solve count and the
// held-out error streamed, sees the consultation view (www/index.html in a frame, handed the ROM
// the planning page fetched with its token) show the slider, moves it and sees the skin landmark move; fits
// the block to an uploaded skin scan with a bump, sees the fit's QA figures beside the slices and
// the fitted skin's outline drawn over the coronal slice at the bump's height; and after a reload
// finds the finished jobs listed.
//
//   node tests/e2e/plan.mjs --bin target/debug/facetwin [--pkg pkg] [--backend webgl2]
//                           [--chromium /usr/bin/chromium] [--out DIR (writes DIR/plan.png)]
// (pkg/ from `wasm-pack build --target web --dev --out-dir pkg`; WebGL2 by default, as e2e.mjs.)

import { execFileSync, spawn } from 'node:child_process';
import { mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const root = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const args = Object.fromEntries(process.argv.slice(2).reduce((pairs, v, i, all) => (i % 2 ? pairs : [...pairs, [v.replace(/^--/, ''), all[i + 1]]]), []));
const bin = resolve(args.bin ?? join(root, 'target/debug/facetwin'));
const pkg = resolve(args.pkg ?? join(root, 'pkg'));
const backend = args.backend ?? 'webgl2';

function check(condition, message) {
  if (!condition) throw new Error(`check failed: ${message}`);
  console.log(`ok: ${message}`);
}

/// A 48 x 40 x 24 CT of 2 mm voxels: air, a soft-tissue ellipsoid (40 HU) in a bone shell (700 HU).
function syntheticCt(path) {
  const dims = [48, 40, 24];
  const header = Buffer.alloc(352);
  header.writeInt32LE(348, 0);
  [3, ...dims, 1, 1, 1, 1].forEach((d, i) => header.writeInt16LE(d, 40 + 2 * i));
  header.writeInt16LE(4, 70); // int16
  header.writeInt16LE(16, 72);
  [1, 2, 2, 2, 1, 1, 1, 1].forEach((p, i) => header.writeFloatLE(p, 76 + 4 * i));
  header.writeFloatLE(352, 108);
  header.writeFloatLE(1, 112);
  header.writeUInt8(2, 123); // mm
  header.writeInt16LE(1, 254); // sform
  [[2, 0, 0, -48], [0, 2, 0, -40], [0, 0, 2, -24]].forEach((row, r) => row.forEach((v, c) => header.writeFloatLE(v, 280 + 16 * r + 4 * c)));
  header.write('n+1\0', 344, 'latin1');
  const data = Buffer.alloc(2 * dims[0] * dims[1] * dims[2]);
  let n = 0;
  for (let k = 0; k < dims[2]; k += 1) for (let j = 0; j < dims[1]; j += 1) for (let i = 0; i < dims[0]; i += 1) {
    const r = Math.hypot((i - 24) / 20, (j - 20) / 16, (k - 12) / 10);
    data.writeInt16LE(r < 0.8 ? 40 : r < 1 ? 700 : -1000, 2 * n);
    n += 1;
  }
  writeFileSync(path, Buffer.concat([header, data]));
}

/// The block's top (z = 12 mm) with a 1.5 mm bump at (0, 20), as an OBJ skin scan.
function bumpedSkin(path) {
  const n = 31;
  const lines = [];
  for (let j = 0; j < n; j += 1) for (let i = 0; i < n; i += 1) {
    const x = -20 + (40 * i) / (n - 1);
    const y = (40 * j) / (n - 1);
    lines.push(`v ${x} ${y} ${12 + 1.5 * Math.exp(-(x * x + (y - 20) ** 2) / 150)}`);
  }
  for (let j = 0; j < n - 1; j += 1) for (let i = 0; i < n - 1; i += 1) {
    const a = j * n + i + 1;
    lines.push(`f ${a} ${a + 1} ${a + n + 1}`, `f ${a} ${a + n + 1} ${a + n}`);
  }
  writeFileSync(path, `${lines.join('\n')}\n`);
}

function startServer(workspace) {
  const server = spawn(bin, ['serve', '--port', '0', '--json', '--workspace', workspace, '--www', join(root, 'www'), '--pkg', pkg], {
    stdio: ['ignore', 'pipe', 'inherit'],
  });
  const announced = new Promise((resolveUrl, reject) => {
    let buffered = '';
    server.stdout.on('data', (chunk) => {
      buffered += chunk;
      if (buffered.includes('\n')) {
        try { resolveUrl(JSON.parse(buffered.split('\n')[0])); } catch (error) { reject(error); }
      }
    });
    server.on('exit', (code) => reject(new Error(`facetwin serve exited with ${code}`)));
    // Unref'd: a pending timer would keep node alive for its 20 s after the test.
    setTimeout(() => reject(new Error('facetwin serve did not announce itself within 20 s')), 20000).unref();
  });
  return { server, announced };
}

async function main() {
  const began = Date.now();
  const scratch = mkdtempSync(join(tmpdir(), 'facetwin-plan-'));
  const workspace = join(scratch, 'workspace');
  const ct = join(scratch, 'ct.nii');
  syntheticCt(ct);
  const { server, announced } = startServer(workspace);
  let browser;
  try {
    const { plan_url: planUrl, port } = await announced;
    check(planUrl.startsWith(`http://127.0.0.1:${port}/plan.html#token=`), `the plan URL carries the token: ${planUrl}`);
    browser = await chromium.launch({ executablePath: args.chromium ?? '/usr/bin/chromium', headless: true, args: ['--no-sandbox', '--disable-dev-shm-usage', '--no-first-run'] });
    const page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
    const errors = [];
    page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
    page.on('pageerror', (e) => errors.push(String(e)));
    await page.goto(backend === 'auto' ? planUrl : planUrl.replace('#', `?backend=${backend}#`));
    await page.evaluate(() => window.facetwinPlan.ready);
    await page.fill('#new-case', 'patient-01');
    await page.click('#create-case');
    await page.waitForFunction(() => document.querySelector('#case').value === 'patient-01');
    await page.setInputFiles('#upload', ct);
    await page.waitForFunction(() => document.querySelector('#ct').value === 'ct.nii' && document.querySelector('#status').textContent.includes('voxels'));
    const pixels = (plane) => page.evaluate((p) => {
      const c = document.querySelector(`figure[data-plane=${p}] canvas`);
      const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      let sum = 0;
      for (let i = 0; i < d.length; i += 4) sum += d[i];
      return { width: c.width, height: c.height, mean: sum / (d.length / 4), centre: d[4 * (Math.floor(c.height / 2) * c.width + Math.floor(c.width / 2))] };
    }, plane);
    const axial = await pixels('axial');
    check(axial.width === 48 && axial.height === 40, `axial slice is 48 x 40 voxels (${axial.width} x ${axial.height})`);
    const coronal = await pixels('coronal');
    const sagittal = await pixels('sagittal');
    check(coronal.width === 48 && coronal.height === 24 && sagittal.width === 40 && sagittal.height === 24, 'coronal and sagittal slices have the volume\'s other extents');
    // Soft-tissue window 400/40: 40 HU is mid grey, air black.
    check(Math.abs(axial.centre - 128) < 3, `soft tissue at the centre is mid grey (${axial.centre})`);
    await page.click('[data-preset="2000,400"]');
    await page.waitForFunction(() => true);
    await page.waitForTimeout(300);
    const bone = await pixels('axial');
    check(bone.centre < axial.centre - 20, `the bone window darkens soft tissue (${axial.centre} -> ${bone.centre})`);

    // A landmark at the centre of the axial slice: voxel (24, 20 or 19, 12) -> RAS about (0, 0, 0).
    await page.fill('#landmark-name', 'ibug_31');
    const canvas = page.locator('figure[data-plane=axial] canvas');
    const box = await canvas.boundingBox();
    await page.mouse.click(box.x + box.width / 2, box.y + box.height / 2);
    check(await page.locator('#landmarks li').count() === 1, 'a click places the landmark');
    await page.click('#save-landmarks');
    const saved = join(workspace, 'patient-01', 'landmarks.mrk.json');
    await page.waitForFunction(() => document.querySelector('#status').textContent.includes('saved'));
    const markups = JSON.parse(readFileSync(saved, 'utf8'));
    const point = markups.markups[0].controlPoints[0];
    check(markups.markups[0].coordinateSystem === 'LPS' && point.label === 'ibug_31', 'saved as Slicer markups (LPS) with its name');
    check(point.position.every((v) => Math.abs(v) < 2.5), `at the clicked place, the volume centre (${point.position})`);
    // Load it back after forgetting it.
    await page.click('#landmarks li button');
    check(await page.locator('#landmarks li').count() === 0, 'removed');
    await page.click('#load-landmarks');
    await page.waitForFunction(() => document.querySelectorAll('#landmarks li').length === 1);
    const loaded = await page.evaluate(() => window.facetwinPlan.state.landmarks);
    check(loaded.length === 1 && loaded[0].label === 'ibug_31' && loaded[0].position.every((v, k) => Math.abs(v - (k < 2 ? -1 : 1) * point.position[k]) < 1e-6),
      `loaded back from the case at the saved place (${loaded.map((l) => l.position)})`);

    // The automatic landmarks of a fit without landmarks (the sample scan on a coarse generic
    // model, written as the fit job writes them into its case): loaded with their confidences.
    const data = process.env.FACETWIN_DATA ?? join(root, 'data');
    const coarse = join(workspace, 'coarse-generic.json');
    execFileSync(bin, ['model', 'generic', '--resolution', '0.5', '--out', coarse], { stdio: 'ignore' });
    execFileSync(bin, ['model', 'fit', '--model', coarse, '--skin', join(data, 'menpo3d_james.obj'), '--out', join(workspace, 'coarse-fit.json'),
      '--landmarks-out', join(workspace, 'patient-01', 'auto_landmarks.mrk.json')], { stdio: 'ignore' });
    await page.click('#load-auto-landmarks');
    await page.waitForFunction(() => window.facetwinPlan.state.landmarks.some((l) => l.label === 'pronasale'));
    const automatic = await page.evaluate(() => window.facetwinPlan.state.landmarks);
    check(automatic.length >= 10 && automatic.every((l) => /confidence \d/.test(l.description)),
      `the automatic landmarks load with their confidences (${automatic.length}: ${automatic.map((l) => l.label).join(', ')})`);
    check((await page.locator('#landmarks li', { hasText: /^pronasale:/ }).textContent()).includes('confidence'), 'the list shows each one\'s confidence');
    await page.click('#load-landmarks');
    await page.waitForFunction(() => document.querySelectorAll('#landmarks li').length === 1);

    // A thread: first cone, then its direction.
    await page.check('input[name=mode][value=thread]');
    await page.mouse.click(box.x + box.width * 0.4, box.y + box.height * 0.6);
    check((await page.textContent('#thread-hint')).includes('direction'), 'after the first cone the page asks for the direction');
    await page.mouse.click(box.x + box.width * 0.7, box.y + box.height * 0.3);
    const threads = await page.evaluate(() => window.facetwinPlan.state.threads);
    check(threads.length === 1 && threads[0].toward && threads[0].first_cone[0] < threads[0].toward[0], 'one thread with its first cone and direction');

    // Without a model the solve is refused before any job runs, and the page says why.
    await page.click('#solve');
    await page.waitForFunction(() => !document.querySelector('#error').hidden);
    check((await page.textContent('#error')).includes('model'), `the missing model is reported: ${await page.textContent('#error')}`);

    // With a model: the block of tests/data/server/block.json (x -20..20, y 0..40, skin at z = 12
    // mm). The CT's world is x = 2i - 48, y = 2j - 40, z = 2k - 24, so z = 12 is axial slice 18.
    await page.setInputFiles('#upload', join(root, 'tests/data/server/block.json'));
    await page.waitForFunction(() => document.querySelector('#model').value === 'block.json');
    await page.locator('#threads li button').click();
    await page.locator('figure[data-plane=axial] input').fill('18');
    await page.waitForFunction(() => document.querySelector('figure[data-plane=axial] .index').textContent === '18');
    const at = (x, y) => {
      const i = (x + 48) / 2;
      const j = (y + 40) / 2;
      return [box.x + (i / 48) * box.width, box.y + ((39 - j) / 40) * box.height];
    };

    // The 3D skin: the block's top face, seen from the front (its frame: z out of the face).
    await page.waitForFunction(() => window.facetwinPlan.state.skin?.path === 'patient-01/block.json');
    const skin = await page.evaluate(() => window.facetwinPlan.state.skin);
    check(skin.source === "the model's skin" && skin.triangles >= 2, `the 3D view shows the model's skin (${skin.vertices} vertices, ${skin.triangles} triangles)`);
    const onScreen = (p) => page.evaluate((q) => window.facetwinPlan.skinView.project(q), p);
    // The 3D view read back in the page: a 2D copy of its canvas and its box on screen.
    await page.evaluate(() => {
      window.readSkin3d = () => {
        const c = document.querySelector('#skin3d');
        const copy = document.createElement('canvas');
        [copy.width, copy.height] = [c.width, c.height];
        const context = copy.getContext('2d');
        context.drawImage(c, 0, 0);
        return { c, box: c.getBoundingClientRect(), context };
      };
    });
    const pixel3d = (p) => page.evaluate(({ x, y }) => {
      const { c, box, context } = window.readSkin3d();
      const [u, v] = [Math.round(((x - box.left) / box.width) * c.width), Math.round(((y - box.top) / box.height) * c.height)];
      return [...context.getImageData(u, v, 1, 1).data.slice(0, 3)];
    }, p);
    const onSkin = await pixel3d(await onScreen([5, 25, 12]));
    // The background: the canvas's top-left corner, which the block (46 x 46 mm seen from 74 mm)
    // leaves empty; it must be the view's clear colour (0.07, 0.07, 0.08), not a read-back of nothing.
    const corner = await page.evaluate(() => { const b = document.querySelector('#skin3d').getBoundingClientRect(); return { x: b.left + 3, y: b.top + 3 }; });
    const offSkin = await pixel3d(corner);
    check(offSkin.every((v, k) => Math.abs(v - [18, 18, 20][k]) <= 2), `the 3D view's background is its clear colour (rgb ${offSkin})`);
    check(onSkin[0] > 100 && onSkin[0] - offSkin[0] > 60, `the skin is drawn lit over the background (rgb ${onSkin} against ${offSkin})`);
    // And the skin covers the part of the view its projection says: the block's top's corners
    // projected, the pixels inside that rectangle lit and those outside it background.
    const corners = await Promise.all([[-20, 0, 12], [20, 40, 12]].map(onScreen));
    const coverage = await page.evaluate(([a, b]) => {
      const { c, box, context } = window.readSkin3d();
      const d = context.getImageData(0, 0, c.width, c.height).data;
      const toPixel = (p) => [((p.x - box.left) / box.width) * c.width, ((p.y - box.top) / box.height) * c.height];
      const [[u0, v0], [u1, v1]] = [toPixel(a), toPixel(b)];
      const [lo, hi] = [[Math.min(u0, u1), Math.min(v0, v1)], [Math.max(u0, u1), Math.max(v0, v1)]];
      let inside = 0; let insideLit = 0; let outside = 0; let outsideLit = 0;
      for (let v = 0; v < c.height; v += 2) for (let u = 0; u < c.width; u += 2) {
        const margin = 3; // antialiased edges
        const isIn = u > lo[0] + margin && u < hi[0] - margin && v > lo[1] + margin && v < hi[1] - margin;
        const isOut = u < lo[0] - margin || u > hi[0] + margin || v < lo[1] - margin || v > hi[1] + margin;
        const lit = d[4 * (v * c.width + u)] > 60;
        if (isIn) { inside += 1; insideLit += lit; } else if (isOut) { outside += 1; outsideLit += lit; }
      }
      return { inside, insideLit, outside, outsideLit };
    }, corners);
    check(coverage.inside > 1000 && coverage.insideLit === coverage.inside && coverage.outsideLit === 0,
      `the lit pixels are the projected skin: ${coverage.insideLit} of ${coverage.inside} inside, ${coverage.outsideLit} of ${coverage.outside} outside`);
    const mouseOn = async (p) => { const q = await onScreen(p); await page.mouse.move(q.x, q.y); };
    const dragOn = async (from, to) => {
      await mouseOn(from);
      await page.mouse.down();
      const q = await onScreen(to);
      await page.mouse.move(q.x, q.y, { steps: 8 });
      await page.mouse.up();
    };
    const near = (a, b, tolerance) => a.every((v, k) => Math.abs(v - b[k]) < tolerance);

    // A landmark by a click on the 3D skin: the surface point under the pointer.
    await page.check('input[name=mode][value=landmark]');
    await page.fill('#landmark-name', 'skin_top');
    const landmarksBefore = await page.locator('#landmarks li').count();
    await mouseOn([0, 20, 12]);
    await page.mouse.down();
    await page.mouse.up();
    const onTop = await page.evaluate(() => window.facetwinPlan.state.landmarks.find((l) => l.label === 'skin_top'));
    check(onTop && near(onTop.position, [0, 20, 12], 0.3), `a click on the 3D skin places the landmark on it (${onTop?.position})`);
    // Dragged from where it is, it moves over the skin (and no second landmark is placed).
    await dragOn([0, 20, 12], [5, 25, 12]);
    const dragged = await page.evaluate(() => window.facetwinPlan.state.landmarks.filter((l) => l.label === "skin_top"));
    check(dragged.length === 1 && near(dragged[0].position, [5, 25, 12], 0.3), `a drag moves the landmark over the skin (${dragged.map((l) => l.position)})`);
    check((await page.locator('#landmarks li', { hasText: 'skin_top' }).textContent()).includes('5.0, 25.0, 12.0'), 'the list shows the moved position');
    await page.locator('#landmarks li', { hasText: 'skin_top' }).locator('button').click();
    check(await page.locator('#landmarks li').count() === landmarksBefore, 'and it can be removed');

    // A thread drawn on the 3D skin in one drag: first cone at the press, end at the release.
    await page.check('input[name=mode][value=thread]');
    await dragOn([-10, 10, 12], [10, 30, 12]);
    let drawn = await page.evaluate(() => window.facetwinPlan.state.threads);
    check(drawn.length === 1 && near(drawn[0].first_cone, [-10, 10, 12], 0.3) && near(drawn[0].toward, [10, 30, 12], 0.3) && drawn[0].length === 28,
      `a drag on the 3D skin lays a thread from the press to the release (${drawn[0]?.first_cone.map((v) => v.toFixed(2))} -> ${drawn[0]?.toward?.map((v) => v.toFixed(2))}, ${drawn[0]?.length} mm)`);
    await page.waitForFunction(() => document.querySelector('#threads li[data-thread="thread1"]')?.classList.contains('valid'));
    check((await page.evaluate(() => window.facetwinPlan.state.threads))[0].check?.valid === true, 'the drawn thread is checked valid by the server');
    // Turned by its end's handle (the end is 28 mm along the diagonal): now along +x, 26 mm.
    const endOf = (t) => { const d = t.toward.map((v, k) => v - t.first_cone[k]); const n = Math.hypot(...d); return t.first_cone.map((v, k) => v + (d[k] / n) * t.length); };
    await dragOn(endOf(drawn[0]), [16, 10, 12]);
    drawn = await page.evaluate(() => window.facetwinPlan.state.threads);
    check(drawn.length === 1 && near(drawn[0].first_cone, [-10, 10, 12], 0.3) && near(drawn[0].toward, [16, 10, 12], 0.3) && drawn[0].length === 26,
      `dragging the end's handle turns and stretches the thread (-> ${drawn[0].toward.map((v) => v.toFixed(2))}, ${drawn[0].length} mm)`);
    await page.waitForFunction(() => window.facetwinPlan.state.threads[0].check?.valid === true);
    // Turned by the handle toward the block's left edge (x = -20 mm): its cones (4, 8 mm apart)
    // leave the block, and it keeps the shortest length its cones allow (24 mm): marked invalid
    // with the scenario stage's reason before anything runs.
    await dragOn(endOf(drawn[0]), [-18, 9, 12]);
    await page.waitForFunction(() => document.querySelector('#threads li[data-thread="thread1"]')?.classList.contains('invalid'));
    const verdict = await page.textContent('#threads li[data-thread="thread1"] .verdict');
    check(/hypodermis|outside the mesh/.test(verdict), `a thread turned off the block on the 3D skin is marked invalid with the reason: ${verdict}`);
    drawn = await page.evaluate(() => window.facetwinPlan.state.threads);
    check(drawn[0].check?.valid === false && drawn[0].length === 24, `the page holds the invalid verdict (the 3D view draws the thread red), ${drawn[0].length} mm`);
    // And back by the handle, which now lies off the skin (x = -33.8 mm): valid again.
    await dragOn(endOf(drawn[0]), [10, 30, 12]);
    await page.waitForFunction(() => document.querySelector('#threads li[data-thread="thread1"]')?.classList.contains('valid'));
    drawn = await page.evaluate(() => window.facetwinPlan.state.threads);
    check(near(drawn[0].toward, [10, 30, 12], 0.3) && drawn[0].length === 28, `turned back over the block by its end off the skin, it is valid again (-> ${drawn[0].toward.map((v) => v.toFixed(2))}, ${drawn[0].length} mm)`);
    await page.locator('#threads input[data-key=length]').fill('30');
    await page.locator('#threads input[data-key=length]').dispatchEvent('change');
    await page.locator('#threads input[data-key=force]').fill('1');
    await page.locator('#threads input[data-key=force]').dispatchEvent('change');
    const placed = await page.evaluate(() => window.facetwinPlan.state.threads[0]);
    check(Math.abs(placed.first_cone[0] + 10) < 1 && Math.abs(placed.toward[1] - 30) < 1 && Math.abs(placed.first_cone[2] - 12) < 0.01 && placed.length === 30, `thread placed at the dragged points (${placed.first_cone} -> ${placed.toward}), 30 mm`);
    await page.click('#solve');
    await page.waitForFunction(() => ['done', 'failed', 'cancelled'].includes(window.facetwinPlan.lastJob?.state), null, { timeout: 120000 });
    const job = await page.evaluate(() => window.facetwinPlan.lastJob);
    check(job.state === 'done', `the solve job finished: ${job.state} ${job.error ?? ''}`);
    check(job.result.max_displacement_mm > 1e-3, `the tissue moved: ${job.result.max_displacement_mm} mm`);
    check((await page.textContent('#job-message')).includes('max displacement'), 'the page shows the result');
    check(await page.evaluate(() => document.querySelector('#progress').value) === 1, 'the progress bar is full');
    check((await page.getAttribute('#threads li[data-thread="thread1"]', 'class')).includes('valid'), 'the thread over the block was checked valid');

    // An invalid placement is shown before anything runs: a second thread running off the block.
    const jobsBefore = await page.locator('#jobs li').count();
    await page.mouse.click(...at(15, 10));
    await page.mouse.click(...at(40, 10));
    await page.waitForFunction(() => document.querySelector('#threads li[data-thread="thread2"]')?.classList.contains('invalid'));
    const why = await page.textContent('#threads li[data-thread="thread2"] .verdict');
    check(/thread2/.test(why) && /hypodermis|outside the mesh/.test(why), `the thread off the block is marked invalid with the reason: ${why}`);
    check(await page.locator('#threads li[data-thread="thread1"].valid').count() === 1, 'the first thread stays valid');
    await page.click('#train');
    await page.waitForFunction(() => document.querySelector('#error').textContent.includes('placement is invalid'));
    check(await page.locator('#jobs li').count() === jobsBefore, `the training was refused before any job started: ${await page.textContent('#error')}`);
    await page.locator('#threads li[data-thread="thread2"] button').click();
    await page.waitForFunction(() => document.querySelector('#placement').textContent.includes('every thread'));
    const remaining = await page.evaluate(() => window.facetwinPlan.state.threads);
    check(remaining.length === 1 && remaining.every((t) => t.check?.valid === true), 'with the invalid thread removed the placement is valid again');

    // Train a ROM of thread1.force over 0..2 N on the block: progress streamed, then the ROM in
    // the consultation view.
    const trainStart = Date.now();
    await page.fill('#train-max', '2');
    await page.fill('#train-tolerance', '0.001');
    await page.fill('#train-budget', '14');
    await page.click('#train');
    await page.waitForFunction(() => window.facetwinPlan.lastJob?.spec.kind === 'train' && ['done', 'failed', 'cancelled'].includes(window.facetwinPlan.lastJob.state), null, { timeout: 120000 });
    const trained = await page.evaluate(() => window.facetwinPlan.lastJob);
    const trainSeconds = (Date.now() - trainStart) / 1000;
    check(trained.state === 'done', `the train job finished: ${trained.state} ${trained.error ?? ''} (${trainSeconds.toFixed(1)} s from the click)`);
    const seen = await page.evaluate((id) => window.facetwinPlan.seen.filter((e) => e.id === id), trained.id);
    check(seen.some((e) => /^solve \d+ of at most 14/.test(e.message)), `the solve count was streamed (${seen.length} events)`);
    check(seen.some((e) => /held-out max error/.test(e.message)), 'the held-out error was streamed');
    check(trained.outputs.some((o) => o.endsWith('rom.ftr')), `the ROM is a result: ${trained.outputs.join(', ')}`);
    const trainingText = await page.textContent('#training');
    check(/held-out max error/.test(trainingText) && /modes/.test(trainingText), `the page shows the training's figures: ${trainingText}`);
    await page.waitForSelector('#consultation:not([hidden])');
    const frame = await (await page.$('#consult')).contentFrame();
    await frame.waitForFunction(() => window.facetwin && document.querySelectorAll('#inputs input[type=range]').length > 0, null, { timeout: 60000 });
    const inputs = await frame.evaluate(() => window.facetwin.inputs());
    check(inputs.length === 1 && inputs[0].name === 'thread1.force' && inputs[0].max === 2, `the consultation view shows the ROM's slider: ${JSON.stringify(inputs)}`);
    check(await frame.locator('#error').isHidden(), 'no error in the consultation view');
    check(!(await frame.evaluate(() => location.href)).includes('token'), 'the framed page\'s URL carries no token');
    check((await page.getAttribute('#consult-link', 'href')).startsWith('blob:'), 'the ROM can be downloaded from the page');
    const before = await frame.evaluate(() => window.facetwin.landmarks());
    const slider = frame.locator('[id="input-thread1.force"]');
    await slider.focus();
    await page.keyboard.press('End');
    const moved = await frame.evaluate(() => window.facetwin.inputs());
    check(Math.abs(moved[0].value - 2) < 1e-9, `End moved the slider to 2 N (from ${inputs[0].value} N)`);
    const after = await frame.evaluate(() => window.facetwin.landmarks());
    check(Math.abs(after.skin_centre.magnitude - before.skin_centre.magnitude) > 1e-3, `moving the slider moves the skin over the thread (${before.skin_centre.magnitude.toFixed(3)} -> ${after.skin_centre.magnitude.toFixed(3)} mm)`);
    const shown = Number(await frame.locator('#landmarks tr[data-landmark="skin_centre"] td').first().textContent());
    check(Math.abs(shown - after.skin_centre.magnitude) < 0.006, `the readout (${shown} mm) is the evaluator's`);

    // Fit the block to a scan with a bump: the QA figures beside the slices, the fitted skin's
    // outline over the coronal slice through the bump (y = 10 mm is coronal slice 25; the fitted
    // skin there is at z = 12.8 mm, voxel k = 18.4, canvas row 23 - 18.4 = 4.6 at x = 0, column 24).
    const scan = join(scratch, 'scan.obj');
    bumpedSkin(scan);
    await page.setInputFiles('#upload', scan);
    await page.waitForFunction(() => [...document.querySelector('#fit-source').options].some((o) => o.value === 'scan.obj'));
    await page.selectOption('#fit-source', 'scan.obj');
    await page.selectOption('#model', 'block.json');
    await page.click('#fit');
    await page.waitForFunction(() => window.facetwinPlan.lastJob?.spec.kind === 'fit' && ['done', 'failed', 'cancelled'].includes(window.facetwinPlan.lastJob.state), null, { timeout: 120000 });
    const fitted = await page.evaluate(() => window.facetwinPlan.lastJob);
    check(fitted.state === 'done', `the fit job finished: ${fitted.state} ${fitted.error ?? ''}`);
    await page.waitForSelector('#qa:not([hidden])');
    const qa = await page.textContent('#qa-figures');
    check(/model skin to patient/.test(qa) && /min scaled/.test(qa), `the fit's QA figures are shown: ${qa}`);
    check(/^status\s*(ok|doubtful|failed)/.test(qa), `the QA leads with the fit's status: ${qa}`);
    check(/method\s*surface/.test(qa), `the QA says which fit ran (a scan: the surface fit): ${qa}`);
    check(/patient skin to model\s*p95 \d+\.\d\d mm, max \d+\.\d\d mm \(\d+ vertices\)/.test(qa), `the QA gives the other direction too, the patient's skin to the model's: ${qa}`);
    check((await page.inputValue('#outline')).endsWith('fitted.json'), 'the fitted model is outlined');
    await page.locator('figure[data-plane=coronal] input').fill('25');
    const outlined = () => page.evaluate(() => {
      const c = document.querySelector('figure[data-plane=coronal] canvas');
      const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      const rows = [];
      for (let y = 0; y < c.height; y += 1) {
        const p = 4 * (y * c.width + 24);
        if (d[p + 1] - d[p] > 40) rows.push(y);
      }
      return rows;
    });
    await page.waitForFunction(() => document.querySelector('figure[data-plane=coronal] .index').textContent === '25');
    await page.waitForTimeout(300);
    const rows = await outlined();
    check(rows.length > 0 && rows.every((y) => y >= 3 && y <= 6), `the outline crosses x = 0 at the bump's height, canvas rows ${rows}`);
    if (args.out) {
      mkdirSync(args.out, { recursive: true });
      await page.screenshot({ path: join(args.out, 'plan.png'), fullPage: true });
    }
    await page.reload();
    await page.evaluate(() => window.facetwinPlan.ready);
    await page.waitForFunction(() => [...document.querySelectorAll('#jobs li')].filter((li) => li.textContent.includes('done')).length === 3);
    check(await page.locator('#jobs li button', { hasText: 'view' }).count() === 1, 'after a reload the finished solve, train and fit jobs are listed, the ROM with a view button');
    check(errors.length === 0, `no page errors (${errors.join('; ')})`);
    console.log(`plan e2e: passed in ${((Date.now() - began) / 1000).toFixed(1)} s (training ${trainSeconds.toFixed(1)} s)`);
  } finally {
    await browser?.close();
    server.kill();
    rmSync(scratch, { recursive: true, force: true });
  }
}

main().catch((error) => { console.error(error); process.exit(1); });
