#!/usr/bin/env node
// End-to-end test of the landmark picker (/retarget) of `codetalker serve` in headless Chromium
// (WebGL through SwiftShader, driven by playwright-core), with the facecap rig as the target:
//   1. the picker's endpoints refuse bad uploads with a 4xx naming the problem: not a mesh, a
//      file type it does not read, a body over --max-body, landmarks out of range, a broken FIT,
//      a cross-origin POST; FLAME_sample.ply reads as its 5,023 vertices;
//   2. the page shows the server's template, and facecap.glb uploaded with the file input reads
//      as its head mesh (2,694 vertices); an automatic fit (no landmarks) runs, and a second fit
//      sent meanwhile is answered 503;
//   3. vertices chosen by this test (visible from the view's camera, checked here by casting
//      rays against every triangle, not by the page) are clicked at their projected positions on
//      both meshes: the page records exactly those indices; rows are renamed and removed;
//   4. the fit with those landmarks shows its report; the landmarks JSON and the FIT are
//      downloaded; the sample sentence plays on the target on the audio clock;
//   5. `codetalker retarget fit --landmarks <downloaded>` exits 0, and `codetalker retarget
//      apply --fit <downloaded FIT>` on the sample's animation exits 0 with the same frames the
//      server's /v1/retarget/apply gives.
//
// usage: node retarget_e2e.mjs --cli build/codetalker --source models/synth_face.ply
//                              --target .../facecap.glb --flame .../FLAME_sample.ply --work DIR
// Exit 0 pass, 1 fail, 77 skipped (CODETALKER_SKIP_BROWSER_TEST=1, or the shared meshes absent
// without CODETALKER_REQUIRE_GOLDEN=1).
import { execFileSync, spawnSync } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import path from 'node:path';

import { browserOrSkip, checker, CHROMIUM_FLAGS, parseArgs, requireArgs, startServer, stopServer } from '../support/e2e.mjs';

const args = parseArgs(process.argv);
requireArgs(args, 'retarget_e2e', ['cli', 'source', 'target', 'flame', 'work']);
for (const f of [args.target, args.flame]) {
  if (fs.existsSync(f)) continue;
  if (process.env.CODETALKER_REQUIRE_GOLDEN === '1') { console.error('retarget_e2e: shared file absent: ' + f); process.exit(1); }
  console.log('*** retarget_browser SKIPPED: shared file absent: ' + f + ' ***');
  process.exit(77);
}
const { chromium, executablePath } = await browserOrSkip('retarget_browser', () => import('playwright-core'));

const { check, fail, failures } = checker();
let server = null, context = null, base = '';
function cleanup() {
  if (server && server.exitCode === null) server.kill('SIGTERM');
}
process.on('exit', cleanup);
const watchdog = setTimeout(() => { console.error('retarget_e2e: timed out'); cleanup(); process.exit(1); }, 285000);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const t0 = Date.now();
const elapsed = () => `[${((Date.now() - t0) / 1000).toFixed(1)} s]`;

const work = path.resolve(args.work);
fs.rmSync(work, { recursive: true, force: true });
fs.mkdirSync(work, { recursive: true });
const cli = path.resolve(args.cli);
const targetFile = path.resolve(args.target);

({ child: server, base } = await startServer(cli, ['serve', '--port', '0', '--access-log', path.join(work, 'access.jsonl')]));
console.log('serve: ' + base);

function form(parts) {  // [{name, filename, bytes}]
  const f = new FormData();
  for (const p of parts) f.append(p.name, new Blob([p.bytes]), p.filename);
  return f;
}
async function post(route, body, headers = {}) {
  const r = await fetch(base + route, { method: 'POST', body, headers });
  const text = Buffer.from(await r.arrayBuffer());
  let json = null;
  try { json = JSON.parse(text.toString()); } catch (e) { /* not JSON */ }
  return { status: r.status, json, bytes: text, headers: r.headers };
}
const errorOf = (r) => (r.json && r.json.error) || '';
// A POST whose head announces `length` bytes of multipart body: the answer to the head alone.
function announce(route, length) {
  return new Promise((resolve, reject) => {
    const req = http.request(base + route, { method: 'POST', headers: { 'Content-Type': 'multipart/form-data; boundary=x',
      'Content-Length': String(length) } }, (res) => {
      let body = '';
      res.on('data', (d) => { body += d; });
      res.on('end', () => { let error = ''; try { error = JSON.parse(body).error; } catch (e) { /* not JSON */ } resolve({ status: res.statusCode, error }); });
    });
    req.on('error', reject);
    req.flushHeaders();
  });
}

