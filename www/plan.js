// The planning page: CT slices with window/level from the local server and the patient's skin in
// 3D (www/skin3d.js: the model's, a scan's or the CT's surface from the server), landmarks placed
// on either and saved as 3D Slicer .mrk.json in the case, threads placed by two clicks (or one drag
// on the 3D skin, turned by their end's handle) and checked against the case's model by the
// server (invalid ones marked with the reason), solved or trained into a ROM as a
// background job with its progress streamed, and the trained ROM opened in the consultation view
// (index.html in a frame, handed the ROM's bytes) below the slices. Talks only to the server that
// served it, with the token from the URL fragment (#token=...), which the browser never sends
// anywhere.

import { SkinView } from './skin3d.js';

const token = new URLSearchParams(location.hash.slice(1)).get('token') ?? '';
const $ = (selector) => document.querySelector(selector);
const PLANES = { axial: [0, 1, 2], coronal: [0, 2, 1], sagittal: [1, 2, 0] };

const state = {
  caseName: null,
  files: [],
  volume: null, // {path, dims, spacing, affine, inverse}
  index: { axial: 0, coronal: 0, sagittal: 0 },
  landmarks: [], // {label, position: [x, y, z] RAS mm}
  threads: [], // {name, first_cone: [..], toward: [..] | null, force, length, check: {valid, error} | undefined}
  placement: null, // the server's verdict on the placed threads
  job: null,
  consultedJob: null, // the training whose ROM the consultation view shows
  jobs: [], // the case's jobs, newest first
  outline: {}, // plane -> segments [u0, v0, u1, v1] of the outlined model's skin (v up)
  skin: null, // the surface in the 3D view: {path, source, vertices, triangles}
};

function showError(error) {
  const box = $('#error');
  box.textContent = error ? String(error.message ?? error) : '';
  box.hidden = !error;
}

function setStatus(text) { $('#status').textContent = text; }

const encodePath = (path) => path.split('/').map(encodeURIComponent).join('/');

async function api(path, options = {}) {
  const response = await fetch(path, {
    ...options,
    headers: { ...(options.headers ?? {}), Authorization: `Bearer ${token}` },
  });
  if (!response.ok) {
    let message = response.statusText;
    try { message = (await response.json()).error; } catch { /* not JSON */ }
    throw new Error(`${response.status}: ${message}`);
  }
  return response;
}

const json = async (path, options) => (await api(path, options)).json();

// ---- cases and files --------------------------------------------------------------------------

async function loadCases(select) {
  const cases = await json('/api/cases');
  const picker = $('#case');
  picker.replaceChildren(...cases.map((c) => new Option(c.name, c.name)));
  const chosen = select ?? state.caseName ?? cases[0]?.name;
  if (chosen) {
    picker.value = chosen;
    await openCase(chosen);
  }
  setStatus(cases.length ? `${cases.length} case(s)` : 'no case yet: create one');
}

async function openCase(name) {
  state.caseName = name;
  const info = await json(`/api/cases/${encodeURIComponent(name)}`);
  state.files = info.files.map((f) => f.name);
  const fill = (select, test) => {
    const current = select.value;
    select.replaceChildren(...state.files.filter(test).map((f) => new Option(f, f)));
    if (state.files.includes(current)) select.value = current;
  };
  fill($('#ct'), (f) => /\.nii(\.gz)?$/i.test(f));
  fill($('#fit-source'), (f) => /\.(nii(\.gz)?|obj|stl|ply)$/i.test(f));
  fill($('#model'), (f) => /\.json$/i.test(f) && !/(mrk|scenario)\.json$/i.test(f) && f !== 'plan-scenario.json');
  await loadJobs();
  await loadSkin();
  const ct = $('#ct').value;
  if (ct && (state.volume?.path !== ct || state.volume?.caseName !== name)) await openVolume(ct);
  else await drawAll();
  await checkPlacement();
}

async function createCase() {
  const name = $('#new-case').value.trim();
  await json('/api/cases', {
    method: 'POST',
    headers: { 'Content-Type': 'application/json' },
    body: JSON.stringify({ name }),
  });
  $('#new-case').value = '';
  await loadCases(name);
}

async function upload(files) {
  if (!state.caseName) throw new Error('create or choose a case first');
  for (const file of files) {
    setStatus(`uploading ${file.name}…`);
    await putFile(file.name, file);
  }
  setStatus(`uploaded ${files.length} file(s)`);
  await openCase(state.caseName);
}

function putFile(name, body) {
  return api(`/api/cases/${encodeURIComponent(state.caseName)}/files/${encodeURIComponent(name)}`, {
    method: 'PUT',
    body,
  });
}

// ---- CT slices ----------------------------------------------------------------------------------

