// The landmark picker of `codetalker serve` (/retarget): the server's template and an uploaded
// head side by side; clicks pick vertices (the fit's own vertex order: the server sends both
// meshes as it reads them, so indices and world-space coordinates agree with
// `codetalker retarget fit`); the fit runs on the server; the sample sentence plays on the target.
import * as THREE from '/three/three.module.js';
import { GLTFLoader } from '/three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from '/three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const status = (text) => { $('status').textContent = text; };
const audio = $('audio');

// The rows a template without a default landmark set starts with: the names of the bundled
// sets (models/landmarks), the subject's left and right as anatomy names them.
const DEFAULT_NAMES = ['right_eye_outer', 'right_eye_inner', 'left_eye_inner', 'left_eye_outer', 'nose_tip',
  'mouth_right', 'mouth_left', 'upper_lip', 'lower_lip', 'chin'];
const COLORS = [0xe6194b, 0x3cb44b, 0xffe119, 0x4363d8, 0xf58231, 0x911eb4, 0x46f0f0, 0xf032e6, 0xbcf60c, 0xfabebe];

// One picking view: a canvas, its scene, camera and controls, the mesh as the server sent it.
class View {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(1);
    this.renderer.setSize(canvas.clientWidth, canvas.clientHeight, false);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0x202124);
    this.camera = new THREE.PerspectiveCamera(25, canvas.clientWidth / canvas.clientHeight, 0.001, 100);
    this.controls = new OrbitControls(this.camera, canvas);
    // Drawn only when something changed (SwiftShader and laptops: no busy loop at rest).
    this.dirty = true;
    this.controls.addEventListener('change', () => { this.dirty = true; });
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x404048, 1.0));
    this.light = new THREE.DirectionalLight(0xffffff, 1.6);
    this.scene.add(this.light);
    this.mesh = null;        // what clicks hit
    this.markers = new THREE.Group();
    this.scene.add(this.markers);
    this.extra = null;       // the fitted overlay or the animated clip
    this.radius = 1;
  }

  setMesh(positions, faces) {
    if (this.mesh) { this.scene.remove(this.mesh); this.mesh.geometry.dispose(); }
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
    g.setIndex(faces);
    g.computeVertexNormals();
    g.computeBoundingBox();
    this.mesh = new THREE.Mesh(g, new THREE.MeshStandardMaterial({ color: 0xc9a08a, roughness: 0.6, side: THREE.DoubleSide }));
    this.scene.add(this.mesh);
    this.frame(g.boundingBox);
    this.dirty = true;
  }

  frame(box) {
    const center = box.getCenter(new THREE.Vector3());
    this.radius = box.getSize(new THREE.Vector3()).length() / 2 || 1;
    const distance = this.radius / Math.sin(THREE.MathUtils.degToRad(this.camera.fov / 2)) * 0.85;
    this.camera.position.set(center.x, center.y, center.z + distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(center);
    this.controls.update();
    this.light.position.set(center.x + this.radius, center.y + this.radius, center.z + 2 * this.radius);
  }

  vertex(index) {
    const p = this.mesh.geometry.attributes.position;
    return new THREE.Vector3(p.getX(index), p.getY(index), p.getZ(index));
  }

  // The vertex under a client point: the ray's first triangle, its corner nearest the hit.
  pick(clientX, clientY) {
    if (!this.mesh || !this.mesh.visible) return -1;
    const r = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - r.left) / r.width) * 2 - 1, -((clientY - r.top) / r.height) * 2 + 1);
    const ray = new THREE.Raycaster();
    ray.setFromCamera(ndc, this.camera);
    const hit = ray.intersectObject(this.mesh, false)[0];
    if (!hit) return -1;
    let best = -1, bestD = Infinity;
    for (const v of [hit.face.a, hit.face.b, hit.face.c]) {
      const d = this.vertex(v).distanceToSquared(hit.point);
      if (d < bestD) { bestD = d; best = v; }
    }
    return best;
  }

  // Client coordinates of a vertex (for scripts and tests).
  project(index) {
    const v = this.vertex(index).project(this.camera);
    const r = this.canvas.getBoundingClientRect();
    return { x: r.left + (v.x + 1) / 2 * r.width, y: r.top + (1 - v.y) / 2 * r.height };
  }

  setMarkers(list) {  // [{index, color, active}]
    for (const m of this.markers.children) m.geometry.dispose();
    this.markers.clear();
    if (!this.mesh) return;
    for (const { index, color, active } of list) {
      const s = new THREE.Mesh(new THREE.SphereGeometry(this.radius * (active ? 0.018 : 0.012), 12, 8),
        new THREE.MeshBasicMaterial({ color }));
      s.position.copy(this.vertex(index));
      this.markers.add(s);
    }
    this.dirty = true;
  }

  setExtra(object) {
    if (this.extra) this.scene.remove(this.extra);
    this.extra = object;
    if (object) this.scene.add(object);
    this.dirty = true;
  }

  render() {
    this.controls.update();
    if (!this.dirty) return;
    this.dirty = false;
    this.renderer.render(this.scene, this.camera);
  }
}

