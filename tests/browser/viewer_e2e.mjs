#!/usr/bin/env node
// End-to-end test of the web viewer of `codetalker serve` in a real browser (headless Debian
// Chromium, WebGL through SwiftShader, driven by playwright-core):
//   1. `codetalker serve --port 0` serves the bundled model and face; the page shows the face at
//      rest before any user action and names the model as the synthetic demo model;
//   2. a .glb of the demo sentence (from POST /v1/animate?format=glb) is opened with the page's
//      file input, with its speech as the audio file;
//   3. the face is drawn (most of its box differs from the background), and between two times
//      of the clip the mouth region changes more than the forehead;
//   4. Play runs the animation on the audio clock (the clip time follows audio.currentTime);
//   5. Record, with Chromium's fake microphone playing the speech file, animates the recording
//      through /v1/animate and plays it;
//   6. the one-click sample sentence is animated and plays on the audio clock;
//   7. with --facecap (the shared facecap.glb rig, when it is there): the sentence retargeted
//      onto its head and solved on the rig (`rig solve --out` the rig scene as a .glb) plays, and
//      its mouth region changes more than its forehead.
// Screenshots: <work>/viewer_t1.png, viewer_t2.png, viewer_recorded.png, viewer_rig_open.png.
//
// usage: node viewer_e2e.mjs --cli build/codetalker --work DIR [--mesh models/synth_face.ply --facecap F.glb]
// Exit 0 pass, 1 fail, 77 skipped (only with CODETALKER_SKIP_BROWSER_TEST=1).
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import zlib from 'node:zlib';

import { checker, parseArgs, requireArgs, startServer, unavailable } from '../support/e2e.mjs';

const args = parseArgs(process.argv);
requireArgs(args, 'viewer_e2e', ['cli', 'work']);
const CHROMIUM = process.env.CODETALKER_CHROMIUM || '/usr/bin/chromium';
const INSTALL = './scripts/setup.sh installs both (apt: chromium; npm ci in tests/browser)';
if (!fs.existsSync(CHROMIUM)) unavailable('viewer_browser', CHROMIUM + ' not found', INSTALL, 'CODETALKER_SKIP_BROWSER_TEST');
let chromium;
try {
  ({ chromium } = await import('playwright-core'));
} catch (e) {
  unavailable('viewer_browser', 'node module playwright-core not found (tests/browser/node_modules): ' + e.message, INSTALL,
    'CODETALKER_SKIP_BROWSER_TEST');
}

const { check, fail, failures } = checker();
let server = null, context = null, base = '';
function cleanup() {
  if (server && server.exitCode === null) server.kill('SIGTERM');
}
process.on('exit', cleanup);
const watchdog = setTimeout(() => { console.error('viewer_e2e: timed out'); cleanup(); process.exit(1); }, 385000);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

const work = path.resolve(args.work);
fs.rmSync(work, { recursive: true, force: true });
fs.mkdirSync(work, { recursive: true });
const cli = path.resolve(args.cli);

// ---- speech: the demo's eSpeak sentence (no video) ----
execFileSync(cli, ['-q', 'demo', '--no-video', '--out', path.join(work, 'demo'),
  '--text', 'Hello there, how are you doing today?'], { stdio: 'inherit' });
const wav = path.join(work, 'demo', 'speech.wav');

