// The user study page: instructions, every pair (two videos, the questions,
// left/right answers), progress, and the completion code. All rules (play
// limits, answer order, one answer per question) are enforced by the server;
// the page only mirrors them. The participant token is kept in localStorage so
// a reload resumes where the participant was.
'use strict';

const $ = (id) => document.getElementById(id);
let study = null;     // GET /api/study
let me = null;        // participant state (POST /api/participants or GET /api/participants/<token>)
let current = -1;     // index into me.pairs
let chosen = [];      // this pair's choices not yet sent: 'left' | 'right' | null
let busy = false;

function storageKey() { return 'codetalker-study:' + location.host + ':' + (study ? study.title : ''); }

async function api(method, url, body) {
  const init = { method, headers: {}, cache: 'no-store' };
  if (body !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  let res;
  try {
    res = await fetch(url, init);
  } catch (e) {
    return { status: 0, body: { error: 'the server cannot be reached; check your connection and try again' } };
  }
  let data = null;
  try { data = await res.json(); } catch (e) { data = null; }
  return { status: res.status, body: data };
}

function showError(message) {
  const e = $('error');
  e.textContent = message;
  e.hidden = !message;
}

function show(section) {
  for (const id of ['loading', 'intro', 'pair', 'done']) $(id).hidden = id !== section;
  $('progress').hidden = section !== 'pair';
}

function answeredAll(p) { return p.answers.every((a) => a !== null); }

function updateProgress() {
  const n = me.pairs.length;
  $('progress-text').textContent = 'Pair ' + (current + 1) + ' of ' + n;
  const done = me.pairs.filter(answeredAll).length;
  $('progress-fill').style.width = (100 * done / n) + '%';
}

function pair() { return me.pairs[current]; }

function refreshPair() {
  const p = pair();
  const max = me.max_plays;
  for (const side of ['left', 'right']) {
    const used = p.plays[side];
    const left = max - used;
    const button = $('play-' + side);
    const video = $('video-' + side);
    button.disabled = busy || left <= 0 || !video.paused;
    button.textContent = used === 0 ? '\u25B6 Play' : '\u21BB Play again';
    $('plays-' + side).textContent = left > 0 ? (left + ' of ' + max + ' plays left') : 'No plays left';
  }
  const playedBoth = p.plays.left > 0 && p.plays.right > 0;
  const hint = $('hint');
  hint.textContent = playedBoth ? 'Now answer the questions.' : 'Play both videos, then answer.';
  hint.classList.toggle('ready', playedBoth);
  me.questions.forEach((q, i) => {
    for (const side of ['left', 'right']) {
      const input = $('q' + i + '-' + side);
      input.disabled = busy || !playedBoth || p.answers[i] !== null;
      input.checked = (p.answers[i] || chosen[i]) === side;
    }
  });
  const complete = me.questions.every((q, i) => p.answers[i] !== null || chosen[i]);
  $('next').disabled = busy || !playedBoth || !complete;
  $('next').textContent = current === me.pairs.length - 1 ? 'Finish' : 'Next';
}

function buildQuestions() {
  const form = $('questions');
  form.textContent = '';
  me.questions.forEach((text, i) => {
    const div = document.createElement('div');
    div.className = 'question';
    const p = document.createElement('p');
    p.textContent = (i + 1) + '. ' + text;
    div.appendChild(p);
    const choices = document.createElement('div');
    choices.className = 'choices';
    for (const side of ['left', 'right']) {
      const label = document.createElement('label');
      label.className = 'choice';
      const input = document.createElement('input');
      input.type = 'radio';
      input.name = 'q' + i;
      input.value = side;
      input.id = 'q' + i + '-' + side;
      input.addEventListener('change', () => { chosen[i] = side; refreshPair(); });
      label.appendChild(input);
      label.appendChild(document.createTextNode(side === 'left' ? 'Left' : 'Right'));
      choices.appendChild(label);
    }
    div.appendChild(choices);
    form.appendChild(div);
  });
}

function openPair(index) {
  current = index;
  chosen = me.questions.map(() => null);
  const p = pair();
  for (const side of ['left', 'right']) {
    const video = $('video-' + side);
    video.pause();
    video.src = p[side];
    video.load();
  }
  updateProgress();
  refreshPair();
  show('pair');
  window.scrollTo(0, 0);
}

async function play(side) {
  if (busy) return;
  const other = $('video-' + (side === 'left' ? 'right' : 'left'));
  other.pause();
  busy = true;
  refreshPair();
  const r = await api('POST', '/api/plays', { token: me.token, pair: pair().id, side });
  busy = false;
  if (r.status === 200) {
    pair().plays[side] += 1;
    showError('');
    const video = $('video-' + side);
    video.currentTime = 0;
    const started = video.play();
    if (started && started.catch) started.catch(() => showError('The video could not be played in this browser.'));
  } else if (r.status === 429) {
    pair().plays[side] = me.max_plays;
    showError('This video cannot be played again.');
  } else {
    showError((r.body && r.body.error) || ('error ' + r.status));
  }
  refreshPair();
}

async function next() {
  if (busy) return;
  const p = pair();
  busy = true;
  refreshPair();
  for (let i = 0; i < me.questions.length; ++i) {
    if (p.answers[i] !== null) continue;
    const r = await api('POST', '/api/answers', { token: me.token, pair: p.id, question: i, choice: chosen[i] });
    if (r.status === 200 || r.status === 409) {
      if (r.status === 200) p.answers[i] = chosen[i];
      else return reload();  // answered from another tab: take the server's state
    } else {
      busy = false;
      showError((r.body && r.body.error) || ('error ' + r.status));
      refreshPair();
      return;
    }
  }
  busy = false;
  showError('');
  advance();
}

async function advance() {
  const index = me.pairs.findIndex((p) => !answeredAll(p));
  if (index >= 0) return openPair(index);
  const r = await api('POST', '/api/finish', { token: me.token });
  if (r.status !== 200) return showError((r.body && r.body.error) || ('error ' + r.status));
  me.finished = true;
  me.code = r.body.code;
  showDone();
}

function showDone() {
  for (const side of ['left', 'right']) $('video-' + side).pause();
  $('code').textContent = me.code;
  show('done');
}

async function start() {
  $('start').disabled = true;
  const r = await api('POST', '/api/participants', {});
  $('start').disabled = false;
  if (r.status !== 201) return showError((r.body && r.body.error) || ('error ' + r.status));
  me = r.body;
  try { localStorage.setItem(storageKey(), me.token); } catch (e) { /* private mode: no resume */ }
  buildQuestions();
  advance();
}

async function reload() {
  const r = await api('GET', '/api/participants/' + me.token);
  busy = false;
  if (r.status !== 200) return showError((r.body && r.body.error) || ('error ' + r.status));
  me = r.body;
  if (me.finished) return showDone();
  advance();
}

async function init() {
  const s = await api('GET', '/api/study');
  if (s.status !== 200) return showError('The study cannot be loaded (' + s.status + ').');
  study = s.body;
  document.title = study.title;
  $('title').textContent = study.title;
  $('instructions').textContent = study.instructions;
  const ol = $('intro-questions');
  for (const q of study.questions) {
    const li = document.createElement('li');
    li.textContent = q;
    ol.appendChild(li);
  }
  $('intro-rules').textContent = 'There are ' + study.pairs + ' pairs. Each video can be played at most ' +
    study.max_plays + (study.max_plays === 1 ? ' time' : ' times') + '; answers can not be changed after "Next".';
  for (const side of ['left', 'right']) {
    $('play-' + side).addEventListener('click', () => play(side));
    const video = $('video-' + side);
    for (const ev of ['play', 'pause', 'ended']) video.addEventListener(ev, () => { if (me && current >= 0) refreshPair(); });
  }
  $('next').addEventListener('click', (e) => { e.preventDefault(); next(); });
  $('questions').addEventListener('submit', (e) => e.preventDefault());
  $('start').addEventListener('click', start);

  let token = null;
  try { token = localStorage.getItem(storageKey()); } catch (e) { token = null; }
  if (token) {
    const r = await api('GET', '/api/participants/' + token);
    if (r.status === 200) {
      me = r.body;
      buildQuestions();
      if (me.finished) return showDone();
      return advance();
    }
    try { localStorage.removeItem(storageKey()); } catch (e) { /* ignore */ }
  }
  show('intro');
}

init();