const views = { source: new View($('source-view')), target: new View($('target-view')) };

// ---- state

const state = {
  source: null,          // {name, vertices, file?: File}
  target: null,          // {name, file: File, mesh, meshes, vertices}
  landmarks: DEFAULT_NAMES.map((name) => ({ name, source: null, target: null })),
  active: 0,
  fit: null,             // the server's answer: {report, summary, fit, fitted_source, source_faces}
  clip: null,            // {mixer, duration}
};

async function errorOf(reply) {
  try { return (await reply.json()).error || reply.statusText; } catch (e) { return reply.statusText; }
}

function clearFit() {
  state.fit = null;
  state.clip = null;
  views.target.setExtra(null);
  if (views.target.mesh) views.target.mesh.visible = true;
  views.target.dirty = true;
  $('report').textContent = '';
  for (const id of ['download-fit', 'play', 'show-fit']) $(id).disabled = true;
  audio.pause();
}

// ---- the landmark list

function complete() { return state.landmarks.filter((l) => l.source !== null && l.target !== null); }

function refreshLandmarks() {
  const body = $('landmarks').querySelector('tbody');
  body.replaceChildren();
  state.landmarks.forEach((l, i) => {
    const tr = document.createElement('tr');
    if (i === state.active) tr.className = 'active';
    const pick = document.createElement('input');
    pick.type = 'radio';
    pick.name = 'active';
    pick.checked = i === state.active;
    pick.setAttribute('aria-label', 'pick ' + l.name);
    pick.addEventListener('change', () => { state.active = i; refreshLandmarks(); });
    const name = document.createElement('input');
    name.type = 'text';
    name.value = l.name;
    name.addEventListener('change', () => { l.name = name.value.trim() || `landmark ${i + 1}`; });
    const cells = [pick, name, l.source === null ? '—' : String(l.source), l.target === null ? '—' : String(l.target)];
    for (const [k, c] of cells.entries()) {
      const td = document.createElement('td');
      if (k >= 2) { td.className = 'index'; td.textContent = c; td.dataset.side = k === 2 ? 'source' : 'target'; } else td.append(c);
      tr.append(td);
    }
    const swatch = tr.children[0];
    swatch.style.borderLeft = `6px solid #${COLORS[i % COLORS.length].toString(16).padStart(6, '0')}`;
    const remove = document.createElement('button');
    remove.type = 'button';
    remove.textContent = '✕';
    remove.title = 'remove ' + l.name;
    remove.addEventListener('click', () => {
      state.landmarks.splice(i, 1);
      state.active = Math.min(state.active, Math.max(state.landmarks.length - 1, 0));
      refreshLandmarks();
    });
    const td = document.createElement('td');
    td.append(remove);
    tr.append(td);
    body.append(tr);
  });
  for (const side of ['source', 'target']) {
    views[side].setMarkers(state.landmarks.map((l, i) => ({ index: l[side], color: COLORS[i % COLORS.length], active: i === state.active }))
      .filter((m) => m.index !== null));
  }
}

function picked(side, index) {
  if (index < 0) return;
  if (!state.landmarks.length) state.landmarks.push({ name: 'landmark 1', source: null, target: null });
  const l = state.landmarks[state.active];
  l[side] = index;
  // Both ends set: on to the next row still missing one.
  if (l.source !== null && l.target !== null) {
    const next = state.landmarks.findIndex((m, k) => k > state.active && (m.source === null || m.target === null));
    if (next >= 0) state.active = next;
  }
  refreshLandmarks();
}

// A click (not the end of a drag that turned the view) picks a vertex.
for (const side of ['source', 'target']) {
  const canvas = views[side].canvas;
  let down = null;
  canvas.addEventListener('pointerdown', (e) => { down = { x: e.clientX, y: e.clientY }; });
  canvas.addEventListener('pointerup', (e) => {
    if (!down || Math.hypot(e.clientX - down.x, e.clientY - down.y) > 4) return;
    down = null;
    if (state.clip && side === 'target') return;
    picked(side, views[side].pick(e.clientX, e.clientY));
  });
}