function invert(affine) {
  const m = affine.map((row) => row.slice(0, 3));
  const t = affine.map((row) => row[3]);
  const [a, b, c] = m;
  const det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
  const inv = [
    [(b[1] * c[2] - b[2] * c[1]) / det, (a[2] * c[1] - a[1] * c[2]) / det, (a[1] * b[2] - a[2] * b[1]) / det],
    [(b[2] * c[0] - b[0] * c[2]) / det, (a[0] * c[2] - a[2] * c[0]) / det, (a[2] * b[0] - a[0] * b[2]) / det],
    [(b[0] * c[1] - b[1] * c[0]) / det, (a[1] * c[0] - a[0] * c[1]) / det, (a[0] * b[1] - a[1] * b[0]) / det],
  ];
  return { inv, t };
}

function toWorld(ijk) {
  const a = state.volume.affine;
  return [0, 1, 2].map((r) => a[r][0] * ijk[0] + a[r][1] * ijk[1] + a[r][2] * ijk[2] + a[r][3]);
}

function toVoxel(xyz) {
  const { inv, t } = state.volume.inverse;
  const d = xyz.map((v, i) => v - t[i]);
  return inv.map((row) => row[0] * d[0] + row[1] * d[1] + row[2] * d[2]);
}

async function openVolume(path) {
  setStatus(`reading ${path}…`);
  const info = await json(`/api/volumes/${encodePath(`${state.caseName}/${path}`)}`);
  state.volume = { path, caseName: state.caseName, ...info, inverse: invert(info.affine) };
  for (const [plane, [across, up, normal]] of Object.entries(PLANES)) {
    const figure = document.querySelector(`figure[data-plane=${plane}]`);
    const range = figure.querySelector('input');
    range.max = String(info.dims[normal] - 1);
    state.index[plane] = Math.floor(info.dims[normal] / 2);
    range.value = String(state.index[plane]);
    const canvas = figure.querySelector('canvas');
    canvas.width = info.dims[across];
    canvas.height = info.dims[up];
    canvas.style.aspectRatio = `${info.dims[across] * info.spacing[across]} / ${info.dims[up] * info.spacing[up]}`;
  }
  await drawAll();
  setStatus(`${path}: ${info.dims.join(' × ')} voxels of ${info.spacing.map((s) => s.toFixed(2)).join(' × ')} mm`);
}

const slices = {}; // plane -> ImageData of the current slice

async function drawSlice(plane) {
  if (!state.volume) return;
  const query = new URLSearchParams({ plane, index: state.index[plane], window: $('#window').value, level: $('#level').value });
  const response = await api(`/api/slices/${encodePath(`${state.caseName}/${state.volume.path}`)}?${query}`);
  const width = Number(response.headers.get('x-slice-width'));
  const height = Number(response.headers.get('x-slice-height'));
  const grey = new Uint8Array(await response.arrayBuffer());
  const image = new ImageData(width, height);
  for (let p = 0; p < grey.length; p += 1) {
    image.data.set([grey[p], grey[p], grey[p], 255], 4 * p);
  }
  slices[plane] = image;
  document.querySelector(`figure[data-plane=${plane}] .index`).textContent = `${state.index[plane]}`;
  state.outline[plane] = await outlineOf(plane);
  paint(plane);
}

/// The chosen model's skin cut by the current slice of `plane` (the server does the geometry).
async function outlineOf(plane) {
  const model = $('#outline').value;
  if (!model || !state.volume) return [];
  const query = new URLSearchParams({ volume: `${state.caseName}/${state.volume.path}`, plane, index: state.index[plane] });
  return (await json(`/api/outline/${encodePath(model)}?${query}`)).segments;
}

/// The slice and, over it, the landmarks and thread points near its plane.
function paint(plane) {
  if (!state.volume) return; // no CT yet: the 3D skin alone shows the marks
  const canvas = document.querySelector(`figure[data-plane=${plane}] canvas`);
  const context = canvas.getContext('2d');
  if (slices[plane]) context.putImageData(slices[plane], 0, 0);
  const [across, up, normal] = PLANES[plane];
  const radius = Math.max(2, canvas.width / 100);
  context.strokeStyle = '#76ff03';
  context.lineWidth = Math.max(1, canvas.width / 300);
  context.beginPath();
  for (const [u0, v0, u1, v1] of state.outline[plane] ?? []) {
    context.moveTo(u0, canvas.height - 1 - v0);
    context.lineTo(u1, canvas.height - 1 - v1);
  }
  context.stroke();
  const mark = (xyz, colour) => {
    const v = toVoxel(xyz);
    if (Math.abs(v[normal] - state.index[plane]) > 2) return;
    context.fillStyle = colour;
    context.beginPath();
    context.arc(v[across], canvas.height - 1 - v[up], radius, 0, 2 * Math.PI);
    context.fill();
  };
  state.landmarks.forEach((l) => mark(l.position, '#ffcc00'));
  state.threads.forEach((t) => {
    const invalid = t.check && !t.check.valid;
    mark(t.first_cone, invalid ? '#ff5252' : '#00ccff');
    if (t.toward) mark(t.toward, invalid ? '#b71c1c' : '#0066ff');
  });
}

/// Every view's marks: the slices' and the 3D skin's.
function repaint() {
  Object.keys(PLANES).forEach(paint);
  showMarks3d();
}

