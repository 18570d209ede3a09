// End-to-end test of the facetwin page: starts `facetwin serve` with a ROM on a free loopback
// port, opens the page in headless Chromium (playwright-core, the system's /usr/bin/chromium),
// waits for window.facetwin.ready, moves a slider with the keyboard, checks the readouts against
// the page API, checks that a bad file shows the decoder's error, times compute per input change
// and saves a screenshot (out/e2e.png) of the face.
//
//   node tests/e2e/e2e.mjs --bin target/debug/facetwin --rom ROM.ftr [--bench-rom BIG.ftr]
//                          [--native-bench target/release/examples/rom_bench]
//                          [--out out] [--backend auto|webgpu|webgl2] [--compositor vulkan|gl]
//                          [--url http://127.0.0.1:PORT/?rom=rom/ROM.ftr]
//
// The page must show ROM.ftr: its vertex and mode counts and creation time are the ones
// `facetwin rom info` reads from the file, and the left commissure's displacement with the first
// input at its maximum is the one `facetwin rom eval` computes natively.
//
// --url drives a page already served (`facetwin serve ROM.ftr`, e.g. by scripts/demo.sh
// --check) instead of starting a server; ROM.ftr is then the file that server serves.
//
// --bench-rom times BIG.ftr in the page: `timeUpdate(200)` (all the CPU work of a slider move)
// and `timeEvaluate(200)` (the ROM evaluation alone), 5 runs each; --native-bench then runs the
// native evaluator (examples/rom_bench.rs) on the same file in the same run, the same 200-change
// sweep, so the two figures share the machine's load. Printed as `BENCH {json}`, written to
// OUT/e2e-bench.json.
//
// --compositor gl leaves Chromium's compositor on ANGLE/GL, where a WebGPU canvas cannot be
// shown and its device is lost at the first present: with --backend auto the page must then
// fall back to WebGL2 by itself and say so (the default, vulkan, composites WebGPU canvases).
//
// Exit code 0 when every check passes; each failed check is printed.

