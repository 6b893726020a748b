// What the Node end-to-end tests share (tests/browser/*.mjs, tests/gltf/validate.mjs):
// flags, the skip-or-fail rule for missing tools, pass/fail bookkeeping, and starting a
// codetalker server on a free loopback port.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import readline from 'node:readline';

// --key value pairs; keys in `lists` may repeat and collect into arrays.
export function parseArgs(argv, required = [], lists = []) {
  const args = {};
  for (const k of lists) args[k] = [];
  for (let i = 2; i < argv.length; i += 2) {
    const k = argv[i].replace(/^--/, '');
    if (lists.includes(k)) args[k].push(argv[i + 1]); else args[k] = argv[i + 1];
  }
  return args;
}

export function requireArgs(args, name, keys) {
  for (const k of keys) if (!args[k]) { console.error(`${name}: --${k} is required`); process.exit(1); }
}

// A tool the test needs is missing: fail (exit 1) with how to install it, or skip (exit 77)
// when the environment variable `skipVar` is 1.
export function unavailable(test, what, install, skipVar) {
  if (process.env[skipVar] === '1') {
    console.log(`*** ${test} SKIPPED (${skipVar}=1): ${what} ***`);
    process.exit(77);
  }
  console.error(`*** ${test} FAILED: ${what} ***\n    ${install};\n    set ${skipVar}=1 to skip this test instead.`);
  process.exit(1);
}

// check(ok, what) prints ok/FAIL lines; failures() counts the FAILs.
export function checker() {
  let failures = 0;
  const check = (ok, what) => {
    console.log((ok ? 'ok    ' : 'FAIL  ') + what);
    if (!ok) failures += 1;
    return ok;
  };
  return { check, fail: () => { failures += 1; }, failures: () => failures };
}

// Spawns `cli argv...` (which must print "listening on http://127.0.0.1:PORT/" first on stdout);
// resolves to { child, port, base }.
export function startServer(cli, argv) {
  const child = spawn(cli, argv, { stdio: ['ignore', 'pipe', 'inherit'] });
  return new Promise((resolve, reject) => {
    const rl = readline.createInterface({ input: child.stdout });
    rl.once('line', (line) => {
      const m = line.match(/^listening on http:\/\/127\.0\.0\.1:(\d+)\//);
      m ? resolve({ child, port: Number(m[1]), base: 'http://127.0.0.1:' + m[1] })
        : reject(new Error('unexpected first line: ' + line));
    });
    child.once('exit', (code) => reject(new Error(argv.join(' ') + ' exited with ' + code)));
  });
}

// Headless Debian Chromium driven by playwright-core, or unavailable()'s skip-or-fail when one
// is missing. `load` imports playwright-core from the caller's folder (tests/browser/node_modules).
export async function browserOrSkip(test, load) {
  const executablePath = process.env.CODETALKER_CHROMIUM || '/usr/bin/chromium';
  const install = './scripts/setup.sh installs both (apt: chromium; npm ci in tests/browser)';
  if (!fs.existsSync(executablePath)) unavailable(test, executablePath + ' not found', install, 'CODETALKER_SKIP_BROWSER_TEST');
  try {
    const { chromium } = await load();
    return { chromium, executablePath };
  } catch (e) {
    unavailable(test, 'node module playwright-core not found (tests/browser/node_modules): ' + e.message, install,
      'CODETALKER_SKIP_BROWSER_TEST');
  }
  return null;
}

// Chromium's flags for the tests: headless, nothing from the network, WebGL through SwiftShader,
// media allowed to play without a gesture.
export const CHROMIUM_FLAGS = ['--headless', '--no-sandbox', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync', '--use-angle=swiftshader',
  '--enable-unsafe-swiftshader', '--autoplay-policy=no-user-gesture-required'];

// SIGTERM to a server from startServer; resolves to its exit code once it has exited.
export function stopServer(child) {
  if (child.exitCode === null) child.kill('SIGTERM');
  return new Promise((r) => (child.exitCode !== null ? r(child.exitCode) : child.once('exit', () => r(child.exitCode))));
}