async function drawAll() {
  await Promise.all(Object.keys(PLANES).map(drawSlice));
}

function clickedWorld(plane, canvas, event) {
  const box = canvas.getBoundingClientRect();
  const u = ((event.clientX - box.left) / box.width) * canvas.width;
  const row = ((event.clientY - box.top) / box.height) * canvas.height;
  const [across, up, normal] = PLANES[plane];
  const ijk = [0, 0, 0];
  ijk[across] = u;
  ijk[up] = canvas.height - 1 - row;
  ijk[normal] = state.index[plane];
  return toWorld(ijk);
}

function place(xyz) {
  const mode = document.querySelector('input[name=mode]:checked').value;
  if (mode === 'landmark') {
    const label = $('#landmark-name').value.trim() || `point_${state.landmarks.length + 1}`;
    state.landmarks = state.landmarks.filter((l) => l.label !== label);
    state.landmarks.push({ label, position: xyz });
  } else {
    const open = state.threads.find((t) => !t.toward);
    if (open) open.toward = xyz;
    else state.threads.push({ name: unusedThreadName(), first_cone: xyz, toward: null, force: 2, length: 60 });
  }
  renderLists();
  repaint();
  if (mode === 'thread') checkPlacement().catch(showError);
}

const clickMode = () => document.querySelector('input[name=mode]:checked').value;

function unusedThreadName() {
  for (let n = 1; ; n += 1) {
    if (!state.threads.some((t) => t.name === `thread${n}`)) return `thread${n}`;
  }
}

// ---- the 3D skin --------------------------------------------------------------------------------

let skinView = null; // the SkinView, null when the browser gives no WebGL2
let skinLoads = 0; // the latest surface asked for wins

/// The workspace path of the surface to show: the chosen one, else the model the threads are
/// checked against.
function skinPath() {
  const chosen = $('#skin-source').value || $('#model').value;
  return chosen && state.caseName ? `${state.caseName}/${chosen}` : null;
}

/// The choice of surfaces: the model (following the Model choice), the fitted models, the
/// case's scans and CTs.
function fillSkinSources() {
  const select = $('#skin-source');
  const current = select.value;
  const fitted = [...$('#model').options].filter((o) => o.dataset.fitted).map((o) => [o.value, o.textContent]);
  const own = state.files.filter((f) => /\.(obj|stl|ply|nii|nii\.gz)$/i.test(f) || [...$('#model').options].some((o) => o.value === f))
    .map((f) => [f, /\.nii(\.gz)?$/i.test(f) ? `${f} (skin at -300 HU)` : f]);
  const choices = [...fitted, ...own];
  select.replaceChildren(new Option('the model chosen below', ''), ...choices.map(([value, label]) => new Option(label, value)));
  select.value = choices.some(([value]) => value === current) ? current : '';
}

/// Fetches and shows the surface unless it is the one shown.
async function loadSkin() {
  if (!skinView) return;
  const path = skinPath();
  if (path === state.skin?.path) return;
  const ticket = ++skinLoads;
  if (!path) {
    state.skin = null;
    skinView.clear();
    $('#skin-caption').textContent = 'no model or scan in the case yet';
    return;
  }
  $('#skin-caption').textContent = `loading ${path}…`;
  const surface = await json(`/api/surface/${encodePath(path)}`);
  if (ticket !== skinLoads) return;
  skinView.setSurface(surface);
  state.skin = { path, source: surface.source, vertices: surface.vertices, triangles: surface.triangles.length / 3 };
  $('#skin-caption').textContent = `${surface.source}: ${surface.vertices} vertices, ${state.skin.triangles} triangles`;
  showMarks3d();
}

const COLOURS = {
  landmark: [1, 0.8, 0],
  valid: [0, 0.8, 1],
  invalid: [1, 0.32, 0.32],
  unchecked: [0.6, 0.7, 0.85],
  handle: [1, 1, 1],
};

/// The thread's straight chord: from its first cone along its direction for its length.
function threadEnd(t) {
  const d = t.toward.map((v, k) => v - t.first_cone[k]);
  const n = Math.hypot(...d) || 1;
  return t.first_cone.map((v, k) => v + (d[k] / n) * t.length);
}

const threadColour = (t) => (!t.check ? COLOURS.unchecked : t.check.valid ? COLOURS.valid : COLOURS.invalid);

function showMarks3d() {
  if (!skinView) return;
  const points = state.landmarks.map((l) => ({ position: l.position, colour: COLOURS.landmark }));
  const lines = [];
  for (const t of state.threads) {
    points.push({ position: t.first_cone, colour: threadColour(t) });
    if (!t.toward) continue;
    const end = threadEnd(t);
    lines.push({ from: t.first_cone, to: end, colour: threadColour(t) });
    points.push({ position: end, colour: COLOURS.handle });
  }
  skinView.setMarks({ points, lines });
}

/// The shortest thread the scenario takes with its default cones: 4 cones 8 mm apart span 24 mm.
const CONE_SPAN = 24;