import { execFileSync, spawn } from 'node:child_process';
import { mkdirSync, writeFileSync } from 'node:fs';
import { loadavg } from 'node:os';
import { basename, join, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const args = parseArgs(process.argv.slice(2));
const root = resolve(new URL('../..', import.meta.url).pathname);
const bin = resolve(args.bin ?? join(root, 'target/debug/facetwin'));
const out = resolve(args.out ?? join(root, 'out'));
const backend = args.backend ?? 'auto';
const compositor = args.compositor ?? 'vulkan';
if (!['vulkan', 'gl'].includes(compositor)) fail(`--compositor ${compositor}: use vulkan or gl`);
if (!args.rom) fail('usage: e2e.mjs --rom ROM.ftr [--bin FACETWIN] [--out DIR] [--bench-rom ROM.ftr]');
mkdirSync(out, { recursive: true });

const failures = [];
function check(condition, message) {
  if (condition) {
    console.log(`ok   ${message}`);
  } else {
    console.log(`FAIL ${message}`);
    failures.push(message);
  }
}

function fail(message) {
  console.error(message);
  process.exit(2);
}

function parseArgs(list) {
  const parsed = {};
  for (let i = 0; i < list.length; i += 2) parsed[list[i].replace(/^--/, '').replace(/-(.)/g, (_, c) => c.toUpperCase())] = list[i + 1];
  return parsed;
}

// Starts the server and resolves with its JSON announcement ({url, port, roms}).
function startServer(roms) {
  const server = spawn(bin, ['serve', '--port', '0', '--json', '--www', join(root, 'www'), '--pkg', join(root, 'pkg'), ...roms], {
    stdio: ['ignore', 'pipe', 'inherit'],
  });
  const announced = new Promise((resolveUrl, reject) => {
    let buffered = '';
    server.stdout.on('data', (chunk) => {
      buffered += chunk;
      const line = buffered.split('\n')[0];
      if (buffered.includes('\n')) {
        try { resolveUrl(JSON.parse(line)); } catch (error) { reject(new Error(`facetwin serve printed ${line}`)); }
      }
    });
    server.on('exit', (code) => reject(new Error(`facetwin serve exited with ${code}`)));
    setTimeout(() => reject(new Error('facetwin serve did not print its URL within 20 s')), 20000);
  });
  return { server, announced };
}

const CHROMIUM_ARGS = [
  '--no-sandbox',
  '--disable-dev-shm-usage',
  '--enable-unsafe-webgpu',
  '--use-angle=swiftshader',
  '--enable-unsafe-swiftshader',
  '--disable-background-networking',
  '--disable-component-update',
  '--no-first-run',
  '--disable-default-apps',
  '--disable-sync',
];
// The compositor on Vulkan (SwiftShader) too: with ANGLE/GL compositing the WebGPU canvas's
// swap-chain image cannot be shared with the compositor ("Could not find
// SharedImageBackingFactory ... WebgpuSwapChainTexture" in the GPU process), so the first present
// loses the WebGPU device and every later buffer creation or map fails.
const VULKAN_COMPOSITOR_ARGS = ['--enable-features=Vulkan', '--use-vulkan=swiftshader'];

// A server already running at --url: its announcement as startServer gives it.
function runningServer(url) {
  const { port } = new URL(url);
  return { server: { kill: () => {} }, announced: Promise.resolve({ url, port: Number(port), roms: [basename(args.rom)] }) };
}

function facetwinJson(...command) {
  return JSON.parse(execFileSync(bin, command, { encoding: 'utf8' }));
}

async function main() {
  const roms = [args.rom, ...(args.benchRom ? [args.benchRom] : [])].map((p) => resolve(p));
  if (args.url && args.benchRom) fail('--bench-rom needs the server e2e.mjs starts: drop --url');
  const { server, announced } = args.url ? runningServer(args.url) : startServer(roms);
  let browser;
  try {
    const { url, port, roms: served } = await announced;
    console.log(`facetwin serve: ${url}`);
    browser = await chromium.launch({ executablePath: args.chromium ?? '/usr/bin/chromium', headless: true, args: [...CHROMIUM_ARGS, ...(compositor === 'vulkan' ? VULKAN_COMPOSITOR_ARGS : [])] });
    const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
    const origin = `http://127.0.0.1:${port}`;
    const foreign = [];
    const consoleErrors = [];
    page.on('request', (request) => {
      const target = request.url();
      if (!target.startsWith(`${origin}/`) && !target.startsWith('blob:') && !target.startsWith('data:')) foreign.push(target);
    });
    page.on('console', (message) => {
      if (message.type() === 'error') {
        consoleErrors.push(message.text());
        console.log(`page console error: ${message.text()}`);
      }
    });
    page.on('pageerror', (error) => consoleErrors.push(String(error)));

    const pageUrl = backend === 'auto' ? url : `${url}&backend=${backend}`;
    await page.goto(pageUrl);
    await page.evaluate(() => window.facetwin.ready);
    const usedBackend = await page.evaluate(() => window.facetwin.backend());
    console.log(`backend: ${usedBackend}`);
    check(['WebGPU', 'WebGL2'].includes(usedBackend), `the page runs on a GPU backend (${usedBackend})`);
    const notice = await page.evaluate(() => window.facetwin.notice());
    if (backend === 'webgpu' || backend === 'webgl2') {
      check(usedBackend === { webgpu: 'WebGPU', webgl2: 'WebGL2' }[backend], `the page uses the backend asked for (${backend})`);
    } else if (compositor === 'vulkan') {
      check(usedBackend === 'WebGPU', `auto-detection picks WebGPU where the browser can show it (${usedBackend})`);
    } else {
      check(usedBackend === 'WebGL2' && /WebGPU/.test(notice), `a WebGPU device lost at the first frame falls back to WebGL2 and says so: ${notice}`);
    }
    check((await page.locator('#error').isHidden()), 'no error is shown after loading the ROM');
    check((await page.locator('#drop').isHidden()), 'the drop overlay is hidden until a file is dragged');
    const info = facetwinJson('rom', 'info', roms[0], '--json');
    const loaded = await page.evaluate(() => window.facetwin.summary());
    check(loaded.vertices === info.skin.vertices && loaded.modes === info.modes.count && loaded.provenance.created_utc === info.provenance.created_utc,
      `the page shows ${basename(roms[0])}: ${loaded.vertices} vertices (file ${info.skin.vertices}), ${loaded.modes} modes (file ${info.modes.count}), created ${loaded.provenance.created_utc} (file ${info.provenance.created_utc})`);

    const inputs = await page.evaluate(() => window.facetwin.inputs());
    check(inputs.length > 0, `the ROM has ${inputs.length} inputs with sliders`);
    check((await page.locator('#inputs input[type=range]').count()) === inputs.length, 'one slider per input');
    const before = await page.evaluate(() => window.facetwin.landmarks());
    const commissure = Object.keys(before).find((name) => /cheilion_left|commissure_left/i.test(name));
    check(commissure !== undefined, `the ROM has a left lip commissure landmark (${Object.keys(before).join(', ')})`);

    // Move the first slider to its maximum with the keyboard (controls are keyboard reachable).
    const first = inputs[0];
    // Attribute selector: real input names carry dots (thread1.force), which `#id` would misread.
    const slider = page.locator(`[id="input-${first.name}"]`);
    await page.evaluate(() => window.facetwin.view('front'));
    await shot(page, 'before the slider');
    await slider.focus();
    await page.keyboard.press('End');
    await shot(page, 'after the slider');
    const reshaped = await differing(page, 'before the slider', 'after the slider');
    check(reshaped > 0.02, `moving ${first.name} to its maximum changes the face drawn (${(100 * reshaped).toFixed(1)}% of pixels change)`);
    const moved = await page.evaluate(() => window.facetwin.inputs());
    check(Math.abs(moved[0].value - first.max) < 1e-9, `End moved ${first.name} to its maximum ${first.max} ${first.unit} (now ${moved[0].value})`);
    const after = await page.evaluate(() => window.facetwin.landmarks());
    if (commissure) {
      const row = page.locator(`#landmarks tr[data-landmark="${commissure}"] td`).first();
      const shown = Number(await row.textContent());
      check(Math.abs(shown - after[commissure].magnitude) < 0.006, `the ${commissure} readout (${shown} mm) is the evaluator's ${after[commissure].magnitude.toFixed(4)} mm`);
      const native = facetwinJson('rom', 'eval', roms[0], '--set', `${first.name}=${first.max}`, '--json').landmarks.find((l) => l.name === commissure);
      const gap = Math.hypot(after[commissure].x - native.ux, after[commissure].y - native.uy, after[commissure].z - native.uz);
      // Both evaluate in single precision: equal to about its rounding (1e-7 relative).
      const bound = 1e-7 * Math.hypot(native.ux, native.uy, native.uz) + 1e-9;
      check(gap <= bound, `the page's ${commissure} at ${first.name} = ${first.max} is the native evaluator's (${gap.toExponential(1)} mm apart, bound ${bound.toExponential(1)} mm)`);
      check(Math.abs(after[commissure].magnitude - before[commissure].magnitude) > 1e-3, `moving ${first.name} moves the ${commissure} (${before[commissure].magnitude.toFixed(3)} -> ${after[commissure].magnitude.toFixed(3)} mm)`);
      const asymmetry = await page.locator('#asymmetry').textContent();
      check(/mm/.test(asymmetry), `the asymmetry readout shows a value: ${asymmetry}`);
    }
    const validation = await page.locator('#validation').textContent();
    check(/mm/.test(validation), `the validated error is shown: ${validation}`);

    // Typing a value outside the trained range is clamped and said so.
    const number = page.locator(`#inputs .input-row`).first().locator('input[type=number]');
    await number.fill(String(first.max * 10 + 1));
    await number.press('Enter');
    await number.blur();
    const clamped = await page.evaluate(() => window.facetwin.inputs()[0].value);
    check(Math.abs(clamped - first.max) < 1e-9, `a value above the range is clamped to ${first.max} (got ${clamped})`);
    check(/outside the trained range/.test(await page.locator('#clamped').textContent()), 'the clamping is reported on the page');

    const msPerChange = await page.evaluate(() => window.facetwin.timeUpdate(100));
    const summary = await page.evaluate(() => window.facetwin.summary());
    console.log(`timeUpdate(100): ${msPerChange.toFixed(4)} ms per change (${summary.vertices} vertices, ${summary.modes} modes, ${usedBackend})`);
    check(msPerChange > 0 && msPerChange < 50, `compute per change ${msPerChange.toFixed(3)} ms`);

    await checkDisplayToggles(page, summary);

    const drag = await measureDrag(page, first.name);
    console.log(`DRAG ${JSON.stringify({ backend: usedBackend, vertices: summary.vertices, ...drag })}`);
    check(Math.abs(drag.value_after_drag - first.max) < 0.02 * (first.max - first.min), `dragging the ${first.name} slider moves it across its range (to ${drag.value_after_drag})`);
    // A functional check (new faces are drawn during the drag), not a speed target: the frame
    // rate depends on the machine's load and on software rendering here, so it is printed (DRAG
    // above) and recorded in BENCHMARKS.md, never asserted.
    const drawnDuringDrag = Math.round(drag.frames_drawn_per_s * drag.seconds);
    check(drawnDuringDrag >= 3, `the face is redrawn while the slider is dragged (${drawnDuringDrag} new faces in ${drag.seconds} s: ${drag.frames_drawn_per_s} frames/s, animation frames ${drag.animation_frames_per_s}/s)`);

    // The page's own screenshot (an offscreen render read back: reliable on WebGPU headless).
    await page.evaluate(() => window.facetwin.view('front'));
    const png = await page.evaluate(async () => {
      const blob = await window.facetwin.screenshot();
      const bytes = new Uint8Array(await blob.arrayBuffer());
      let text = '';
      for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
      return btoa(text);
    }).catch((error) => { console.log(`page screenshot: ${error.message}`); return ''; });
    if (png) writeFileSync(join(out, 'e2e.png'), Buffer.from(png, 'base64'));
    check(png.length > 1000, `the page's screenshot (offscreen render) saved to out/e2e.png (${Math.round(png.length * 0.75 / 1024)} KiB)`);
    await page.screenshot({ path: join(out, 'e2e-page.png') });

    // A bad file shows the decoder's error on the page, and the previous ROM stays usable.
    const error = await page.evaluate(async () => {
      try { await window.facetwin.loadBytes(new Uint8Array([1, 2, 3, 4, 5, 6, 7, 8, 9]), 'broken.ftr'); return null; } catch (e) { return e.message; }
    });
    const shownError = await page.locator('#error').textContent();
    check(error !== null && /broken\.ftr/.test(shownError) && /ROM/.test(shownError), `a bad file is refused with the decoder's message: ${shownError}`);
    const stillThere = await page.evaluate(() => window.facetwin.inputs().length);
    check(stillThere === inputs.length, 'the previous ROM stays loaded after a bad file');
    const missing = await page.evaluate(async () => {
      try { await window.facetwin.load('rom/does-not-exist.ftr'); return null; } catch (e) { return e.message; }
    });
    check(missing !== null && /404/.test(missing), `a missing ROM URL is reported: ${missing}`);

    if (args.benchRom) {
      const name = served.find((n) => args.benchRom.endsWith(n));
      await page.evaluate((n) => window.facetwin.load(`rom/${n}`), name);
      const big = await page.evaluate(() => window.facetwin.summary());
      const load = loadavg()[0];
      const runs = async (what) => {
        const times = [];
        for (let run = 0; run < 5; run++) times.push(await page.evaluate((w) => window.facetwin[w](200), what));
        return times.sort((a, b) => a - b);
      };
      const times = await runs('timeUpdate');
      const evaluations = await runs('timeEvaluate');
      const bigFirst = (await page.evaluate(() => window.facetwin.inputs()))[0];
      const bigDrag = await measureDrag(page, bigFirst.name);
      const result = {
        backend: usedBackend, browser: browser.version(), load_average_1min: load,
        vertices: big.vertices, modes: big.modes, inputs: (await page.evaluate(() => window.facetwin.inputs())).length,
        changes_per_run: 200, ms_per_change_median_of_5: times[2], ms_per_change_runs: times,
        evaluate_ms_per_change_median_of_5: evaluations[2], evaluate_ms_per_change_runs: evaluations, drag: bigDrag,
      };
      if (args.nativeBench) {
        const text = execFileSync(resolve(args.nativeBench), [resolve(args.benchRom)], { encoding: 'utf8' });
        const line = text.split('\n').find((l) => l.startsWith('NATIVE '));
        if (!line) fail(`${args.nativeBench}: no NATIVE line in its output`);
        result.native = JSON.parse(line.slice(7));
        result.wasm_over_native_evaluation = evaluations[2] / result.native.ms_per_change_median;
      }
      check(times[2] > 0 && evaluations[2] > 0 && evaluations[2] <= times[2] * 1.5, `the benchmark ROM (${big.vertices} vertices) timed: ${times[2].toFixed(3)} ms per change, ${evaluations[2].toFixed(3)} ms of it evaluation`);
      console.log(`BENCH ${JSON.stringify(result)}`);
      writeFileSync(join(out, 'e2e-bench.json'), JSON.stringify(result, null, 2));
    }

    check(foreign.length === 0, `no request beyond the page's origin (${foreign.join(', ') || 'none'})`);
    // The missing-ROM check asks for a 404 on purpose; Chromium logs it.
    // With --compositor gl the WebGPU device is lost on purpose, and the page logs it.
    const expected = compositor === 'gl' ? /404 \(Not Found\)|WebGPU device was lost/ : /404 \(Not Found\)/;
    const unexpected = consoleErrors.filter((text) => !expected.test(text));
    check(unexpected.length === 0, `no console errors (${unexpected.join(' | ') || 'none'})`);
  } finally {
    if (browser) await browser.close();
    server.kill();
  }
  if (failures.length > 0) {
    console.log(`\n${failures.length} check(s) failed`);
    process.exit(1);
  }
  console.log('\nall end-to-end checks passed');
}

// Drags the first slider across its range with the mouse as a person would (120 moves, ~16 ms
// apart) and returns the frame rate: frames drawn (each a new face) and animation frames per
// second over the drag, and how far the slider moved.
async function measureDrag(page, inputName) {
  const slider = page.locator(`[id="input-${inputName}"]`);
  await page.evaluate((name) => window.facetwin.set(name, window.facetwin.inputs().find((i) => i.name === name).min), inputName);
  const box = await slider.boundingBox();
  const y = box.y + box.height / 2;
  const [left, right] = [box.x + 4, box.x + box.width - 4];
  await page.mouse.move(left, y);
  await page.mouse.down();
  const start = await page.evaluate(() => window.facetwin.frames());
  const moves = 120;
  for (let i = 1; i <= moves; i++) {
    await page.mouse.move(left + ((right - left) * i) / moves, y);
    await page.waitForTimeout(16);
  }
  const end = await page.evaluate(() => window.facetwin.frames());
  await page.mouse.up();
  const seconds = (end.at_ms - start.at_ms) / 1000;
  const value = await page.evaluate((name) => window.facetwin.inputs().find((i) => i.name === name).value, inputName);
  // The same sweep driven from inside the page, one slider step per animation frame (the input
  // events a drag gives, without the test driver's round trip per mouse move): the frame rate
  // the page reaches when every frame has a new face to draw.
  const scripted = await page.evaluate(async (name) => {
    const range = document.getElementById(`input-${name}`);
    const [min, max] = [Number(range.min), Number(range.max)];
    const start = window.facetwin.frames();
    const frames = 120;
    for (let i = 1; i <= frames; i++) {
      await new Promise((resolve) => requestAnimationFrame(resolve));
      range.value = String(min + ((max - min) * i) / frames);
      range.dispatchEvent(new Event('input', { bubbles: true }));
    }
    await new Promise((resolve) => requestAnimationFrame(resolve));
    const end = window.facetwin.frames();
    const s = (end.at_ms - start.at_ms) / 1000;
    return { seconds: s, drawn_per_s: (end.drawn - start.drawn) / s, animation_frames_per_s: (end.animationFrames - start.animationFrames) / s };
  }, inputName);
  return {
    seconds: Number(seconds.toFixed(3)),
    moves,
    frames_drawn_per_s: Number(((end.drawn - start.drawn) / seconds).toFixed(1)),
    animation_frames_per_s: Number(((end.animationFrames - start.animationFrames) / seconds).toFixed(1)),
    value_after_drag: value,
    scripted_seconds: Number(scripted.seconds.toFixed(3)),
    scripted_frames_drawn_per_s: Number(scripted.drawn_per_s.toFixed(1)),
    scripted_animation_frames_per_s: Number(scripted.animation_frames_per_s.toFixed(1)),
  };
}

// Keeps the page's own offscreen render as RGBA in the page (window.__shots[key]).
async function shot(page, key) {
  await page.evaluate(async (name) => {
    const bitmap = await createImageBitmap(await window.facetwin.screenshot());
    const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
    const context = canvas.getContext('2d');
    context.drawImage(bitmap, 0, 0);
    (window.__shots ??= {})[name] = context.getImageData(0, 0, canvas.width, canvas.height).data;
  }, key);
}

// Fraction of pixels whose colour differs clearly (summed channel difference > 24) between shots.
function differing(page, a, b) {
  return page.evaluate(([x, y]) => {
    const [p, q] = [window.__shots[x], window.__shots[y]];
    let n = 0;
    for (let i = 0; i < p.length; i += 4) {
      if (Math.abs(p[i] - q[i]) + Math.abs(p[i + 1] - q[i + 1]) + Math.abs(p[i + 2] - q[i + 2]) > 24) n++;
    }
    return n / (p.length / 4);
  }, [a, b]);
}

// The texture and colour-map switches, clicked as a person would, change the face as they say.
// A ROM with the patient's texture opens textured with the map off; the map is blended over the
// texture on demand. The first input is at its maximum here, so the skin has moved.
async function checkDisplayToggles(page, summary) {
  const texture = page.locator('#opt-texture');
  const colormap = page.locator('#opt-colormap');
  await page.evaluate(() => window.facetwin.view('front'));
  if (summary.texture) {
    check(await texture.isChecked() && !(await colormap.isChecked()), 'a textured ROM opens showing the patient texture, colour map off');
    await shot(page, 'texture');
    await colormap.check();
    await shot(page, 'texture+map');
    const blended = await differing(page, 'texture', 'texture+map');
    check(blended > 0.002, `the colour map toggle blends the map over the texture (${(100 * blended).toFixed(2)}% of pixels change)`);
    await colormap.uncheck();
    await shot(page, 'texture again');
    check(await differing(page, 'texture', 'texture again') === 0, 'turning the colour map off gives the textured face back exactly');
    await texture.uncheck();
    await shot(page, 'skin tone');
    const untextured = await differing(page, 'texture', 'skin tone');
    check(untextured > 0.05, `the texture toggle switches to the plain skin tone (${(100 * untextured).toFixed(1)}% of pixels change)`);
    await texture.check();
  } else {
    check(await texture.isDisabled(), 'a ROM without a texture leaves the texture switch disabled');
    await shot(page, 'map');
    await colormap.uncheck();
    await shot(page, 'no map');
    const mapped = await differing(page, 'map', 'no map');
    check(mapped > 0.02, `the colour map toggle changes the face (${(100 * mapped).toFixed(1)}% of pixels change)`);
    await colormap.check();
  }
}

main().catch((error) => {
  console.error(`e2e: ${error.stack ?? error}`);
  process.exit(1);
});
