#!/usr/bin/env node
// End-to-end test of the user study in a real browser (headless Debian
// Chromium driven by playwright-core):
//   1. `codetalker study make` renders 3 pairs of tiny videos (two made-up
//      "methods" on the bundled face, with a tone as audio);
//   2. `codetalker study serve --port 0` serves them;
//   3. participant 1 reads the instructions, plays every video to its end,
//      hits the play limit, reloads mid-study (resume), answers every pair
//      and gets a completion code; participant 2 rushes through in seconds;
//   4. `codetalker study report` must discard participant 2 (too fast) and its
//      numbers must equal participant 1's answers, the left/right placement
//      undone independently here (each video URL's bytes are matched to the
//      rendered files).
// Screenshots: <work>/instructions.png, pair.png, done.png.
//
// usage: node study_e2e.mjs --cli build/codetalker --work DIR --mesh models/synth_face.ply
// Exit 0 pass, 1 fail, 77 skipped (only with CODETALKER_SKIP_BROWSER_TEST=1).
import { execFileSync } from 'node:child_process';
import { createHash } from 'node:crypto';
import fs from 'node:fs';
import path from 'node:path';

import { checker, parseArgs, requireArgs, startServer, unavailable } from '../support/e2e.mjs';

const args = parseArgs(process.argv);
requireArgs(args, 'study_e2e', ['cli', 'work', 'mesh']);
const CHROMIUM = process.env.CODETALKER_CHROMIUM || '/usr/bin/chromium';
const MIN_DURATION = 10;      // seconds: participant 1 takes longer, participant 2 less
const CLIPS = 3, FRAMES = 30;  // 1 s videos at 30 fps

const INSTALL = './scripts/setup.sh installs both (apt: chromium; npm ci in tests/browser)';
if (!fs.existsSync(CHROMIUM)) unavailable('study_browser', CHROMIUM + ' not found', INSTALL, 'CODETALKER_SKIP_BROWSER_TEST');
let chromium;
try {
  ({ chromium } = await import('playwright-core'));
} catch (e) {
  unavailable('study_browser', 'node module playwright-core not found (tests/browser/node_modules): ' + e.message, INSTALL,
    'CODETALKER_SKIP_BROWSER_TEST');
}

const { check, fail, failures } = checker();
const watchdog = setTimeout(() => { console.error('study_e2e: timed out'); cleanup(); process.exit(1); }, 240000);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// ---- data: two methods' animations (.npy) and speech (.wav) ----
const work = path.resolve(args.work);
fs.rmSync(work, { recursive: true, force: true });
for (const d of ['data/A', 'data/B', 'data/wav']) fs.mkdirSync(path.join(work, d), { recursive: true });