/// Points the thread at `point` of the skin, its length the distance (24 to 120 mm).
function aim(thread, point) {
  const distance = Math.hypot(...point.map((v, k) => v - thread.first_cone[k]));
  if (distance < 1) return;
  thread.toward = point;
  thread.length = Math.min(120, Math.max(CONE_SPAN, Math.round(distance)));
}

/// After a thread was drawn or turned: the lists, the slices and the server's check.
function threadChanged() {
  renderLists();
  repaint();
  checkPlacement().catch(showError);
}

/// A press on the 3D view in thread mode: on a thread's end handle (on the skin or off it, where
/// a thread's end may lie) it turns and stretches that thread; elsewhere on the skin (no thread
/// waiting for its direction) a drag lays a new one from there. `hit` is null off the skin.
function grab(hit, screen) {
  if (clickMode() === 'landmark') return grabLandmark(screen);
  if (clickMode() !== 'thread') return null;
  const handle = state.threads.find((t) => {
    if (!t.toward) return false;
    const end = skinView.project(threadEnd(t));
    return end && Math.hypot(end.x - screen.x, end.y - screen.y) < 12;
  });
  if (handle) {
    return {
      move: (h) => { aim(handle, h.point); delete handle.check; showMarks3d(); },
      end: (h) => { if (h) aim(handle, h.point); threadChanged(); },
    };
  }
  if (!hit || state.threads.some((t) => !t.toward)) return null;
  let drawn = null; // made at the first move, so that a plain click keeps the two-click way
  return {
    move: (h) => {
      if (!drawn) {
        drawn = { name: unusedThreadName(), first_cone: hit.point, toward: null, force: 2, length: 60 };
        state.threads.push(drawn);
      }
      aim(drawn, h.point);
      showMarks3d();
    },
    end: (h) => {
      if (!drawn) return;
      if (h) aim(drawn, h.point);
      if (!drawn.toward) state.threads.splice(state.threads.indexOf(drawn), 1);
      threadChanged();
    },
  };
}

/// A press on a placed landmark (within 12 px of it) in landmark mode drags it over the skin;
/// elsewhere a click places the current one.
function grabLandmark(screen) {
  const mark = state.landmarks.find((l) => {
    const at = skinView.project(l.position);
    return at && Math.hypot(at.x - screen.x, at.y - screen.y) < 12;
  });
  if (!mark) return null;
  return {
    move: (h) => { if (h) { mark.position = h.point; showMarks3d(); } },
    end: (h) => {
      if (h) mark.position = h.point;
      renderLists();
      repaint();
    },
  };
}

function startSkinView() {
  try {
    skinView = new SkinView($('#skin3d'), { click: (hit) => place(hit.point), grab });
  } catch (error) {
    $('#skin-caption').textContent = `no 3D view: ${error.message}`;
    return;
  }
  window.facetwinPlan.skinView = skinView;
  document.querySelectorAll('[data-view]').forEach((button) => button.addEventListener('click', () => skinView.view(button.dataset.view)));
  $('#skin-source').addEventListener('change', guarded(loadSkin));
}

// ---- landmarks and threads ----------------------------------------------------------------------

const format = (p) => p.map((v) => v.toFixed(1)).join(', ');

function renderLists() {
  $('#landmarks').replaceChildren(...state.landmarks.map((l, i) => {
    const item = document.createElement('li');
    item.textContent = `${l.label}: ${format(l.position)} mm${l.description ? ` (${l.description})` : ''}`;
    item.append(removeButton(() => state.landmarks.splice(i, 1)));
    return item;
  }));
  $('#threads').replaceChildren(...state.threads.map((t, i) => {
    const item = document.createElement('li');
    item.dataset.thread = t.name;
    item.textContent = `${t.name}: cone ${format(t.first_cone)}${t.toward ? ` → ${format(t.toward)}` : ' (click its direction)'} `;
    for (const [key, unit, max] of [['force', 'N', 20], ['length', 'mm', 120]]) {
      const input = document.createElement('input');
      Object.assign(input, { type: 'number', min: key === 'length' ? CONE_SPAN : 0, max, step: key === 'force' ? 0.5 : 5, value: t[key], title: `${key} (${unit})` });
      input.dataset.thread = String(i);
      input.dataset.key = key;
      input.addEventListener('change', () => {
        t[key] = Number(input.value);
        if (key === 'length') checkPlacement().catch(showError);
      });
      item.append(input, ` ${unit} `);
    }
    item.append(removeButton(() => state.threads.splice(i, 1)));
    if (t.check) {
      item.classList.add(t.check.valid ? 'valid' : 'invalid');
      const verdict = document.createElement('span');
      verdict.className = 'verdict';
      verdict.textContent = t.check.valid ? 'in the hypodermis' : `invalid: ${t.check.error}`;
      item.append(verdict);
    }
    return item;
  }));
  const open = state.threads.some((t) => !t.toward);
  $('#thread-hint').textContent = open ? 'click the direction the thread runs toward (its anchor side)' : '';
}

