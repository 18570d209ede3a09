// facetwin page: DOM, input and the window.facetwin API around the WebAssembly app (pkg/).
// Everything is fetched from this page's origin; nothing else is contacted.

import init, { FaceTwin, decodeJpeg } from './pkg/facetwin.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

let app = null;
// The backend the URL asked for ('auto' unless ?backend=); a lost WebGPU device falls back to
// WebGL2 when it is 'auto'.
const requestedBackend = params.get('backend') || 'auto';
// The ROM shown, so that the page can start over on a new canvas after a lost device.
let shownRom = null;
let recovering = false;
let stopResize = () => {};
// The app is borrowed mutably while an offscreen snapshot is read back: no frame meanwhile.
let snapshotting = false;
let sliders = new Map(); // input name -> { range, number }

// ---------- errors and status ----------

function showNotice(message) {
  const box = $('notice');
  box.textContent = message;
  box.hidden = !message;
}

function showError(message) {
  const box = $('error');
  box.textContent = message;
  box.hidden = !message;
}

function errorText(error) {
  if (error instanceof Error) return error.message;
  return String(error);
}

// ---------- loading ROM files ----------

async function loadBytes(bytes, name) {
  try {
    app.load(bytes);
  } catch (error) {
    const message = `${name}: ${errorText(error)}`;
    showError(message);
    throw new Error(message);
  }
  showError('');
  shownRom = { bytes, name };
  $('rom-name').textContent = name;
  await useTexture();
  buildSliders();
  refreshReadouts();
  return JSON.parse(app.summary());
}

async function useTexture() {
  const jpeg = app.texture_jpeg();
  const box = $('opt-texture');
  box.disabled = true;
  box.checked = false;
  if (!jpeg) return;
  try {
    app.set_texture(await decodeJpeg(jpeg));
    box.disabled = false;
    box.checked = true;
    // The patient's own face first; the colour map is blended over it on demand.
    $('opt-colormap').checked = false;
    app.set_option('colormap', false);
  } catch (error) {
    showError(`the ROM's texture cannot be decoded (${errorText(error)}); showing the skin tone`);
  }
}

async function loadUrl(url) {
  const target = new URL(url, location.href);
  if (target.origin !== location.origin) {
    const message = `${url}: only ROM files served beside the page can be opened (this page contacts no other site)`;
    showError(message);
    throw new Error(message);
  }
  let response;
  try {
    response = await fetch(target, { credentials: 'same-origin' });
  } catch (error) {
    const message = `${url}: cannot be fetched (${errorText(error)})`;
    showError(message);
    throw new Error(message);
  }
  if (!response.ok) {
    const message = `${url}: the server answered ${response.status} ${response.statusText}`;
    showError(message);
    throw new Error(message);
  }
  const bytes = new Uint8Array(await response.arrayBuffer());
  return loadBytes(bytes, decodeURIComponent(target.pathname.split('/').pop() || url));
}

async function loadFile(file) {
  const bytes = new Uint8Array(await file.arrayBuffer());
  return loadBytes(bytes, file.name);
}

// ---------- sliders ----------

function formatValue(value) {
  const abs = Math.abs(value);
  if (abs !== 0 && (abs < 0.01 || abs >= 1e4)) return value.toExponential(3);
  return Number(value.toPrecision(4)).toString();
}

function buildSliders() {
  const box = $('inputs');
  box.replaceChildren();
  sliders = new Map();
  for (const input of JSON.parse(app.inputs())) {
    const id = `input-${input.name}`;
    const row = document.createElement('div');
    row.className = 'input-row';
    const label = document.createElement('label');
    label.htmlFor = id;
    label.textContent = `${input.name} (${input.unit})`;
    const range = document.createElement('input');
    range.type = 'range';
    range.id = id;
    range.min = input.min;
    range.max = input.max;
    range.step = 'any';
    range.value = input.value;
    range.dataset.name = input.name;
    range.setAttribute('aria-valuetext', `${formatValue(input.value)} ${input.unit}`);
    const number = document.createElement('input');
    number.type = 'number';
    number.min = input.min;
    number.max = input.max;
    number.step = 'any';
    number.value = formatValue(input.value);
    number.setAttribute('aria-label', `${input.name} in ${input.unit}`);
    const bounds = document.createElement('span');
    bounds.className = 'muted small';
    bounds.textContent = `trained ${formatValue(input.min)} … ${formatValue(input.max)} ${input.unit}`;
    range.addEventListener('input', () => setInput(input.name, Number(range.value)));
    number.addEventListener('change', () => setInput(input.name, Number(number.value)));
    row.append(label, range, number, bounds);
    box.append(row);
    sliders.set(input.name, { range, number, unit: input.unit });
  }
  $('reset-inputs').disabled = sliders.size === 0;
}