function readPly(file) {  // binary little-endian float x y z (the bundled face)
  const buf = fs.readFileSync(file);
  const end = buf.indexOf('end_header\n');
  const header = buf.subarray(0, end).toString('latin1');
  const m = header.match(/element vertex (\d+)/);
  if (!m || !header.includes('binary_little_endian')) throw new Error(file + ': expected a binary little-endian PLY');
  const n = Number(m[1]), off = end + 'end_header\n'.length;
  const v = new Float32Array(n * 3);
  for (let i = 0; i < n * 3; ++i) v[i] = buf.readFloatLE(off + 4 * i);
  return v;
}
function writeNpy(file, data, shape) {
  let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + shape.join(', ') + '), }';
  const total = 10 + header.length + 1;
  header += ' '.repeat((64 - (total % 64)) % 64) + '\n';
  const pre = Buffer.alloc(10);
  pre.write('\x93NUMPY', 0, 'latin1');
  pre[6] = 1; pre[7] = 0;
  pre.writeUInt16LE(header.length, 8);
  fs.writeFileSync(file, Buffer.concat([pre, Buffer.from(header, 'latin1'), Buffer.from(data.buffer)]));
}
function writeWav(file, samples, rate) {
  const b = Buffer.alloc(44 + samples.length * 2);
  b.write('RIFF', 0); b.writeUInt32LE(36 + samples.length * 2, 4); b.write('WAVE', 8);
  b.write('fmt ', 12); b.writeUInt32LE(16, 16); b.writeUInt16LE(1, 20); b.writeUInt16LE(1, 22);
  b.writeUInt32LE(rate, 24); b.writeUInt32LE(rate * 2, 28); b.writeUInt16LE(2, 32); b.writeUInt16LE(16, 34);
  b.write('data', 36); b.writeUInt32LE(samples.length * 2, 40);
  samples.forEach((s, i) => b.writeInt16LE(Math.round(Math.max(-1, Math.min(1, s)) * 32767), 44 + 2 * i));
  fs.writeFileSync(file, b);
}
const face = readPly(args.mesh);
const V = face.length / 3;
let ymin = Infinity, ymax = -Infinity;
for (let i = 0; i < V; ++i) { ymin = Math.min(ymin, face[3 * i + 1]); ymax = Math.max(ymax, face[3 * i + 1]); }
for (let c = 0; c < CLIPS; ++c) {
  for (const [dir, amp] of [['A', 0.15], ['B', 0.04]]) {
    const anim = new Float32Array(FRAMES * V * 3);
    for (let t = 0; t < FRAMES; ++t) {
      const open = amp * Math.sin(t * 0.6 + c) * (ymax - ymin);
      for (let i = 0; i < V; ++i) {
        const below = Math.max(0, ymin + 0.45 * (ymax - ymin) - face[3 * i + 1]);
        const o = (t * V + i) * 3;
        anim[o] = face[3 * i];
        anim[o + 1] = face[3 * i + 1] - open * below / (ymax - ymin);
        anim[o + 2] = face[3 * i + 2];
      }
    }
    writeNpy(path.join(work, 'data', dir, 'clip' + c + '.npy'), anim, [FRAMES, V * 3]);
  }
  const tone = Array.from({ length: 16000 * FRAMES / 30 }, (_, i) => 0.3 * Math.sin(2 * Math.PI * (220 + 60 * c) * i / 16000));
  writeWav(path.join(work, 'data', 'wav', 'clip' + c + '.wav'), tone, 16000);
}

// ---- study make ----
const cli = path.resolve(args.cli);
const study = path.join(work, 'study');
const t0 = Date.now();
execFileSync(cli, ['-q', 'study', 'make', '--a', path.join(work, 'data/A'), '--b', path.join(work, 'data/B'),
  '--names', 'CodeTalker,FaceFormer', '--mesh', args.mesh, '--wav-dir', path.join(work, 'data/wav'),
  '--dataset', 'vocaset', '--size', '256', '--max-plays', '2', '--out', study], { stdio: 'inherit' });
console.log('study make: ' + (Date.now() - t0) + ' ms');
// Which rendered file is which: sha256 of the bytes -> {pair, method}.
const byHash = new Map();
for (const f of fs.readdirSync(path.join(study, 'videos'))) {
  const m = f.match(/^(.*)_([ab])\.mp4$/);
  const h = createHash('sha256').update(fs.readFileSync(path.join(study, 'videos', f))).digest('hex');
  byHash.set(h, { pair: m[1], method: m[2] === 'a' ? 'CodeTalker' : 'FaceFormer' });
}
check(byHash.size === 2 * CLIPS, 'study make rendered ' + 2 * CLIPS + ' distinct videos');

// ---- study serve ----
const db = path.join(work, 'study.sqlite');
let server = null, context = null;
function cleanup() {
  if (server && server.exitCode === null) server.kill('SIGTERM');
}
process.on('exit', cleanup);
const { child, base } = await startServer(cli, ['study', 'serve', '--study', path.join(study, 'study.yaml'), '--db', db,
  '--port', '0']);
server = child;
console.log('study serve: ' + base);

async function methodOf(url) {
  const res = await fetch(base + new URL(url, base).pathname);
  const h = createHash('sha256').update(Buffer.from(await res.arrayBuffer())).digest('hex');
  return byHash.get(h);
}