function removeButton(remove) {
  const button = document.createElement('button');
  button.type = 'button';
  button.textContent = '×';
  button.title = 'remove';
  button.addEventListener('click', () => {
    remove();
    renderLists();
    repaint();
    checkPlacement().catch(showError);
  });
  return button;
}

// ---- the placement check ----------------------------------------------------------------------

/// The scenario of the placed threads over the chosen model (positions as the model's mm).
function planScenario() {
  const model = $('#model').value;
  if (!model) throw new Error('upload a face model (.json, from `facetwin model fit`) into the case first');
  const threads = state.threads.filter((t) => t.toward);
  if (!threads.length) throw new Error('place a thread first: click its first cone, then its direction');
  return {
    model,
    threads: threads.map((t) => ({ name: t.name, first_cone: { point: t.first_cone }, toward: { point: t.toward }, force: t.force, length: t.length })),
  };
}

let checks = 0; // the latest check wins when several are in flight

/// Asks the server to lay the placed threads in the case's model (the scenario stage's own
/// check: inside the mesh, in the hypodermis) and marks each thread; null when there is nothing
/// to check yet.
async function checkPlacement() {
  const ticket = ++checks;
  const complete = state.threads.filter((t) => t.toward);
  if (!state.caseName || !$('#model').value || !complete.length) {
    state.threads.forEach((t) => { delete t.check; });
    state.placement = null;
    $('#placement').textContent = '';
    renderLists();
    return null;
  }
  const verdict = await json(`/api/cases/${encodeURIComponent(state.caseName)}/check`, {
    method: 'POST',
    headers: { 'Content-Type': 'application/json' },
    body: JSON.stringify(planScenario()),
  });
  if (ticket !== checks) return verdict;
  state.placement = verdict;
  for (const t of state.threads) {
    const found = verdict.threads.find((c) => c.name === t.name);
    if (found) t.check = found; else delete t.check;
  }
  const bad = verdict.threads.filter((c) => !c.valid).length;
  $('#placement').textContent = verdict.valid
    ? `placement checked against ${$('#model').value}: every thread lies in the hypodermis`
    : (bad ? `${bad} thread(s) invalid: move them before solving or training` : `the scenario does not build: ${verdict.error}`);
  renderLists();
  repaint();
  return verdict;
}

/// The scenario, refused before anything runs when a thread is invalid.
async function checkedScenario() {
  const scenario = planScenario();
  const verdict = await checkPlacement();
  if (verdict && !verdict.valid) {
    const reasons = verdict.threads.filter((c) => !c.valid).map((c) => `${c.name}: ${c.error}`);
    throw new Error(`not started, the placement is invalid: ${reasons.join('; ') || verdict.error}`);
  }
  await putFile('plan-scenario.json', JSON.stringify(scenario, null, 2));
  return scenario;
}

/// 3D Slicer markups (LPS), as facetwin's own reader and writer expect.
function markupsJson() {
  return {
    '@schema': 'https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#',
    markups: [{
      type: 'Fiducial',
      coordinateSystem: 'LPS',
      coordinateUnits: 'mm',
      locked: false,
      labelFormat: '%N-%d',
      controlPoints: state.landmarks.map((l, i) => ({
        id: String(i + 1),
        label: l.label,
        description: l.description ?? '',
        associatedNodeID: '',
        position: [-l.position[0], -l.position[1], l.position[2]],
        orientation: [-1, 0, 0, 0, -1, 0, 0, 0, 1],
        selected: true,
        locked: false,
        visibility: true,
        positionStatus: 'defined',
      })),
    }],
  };
}

async function saveLandmarks() {
  await putFile('landmarks.mrk.json', JSON.stringify(markupsJson(), null, 2));
  await openCase(state.caseName);
  setStatus(`saved ${state.landmarks.length} landmark(s) to ${state.caseName}/landmarks.mrk.json`);
}

/// Loads the case's `file` (a Slicer point list, LPS or RAS): `landmarks.mrk.json` as saved, or
/// `auto_landmarks.mrk.json`, the automatic landmarks a fit job without landmarks writes (each
/// point's description gives its confidence); moved and saved, they become the case's landmarks.
async function loadLandmarks(file = 'landmarks.mrk.json') {
  const markups = await json(`/api/files/${encodePath(`${state.caseName}/${file}`)}`);
  const markup = markups.markups?.[0];
  const lps = (markup?.coordinateSystem ?? 'LPS').toUpperCase() === 'LPS';
  state.landmarks = (markup?.controlPoints ?? []).map((p) => ({
    label: p.label,
    position: lps ? [-p.position[0], -p.position[1], p.position[2]] : p.position,
    description: p.description ?? '',
  }));
  renderLists();
  repaint();
}

// ---- jobs ---------------------------------------------------------------------------------------

async function startJob(spec) {
  const job = await json('/api/jobs', {
    method: 'POST',
    headers: { 'Content-Type': 'application/json' },
    body: JSON.stringify({ case: state.caseName, ...spec }),
  });
  follow(job.id).catch(showError);
}

