// The web viewer of `codetalker serve`: plays a .glb (morph-target animation) in sync with
// its audio, and animates speech recorded from the microphone (or a file) via /v1/animate.
import * as THREE from '/three/three.module.js';
import { GLTFLoader } from '/three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from '/three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const canvas = $('view');
const audio = $('audio');
const status = (text) => { $('status').textContent = text; };

const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
renderer.setSize(canvas.clientWidth, canvas.clientHeight, false);
renderer.outputColorSpace = THREE.SRGBColorSpace;
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x202124);
const camera = new THREE.PerspectiveCamera(25, 1, 0.001, 100);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = false;
// A soft three-point light: key, fill and rim.
scene.add(new THREE.HemisphereLight(0xffffff, 0x404048, 0.9));
const key = new THREE.DirectionalLight(0xffffff, 1.6);
const fill = new THREE.DirectionalLight(0xdde4ff, 0.6);
const rim = new THREE.DirectionalLight(0xffffff, 0.8);
scene.add(key, fill, rim);

// KTX2/WebP textures without a PNG/JPEG fallback (what `retarget apply` keeps of a gltfpack'd
// character) load as no texture: three.js would otherwise look for the missing fallback image
// and refuse the whole file.
const gltfLoader = new GLTFLoader().register((parser) => ({
  name: 'codetalker_texture_without_fallback',
  loadTexture(index) {
    const t = parser.json.textures[index];
    return t && t.source === undefined ? Promise.resolve(null) : null;
  },
}));

let face = null;    // the loaded scene root
let textured = 0;   // meshes drawn with their own textured material
let mixer = null;   // drives the morph weights
let duration = 0;   // seconds
let clockStart = 0; // playback without audio: performance.now() at t = 0
let pausedAt = 0;
let playing = false;
let audioUrl = null;

function frameCamera(object) {
  const box = new THREE.Box3().setFromObject(object);
  const size = box.getSize(new THREE.Vector3());
  const center = box.getCenter(new THREE.Vector3());
  const radius = size.length() / 2 || 1;
  const distance = radius / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2)) * 0.9;
  camera.position.set(center.x, center.y, center.z + distance);
  camera.near = distance / 100;
  camera.far = distance * 100;
  camera.updateProjectionMatrix();
  controls.target.copy(center);
  controls.update();
  key.position.set(center.x + radius, center.y + radius, center.z + 2 * radius);
  fill.position.set(center.x - 2 * radius, center.y, center.z + radius);
  rim.position.set(center.x, center.y + radius, center.z - 2 * radius);
}

function currentTime() {
  if (audio.src && !Number.isNaN(audio.duration)) return audio.currentTime;
  return playing ? (performance.now() - clockStart) / 1000 : pausedAt;
}

function setTime(t) {
  if (!mixer) return;
  mixer.setTime(Math.min(Math.max(t, 0), Math.max(duration - 1e-4, 0)));
}

async function loadGlb(buffer, label) {
  const gltf = await gltfLoader.parseAsync(buffer, '');
  if (face) scene.remove(face);
  face = gltf.scene;
  // A character whose own texture loaded (a PNG or JPEG one: `retarget apply` and `rig solve`
  // keep the character's materials) keeps its look; the rest is drawn in one skin tone (the
  // model's face has colours by name only; a KTX2 texture would need three.js's Basis
  // transcoder, WebAssembly that evaluates strings, which the page's policy refuses).
  textured = 0;
  face.traverse((o) => {
    if (!o.isMesh) return;
    if (o.material && o.material.map) textured += 1;
    else o.material = new THREE.MeshStandardMaterial({ color: 0xc9a08a, roughness: 0.55, metalness: 0.0 });
  });
  scene.add(face);
  frameCamera(face);
  mixer = new THREE.AnimationMixer(face);
  const clip = gltf.animations[0];
  duration = clip ? clip.duration : 0;
  if (clip) mixer.clipAction(clip).play();
  setTime(0);
  pausedAt = 0;
  playing = false;
  const extras = gltf.asset && gltf.asset.extras ? gltf.asset.extras : (gltf.parser.json.extras || {});
  for (const id of ['play', 'pause', 'seek']) $(id).disabled = !clip;
  $('seek').max = String(duration);
  status(`${label}: ${duration.toFixed(2)} s` + (extras.fps ? ` at ${extras.fps} fps` : '') +
         (clip ? `, ${clip.tracks.length} track(s)` : ', no animation'));
  return { duration, extras };
}

function setAudio(blobOrNull) {
  if (audioUrl) URL.revokeObjectURL(audioUrl);
  audioUrl = blobOrNull ? URL.createObjectURL(blobOrNull) : null;
  if (audioUrl) audio.src = audioUrl;
  else audio.removeAttribute('src');
  audio.load();
}

function play() {
  if (!mixer) return;
  playing = true;
  if (audio.src) {
    if (audio.currentTime >= duration - 0.01) audio.currentTime = 0;
    audio.play().catch(() => { /* autoplay refused: the clock still runs */ });
  }
  clockStart = performance.now() - pausedAt * 1000;
}