// ---- a textured character: the demo's .glb given its own PNG texture (a red and blue
// checker, planar texture coordinates) the way `retarget apply` writes a character's ----
const texturedGlb = path.join(work, 'textured.glb');
{
  const src = fs.readFileSync(path.join(work, 'demo', 'out.glb'));
  const jsonLen = src.readUInt32LE(12);
  const doc = JSON.parse(src.subarray(20, 20 + jsonLen).toString('utf8'));
  const binAt = 20 + jsonLen + 8;
  let bin = Buffer.from(src.subarray(binAt, binAt + src.readUInt32LE(20 + jsonLen)));
  const pos = doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION];
  const view = doc.bufferViews[pos.bufferView];
  const p = new Float32Array(bin.buffer.slice(bin.byteOffset + (view.byteOffset || 0), bin.byteOffset + (view.byteOffset || 0) + pos.count * 12));
  const uv = new Float32Array(pos.count * 2);
  for (let i = 0; i < pos.count; i++) {
    uv[2 * i] = (p[3 * i] - pos.min[0]) / (pos.max[0] - pos.min[0]);
    uv[2 * i + 1] = 1 - (p[3 * i + 1] - pos.min[1]) / (pos.max[1] - pos.min[1]);
  }
  const png = checkerPng(64, 8, [230, 20, 20], [20, 20, 230]);
  const add = (bytes) => {
    const pad = (4 - (bin.length % 4)) % 4;
    bin = Buffer.concat([bin, Buffer.alloc(pad), bytes]);
    doc.bufferViews.push({ buffer: 0, byteOffset: bin.length - bytes.length, byteLength: bytes.length });
    return doc.bufferViews.length - 1;
  };
  doc.accessors.push({ bufferView: add(Buffer.from(uv.buffer)), componentType: 5126, count: pos.count, type: 'VEC2' });
  doc.meshes[0].primitives[0].attributes.TEXCOORD_0 = doc.accessors.length - 1;
  doc.images = [{ bufferView: add(png), mimeType: 'image/png' }];
  doc.samplers = [{}];
  doc.textures = [{ source: 0, sampler: 0 }];
  doc.materials[doc.meshes[0].primitives[0].material].pbrMetallicRoughness.baseColorTexture = { index: 0 };
  doc.materials[doc.meshes[0].primitives[0].material].pbrMetallicRoughness.baseColorFactor = [1, 1, 1, 1];
  bin = Buffer.concat([bin, Buffer.alloc((4 - (bin.length % 4)) % 4)]);
  doc.buffers = [{ byteLength: bin.length }];
  let text = Buffer.from(JSON.stringify(doc));
  text = Buffer.concat([text, Buffer.alloc((4 - (text.length % 4)) % 4, 0x20)]);
  const header = Buffer.alloc(12), jh = Buffer.alloc(8), bh = Buffer.alloc(8);
  header.writeUInt32LE(0x46546c67, 0), header.writeUInt32LE(2, 4), header.writeUInt32LE(12 + 8 + text.length + 8 + bin.length, 8);
  jh.writeUInt32LE(text.length, 0), jh.writeUInt32LE(0x4e4f534a, 4);
  bh.writeUInt32LE(bin.length, 0), bh.writeUInt32LE(0x004e4942, 4);
  fs.writeFileSync(texturedGlb, Buffer.concat([header, jh, text, bh, bin]));
}

// ---- a character: the sentence on the facecap rig (fit, apply, solve → the rig scene .glb) ----
let rigGlb = null, rigOpen = 0;
if (args.facecap && args.mesh && fs.existsSync(args.facecap)) {
  const fit = path.join(work, 'facecap.fit'), head = path.join(work, 'facecap_head.npy');
  rigGlb = path.join(work, 'facecap_rig.glb');
  execFileSync(cli, ['-q', 'retarget', 'fit', '--source', args.mesh, '--target', args.facecap, '--no-png', '--out', fit],
    { stdio: 'inherit' });
  execFileSync(cli, ['-q', 'retarget', 'apply', '--fit', fit, '--vertices', path.join(work, 'demo', 'out.npy'), '--out', head],
    { stdio: 'inherit' });
  execFileSync(cli, ['-q', 'rig', 'solve', '--rig', args.facecap, '--vertices', head, '--out', rigGlb], { stdio: 'inherit' });
  // The frame where the solved jaw opens most (the same solve, as JSON).
  const weights = path.join(work, 'facecap_rig.json');
  execFileSync(cli, ['-q', 'rig', 'solve', '--rig', args.facecap, '--vertices', head, '--out', weights], { stdio: 'inherit' });
  const w = JSON.parse(fs.readFileSync(weights, 'utf8')), jaw = w.names.indexOf('jawOpen');
  rigOpen = w.weights.reduce((best, f, t) => (f[jaw] > w.weights[best][jaw] ? t : best), 0);
  console.log(`the character's jaw opens most at frame ${rigOpen} (jawOpen ${w.weights[rigOpen][jaw]})`);
} else {
  console.log('note: no --facecap rig (' + (args.facecap || 'not given') + '): the character is not checked');
}

// ---- codetalker serve ----
({ child: server, base } = await startServer(cli, ['serve', '--port', '0', '--access-log', path.join(work, 'access.jsonl')]));
console.log('serve: ' + base);

const glbReply = await fetch(base + '/v1/animate?format=glb', { method: 'POST', body: fs.readFileSync(wav),
  headers: { 'Content-Type': 'audio/wav' } });
check(glbReply.status === 200, 'POST /v1/animate?format=glb: ' + glbReply.status);
const glb = path.join(work, 'clip.glb');
fs.writeFileSync(glb, Buffer.from(await glbReply.arrayBuffer()));
const frames = Number(glbReply.headers.get('x-frames'));
check(frames > 30, 'the clip has ' + frames + ' frames');