/// Fits the chosen model to the CT or skin scan, with the saved landmarks when there are some.
async function fit() {
  const model = $('#model').value;
  const source = $('#fit-source').value;
  if (!model || !source) throw new Error('a fit needs a model (.json) and a CT (.nii, .nii.gz) or skin scan (.obj, .stl, .ply) in the case');
  const patient = /\.nii(\.gz)?$/i.test(source) ? { ct: source } : { skin: source };
  const landmarks = state.files.includes('landmarks.mrk.json') ? { landmarks: 'landmarks.mrk.json' } : {};
  await startJob({ kind: 'fit', model, ...patient, ...landmarks });
}

async function solve() {
  await checkedScenario();
  await startJob({ kind: 'solve', scenario: 'plan-scenario.json' });
}

/// A ROM over the force of every placed thread, 0 to the chosen maximum (N).
async function train() {
  const scenario = await checkedScenario();
  const number = (id, what) => {
    const value = Number($(id).value);
    if (!(value > 0)) throw new Error(`${what}: give a positive number`);
    return value;
  };
  const max = number('#train-max', 'the largest force');
  const tolerance = number('#train-tolerance', 'the tolerance');
  const budget = Math.round(number('#train-budget', 'the number of solves'));
  const inputs = Object.fromEntries(scenario.threads.map((t) => [`${t.name}.force`, [0, max]]));
  $('#training').textContent = '';
  await startJob({ kind: 'train', scenario: 'plan-scenario.json', inputs, tolerance, budget });
}

/// Follows a job's server-sent events (read with fetch: EventSource cannot send the token).
async function follow(id) {
  state.job = id;
  $('#cancel').disabled = false;
  const response = await api(`/api/jobs/${encodeURIComponent(id)}/events`);
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let text = '';
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    text += value;
    let end;
    while ((end = text.indexOf('\n\n')) >= 0) {
      const event = text.slice(0, end);
      text = text.slice(end + 2);
      const data = event.split('\n').filter((l) => l.startsWith('data:')).map((l) => l.slice(5).trim()).join('');
      if (data) showJob(JSON.parse(data));
    }
  }
  if (state.job === id) $('#cancel').disabled = true;
  await loadJobs();
  await drawAll();
}

function showJob(job) {
  $('#progress').value = job.progress;
  const result = job.result?.max_displacement_mm;
  $('#job-message').textContent = `${job.id}: ${job.state}, ${job.message}`
    + (job.error ? ` — ${job.error}` : '')
    + (result !== undefined ? ` — max displacement ${result.toFixed(3)} mm` : '');
  if (job.spec.kind === 'train') showTraining(job);
  window.facetwinPlan.lastJob = job;
  window.facetwinPlan.seen.push({ id: job.id, state: job.state, progress: job.progress, message: job.message });
}

/// A training's figures: solves so far, the error on the random validation inputs (which the
/// training stops on) against the tolerance; when done, the ROM in the consultation view.
function showTraining(job) {
  const d = job.details ?? {};
  const r = job.result;
  const error = r?.max_error_mm ?? d.max_error_mm;
  const samples = r?.validation?.samples;
  const basis = samples ? `${samples} random inputs` : 'the random validation inputs';
  const solves = r ? `${r.solves_total} full solves (${r.solves_now} now)` : `${d.solves ?? 0} of at most ${d.budget ?? '?'} full solves`;
  $('#training').textContent = `training: ${solves}`
    + (error !== undefined && error !== null ? `; held-out max error ${error.toPrecision(3)} mm on ${basis} (tolerance ${r?.tolerance_mm ?? d.tolerance_mm} mm)` : '')
    + (r ? `; ${r.modes} modes, ${r.stop_reason.replaceAll('_', ' ')}` : '');
  if (job.state === 'done' && job.id !== state.consultedJob) {
    state.consultedJob = job.id;
    openConsultation(job).catch(showError);
  }
}

const romOf = (job) => job.outputs.find((o) => o.endsWith('.ftr'));

let consulted = 0; // the latest ROM asked for wins when several loads are in flight

/// The consultation page (index.html) below the slices with the job's ROM: this page fetches it
/// from the API with its token and hands the bytes to that page's `window.facetwin.loadBytes`
/// (same origin), so the token never leaves this page and index.html needs no API access.
async function openConsultation(job) {
  const rom = romOf(job);
  if (!rom) return;
  const ticket = ++consulted;
  $('#consult-name').textContent = `${job.spec.case}, job ${job.id}`;
  $('#consultation').hidden = false;
  const [bytes, view] = await Promise.all([
    api(`/api/files/${encodePath(rom)}`).then((r) => r.arrayBuffer()),
    consultationPage(),
  ]);
  if (ticket !== consulted) return;
  const link = $('#consult-link');
  if (link.href.startsWith('blob:')) URL.revokeObjectURL(link.href);
  link.href = URL.createObjectURL(new Blob([bytes], { type: 'application/octet-stream' }));
  link.download = `${job.spec.case}-${job.id}.ftr`;
  await view.loadBytes(new Uint8Array(bytes), `${job.spec.case}/${job.id}/rom.ftr`);
  window.facetwinPlan.consulted = rom;
}