$('add').addEventListener('click', () => {
  state.landmarks.push({ name: `landmark ${state.landmarks.length + 1}`, source: null, target: null });
  state.active = state.landmarks.length - 1;
  refreshLandmarks();
});

function landmarksJson() {
  return JSON.stringify(complete().map((l) => ({ name: l.name, source: l.source, target: l.target })), null, 1) + '\n';
}

function download(text, name, type) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement('a');
  a.href = url;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

$('download-landmarks').addEventListener('click', () => download(landmarksJson(), 'landmarks.json', 'application/json'));
$('download-fit').addEventListener('click', () => {
  if (state.fit) download(state.fit.fit, (state.target ? state.target.name.replace(/\.[^.]*$/, '') : 'head') + '.fit', 'application/json');
});

// ---- loading meshes

async function uploadMesh(file, mesh) {
  const form = new FormData();
  form.append('mesh', file, file.name);
  const reply = await fetch('/v1/retarget/mesh' + (mesh !== undefined ? `?mesh=${encodeURIComponent(mesh)}` : ''),
    { method: 'POST', body: form });
  if (!reply.ok) throw new Error(`${reply.status}: ${await errorOf(reply)}`);
  return reply.json();
}

async function loadTarget(file, mesh) {
  status(`reading ${file.name}…`);
  clearFit();
  try {
    const m = await uploadMesh(file, mesh);
    state.target = { name: file.name, file, mesh: m.name, index: m.index, meshes: m.meshes, vertices: m.vertices };
    views.target.setMesh(m.positions, m.faces);
    const select = $('target-mesh');
    select.replaceChildren(...m.meshes.map((s) => new Option(`${s.name}: ${s.vertices} vertices` +
      (s.morph_targets ? `, ${s.morph_targets} morph targets` : ''), String(s.index), false, s.index === m.index)));
    select.disabled = m.meshes.length < 2;
    $('target-name').textContent = `${file.name}, mesh ${m.name} (${m.vertices} vertices)`;
    for (const l of state.landmarks) l.target = null;
    $('fit').disabled = false;
    refreshLandmarks();
    status(`${file.name}: mesh ${m.name}, ${m.vertices} vertices. Pick landmarks, or fit without them.`);
  } catch (err) {
    status(`${file.name}: the server refused it (${err.message || err})`);
  }
}

$('target-file').addEventListener('change', (e) => { if (e.target.files[0]) loadTarget(e.target.files[0]); });
$('target-mesh').addEventListener('change', (e) => { if (state.target) loadTarget(state.target.file, e.target.value); });
$('source-file').addEventListener('change', async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  try {
    const m = await uploadMesh(file);
    state.source = { name: file.name, file, vertices: m.vertices };
    views.source.setMesh(m.positions, m.faces);
    $('source-name').textContent = `${file.name} (${m.vertices} vertices)`;
    for (const l of state.landmarks) l.source = null;
    clearFit();
    refreshLandmarks();
    status(`source ${file.name}: ${m.vertices} vertices (the sample sentence plays only with the server's template)`);
  } catch (err) {
    status(`${file.name}: the server refused it (${err.message || err})`);
  }
});

async function loadTemplate() {
  const reply = await fetch('/v1/retarget/source');
  if (!reply.ok) throw new Error(`${reply.status}: ${await errorOf(reply)}`);
  const m = await reply.json();
  state.source = { name: m.name, vertices: m.vertices };
  // The template's default set (when the server has one): the source ends are picked already.
  if (m.landmarks && m.landmarks.length) state.landmarks = m.landmarks.map((l) => ({ name: l.name, source: l.source, target: null }));
  views.source.setMesh(m.positions, m.faces);
  $('source-name').textContent = `${m.name} (${m.vertices} vertices)`;
  refreshLandmarks();
}

// ---- the fit

function showFitOverlay() {
  if (!state.fit || !$('show-fit').checked || state.clip) { if (!state.clip) views.target.setExtra(null); return; }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute(state.fit.fitted_source, 3));
  g.setIndex(state.fit.source_faces);
  views.target.setExtra(new THREE.Mesh(g, new THREE.MeshBasicMaterial({ color: 0x4f8ff7, wireframe: true, transparent: true, opacity: 0.45 })));
}
$('show-fit').addEventListener('change', showFitOverlay);