// ---- 1. the endpoints refuse bad input, naming it ----
{
  let r = await post('/v1/retarget/mesh', form([{ name: 'mesh', filename: 'notamesh.glb', bytes: Buffer.from('hello, not a glTF') }]));
  check(r.status === 400 && errorOf(r).includes("'notamesh.glb'"), `not a mesh: ${r.status} ${errorOf(r)}`);
  r = await post('/v1/retarget/mesh', form([{ name: 'mesh', filename: 'notes.txt', bytes: Buffer.from('v 0 0 0') }]));
  check(r.status === 400 && /\.glb, \.gltf, \.ply or \.obj/.test(errorOf(r)), `a .txt: ${r.status} ${errorOf(r)}`);
  r = await announce('/v1/retarget/mesh', 21 << 20);
  check(r.status === 413 && /body/.test(r.error), `a 21 MB upload (--max-body 20): ${r.status} ${r.error}`);
  r = await post('/v1/retarget/mesh', form([{ name: 'mesh', filename: 'FLAME_sample.ply', bytes: fs.readFileSync(args.flame) }]));
  check(r.status === 200 && r.json.vertices === 5023 && r.json.positions.length === 5023 * 3 && r.json.faces.length % 3 === 0 &&
    r.json.name === 'FLAME_sample.ply', `FLAME_sample.ply reads as ${r.json && r.json.vertices} vertices, mesh ${r.json && r.json.name}`);
  const far = [{ name: 'a', source: 0, target: 0 }, { name: 'b', source: 1, target: 1 }, { name: 'c', source: 2, target: 999999 }];
  r = await post('/v1/retarget/fit', form([{ name: 'target', filename: 'FLAME_sample.ply', bytes: fs.readFileSync(args.flame) },
    { name: 'landmarks', filename: 'landmarks.json', bytes: Buffer.from(JSON.stringify(far)) }]));
  check(r.status === 400 && errorOf(r).startsWith('the landmarks') && errorOf(r).includes('999999'),
    `landmarks out of range: ${r.status} ${errorOf(r)}`);
  r = await post('/v1/retarget/fit', form([{ name: 'mesh', filename: 'x.ply', bytes: Buffer.from('ply') }]));
  check(r.status === 400 && /unknown multipart part 'mesh'/.test(errorOf(r)), `a fit without 'target': ${r.status} ${errorOf(r)}`);
  r = await post('/v1/retarget/apply', Buffer.from('{"format": "codetalker-fit"}'), { 'Content-Type': 'application/json' });
  check(r.status === 400 && errorOf(r).startsWith('the FIT'), `a broken FIT: ${r.status} ${errorOf(r)}`);
  r = await post('/v1/retarget/mesh', form([{ name: 'mesh', filename: 'FLAME_sample.ply', bytes: fs.readFileSync(args.flame) }]),
    { Origin: 'http://evil.example' });
  check(r.status === 403, `a cross-origin upload: ${r.status}`);
}

// The meshes as the server reads them (the test's own copy, for choosing vertices).
const sourceMesh = await (await fetch(base + '/v1/retarget/source')).json();
const targetMesh = (await post('/v1/retarget/mesh', form([{ name: 'mesh', filename: 'facecap.glb', bytes: fs.readFileSync(targetFile) }]))).json;
check(targetMesh.vertices === 2694 && targetMesh.name === 'head', `facecap.glb: mesh ${targetMesh.name}, ${targetMesh.vertices} vertices`);
// The server's template is the bundled head: its default landmark set (models/landmarks) comes with it.
const defaults = sourceMesh.landmarks || [];
check(defaults.length === 10 && defaults.every((l) => Number.isInteger(l.source) && l.source >= 0 && l.source < sourceMesh.vertices),
  `the template's default landmarks: ${defaults.map((l) => l.name + '=' + l.source).join(' ')}`);