/// The framed consultation page's API once it has started (loaded once, then reused).
async function consultationPage() {
  const frame = $('#consult');
  if (!frame.dataset.loaded) {
    const query = new URLSearchParams();
    const backend = new URLSearchParams(location.search).get('backend');
    if (backend) query.set('backend', backend);
    const loaded = new Promise((resolve) => frame.addEventListener('load', resolve, { once: true }));
    frame.src = `index.html${query.size ? `?${query}` : ''}`;
    frame.dataset.loaded = 'yes';
    await loaded;
  }
  const view = frame.contentWindow.facetwin;
  if (!view) throw new Error('the consultation view (index.html) did not start in its frame');
  await view.ready;
  return view;
}

/// The models that can be outlined: the case's own and the fitted models of its finished fits
/// (newest first, the default).
function fillOutlines() {
  const select = $('#outline');
  const current = select.value;
  const fitted = state.jobs.filter((j) => j.spec.kind === 'fit' && j.state === 'done')
    .flatMap((j) => j.outputs.filter((o) => o.endsWith('fitted.json')).map((o) => [o, `fit ${j.id}`]));
  const own = [...$('#model').options].filter((o) => !o.dataset.fitted).map((o) => [`${state.caseName}/${o.value}`, o.value]);
  // The fitted models can also carry the threads (paths relative to the case folder).
  const model = $('#model');
  [...model.options].filter((o) => o.dataset.fitted).forEach((o) => o.remove());
  for (const [path, label] of fitted) {
    const option = new Option(label, path.slice(state.caseName.length + 1));
    option.dataset.fitted = 'yes';
    model.append(option);
  }
  const choices = [...fitted, ...own];
  select.replaceChildren(new Option('none', ''), ...choices.map(([path, label]) => new Option(label, path)));
  select.value = choices.some(([path]) => path === current) ? current : (fitted[0]?.[0] ?? '');
  showQa();
  fillSkinSources();
}

/// The bone figure of a fit's QA: over the covered bone-attached nodes, and, when the CT shows
/// no bone under some (a defect of the skull, air with no bone in front of it, soft tissue in a
/// patch too small for a defect), over all of them.
function boneWithin(r) {
  const covered = `${r.bone_within_2mm_percent.toFixed(1)} % of the covered bone-attached nodes`;
  const p = r.bone_pairing;
  const kinds = [
    [p?.over_skull_defect ?? 0, 'over a defect of the skull'],
    [p?.over_air_cavity ?? 0, 'over air'],
    [p?.over_soft_tissue ?? 0, 'over soft tissue'],
  ].filter(([count]) => count > 0);
  if (!kinds.length || r.bone_within_2mm_percent_counting_no_bone_shown == null) return covered;
  const all = r.bone_within_2mm_percent_counting_no_bone_shown.toFixed(1);
  const apart = kinds.map(([count, where]) => `${count} ${where}`).join(', ');
  return `${covered}; ${all} % counting the ${apart}, where the CT shows no bone`;
}

/// The QA figures of the fit whose model is outlined.
function showQa() {
  const model = $('#outline').value;
  const job = state.jobs.find((j) => j.spec.kind === 'fit' && j.outputs.includes(model));
  const r = job?.result;
  $('#qa').hidden = !r;
  if (!r) return;
  const mm = (v) => `${v.toFixed(2)} mm`;
  const d = r.skin_distance_mm;
  const back = r.patient_skin_to_model?.distance_mm;
  // The verdict first: from the figures the fit did not optimise (see `model fit --help`).
  const status = r.status ?? 'ok';
  const figures = [
    ['status', status + (r.status_reasons?.length ? `: ${r.status_reasons.join('; ')}` : '')],
    // What the fit did not project onto leads: the patient's skin over the face to the model.
    ...(back?.count ? [['patient skin to model', `p95 ${mm(back.p95)}, max ${mm(back.max)} (${back.count} vertices)`]] : []),
    ...(r.anatomy_checks?.mirrored_skin_distance_mm ? [['mirror symmetry', `p50 ${mm(r.anatomy_checks.mirrored_skin_distance_mm.p50)}, p90 ${mm(r.anatomy_checks.mirrored_skin_distance_mm.p90)} (the patient's skin under the face mirrored in the fitted mid-plane)`]] : []),
    ...(r.anatomy_checks?.nose_projection_mm != null ? [['nose projection', mm(r.anatomy_checks.nose_projection_mm)]] : []),
    ['start', r.start.replaceAll('_', ' ')],
    // Which fit ran: surface, image, or image then surface (the default for a CT).
    ['method', (r.method ?? 'surface').replaceAll('_', ' ')],
    ['model skin to patient', `mean ${mm(d.mean)}, p95 ${mm(d.p95)}, max ${mm(d.max)} (${d.count} nodes; the surface the fit projected onto)`],
    ['within 2 mm', `${r.within_2mm_percent.toFixed(1)} % of the measured skin nodes`],
    ...(r.bone_distance_mm ? [['bone distance', `mean ${mm(r.bone_distance_mm.mean)}, p95 ${mm(r.bone_distance_mm.p95)}, max ${mm(r.bone_distance_mm.max)}`]] : []),
    ...(r.bone_within_2mm_percent != null ? [['bone within 2 mm', boneWithin(r)]] : []),
    ['Jacobians', `min scaled ${r.min_scaled_jacobian.toFixed(3)}; ${r.jacobian_after_repair.non_positive} inverted and ${r.jacobian_after_repair.below_threshold} below ${r.jacobian_after_repair.threshold} after the repair (${r.jacobian_before_repair.below_threshold} before)`],
    ['repaired', `${r.repaired_elements} elements`],
    ['time', `${r.seconds.toFixed(1)} s`],
  ];
  $('#qa-name').textContent = `(fit ${job.id})`;
  $('#qa').dataset.status = status;
  $('#qa-figures').replaceChildren(...figures.flatMap(([term, value]) => {
    const dt = document.createElement('dt');
    dt.textContent = term;
    const dd = document.createElement('dd');
    dd.textContent = value;
    return [dt, dd];
  }));
  $('#qa-warnings').replaceChildren(...r.warnings.map((w) => {
    const li = document.createElement('li');
    li.textContent = w;
    return li;
  }));
}