function pause() {
  pausedAt = currentTime();
  playing = false;
  if (audio.src) audio.pause();
}

function seek(t) {
  pausedAt = t;
  clockStart = performance.now() - t * 1000;
  if (audio.src) audio.currentTime = t;
  setTime(t);
}

function tick() {
  if (mixer) {
    let t = currentTime();
    if (playing && t >= duration) { playing = false; pausedAt = duration; t = duration; }
    if (playing || !audio.src) setTime(t);
    else setTime(audio.currentTime);
    $('time').textContent = `${t.toFixed(2)} / ${duration.toFixed(2)} s`;
    if (document.activeElement !== $('seek')) $('seek').value = String(t);
  }
  controls.update();
  renderer.render(scene, camera);
  requestAnimationFrame(tick);
}
requestAnimationFrame(tick);

async function animateSpeech(blob, name) {
  const condition = $('condition').value;
  status(`animating ${name} (${(blob.size / 1024).toFixed(0)} KB)…`);
  const started = performance.now();
  const reply = await fetch(`/v1/animate?format=glb&condition=${encodeURIComponent(condition)}`, {
    method: 'POST', body: blob, headers: { 'Content-Type': blob.type || 'application/octet-stream' },
  });
  if (!reply.ok) {
    let message = reply.statusText;
    try { message = (await reply.json()).error; } catch (e) { /* not JSON */ }
    status(`the server refused it (${reply.status}): ${message}`);
    return null;
  }
  const buffer = await reply.arrayBuffer();
  setAudio(blob);
  const info = await loadGlb(buffer, `${name}, animated in ${((performance.now() - started) / 1000).toFixed(1)} s`);
  play();
  return info;
}

// ---- controls

$('glb-file').addEventListener('change', async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  try {
    await loadGlb(await file.arrayBuffer(), file.name);
    if (!$('audio-file').files[0]) setAudio(null);
  } catch (err) {
    status(`${file.name}: not a glTF binary this viewer can read (${err.message || err})`);
  }
});
$('audio-file').addEventListener('change', (e) => { if (e.target.files[0]) setAudio(e.target.files[0]); });
$('speech-file').addEventListener('change', (e) => { if (e.target.files[0]) animateSpeech(e.target.files[0], e.target.files[0].name); });
$('play').addEventListener('click', play);
$('pause').addEventListener('click', pause);
$('seek').addEventListener('input', (e) => seek(parseFloat(e.target.value)));

let recorder = null;
$('record').addEventListener('click', async () => {
  let stream;
  try {
    stream = await navigator.mediaDevices.getUserMedia({ audio: true });
  } catch (err) {
    status(`no microphone: ${err.message || err}`);
    return;
  }
  const chunks = [];
  recorder = new MediaRecorder(stream);
  recorder.ondataavailable = (ev) => { if (ev.data.size) chunks.push(ev.data); };
  recorder.onstop = () => {
    stream.getTracks().forEach((t) => t.stop());
    $('record').classList.remove('on');
    $('record').disabled = false;
    $('stop').disabled = true;
    animateSpeech(new Blob(chunks, { type: recorder.mimeType || 'audio/webm' }), 'your recording');
  };
  recorder.start();
  $('record').classList.add('on');
  $('record').disabled = true;
  $('stop').disabled = false;
  status('recording… press stop when done');
});
$('stop').addEventListener('click', () => { if (recorder && recorder.state === 'recording') recorder.stop(); });

$('sample').addEventListener('click', async () => {
  $('sample').disabled = true;
  try {
    const reply = await fetch('/v1/sample.wav');
    if (!reply.ok) throw new Error(`${reply.status} ${reply.statusText}`);
    await animateSpeech(await reply.blob(), 'the sample sentence');
  } catch (err) {
    status(`no sample sentence: ${err.message || err}`);
  } finally {
    $('sample').disabled = false;
  }
});

fetch('/v1/models').then((r) => r.json()).then((m) => {
  $('model').textContent = `${m.model}: ${m.vertices} vertices (${m.dataset} layout), ${m.fps} fps`;
  for (const c of m.conditions) $('condition').add(new Option(c, c));
}).catch(() => { $('model').textContent = 'no model information'; });

// The first screen: the server's face at rest, at once (no click needed).
fetch('/v1/face.glb').then(async (r) => {
  if (!r.ok) throw new Error(r.status === 404 ? 'the server\'s face has no triangles' : `${r.status}`);
  const buffer = await r.arrayBuffer();
  if (mixer) return;  // something was opened meanwhile
  await loadGlb(buffer, 'the face at rest');
  status('The face at rest. Animate the sample sentence, record your voice, or open a .glb.');
}).catch((err) => status(`Open a .glb, or record your voice (no face to show: ${err.message || err}).`));

// For scripts and tests: load from bytes, seek, and read the state.
window.viewer = {
  loadGlb: (bytes, label = 'clip') => loadGlb(bytes, label),
  animateSpeech,
  play, pause, seek,
  state: () => ({ loaded: !!mixer, duration, time: currentTime(), playing, textured, status: $('status').textContent }),
};
window.dispatchEvent(new Event('viewer-ready'));