// ---- geometry for choosing clickable vertices ----
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.hypot(a[0], a[1], a[2]);
const vtx = (m, i) => [m.positions[3 * i], m.positions[3 * i + 1], m.positions[3 * i + 2]];

function vertexNormals(m) {
  const n = new Float64Array(m.positions.length);
  for (let f = 0; f < m.faces.length; f += 3) {
    const [a, b, c] = [m.faces[f], m.faces[f + 1], m.faces[f + 2]];
    const fn = cross(sub(vtx(m, b), vtx(m, a)), sub(vtx(m, c), vtx(m, a)));
    for (const v of [a, b, c]) for (let k = 0; k < 3; k++) n[3 * v + k] += fn[k];
  }
  return n;
}
// Whether the segment camera → vertex v meets no triangle before v (Möller–Trumbore).
function unoccluded(m, v, camera) {
  const dir = sub(vtx(m, v), camera);
  for (let f = 0; f < m.faces.length; f += 3) {
    const ids = [m.faces[f], m.faces[f + 1], m.faces[f + 2]];
    if (ids.includes(v)) continue;
    const [a, b, c] = ids.map((i) => vtx(m, i));
    const e1 = sub(b, a), e2 = sub(c, a), h = cross(dir, e2), det = dot(e1, h);
    if (Math.abs(det) < 1e-12) continue;
    const s = sub(camera, a), u = dot(s, h) / det;
    if (u < 0 || u > 1) continue;
    const q = cross(s, e1), w = dot(dir, q) / det;
    if (w < 0 || u + w > 1) continue;
    const t = dot(e2, q) / det;
    if (t > 1e-6 && t < 1 - 1e-4) return false;
  }
  return true;
}
function neighbours(m) {
  const nb = Array.from({ length: m.vertices }, () => new Set());
  for (let f = 0; f < m.faces.length; f += 3) {
    const t = [m.faces[f], m.faces[f + 1], m.faces[f + 2]];
    for (const x of t) for (const y of t) if (x !== y) nb[x].add(y);
  }
  return nb;
}
// A vertex is safe to click when it faces the camera, nothing hides it, and its projected
// neighbours are all at least 3 px away (a click lands on one of its triangles, nearest to it).
async function clickable(page, side, m, v, normals, nb) {
  const { position: cam } = await page.evaluate((s) => window.picker.camera(s), side);
  const n = [normals[3 * v], normals[3 * v + 1], normals[3 * v + 2]];
  const view = sub(cam, vtx(m, v));
  if (dot(n, view) < 0.5 * norm(n) * norm(view)) return false;
  if (!unoccluded(m, v, cam)) return false;
  const pts = await page.evaluate(([s, ids]) => ids.map((i) => window.picker.project(s, i)), [side, [v, ...nb[v]]]);
  return pts.slice(1).every((q) => Math.hypot(q.x - pts[0].x, q.y - pts[0].y) >= 3);
}