function setInput(name, value) {
  if (!app) throw new Error('the app is not ready');
  if (typeof value !== 'number' || Number.isNaN(value)) {
    throw new Error(`${name}: ${value} is not a number`);
  }
  const used = app.set(name, value);
  const slider = sliders.get(name);
  if (slider) {
    slider.range.value = used;
    slider.number.value = formatValue(used);
    slider.range.setAttribute('aria-valuetext', `${formatValue(used)} ${slider.unit}`);
  }
  refreshReadouts();
  return used;
}

// ---------- readouts ----------

function landmarkMap() {
  const out = {};
  for (const l of JSON.parse(app.landmarks())) {
    out[l.name] = { x: l.displacement[0], y: l.displacement[1], z: l.displacement[2], magnitude: l.magnitude };
  }
  return out;
}

function refreshReadouts() {
  const summary = JSON.parse(app.summary());
  if (!summary) return;
  const body = $('landmarks');
  body.replaceChildren();
  for (const l of JSON.parse(app.landmarks())) {
    const row = document.createElement('tr');
    row.dataset.landmark = l.name;
    for (const text of [l.name, l.magnitude.toFixed(2), ...l.displacement.map((v) => v.toFixed(2))]) {
      const cell = document.createElement(row.children.length === 0 ? 'th' : 'td');
      if (row.children.length === 0) cell.scope = 'row';
      cell.textContent = text;
      row.append(cell);
    }
    body.append(row);
  }
  const a = summary.asymmetry;
  $('asymmetry').textContent = a
    ? `${Math.abs(a.magnitude_difference_mm).toFixed(2)} mm (${a.magnitude_difference_mm >= 0 ? 'left' : 'right'} moves more); mirrored difference ${a.mirrored_difference_mm.toFixed(2)} mm`
    : 'this ROM names no lip commissures (cheilion_left / cheilion_right)';
  $('validation').textContent = validationText(summary.validation, summary.tolerance_mm);
  $('timing').textContent = `${summary.last_compute_ms.toFixed(2)} ms (${summary.vertices} vertices, ${summary.modes} modes)`;
  $('clamped').textContent = summary.clamped
    .map((c) => `${c.name}: ${formatValue(c.requested)} is outside the trained range, ${formatValue(c.used)} used`)
    .join('; ');
  $('full-scale').value = formatValue(summary.full_scale_mm);
  drawLegend(summary.full_scale_mm);
  $('about').textContent = `${summary.provenance.model}; ${summary.provenance.scenario}; written by facetwin ${summary.provenance.tool_version} on ${summary.provenance.created_utc}.`;
}

function drawLegend(fullScale) {
  const stops = JSON.parse(FaceTwin.colormap_stops());
  const css = stops.map(([r, g, b], i) => `rgb(${r} ${g} ${b}) ${(100 * i / (stops.length - 1)).toFixed(1)}%`);
  $('legend-bar').style.background = `linear-gradient(to right, ${css.join(', ')})`;
  const ticks = $('legend-ticks');
  ticks.replaceChildren();
  for (let i = 0; i <= 4; i++) {
    const tick = document.createElement('span');
    tick.textContent = formatValue(fullScale * i / 4);
    ticks.append(tick);
  }
}

// ---------- camera input ----------

function attachCamera(canvas) {
  const pointers = new Map();
  let pinch = null;
  canvas.addEventListener('contextmenu', (e) => e.preventDefault());
  canvas.addEventListener('pointerdown', (e) => {
    canvas.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, { x: e.clientX, y: e.clientY, button: e.button, shift: e.shiftKey });
    pinch = null;
  });
  const release = (e) => { pointers.delete(e.pointerId); pinch = null; };
  canvas.addEventListener('pointerup', release);
  canvas.addEventListener('pointercancel', release);
  canvas.addEventListener('pointermove', (e) => {
    const p = pointers.get(e.pointerId);
    if (!p || !app) return;
    const dx = e.clientX - p.x;
    const dy = e.clientY - p.y;
    p.x = e.clientX;
    p.y = e.clientY;
    if (pointers.size >= 2) {
      // Two fingers: the distance between them zooms, their midpoint pans.
      const [a, b] = [...pointers.values()];
      const distance = Math.hypot(a.x - b.x, a.y - b.y);
      const mid = { x: (a.x + b.x) / 2, y: (a.y + b.y) / 2 };
      if (pinch) {
        if (distance > 0 && pinch.distance > 0) app.zoom(pinch.distance / distance);
        app.pan(mid.x - pinch.mid.x, mid.y - pinch.mid.y);
      }
      pinch = { distance, mid };
    } else if (p.button === 2 || p.button === 1 || p.shift || e.shiftKey) {
      app.pan(dx, dy);
    } else {
      app.orbit(dx, dy);
    }
  });
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    if (app) app.zoom(Math.exp(e.deltaY * 0.001));
  }, { passive: false });
  canvas.addEventListener('keydown', (e) => {
    if (!app) return;
    const step = 20;
    const move = e.shiftKey ? (dx, dy) => app.pan(dx, dy) : (dx, dy) => app.orbit(dx, dy);
    const actions = {
      ArrowLeft: () => move(-step, 0),
      ArrowRight: () => move(step, 0),
      ArrowUp: () => move(0, -step),
      ArrowDown: () => move(0, step),
      '+': () => app.zoom(0.9),
      '=': () => app.zoom(0.9),
      '-': () => app.zoom(1 / 0.9),
      f: () => app.reset_view('front'),
      l: () => app.reset_view('left'),
      r: () => app.reset_view('right'),
    };
    const action = actions[e.key] ?? actions[e.key.toLowerCase()];
    if (action) {
      e.preventDefault();
      action();
    }
  });
}