// Statistics of the canvas at clip time t, computed in the page from the WebGL pixels:
// the face's box (pixels unlike the background) and the RGB bytes for region differences.
// An RGB PNG of a checker of `cell`-pixel squares in colours a and b.
function checkerPng(size, cell, a, b) {
  const raw = Buffer.alloc(size * (1 + 3 * size));
  for (let y = 0; y < size; y++)
    for (let x = 0; x < size; x++) raw.set(((x / cell | 0) + (y / cell | 0)) % 2 ? a : b, y * (1 + 3 * size) + 1 + 3 * x);
  const crcTable = Array.from({ length: 256 }, (_, n) => {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    return c >>> 0;
  });
  const crc = (buf) => { let c = 0xffffffff; for (const x of buf) c = crcTable[(c ^ x) & 0xff] ^ (c >>> 8); return (c ^ 0xffffffff) >>> 0; };
  const chunk = (type, data) => {
    const len = Buffer.alloc(4), sum = Buffer.alloc(4), td = Buffer.concat([Buffer.from(type), data]);
    len.writeUInt32BE(data.length), sum.writeUInt32BE(crc(td));
    return Buffer.concat([len, td, sum]);
  };
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(size, 0), ihdr.writeUInt32BE(size, 4), ihdr.set([8, 2, 0, 0, 0], 8);
  return Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]), chunk('IHDR', ihdr),
    chunk('IDAT', zlib.deflateSync(raw)), chunk('IEND', Buffer.alloc(0))]);
}