try {
  const profile = fs.mkdtempSync(path.join(work, 'profile-'));
  context = await chromium.launchPersistentContext(profile, {
    executablePath,
    headless: true,
    acceptDownloads: true,
    viewport: { width: 1600, height: 1200 },
    args: CHROMIUM_FLAGS,
  });
  const page = context.pages()[0] || await context.newPage();
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(base + '/retarget');
  await page.waitForFunction(() => window.picker && window.picker.state().source, null, { timeout: 20000 });
  const st0 = await page.evaluate(() => window.picker.state());
  check(st0.source.vertices === sourceMesh.vertices && st0.source.vertices > 1000,
    `the page shows the server's template: ${st0.source.vertices} vertices`);

  console.log(elapsed());
  // ---- 2. upload the target; an automatic fit; a second fit meanwhile is refused ----
  await page.setInputFiles('#target-file', targetFile);
  await page.waitForFunction(() => window.picker.state().target, null, { timeout: 30000 });
  const st1 = await page.evaluate(() => window.picker.state());
  check(st1.target.vertices === 2694 && st1.target.mesh === 'head', `the page reads facecap.glb: ${st1.target.mesh}, ${st1.target.vertices} vertices`);
  await page.locator('.views').screenshot({ path: path.join(work, 'retarget_loaded.png') });

  await page.click('#fit');
  let busy = false;
  for (let i = 0; i < 200 && !busy; i++) {
    busy = (await (await fetch(base + '/v1/retarget')).json()).fitting;
    if (!busy) await sleep(25);
  }
  check(busy, 'GET /v1/retarget says a fit is running');
  const second = await post('/v1/retarget/fit', form([{ name: 'target', filename: 'facecap.glb', bytes: fs.readFileSync(targetFile) }]));
  check(second.status === 503 && /one at a time/.test(errorOf(second)), `a second fit meanwhile: ${second.status} ${errorOf(second)}`);
  await page.waitForFunction(() => /fitted in|failed/.test(window.picker.state().status), null, { timeout: 120000 });
  const auto = await page.evaluate(() => window.picker.state());
  check(/fitted in/.test(auto.status) && auto.report && auto.report.face.mean_percent < 1.5,
    `the automatic fit: ${auto.status}; face residual ${auto.report && auto.report.face.mean_percent.toFixed(3)} % of the diagonal`);

  console.log(elapsed());
  // ---- 3. click known vertices on both meshes ----
  // Source points spread over the face; each one's target: the target vertex nearest to where
  // the automatic fit put it.
  const sn = vertexNormals(sourceMesh), snb = neighbours(sourceMesh);
  const tn = vertexNormals(targetMesh), tnb = neighbours(targetMesh);
  const fitted = auto.fitted;
  const box = [0, 1, 2].map((k) => {
    let lo = Infinity, hi = -Infinity;
    for (let i = k; i < sourceMesh.positions.length; i += 3) { lo = Math.min(lo, sourceMesh.positions[i]); hi = Math.max(hi, sourceMesh.positions[i]); }
    return [lo, hi];
  });
  const goals = [[0.35, 0.62], [0.65, 0.62], [0.5, 0.5], [0.38, 0.32], [0.62, 0.32], [0.5, 0.2]];  // x, y fractions of the box
  const pairs = [];
  for (const [fx, fy] of goals) {
    const gx = box[0][0] + fx * (box[0][1] - box[0][0]), gy = box[1][0] + fy * (box[1][1] - box[1][0]);
    // Front vertices by distance to the goal in x, y.
    const order = [...Array(sourceMesh.vertices).keys()].filter((i) => sn[3 * i + 2] > 0)
      .sort((a, b) => Math.hypot(vtx(sourceMesh, a)[0] - gx, vtx(sourceMesh, a)[1] - gy) - Math.hypot(vtx(sourceMesh, b)[0] - gx, vtx(sourceMesh, b)[1] - gy));
    for (const s of order.slice(0, 40)) {
      if (!(await clickable(page, 'source', sourceMesh, s, sn, snb))) continue;
      const f = [fitted[3 * s], fitted[3 * s + 1], fitted[3 * s + 2]];
      let t = -1, best = Infinity;
      for (let i = 0; i < targetMesh.vertices; i++) { const d = norm(sub(vtx(targetMesh, i), f)); if (d < best) { best = d; t = i; } }
      if (pairs.some((p) => p.t === t) || !(await clickable(page, 'target', targetMesh, t, tn, tnb))) continue;
      pairs.push({ s, t });
      break;
    }
  }
  check(pairs.length >= 4, `${pairs.length} clickable corresponding vertex pairs found: ${JSON.stringify(pairs)}`);

  // Keep as many rows as pairs: remove the rest with their ✕ buttons, rename the kept ones.
  while ((await page.evaluate(() => window.picker.state().landmarks.length)) > pairs.length)
    await page.click('#landmarks tbody tr:last-child button');
  for (let i = 0; i < pairs.length; i++)
    await page.fill(`#landmarks tbody tr:nth-child(${i + 1}) input[type=text]`, `point ${i + 1}`).then(() =>
      page.press(`#landmarks tbody tr:nth-child(${i + 1}) input[type=text]`, 'Tab'));
  await page.click('#landmarks tbody tr:nth-child(1) input[type=radio]');
  await page.evaluate(() => window.scrollTo(0, 0));
  for (const { s, t } of pairs) {
    const ps = await page.evaluate((v) => window.picker.project('source', v), s);
    await page.mouse.click(ps.x, ps.y);
    const pt = await page.evaluate((v) => window.picker.project('target', v), t);
    await page.mouse.click(pt.x, pt.y);
  }
  const st2 = await page.evaluate(() => window.picker.state());
  const recorded = st2.landmarks.map((l) => ({ s: l.source, t: l.target }));
  check(JSON.stringify(recorded) === JSON.stringify(pairs), `the page recorded exactly the clicked vertices: ${JSON.stringify(recorded)}`);
  check(st2.landmarks.every((l, i) => l.name === `point ${i + 1}`), 'the rows carry the names typed in');
  await page.locator('.views').screenshot({ path: path.join(work, 'retarget_picked.png') });

  console.log(elapsed());
  // ---- 4. the fit with the landmarks, the downloads, the clip ----
  await page.click('#fit');
  await page.waitForFunction(() => /fitted in|failed/.test(window.picker.state().status), null, { timeout: 120000 });
  const fitted2 = await page.evaluate(() => window.picker.state());
  check(/fitted in .* with \d+ landmarks/.test(fitted2.status) && fitted2.report && fitted2.report.landmark_error_percent > 0,
    `the fit with landmarks: ${fitted2.status}; landmark error ${fitted2.report && fitted2.report.landmark_error_percent} %`);
  const shown = await page.textContent('#report');
  check(/residual target -> fitted source/.test(shown) && /landmark error/.test(shown), 'the page shows the report:\n' + shown);
  await page.locator('.views').screenshot({ path: path.join(work, 'retarget_fit.png') });

  const landmarksPath = path.join(work, 'landmarks.json'), fitPath = path.join(work, 'facecap.fit');
  let [dl] = await Promise.all([page.waitForEvent('download'), page.click('#download-landmarks')]);
  await dl.saveAs(landmarksPath);
  const saved = JSON.parse(fs.readFileSync(landmarksPath, 'utf8'));
  check(JSON.stringify(saved.map((l) => ({ s: l.source, t: l.target }))) === JSON.stringify(pairs) &&
    saved.every((l, i) => l.name === `point ${i + 1}`), 'the downloaded landmarks.json holds the picked pairs: ' + JSON.stringify(saved));
  [dl] = await Promise.all([page.waitForEvent('download'), page.click('#download-fit')]);
  await dl.saveAs(fitPath);
  check(dl.suggestedFilename() === 'facecap.fit' && JSON.parse(fs.readFileSync(fitPath, 'utf8')).format === 'codetalker-fit',
    `the downloaded FIT (${dl.suggestedFilename()}) is a codetalker-fit`);

  await page.click('#play');
  await page.waitForFunction(() => /sample sentence on the target|no clip/.test(window.picker.state().status), null, { timeout: 60000 });
  await sleep(800);
  const clip = await page.evaluate(() => ({ s: window.picker.state(), audio: document.getElementById('audio').currentTime,
    paused: document.getElementById('audio').paused }));
  check(clip.s.clip && clip.s.clip.duration > 1 && !clip.paused && clip.audio > 0.2,
    `the sample plays on the target: ${clip.s.status} (audio at ${clip.audio.toFixed(2)} s)`);
  // Paused at some time, the next frames show the clip at the audio's time.
  const held = await page.evaluate(async () => {
    const a = document.getElementById('audio');
    a.pause();
    await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
    return { clip: window.picker.state().clip.time, audio: a.currentTime };
  });
  check(held.audio > 0.3 && Math.abs(held.clip - held.audio) < 1e-3,
    `the clip follows the audio clock (${held.clip.toFixed(3)} vs ${held.audio.toFixed(3)} s)`);
  await page.locator('.views').screenshot({ path: path.join(work, 'retarget_clip.png') });
  check(errors.length === 0, 'no errors in the page' + (errors.length ? ': ' + errors.join(' | ') : ''));

  console.log(elapsed());
  // ---- 5. the downloads work with the CLI ----
  const fit = spawnSync(cli, ['-q', 'retarget', 'fit', '--source', path.resolve(args.source), '--target', targetFile,
    '--landmarks', landmarksPath, '--no-png', '--out', path.join(work, 'cli.fit')], { encoding: 'utf8' });
  check(fit.status === 0, `codetalker retarget fit --landmarks <downloaded>: exit ${fit.status} ${fit.stderr}`);
  // The meshes the page drew are the CLI's: its FIT holds them as it read them.
  const cliFit = JSON.parse(fs.readFileSync(path.join(work, 'cli.fit'), 'utf8'));
  const same = (a, b) => a.length === b.length && a.every((x, i) => Math.fround(x) === Math.fround(b[i]));
  check(same(cliFit.target_rest, targetMesh.positions) && same(cliFit.target_triangles, targetMesh.faces) &&
    same(cliFit.source_rest, sourceMesh.positions),
    `the vertices the page drew are those of the CLI's fit (${cliFit.target_rest.length / 3} target, ${cliFit.source_rest.length / 3} source)`);
  const speech = await (await fetch(base + '/v1/sample.wav')).arrayBuffer();
  const anim = await post('/v1/animate?format=npy', Buffer.from(speech), { 'Content-Type': 'audio/wav' });
  fs.writeFileSync(path.join(work, 'sample.npy'), anim.bytes);
  const out = path.join(work, 'target.npy');
  execFileSync(cli, ['-q', 'retarget', 'apply', '--fit', fitPath, '--vertices', path.join(work, 'sample.npy'), '--out', out]);
  const served = await post('/v1/retarget/apply?format=npy', fs.readFileSync(fitPath), { 'Content-Type': 'application/json' });
  const mine = fs.readFileSync(out);
  const floats = (b) => new Float32Array(b.buffer.slice(b.byteOffset + b.length - 4 * Number(served.headers.get('x-frames')) * 2694 * 3,
    b.byteOffset + b.length));
  const a = floats(mine), b = floats(served.bytes);
  let diff = 0;
  for (let i = 0; i < a.length; i++) diff = Math.max(diff, Math.abs(a[i] - b[i]));
  check(served.status === 200 && mine.length === served.bytes.length && diff < 1e-5,
    `retarget apply with the downloaded FIT gives the server's frames (${served.headers.get('x-frames')} frames, max diff ${diff})`);
} catch (e) {
  console.error(e);
  fail();
} finally {
  if (context) await context.close();
}

// ---- the access log has the picker's requests ----
const exitCode = await stopServer(server);
const lines = fs.readFileSync(path.join(work, 'access.jsonl'), 'utf8').trim().split('\n').map((l) => JSON.parse(l));
check(lines.some((l) => l.path === '/v1/retarget/fit' && l.status === 200) && lines.some((l) => l.path === '/v1/retarget/fit' && l.status === 503),
  `the access log has the fits, the refused one included (${lines.length} lines)`);
check(exitCode === 0, `serve exits 0 on SIGTERM (${exitCode})`);
clearTimeout(watchdog);
console.log(failures() ? `retarget_e2e: ${failures()} check(s) FAILED` : 'retarget_e2e: all checks passed');
process.exit(failures() ? 1 : 0);