function attachResize(canvas) {
  const fit = () => {
    const ratio = window.devicePixelRatio || 1;
    const width = Math.max(1, Math.round(canvas.clientWidth * ratio));
    const height = Math.max(1, Math.round(canvas.clientHeight * ratio));
    if (canvas.width !== width || canvas.height !== height) {
      canvas.width = width;
      canvas.height = height;
    }
    if (app) app.resize(width, height);
  };
  const observer = new ResizeObserver(fit);
  observer.observe(canvas);
  fit();
  return () => observer.disconnect();
}

// Animation frames seen and frames drawn (for the frame-rate figure of a scripted drag).
const frameCounters = { animationFrames: 0, drawn: 0 };

function renderLoop() {
  const frame = () => {
    frameCounters.animationFrames++;
    try {
      if (app && !recovering && !snapshotting) {
        const lost = app.lost();
        if (lost) {
          recoverFromLostDevice(lost);
        } else if (app.needs_redraw()) {
          app.render();
          frameCounters.drawn++;
        }
      }
    } catch (error) {
      showError(`drawing failed: ${errorText(error)}`);
    }
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
}

const nextFrame = () => new Promise((resolve) => requestAnimationFrame(resolve));

// Opens the app on `canvas`, draws and presents a first frame and checks that the device
// survived it: headless Chromium with GL compositing, for one, loses a WebGPU device at the
// first present of its canvas.
async function openApp(canvas, backend) {
  stopResize();
  stopResize = attachResize(canvas);
  const created = await FaceTwin.create(canvas, backend);
  try {
    created.resize(canvas.width, canvas.height);
    created.render();
    await nextFrame();
    await nextFrame();
    await created.check_device();
  } catch (error) {
    created.free();
    throw error;
  }
  attachCamera(canvas);
  $('backend').textContent = created.backend();
  $('backend').title = `graphics backend: ${created.adapter()}`;
  return created;
}

// A canvas that handed out a "webgpu" context never gives a "webgl2" one: a new element.
function replaceCanvas() {
  const old = $('view');
  const fresh = old.cloneNode(false);
  old.replaceWith(fresh);
  return fresh;
}

// The device was lost while the page ran: start over on a new canvas (WebGL2 unless WebGPU was
// asked for), with the same ROM, inputs and display options.
async function recoverFromLostDevice(reason) {
  recovering = true;
  const was = app.backend();
  const inputs = JSON.parse(app.inputs());
  app.free();
  app = null;
  const backend = requestedBackend === 'auto' ? 'webgl2' : requestedBackend;
  try {
    app = await openApp(replaceCanvas(), backend);
    if (shownRom) {
      await loadBytes(shownRom.bytes, shownRom.name);
      for (const input of inputs) setInput(input.name, input.value);
      applyDisplayOptions();
    }
    showNotice(`${reason}; the page now draws with ${app.backend()} (was ${was})`);
  } catch (error) {
    showError(`${reason}, and the page cannot start over: ${errorText(error)}`);
  } finally {
    recovering = false;
  }
}

const DISPLAY_OPTIONS = ['colormap', 'texture', 'threads', 'landmarks', 'ghost', 'before'];

function applyDisplayOptions() {
  for (const name of DISPLAY_OPTIONS) {
    const box = $(`opt-${name}`);
    if (!box.disabled) app.set_option(name, box.checked);
  }
}

// ---------- controls ----------

function attachControls() {
  $('file').addEventListener('change', async (e) => {
    const file = e.target.files[0];
    if (file) await loadFile(file).catch(() => {});
  });
  let dragDepth = 0;
  window.addEventListener('dragenter', (e) => { e.preventDefault(); dragDepth++; $('drop').hidden = false; });
  window.addEventListener('dragleave', () => { if (--dragDepth <= 0) { dragDepth = 0; $('drop').hidden = true; } });
  window.addEventListener('dragover', (e) => e.preventDefault());
  window.addEventListener('drop', async (e) => {
    e.preventDefault();
    dragDepth = 0;
    $('drop').hidden = true;
    const file = e.dataTransfer.files[0];
    if (file) await loadFile(file).catch(() => {});
  });
  for (const button of document.querySelectorAll('[data-view]')) {
    button.addEventListener('click', () => app && app.reset_view(button.dataset.view));
  }
  for (const name of DISPLAY_OPTIONS) {
    const box = $(`opt-${name}`);
    box.addEventListener('change', () => app && app.set_option(name, box.checked));
  }
  $('full-scale').addEventListener('change', (e) => {
    const mm = Number(e.target.value);
    if (app && mm > 0) {
      app.set_full_scale_mm(mm);
      drawLegend(app.full_scale_mm());
    }
  });
  $('reset-inputs').addEventListener('click', () => {
    app.reset_inputs();
    buildSliders();
    refreshReadouts();
  });
  $('screenshot').addEventListener('click', async () => {
    const blob = await screenshot().catch((error) => showError(`screenshot failed: ${errorText(error)}`));
    if (!blob) return;
    const link = document.createElement('a');
    link.href = URL.createObjectURL(blob);
    link.download = 'facetwin.png';
    link.click();
    setTimeout(() => URL.revokeObjectURL(link.href), 10000);
  });
}

async function screenshot() {
  snapshotting = true;
  let pixels;
  try {
    pixels = await app.snapshot();
  } finally {
    snapshotting = false;
  }
  const width = app.width();
  const height = app.height();
  const canvas = document.createElement('canvas');
  canvas.width = width;
  canvas.height = height;
  canvas.getContext('2d').putImageData(new ImageData(new Uint8ClampedArray(pixels.buffer, pixels.byteOffset, pixels.byteLength), width, height), 0, 0);
  return new Promise((resolve, reject) => canvas.toBlob((b) => (b ? resolve(b) : reject(new Error('PNG encoding failed'))), 'image/png'));
}

// ---------- start ----------

async function start() {
  await init();
  try {
    app = await openApp($('view'), requestedBackend);
  } catch (error) {
    // Forced backends fail plainly; 'auto' that got a WebGPU device the browser cannot show
    // tries WebGL2 on a new canvas.
    if (requestedBackend !== 'auto') throw error;
    app = await openApp(replaceCanvas(), 'webgl2');
    showNotice(`WebGPU does not work here (${errorText(error)}); the page draws with WebGL2`);
  }
  attachControls();
  renderLoop();
  const rom = params.get('rom');
  if (rom) await loadUrl(rom).catch(() => {});
}

const ready = start().catch((error) => {
  showError(`facetwin cannot start: ${errorText(error)}`);
  $('backend').textContent = 'no GPU';
  throw error;
});

window.facetwin = {
  ready,
  load: (url) => loadUrl(url),
  loadBytes: (bytes, name = 'ROM') => loadBytes(bytes, name),
  inputs: () => JSON.parse(app.inputs()).map(({ name, unit, min, max, value }) => ({ name, unit, min, max, value })),
  set: (name, value) => setInput(name, value),
  landmarks: () => landmarkMap(),
  summary: () => JSON.parse(app.summary()),
  timeUpdate: (n = 100) => app.time_update(n),
  timeEvaluate: (n = 100) => app.time_evaluate(n),
  backend: () => app.backend(),
  notice: () => ($('notice').hidden ? '' : $('notice').textContent),
  frames: () => ({ ...frameCounters, at_ms: performance.now() }),
  screenshot: () => screenshot(),
  option: (name, on) => app.set_option(name, on),
  view: (name) => app.reset_view(name),
};

/// What the ROM file states of its error, and what the figure rests on: random inputs the
/// training never chose from (files that say so), else the training plan's held-out points.
function validationText(v, tolerance) {
  const figures = `max error ${v.max_error_mm.toPrecision(3)} mm, p95 ${v.p95_error_mm.toPrecision(3)} mm`;
  if (v.kind === 'latin_hypercube' && v.samples > 0) {
    return `${figures} on ${v.samples} random inputs (seed ${v.seed}; tolerance ${tolerance} mm)`;
  }
  if (v.held_out_samples > 0) {
    return `${figures} on ${v.held_out_samples} held-out solves the training chose among, not random inputs (tolerance ${tolerance} mm)`;
  }
  return `not validated against full solves (${v.stop_reason.replaceAll('_', ' ')}); tolerance ${tolerance} mm`;
}