async function capture(page, t, file) {
  await page.evaluate((time) => window.viewer.seek(time), t);
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  await page.locator('#view').screenshot({ path: path.join(work, file) });
  return page.evaluate(() => {
    const c = document.getElementById('view');
    const g = document.createElement('canvas');
    g.width = c.width; g.height = c.height;
    const ctx = g.getContext('2d');
    ctx.drawImage(c, 0, 0);
    const { data } = ctx.getImageData(0, 0, g.width, g.height);
    const bg = [data[0], data[1], data[2]];
    let x0 = g.width, y0 = g.height, x1 = -1, y1 = -1, count = 0;
    for (let y = 0; y < g.height; y++) for (let x = 0; x < g.width; x++) {
      const i = 4 * (y * g.width + x);
      if (Math.abs(data[i] - bg[0]) + Math.abs(data[i + 1] - bg[1]) + Math.abs(data[i + 2] - bg[2]) > 30) {
        count++; x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
    }
    return { w: g.width, h: g.height, count, box: [x0, y0, x1, y1], pixels: Array.from(data) };
  });
}

// Mean absolute RGB difference of a and b inside the box fractions [fx0, fy0, fx1, fy1] of a's face box.
function regionDiff(a, b, [fx0, fy0, fx1, fy1]) {
  const [x0, y0, x1, y1] = a.box;
  const X0 = Math.round(x0 + fx0 * (x1 - x0)), X1 = Math.round(x0 + fx1 * (x1 - x0));
  const Y0 = Math.round(y0 + fy0 * (y1 - y0)), Y1 = Math.round(y0 + fy1 * (y1 - y0));
  let sum = 0, n = 0;
  for (let y = Y0; y < Y1; y++) for (let x = X0; x < X1; x++) {
    const i = 4 * (y * a.w + x);
    sum += Math.abs(a.pixels[i] - b.pixels[i]) + Math.abs(a.pixels[i + 1] - b.pixels[i + 1]) + Math.abs(a.pixels[i + 2] - b.pixels[i + 2]);
    n++;
  }
  return n ? sum / n : 0;
}

let errors = [];  // the page's console errors and uncaught exceptions
try {
  const profile = fs.mkdtempSync(path.join(work, 'profile-'));
  context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    viewport: { width: 1280, height: 900 },
    args: ['--headless', '--no-sandbox', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
      '--autoplay-policy=no-user-gesture-required', '--use-fake-ui-for-media-stream',
      '--use-fake-device-for-media-stream', '--use-file-for-fake-audio-capture=' + wav],
  });
  await context.grantPermissions(['microphone'], { origin: base });
  const page = context.pages()[0] || await context.newPage();
  errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(base + '/');
  await page.waitForFunction(() => window.viewer !== undefined, null, { timeout: 20000 });
  await page.waitForFunction(() => document.getElementById('condition').options.length > 0, null, { timeout: 10000 });
  check((await page.textContent('#model')).includes('synthetic'), 'the page names the model: ' + await page.textContent('#model'));

  // ---- the first screen: the face at rest, before any user action ----
  await page.waitForFunction(() => /face at rest/.test(window.viewer.state().status), null, { timeout: 20000 });
  const rest = await capture(page, 0.0, 'viewer_rest.png');
  check(rest.count > 0.05 * rest.w * rest.h && rest.box[2] - rest.box[0] > rest.w / 4,
    `the face at rest is drawn at once: ${rest.count} pixels unlike the background, box ${rest.box}`);

  // ---- open the .glb and its audio with the file inputs ----
  await page.setInputFiles('#audio-file', wav);
  await page.setInputFiles('#glb-file', glb);
  await page.waitForFunction(() => window.viewer.state().duration > 0, null, { timeout: 20000 });
  const state = await page.evaluate(() => window.viewer.state());
  check(Math.abs(state.duration - (frames - 1) / 30) < 0.05 || Math.abs(state.duration - frames / 30) < 0.05,
    'the animation lasts ' + state.duration.toFixed(3) + ' s for ' + frames + ' frames at 30 fps');

  // ---- the face is drawn, and its mouth moves ----
  const a = await capture(page, 0.0, 'viewer_t0.png');
  const b = await capture(page, 0.8, 'viewer_t1.png');
  const c = await capture(page, 1.5, 'viewer_t2.png');
  const [x0, y0, x1, y1] = a.box;
  check(a.count > 0.05 * a.w * a.h && x1 - x0 > a.w / 4 && y1 - y0 > a.h / 4,
    `the face is drawn: ${a.count} pixels unlike the background, box ${a.box}`);
  const mouth = [0.3, 0.6, 0.7, 0.9], forehead = [0.25, 0.05, 0.75, 0.3];
  // At one of the two times the mouth has clearly moved; at both it moved more than the forehead
  // (at a given time the lips may be back near their shape at 0 s: the retrained bundled model's
  // mouth closes between words).
  let moved = 0;
  for (const [name, other] of [['0.8 s', b], ['1.5 s', c]]) {
    const dm = regionDiff(a, other, mouth), df = regionDiff(a, other, forehead);
    moved = Math.max(moved, dm);
    check(dm > 0.1 && dm > 3 * df, `from 0 s to ${name} the mouth region changes (${dm.toFixed(2)}) more than the forehead (${df.toFixed(2)})`);
  }
  check(moved > 1.0, `the mouth region changes clearly at one of the two times (largest change ${moved.toFixed(2)})`);

  // ---- playback follows the audio clock ----
  await page.evaluate(() => window.viewer.seek(0));
  await page.click('#play');
  await sleep(1200);
  const playing = await page.evaluate(() => ({ s: window.viewer.state(), audio: document.getElementById('audio').currentTime,
    paused: document.getElementById('audio').paused }));
  check(!playing.paused && playing.audio > 0.3, 'the audio plays (currentTime ' + playing.audio.toFixed(2) + ' s)');
  check(Math.abs(playing.s.time - playing.audio) < 0.05, 'the animation time follows the audio (' +
    playing.s.time.toFixed(3) + ' vs ' + playing.audio.toFixed(3) + ' s)');
  await page.click('#pause');

  // ---- record from the (fake) microphone ----
  // The clip's length is the time between the recorder starting and stop being pressed; on a
  // loaded machine that can exceed the 2.5 s slept here, so it is measured, not assumed.
  await page.click('#record');
  await page.waitForFunction(() => /recording/.test(document.getElementById('status').textContent), null, { timeout: 30000 });
  const recordStart = Date.now();
  await sleep(2500);
  await page.click('#stop');
  const recordedFor = (Date.now() - recordStart) / 1000;
  await page.waitForFunction(() => /animated in/.test(document.getElementById('status').textContent) ||
    /refused|no microphone/.test(document.getElementById('status').textContent), null, { timeout: 60000 });
  const recorded = await page.textContent('#status');
  check(/animated in/.test(recorded), 'the recording was animated: ' + recorded);
  const rs = await page.evaluate(() => window.viewer.state());
  check(rs.loaded && rs.duration > 1.5 && rs.duration < recordedFor + 1.0,
    'the recorded clip lasts ' + rs.duration.toFixed(2) + ' s (recorded for ' + recordedFor.toFixed(2) + ' s)');
  await sleep(500);
  await page.locator('#view').screenshot({ path: path.join(work, 'viewer_recorded.png') });

  // ---- the one-click sample: animated, with sound, on the audio clock ----
  await page.click('#pause');
  await page.click('#sample');
  await page.waitForFunction(() => /the sample sentence, animated in/.test(document.getElementById('status').textContent) ||
    /refused|no sample/.test(document.getElementById('status').textContent), null, { timeout: 60000 });
  check(/animated in/.test(await page.textContent('#status')), 'the sample was animated: ' + await page.textContent('#status'));
  await sleep(800);
  const sample = await page.evaluate(() => ({ s: window.viewer.state(), audio: document.getElementById('audio').currentTime,
    paused: document.getElementById('audio').paused }));
  check(!sample.paused && sample.audio > 0.2 && sample.s.duration > 1, 'the sample plays with its sound (' +
    sample.audio.toFixed(2) + ' s of ' + sample.s.duration.toFixed(2) + ')');
  check(Math.abs(sample.s.time - sample.audio) < 0.05, 'the sample follows the audio clock (' +
    sample.s.time.toFixed(3) + ' vs ' + sample.audio.toFixed(3) + ' s)');
  await page.screenshot({ path: path.join(work, 'viewer_page.png') });

  // ---- a character with its own PNG texture is drawn with it, the others in the skin tone ----
  check(await page.evaluate(() => window.viewer.state().textured) === 0, 'the model\'s face is drawn in the skin tone (0 textured)');
  await page.click('#pause');
  await page.setInputFiles('#glb-file', texturedGlb);
  await page.waitForFunction(() => /textured\.glb/.test(window.viewer.state().status), null, { timeout: 20000 });
  const tx = await page.evaluate(() => window.viewer.state().textured);
  const shot = await capture(page, 0.0, 'viewer_textured.png');
  let red = 0, blue = 0;
  for (let i = 0; i < shot.pixels.length; i += 4) {
    const [r, g, bb] = [shot.pixels[i], shot.pixels[i + 1], shot.pixels[i + 2]];
    if (r > 2 * g + 20 && r > 2 * bb + 20) red++;
    if (bb > 2 * g + 20 && bb > 2 * r + 20) blue++;
  }
  check(tx === 1 && red > 0.05 * shot.count && blue > 0.05 * shot.count,
    `the textured character keeps its checker: ${tx} textured mesh, red ${red} and blue ${blue} of ${shot.count} pixels`);

  // ---- the character (rig scene, weights animation) plays and its mouth moves ----
  if (rigGlb) {
    await page.click('#pause');
    await page.setInputFiles('#audio-file', wav);
    await page.setInputFiles('#glb-file', rigGlb);
    await page.waitForFunction(() => /facecap_rig\.glb/.test(window.viewer.state().status), null, { timeout: 20000 });
    const rigStatus = await page.evaluate(() => window.viewer.state().status);
    check(!/not a glTF/.test(rigStatus), 'the rig scene (its KTX2 skin kept, no fallback image) loads: ' + rigStatus);
    const rs0 = await capture(page, 0.0, 'viewer_rig_t0.png');
    check(rs0.count > 0.05 * rs0.w * rs0.h, `the character is drawn: ${rs0.count} pixels unlike the background`);
    const open = await capture(page, rigOpen / 30, 'viewer_rig_open.png');
    const dm = regionDiff(rs0, open, mouth), df = regionDiff(rs0, open, forehead), rigMoved = dm;
    check(dm > 3 * df, `the character from 0 s to ${(rigOpen / 30).toFixed(2)} s (its jaw most open): the mouth region ` +
      `changes (${dm.toFixed(2)}) more than the forehead (${df.toFixed(2)})`);
    check(rigMoved > 1.0, `the character's mouth moves clearly at one of the two times (largest change ${rigMoved.toFixed(2)})`);
  }
  check(errors.length === 0, 'no errors in the page' + (errors.length ? ': ' + errors.join(' | ') : ''));
} catch (e) {
  console.error(e);
  if (errors.length) console.error('errors in the page: ' + errors.join(' | '));
  fail();
} finally {
  if (context) await context.close();
}

// ---- the access log has one JSON line per request ----
cleanup();
await new Promise((r) => (server.exitCode !== null ? r() : server.once('exit', r)));
const lines = fs.readFileSync(path.join(work, 'access.jsonl'), 'utf8').trim().split('\n').map((l) => JSON.parse(l));
check(lines.some((l) => l.path === '/v1/animate' && l.status === 200 && typeof l.ms === 'number'),
  'the access log has the animate requests with their latency (' + lines.length + ' lines)');
check(server.exitCode === 0, 'serve exits 0 on SIGTERM (' + server.exitCode + ')');
clearTimeout(watchdog);
console.log(failures() ? `viewer_e2e: ${failures()} check(s) FAILED` : 'viewer_e2e: all checks passed');
process.exit(failures() ? 1 : 0);