async function loadJobs() {
  const jobs = (await json('/api/jobs')).filter((j) => j.spec.case === state.caseName);
  state.jobs = jobs;
  fillOutlines();
  $('#jobs').replaceChildren(...jobs.map((j) => {
    const item = document.createElement('li');
    item.textContent = `${j.spec.kind} ${j.id}: ${j.state}${j.error ? ` (${j.error})` : ''}`;
    if (j.state === 'done' && romOf(j)) {
      const view = document.createElement('button');
      view.type = 'button';
      view.textContent = 'view';
      view.title = 'open this ROM in the consultation view';
      view.addEventListener('click', guarded(() => openConsultation(j)));
      item.append(view);
    }
    return item;
  }));
  // After a page reload: pick up the job still running.
  const running = jobs.find((j) => j.state === 'running' || j.state === 'queued');
  if (running && state.job !== running.id) follow(running.id).catch(showError);
}

// ---- wiring -------------------------------------------------------------------------------------

const guarded = (f) => async (...args) => {
  try { showError(null); await f(...args); } catch (error) { showError(error); }
};

function wire() {
  $('#case').addEventListener('change', guarded((e) => openCase(e.target.value)));
  $('#create-case').addEventListener('click', guarded(createCase));
  $('#upload').addEventListener('change', guarded((e) => upload([...e.target.files])));
  $('#ct').addEventListener('change', guarded((e) => openVolume(e.target.value)));
  for (const id of ['#window', '#level']) $(id).addEventListener('change', guarded(drawAll));
  document.querySelectorAll('[data-preset]').forEach((button) => button.addEventListener('click', guarded(async () => {
    const [w, l] = button.dataset.preset.split(',');
    $('#window').value = w;
    $('#level').value = l;
    await drawAll();
  })));
  for (const plane of Object.keys(PLANES)) {
    const figure = document.querySelector(`figure[data-plane=${plane}]`);
    figure.querySelector('input').addEventListener('input', guarded(async (e) => {
      state.index[plane] = Number(e.target.value);
      await drawSlice(plane);
    }));
    const canvas = figure.querySelector('canvas');
    canvas.addEventListener('click', (event) => { if (state.volume) place(clickedWorld(plane, canvas, event)); });
  }
  $('#save-landmarks').addEventListener('click', guarded(saveLandmarks));
  $('#load-landmarks').addEventListener('click', guarded(() => loadLandmarks()));
  $('#load-auto-landmarks').addEventListener('click', guarded(() => loadLandmarks('auto_landmarks.mrk.json')));
  $('#solve').addEventListener('click', guarded(solve));
  $('#train').addEventListener('click', guarded(train));
  $('#fit').addEventListener('click', guarded(fit));
  $('#model').addEventListener('change', guarded(async () => { await loadSkin(); await checkPlacement(); }));
  $('#outline').addEventListener('change', guarded(async () => { showQa(); await drawAll(); }));
  $('#cancel').addEventListener('click', guarded(() => api(`/api/jobs/${encodeURIComponent(state.job)}/cancel`, { method: 'POST' })));
}

// For scripts and the end-to-end test: the state, the last job status and every one seen.
window.facetwinPlan = { state, lastJob: null, seen: [], ready: null, skinView: null };
wire();
startSkinView();
window.facetwinPlan.ready = (token ? loadCases() : Promise.reject(new Error('open this page with the URL `facetwin serve --workspace` printed (it carries the token)')))
  .catch((error) => { showError(error); setStatus('not connected'); });