async function runFit() {
  if (!state.target) return;
  const chosen = complete();
  const form = new FormData();
  form.append('target', state.target.file, state.target.file.name);
  if (chosen.length) form.append('landmarks', new Blob([landmarksJson()], { type: 'application/json' }), 'landmarks.json');
  if (state.source.file) form.append('source', state.source.file, state.source.file.name);
  // The mesh by name, as `--target-mesh` takes it; by index when another mesh has its name.
  const named = state.target.meshes.filter((x) => x.name === state.target.mesh).length === 1;
  const query = new URLSearchParams({ target_mesh: named ? state.target.mesh : String(state.target.index) });
  if ($('force').checked) query.set('force', '1');
  clearFit();
  $('fit').disabled = true;
  status(`fitting the template onto ${state.target.mesh}` + (chosen.length ? ` with ${chosen.length} landmarks…` : ' (automatic)…'));
  const started = performance.now();
  try {
    const reply = await fetch('/v1/retarget/fit?' + query, { method: 'POST', body: form });
    if (!reply.ok) throw new Error(`${reply.status}: ${await errorOf(reply)}`);
    state.fit = await reply.json();
    $('report').textContent = state.fit.summary;  // retarget::describe, as the CLI prints it
    for (const id of ['download-fit', 'show-fit']) $(id).disabled = false;
    $('play').disabled = !!state.source.file;
    showFitOverlay();
    status(`fitted in ${((performance.now() - started) / 1000).toFixed(1)} s` + (chosen.length ? ` with ${chosen.length} landmarks` : ''));
  } catch (err) {
    status(`the fit failed (${err.message || err})`);
  } finally {
    $('fit').disabled = false;
  }
}
$('fit').addEventListener('click', runFit);

// ---- the sample sentence on the target

async function playClip() {
  if (!state.fit) return;
  $('play').disabled = true;
  status('animating the sample sentence and moving it onto the target…');
  try {
    const [clip, wav] = await Promise.all([
      fetch('/v1/retarget/apply?format=glb', { method: 'POST', body: state.fit.fit, headers: { 'Content-Type': 'application/json' } }),
      fetch('/v1/sample.wav'),
    ]);
    if (!clip.ok) throw new Error(`${clip.status}: ${await errorOf(clip)}`);
    if (!wav.ok) throw new Error(`the sample sentence: ${wav.status}`);
    const gltf = await new GLTFLoader().parseAsync(await clip.arrayBuffer(), '');
    gltf.scene.traverse((o) => { if (o.isMesh) o.material = new THREE.MeshStandardMaterial({ color: 0xc9a08a, roughness: 0.6 }); });
    const mixer = new THREE.AnimationMixer(gltf.scene);
    const animation = gltf.animations[0];
    if (animation) mixer.clipAction(animation).play();
    mixer.setTime(0);
    state.clip = { mixer, duration: animation ? animation.duration : 0 };
    views.target.mesh.visible = false;
    views.target.setMarkers([]);
    views.target.setExtra(gltf.scene);
    audio.src = URL.createObjectURL(await wav.blob());
    await audio.play().catch(() => { /* autoplay refused: press play again */ });
    status(`the sample sentence on the target: ${state.clip.duration.toFixed(2)} s`);
  } catch (err) {
    status(`no clip (${err.message || err})`);
  } finally {
    $('play').disabled = false;
  }
}
$('play').addEventListener('click', playClip);

function tick() {
  if (state.clip) {  // the clip's time is the audio's
    const t = Math.min(audio.currentTime, Math.max(state.clip.duration - 1e-4, 0));
    if (t !== state.clip.mixer.time) { state.clip.mixer.setTime(t); views.target.dirty = true; }
  }
  views.source.render();
  views.target.render();
  requestAnimationFrame(tick);
}
requestAnimationFrame(tick);

loadTemplate().then(() => status('The template is loaded. Open the target head.'))
  .catch((err) => status(`no template (${err.message || err})`));

// For scripts and tests.
window.picker = {
  state: () => ({
    source: state.source && { name: state.source.name, vertices: state.source.vertices },
    target: state.target && { name: state.target.name, mesh: state.target.mesh, vertices: state.target.vertices },
    landmarks: state.landmarks.map((l) => ({ ...l })),
    active: state.active,
    report: state.fit ? state.fit.report : null,
    fitted: state.fit ? state.fit.fitted_source : null,
    clip: state.clip ? { duration: state.clip.duration, time: state.clip.mixer.time } : null,
    status: $('status').textContent,
  }),
  project: (side, index) => views[side].project(index),
  camera: (side) => ({ position: views[side].camera.position.toArray() }),
  select: (i) => { state.active = i; refreshLandmarks(); },
};
window.dispatchEvent(new Event('picker-ready'));