async function browser() {
  const dir = fs.mkdtempSync(path.join(work, 'profile-'));
  return chromium.launchPersistentContext(dir, {
    executablePath: CHROMIUM,
    headless: true,
    viewport: { width: 1280, height: 900 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
}

const expected = [{ CodeTalker: 0, FaceFormer: 0 }, { CodeTalker: 0, FaceFormer: 0 }];  // per question, participant 1
const expected2 = [{ CodeTalker: 0, FaceFormer: 0 }, { CodeTalker: 0, FaceFormer: 0 }];  // participant 2

async function pairOnPage(page) {
  const left = await methodOf(await page.getAttribute('#video-left', 'src'));
  const right = await methodOf(await page.getAttribute('#video-right', 'src'));
  check(left && right && left.pair === right.pair && left.method !== right.method,
    'pair ' + (left && left.pair) + ': left = ' + (left && left.method) + ', right = ' + (right && right.method));
  return { pair: left.pair, left: left.method, right: right.method };
}

async function playToEnd(page, side) {
  await page.click('#play-' + side);
  await page.waitForFunction((s) => {
    const v = document.getElementById('video-' + s);
    return v.ended || (v.currentTime > 0.9 && v.paused);
  }, side, { timeout: 20000 });
}

// ---- participant 1: careful ----
try {
  context = await browser();
  const page = context.pages()[0] || await context.newPage();
  const consoleErrors = [];
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  page.on('pageerror', (e) => consoleErrors.push(String(e)));
  await page.goto(base + '/');
  await page.waitForSelector('#intro', { state: 'visible' });
  check((await page.textContent('.sound')).includes('turn on the sound'), 'instructions ask to turn on the sound');
  check((await page.$$('#intro-questions li')).length === 2, 'instructions list the two questions');
  await page.screenshot({ path: path.join(work, 'instructions.png'), fullPage: true });
  const started = Date.now();
  await page.click('#start');
  for (let i = 0; i < CLIPS; ++i) {
    await page.waitForSelector('#pair', { state: 'visible' });
    await page.waitForFunction((n) => document.getElementById('progress-text').textContent === 'Pair ' + n + ' of 3', i + 1);
    check(true, 'progress shows pair ' + (i + 1) + ' of ' + CLIPS);
    const shown = await pairOnPage(page);
    check(await page.isDisabled('#q0-left'), 'answers are locked before the videos were played');
    await playToEnd(page, 'left');
    check(await page.isDisabled('#q0-left'), 'answers stay locked after one video');
    await playToEnd(page, 'right');
    const played = await page.evaluate(() => ['left', 'right'].map((s) => document.getElementById('video-' + s).played.length));
    check(played[0] > 0 && played[1] > 0, 'Chromium decoded and played both videos (H.264 + AAC)');
    check(!(await page.isDisabled('#q0-left')), 'answers unlock after both videos were played');
    if (i === 0) {  // the play limit (max_plays 2) as the participant sees it
      await playToEnd(page, 'left');
      check(await page.isDisabled('#play-left'), 'play button disabled after max_plays plays');
      // The button is disabled while the play is recorded; the count follows the server's answer.
      await page.waitForFunction(() => document.getElementById('plays-left').textContent === 'No plays left', null,
                                 { timeout: 5000 }).catch(() => {});
      check((await page.textContent('#plays-left')) === 'No plays left', '"No plays left" is shown');
    }
    // Question 1: CodeTalker on the first two pairs, FaceFormer on the third; question 2: always the left face.
    const want0 = i < 2 ? 'CodeTalker' : 'FaceFormer';
    const side0 = shown.left === want0 ? 'left' : 'right';
    await page.check('#q0-' + side0);
    expected[0][want0] += 1;
    await page.check('#q1-left');
    expected[1][shown.left] += 1;
    if (i === 1) await page.screenshot({ path: path.join(work, 'pair.png'), fullPage: true });
    if (i === CLIPS - 1) {
      const wait = MIN_DURATION * 1000 + 2500 - (Date.now() - started);
      if (wait > 0) await sleep(wait);  // a careful participant: comfortably above --min-duration
    }
    await page.click('#next');
    if (i === 0) {  // reload: resumes at pair 2, not at the instructions
      await page.waitForFunction(() => document.getElementById('progress-text').textContent === 'Pair 2 of 3');
      await page.reload();
      await page.waitForSelector('#pair', { state: 'visible' });
      check((await page.textContent('#progress-text')) === 'Pair 2 of 3', 'a reload resumes at pair 2');
    }
  }
  await page.waitForSelector('#done', { state: 'visible' });
  const code = (await page.textContent('#code')).trim();
  check(/^[A-Z0-9]{4}-[A-Z0-9]{4}-[A-Z0-9]{4}$/.test(code), 'completion code shown: ' + code);
  await page.screenshot({ path: path.join(work, 'done.png'), fullPage: true });
  await page.reload();
  await page.waitForSelector('#done', { state: 'visible' });
  check((await page.textContent('#code')).trim() === code, 'a reload after finishing shows the same code');
  check(consoleErrors.length === 0, 'no console errors' + (consoleErrors.length ? ': ' + consoleErrors.join(' | ') : ''));
  await context.close();
  context = null;

  // ---- participant 2: rushes (does not watch the videos) ----
  context = await browser();
  const p2 = context.pages()[0] || await context.newPage();
  await p2.goto(base + '/');
  await p2.waitForSelector('#intro', { state: 'visible' });
  const t2 = Date.now();
  await p2.click('#start');
  for (let i = 0; i < CLIPS; ++i) {
    await p2.waitForFunction((n) => document.getElementById('progress-text').textContent === 'Pair ' + n + ' of 3', i + 1);
    const shown = await pairOnPage(p2);
    await p2.click('#play-left');
    await p2.waitForFunction(() => !document.getElementById('play-right').disabled);
    await p2.click('#play-right');
    await p2.waitForSelector('#q0-right:not([disabled])');
    await p2.check('#q0-right');
    await p2.check('#q1-right');
    expected2[0][shown.right] += 1;
    expected2[1][shown.right] += 1;
    await p2.click('#next');
  }
  await p2.waitForSelector('#done', { state: 'visible' });
  const rushed = (Date.now() - t2) / 1000;
  check(rushed < MIN_DURATION, 'participant 2 finished in ' + rushed.toFixed(1) + ' s (< ' + MIN_DURATION + ' s)');
  await context.close();
  context = null;
} catch (e) {
  console.error(e);
  fail();
}

// ---- study report ----
function report(min, out) {
  execFileSync(cli, ['-q', 'study', 'report', '--db', db, '--study', path.join(study, 'study.yaml'),
    '--min-duration', String(min), '--out', out], { stdio: 'inherit' });
  return JSON.parse(fs.readFileSync(path.join(out, 'study.json'), 'utf8'));
}
try {
  const r = report(MIN_DURATION, path.join(work, 'report'));
  console.log(fs.readFileSync(path.join(work, 'report', 'study.md'), 'utf8'));
  check(r.participants.total === 2 && r.participants.kept === 1 && r.participants.discarded_too_fast === 1,
    'report: 2 participants, 1 kept, the rushed one discarded');
  for (let q = 0; q < 2; ++q) {
    const row = r.rows[q];
    check(row.method_a === 'CodeTalker' && row.method_b === 'FaceFormer' && row.question === q, 'row ' + q + ' compares CodeTalker with FaceFormer');
    check(row.judgements === CLIPS && row.participants === 1, 'question ' + q + ': ' + row.judgements + ' judgements of 1 participant');
    check(row.votes_a === expected[q].CodeTalker, 'question ' + q + ': CodeTalker chosen ' + row.votes_a + ' times (answers given: ' + expected[q].CodeTalker + ')');
    check(Math.abs(row.pct_a - 100 * expected[q].CodeTalker / CLIPS) < 1e-9, 'question ' + q + ': ' + row.pct_a.toFixed(1) + '% CodeTalker');
  }
  const all = report(0, path.join(work, 'report_all'));
  check(all.participants.kept === 2, 'report --min-duration 0 keeps both participants');
  for (let q = 0; q < 2; ++q)
    check(all.rows[q].votes_a === expected[q].CodeTalker + expected2[q].CodeTalker && all.rows[q].judgements === 2 * CLIPS,
      'both participants, question ' + q + ': CodeTalker ' + all.rows[q].votes_a + ' of ' + all.rows[q].judgements);
  for (const f of ['study.md', 'study.csv', 'study.png', 'study.svg'])
    check(fs.statSync(path.join(work, 'report', f)).size > 100, 'report wrote ' + f);
} catch (e) {
  console.error(e);
  fail();
}
cleanup();
clearTimeout(watchdog);
console.log(failures() ? 'study_browser: ' + failures() + ' check(s) FAILED' : 'study_browser: all checks passed (' + work + ')');
process.exit(failures() ? 1 : 0);
