#!/usr/bin/env node
// The Khronos glTF validator (npm gltf-validator, the official Dart build compiled to JS)
// on the .glb files codetalker writes for the bundled model:
//   1. `codetalker demo --no-video` → WORK/demo/out.glb (PCA morph targets, speech.wav);
//   2. `codetalker export` of that animation with the default basis and the speech copied
//      beside it → WORK/export.glb (+ export.wav);
//   3. `codetalker export --basis 0 --interpolation step` → WORK/frames.glb;
//   4. with --facecap (the shared facecap.glb rig, when it is there): the demo's animation
//      retargeted onto its head (`retarget fit`, then `retarget apply --out` the whole scene with
//      the speech → WORK/facecap_scene.glb), and that head animation solved on the rig
//      (`rig solve --out` the rig scene with a weights animation → WORK/facecap_rig.glb).
// Each must have 0 errors; the warnings and infos are printed with their codes.
//
// usage: node validate.mjs --cli build/codetalker --work DIR --mesh models/synth_face.ply [--facecap F.glb]
//        [--glb F.glb ...]
// (--glb: validate these files instead of making them). Exit 0 pass, 1 fail, 77 skipped
// (only with CODETALKER_SKIP_GLTF_VALIDATOR=1 when node_modules is missing).
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';

import { parseArgs, requireArgs, unavailable } from '../support/e2e.mjs';

const args = parseArgs(process.argv, [], ['glb']);

let validator;
try {
  validator = (await import('gltf-validator')).default;
} catch (e) {
  unavailable('gltf_validator', 'node module gltf-validator not found (tests/gltf/node_modules): ' + e.message,
    './scripts/setup.sh installs it (npm ci in tests/gltf)', 'CODETALKER_SKIP_GLTF_VALIDATOR');
}

// Runs a codetalker command, its output shown as it comes; a failure ends the test.
function run(argv) {
  console.log('$ codetalker ' + argv.join(' '));
  try {
    execFileSync(args.cli, argv, { stdio: ['ignore', 'inherit', 'inherit'] });
  } catch (e) {
    console.error('FAIL  codetalker ' + argv[0] + ' exited with ' + e.status);
    process.exit(1);
  }
}

let files = args.glb;
if (files.length === 0) {
  requireArgs(args, 'validate', ['cli', 'work', 'mesh']);
  const work = path.resolve(args.work);
  fs.rmSync(work, { recursive: true, force: true });
  fs.mkdirSync(work, { recursive: true });
  const demo = path.join(work, 'demo');
  run(['demo', '-q', '--no-video', '--out', demo]);
  const npy = path.join(demo, 'out.npy'), wav = path.join(demo, 'speech.wav');
  const exp = ['export', '--vertices', npy, '--mesh', args.mesh];
  run([...exp, '--wav', wav, '--out', path.join(work, 'export.glb')]);
  run([...exp, '--basis', '0', '--interpolation', 'step', '--out', path.join(work, 'frames.glb')]);
  if (!fs.existsSync(path.join(work, 'export.wav'))) { console.error('FAIL  export.wav was not copied beside export.glb'); process.exit(1); }
  files = [path.join(demo, 'out.glb'), path.join(work, 'export.glb'), path.join(work, 'frames.glb')];
  if (args.facecap && fs.existsSync(args.facecap)) {
    const fit = path.join(work, 'facecap.fit'), head = path.join(work, 'facecap_head.npy');
    run(['-q', 'retarget', 'fit', '--source', args.mesh, '--target', args.facecap, '--no-png', '--out', fit]);
    run(['retarget', 'apply', '--fit', fit, '--vertices', npy, '--out', head]);
    run(['retarget', 'apply', '--fit', fit, '--vertices', npy, '--wav', wav, '--out', path.join(work, 'facecap_scene.glb')]);
    run(['rig', 'solve', '--rig', args.facecap, '--vertices', head, '--wav', wav, '--out', path.join(work, 'facecap_rig.glb')]);
    for (const f of ['facecap_scene.wav', 'facecap_rig.wav'])
      if (!fs.existsSync(path.join(work, f))) { console.error('FAIL  ' + f + ' was not copied beside its .glb'); process.exit(1); }
    files.unshift(path.join(work, 'facecap_scene.glb'), path.join(work, 'facecap_rig.glb'));
  } else {
    console.log('note: no --facecap rig (' + (args.facecap || 'not given') + '): the character scenes are not validated');
  }
}

let failures = 0;
console.log('gltf-validator ' + validator.version());
for (const file of files) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, { uri: path.basename(file), maxIssues: 0, writeTimestamp: false });
  const is = report.issues;
  const info = report.info || {};
  console.log(`${is.numErrors === 0 ? 'ok    ' : 'FAIL  '}${file}: ${bytes.length} bytes, ` +
    `${is.numErrors} errors, ${is.numWarnings} warnings, ${is.numInfos} infos, ${is.numHints} hints ` +
    `(morph targets ${info.hasMorphTargets}, animations ${info.animationCount}, ` +
    `vertices ${info.totalVertexCount}, triangles ${info.totalTriangleCount})`);
  for (const m of is.messages) {
    const sev = ['error', 'warning', 'info', 'hint'][m.severity] || m.severity;
    console.log(`      ${sev} ${m.code} ${m.pointer || ''}: ${m.message}`);
  }
  // The mesh, its morph targets and one animation must be there.
  if (info.animationCount !== 1 || info.hasMorphTargets !== true) {
    console.log('FAIL  ' + file + ': expected one animation and morph targets');
    failures += 1;
  }
  if (is.numErrors !== 0) failures += 1;
}
// The validator is live: the same file with one wrong accessor bound must fail.
{
  const bytes = fs.readFileSync(files[files.length - 1]);
  const jsonLength = bytes.readUInt32LE(12);
  const doc = JSON.parse(bytes.subarray(20, 20 + jsonLength).toString('utf8'));
  doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION].max[0] += 1;
  let text = JSON.stringify(doc);
  while (text.length % 4) text += ' ';
  const bin = bytes.subarray(20 + jsonLength);
  const head = Buffer.alloc(20);
  head.writeUInt32LE(0x46546c67, 0); head.writeUInt32LE(2, 4);
  head.writeUInt32LE(20 + text.length + bin.length, 8);
  head.writeUInt32LE(text.length, 12); head.writeUInt32LE(0x4e4f534a, 16);
  const broken = Buffer.concat([head, Buffer.from(text, 'utf8'), bin]);
  const report = await validator.validateBytes(new Uint8Array(broken), { maxIssues: 0, writeTimestamp: false });
  const codes = report.issues.messages.map((m) => m.code);
  const ok = report.issues.numErrors > 0 && codes.includes('ACCESSOR_MAX_MISMATCH');
  console.log(`${ok ? 'ok    ' : 'FAIL  '}a wrong POSITION max is caught: ${report.issues.numErrors} errors (${[...new Set(codes)].join(', ')})`);
  if (!ok) failures += 1;
}
if (failures) { console.error(`gltf_validator: ${failures} file(s) failed`); process.exit(1); }
console.log('gltf_validator: all ' + files.length + ' files pass (0 errors)');
