// kinesync studio: author a scene (keyframes, relations) and recompose it live.
// Drawing is the viewer's (viewer.js: Rig, PoseSource, MeshSource, addPaths, addRelations);
// the scene lives on the server (JSON API, see the README), this page edits a copy and
// PUTs every change; the server validates it with the CLI's own checks.
// Positions are metres in the viewer's Y-up axes; offsets in the scene are world axes.
// Test hook: window.studio.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';
import { banner, f32, PoseSource, MeshSource, Rig, addPaths, addRelations } from './viewer.js';

const $ = (id) => document.getElementById(id);
const el = (tag, props = {}, ...kids) => {
  const e = Object.assign(document.createElement(tag), props);
  for (const k of kids) e.append(k);
  return e;
};
const token = new URLSearchParams(location.search).get('token') || '';
const hook = { ready: false, composes: 0, saves: 0, puts: 0 };
window.studio = hook;

async function api(method, path, body) {
  const r = await fetch(path, {
    method,
    headers: { 'X-Kinesync-Token': token, 'Content-Type': 'application/json' },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  let j = null;
  try { j = await r.json(); } catch (_) { /* not JSON */ }
  if (!r.ok) {
    const e = new Error((j && j.error) || `${method} ${path}: HTTP ${r.status}`);
    e.status = r.status;
    throw e;
  }
  return j;
}

// ---------------------------------------------------------------- state
let scene = null;          // the scene as edited here (TOML tables and keys)
let names = [];
let up = 'y';
let takes = null;          // per performer: the source take as /api/takes sends it
let suggestions = [];
let hist = { pos: 0, length: 1 };   // the edit history, held by the server (survives a reload)
let valid = true;
let dirty = false;         // changed since the file was read or saved
let frames = {};           // performer -> its source frame on its own timeline
let selKey = null;         // selected keyframe (1-based)
let stays = null;          // the performer that stays put when a relation is dragged
let show = 'author';       // 'author' | 'after' | 'before'
let composed = null;       // last compose: {body, group, rigs, frame, n}
let stale = false;
let queue = Promise.resolve();   // PUTs in order
let topoSession = null;    // the server's topology ids (a 3D video's faces are sent once)

const clone = (o) => JSON.parse(JSON.stringify(o));
const nKeys = (s) => s.performers[0].keyframes.length;
const relsAt = (s, k) => (s.relations || []).filter((r) => r.keyframe === k);
const pairOf = (r) => r.between || [names[0], names[1]];
const usesBetween = (s) => names.length > 2 || (s.relations || []).some((r) => r.between);

// world (scene) ground vector <-> view (Y-up) ground vector [x, z]
const toView = (o) => (up === 'z' ? [o[0], -o[1]] : [o[0], o[2]]);
function fromView(v, old) {
  const o = old ? old.slice() : [0, 0, 0];
  while (o.length < 3) o.push(0);
  if (up === 'z') { o[0] = v[0]; o[1] = -v[1]; } else { o[0] = v[0]; o[2] = v[1]; }
  return o.map((x) => Math.round(x * 1e6) / 1e6);
}
const groundNames = () => (up === 'z' ? ['x', 'y'] : ['x', 'z']);

// ---------------------------------------------------------------- server sync
function setStatus() {
  const s = $('status');
  s.textContent = !valid ? 'scene has an error: fix it or undo'
    : (dirty ? 'unsaved changes' : 'as saved');
  s.classList.toggle('dirty', dirty || !valid);
  $('undo').disabled = hist.pos <= 0;
  $('redo').disabled = hist.pos >= hist.length - 1;
  $('compose').disabled = !valid;
  $('save').disabled = !valid;
  $('stale').hidden = !stale;
}
function showError(msg) {
  const b = $('scene-error');
  b.hidden = !msg;
  b.textContent = msg ? `error: ${msg}` : '';
  hook.sceneError = msg || null;
}
function put(s) {
  hook.puts++;
  const p = queue.then(async () => {
    try {
      const r = await api('PUT', '/api/scene', { scene: s });
      hist = r.history;
      valid = true; showError(null);
      if (!takes) location.reload();   // opened with an error: now the takes can be drawn
    } catch (e) {
      valid = false; showError(e.message);
      try { hist = await api('GET', '/api/history'); } catch (_) { /* shown above */ }
    }
    setStatus();
  });
  queue = p;
  return p;
}
function commit(s) {
  hist = { pos: hist.pos + 1, length: hist.pos + 2 };   // as the server records the PUT
  scene = s; dirty = true; if (composed) stale = true;
  refresh();
  return put(s);
}
// undo (d = -1) / redo (+1): the server steps its history and holds that scene
function travel(d) {
  const p = queue.then(async () => {
    const i = hist.pos + d;
    if (i < 0 || i >= hist.length) return;
    const r = await api('POST', d < 0 ? '/api/undo' : '/api/redo');
    hist = r.history; scene = r.scene; valid = !r.error; showError(r.error);
    dirty = true; if (composed) stale = true;
    if (selKey != null && selKey > nKeys(scene)) selKey = null;
    refresh();
  }).catch((e) => { showError(e.message); setStatus(); });
  queue = p;
  return p;
}

// ---------------------------------------------------------------- scene edits
function rootAt(name, f) {
  const t = takes[names.indexOf(name)];
  const r = t.rootArr; const i = Math.max(0, Math.min(t.n_frames - 1, f));
  return [r[3 * i], r[3 * i + 1], r[3 * i + 2]];
}
// current relative root vector (world axes, vertical 0) of b - a at their current frames
function currentOffset(a, b, fa, fb) {
  const ra = rootAt(a, fa); const rb = rootAt(b, fb);
  return fromView([rb[0] - ra[0], rb[2] - ra[2]], [0, 0, 0]);
}
// insert keyframe frames {name: frame} (one event); offsets {"a|b": offset} optional
function addKeyframe(fr, offsets = {}) {
  const s = clone(scene);
  const kf0 = s.performers[0].keyframes;
  let idx = kf0.findIndex((f) => f > fr[names[0]]);
  if (idx < 0) idx = kf0.length;
  idx = Math.max(1, idx);
  s.performers.forEach((p, i) => p.keyframes.splice(idx, 0, Math.round(fr[names[i]])));
  const k = idx + 1;
  for (const r of s.relations || []) if (r.keyframe >= k) r.keyframe += 1;
  s.relations = s.relations || [];
  const rels = [];
  for (let j = 1; j < names.length; j++) {
    const a = names[j === 1 ? 0 : j - 1]; const b = names[j];
    const off = offsets[`${a}|${b}`] || currentOffset(a, b, fr[a], fr[b]);
    const r = { keyframe: k };
    if (usesBetween(s)) r.between = [a, b];
    r.offset = off;
    rels.push(r);
  }
  s.relations.push(...rels);
  s.relations.sort((x, y) => x.keyframe - y.keyframe);
  const done = commit(s);
  selectKey(k);          // show the new keyframe arranged, ready to drag
  return done;
}
function deleteKeyframe(k) {
  const s = clone(scene);
  s.performers.forEach((p) => p.keyframes.splice(k - 1, 1));
  s.relations = (s.relations || []).filter((r) => r.keyframe !== k);
  for (const r of s.relations) if (r.keyframe > k) r.keyframe -= 1;
  if (selKey === k) selKey = null; else if (selKey > k) selKey -= 1;
  return commit(s);
}
function moveKeyframe(name, k, frame) {
  const s = clone(scene);
  s.performers[names.indexOf(name)].keyframes[k - 1] = Math.round(frame);
  return commit(s);
}
function setOffset(k, rel, offset) {
  const s = clone(scene);
  const i = (scene.relations || []).indexOf(rel);
  s.relations[i].offset = offset;
  return commit(s);
}
// accepted as the scene stands: the relation the performers have at those source frames
// in the composed scene (the server's last compose, or one of the current scene)
function acceptSuggestion(j) {
  const sg = suggestions[j];
  // in the queue of PUTs: after the edits before it, before the ones after it
  const p = queue.then(() => api('POST', '/api/relation', { frames: sg.frames }))
    .then((r) => { filled(sg, r); }, (e) => { showError(e.message); });
  queue = p;
  return p;
}
function filled(sg, r) {
  const offsets = {};
  const said = r.offsets.map((o) => {
    offsets[`${o.between[0]}|${o.between[1]}`] = o.offset;
    const v = up === 'z' ? [o.offset[0], o.offset[1]] : [o.offset[0], o.offset[2]];
    return `${o.between[1]} − ${o.between[0]} = (${fmt(v[0])}, ${fmt(v[1])}) m`;
  }).join('; ');
  const at = names.map((n) => `${n} ${sg.frames[n]}`).join(', ');
  const note = `accepted ${at}: filled in ${said} (${groundNames().join(', ')}), as the ${r.source === 'last compose' ? 'composed scene' : 'scene composed now'} has them`;
  $('accept-note').textContent = note; $('accept-note').hidden = false;
  hook.acceptNote = note; hook.accepted = r;
  addKeyframe(sg.frames, offsets);   // queued after this step (settle() waits for it)
}

// ---------------------------------------------------------------- 3D
let renderer; let scene3; let camera; let controls; let floorY = 0;
let needRender = true;
const requestRender = () => { needRender = true; };
const authorGroup = new THREE.Group();
const authorRigs = {};

function initThree() {
  renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  const view = $('view');
  $('loading').remove();
  view.appendChild(renderer.domElement);
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  scene3 = new THREE.Scene();
  scene3.background = new THREE.Color(0xe9ecf1);
  scene3.add(new THREE.HemisphereLight(0xffffff, 0x8a8f99, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.2); sun.position.set(3, 6, 4); scene3.add(sun);
  camera = new THREE.PerspectiveCamera(45, 1, 0.02, 500);
  controls = new OrbitControls(camera, renderer.domElement);
  controls.addEventListener('change', requestRender);
  scene3.add(authorGroup);
  const resize = () => {
    const w = Math.max(1, view.clientWidth); const h = Math.max(1, view.clientHeight);
    renderer.setSize(w, h, false); camera.aspect = w / h; camera.updateProjectionMatrix(); requestRender();
  };
  new ResizeObserver(resize).observe(view);
  resize();
}

function frameCamera() {
  const box = new THREE.Box3();
  for (const t of takes) {
    const r = t.rootArr;
    for (let i = 0; i < r.length; i += 9) box.expandByPoint(new THREE.Vector3(r[i], r[i + 1], r[i + 2]));
  }
  if (box.isEmpty()) box.set(new THREE.Vector3(-1, 0, -1), new THREE.Vector3(1, 2, 1));
  const c = box.getCenter(new THREE.Vector3()); const size = box.getSize(new THREE.Vector3());
  const extent = Math.max(2, size.x, size.z);
  const n = 2 * Math.ceil(extent + 3);
  const grid = new THREE.GridHelper(n, n * 2, 0x7a808c, 0xc3c8d0);
  grid.position.set(Math.round(c.x), floorY, Math.round(c.z));
  scene3.add(grid);
  const d = extent * 0.75 + 1.5;
  c.y = floorY + 0.9;
  camera.position.set(c.x + d * 0.2, c.y + d * 1.1, c.z + d * 0.9);
  controls.target.copy(c); controls.update();
}

// one frame source per 3D-video performer, shared by the authoring view and every compose:
// both draw the untransformed source frames (placed on the GPU), so a frame fetched once
// is drawn again without a request
const meshSources = {};
function meshSourceFor(name, perf, session) {
  const place = takes && takes[names.indexOf(name)] && takes[names.indexOf(name)].mesh ? takes[names.indexOf(name)].mesh.place : null;
  const p = { ...perf, mesh: { ...perf.mesh, place } };
  let ms = meshSources[name];
  if (!ms || ms.p.mesh.n_sources !== p.mesh.n_sources || ms.session !== session) ms = meshSources[name] = new MeshSource(p, false, session);
  ms.p = p; ms._afterAt = null;
  return ms;
}
// each performer on its own timeline as itself: a skeleton, a 3D video's mesh (3D Gaussian
// splats: Spark's, t.mesh.splat) at its current source frame (with its skeleton where it
// has one), under the scene's place
function buildAuthorRigs(session) {
  for (const t of takes) {
    const meshes = t.mesh ? meshSourceFor(t.name, { name: t.name, color: t.color, mesh: t.mesh }, session) : null;
    const poses = !meshes || t.bones.length ? new PoseSource(t.positions, t.name, 'source', requestRender) : null;
    const perf = { name: t.name, color: t.color, skeleton: { bones: t.bones }, mesh: t.mesh };
    authorRigs[t.name] = new Rig(authorGroup, perf, 'source', poses, meshes, requestRender);
  }
}

// arranged = every performer on the selected keyframe's frame: relations are shown
function arranged() {
  return selKey != null && selKey >= 2 && scene && names.every((n, i) => frames[n] === scene.performers[i].keyframes[selKey - 1]);
}
// view-space ground translation of every performer so the relations of selKey hold,
// starting from the one that stays put (breadth first over the relation graph)
function translations() {
  const t = Object.fromEntries(names.map((n) => [n, [0, 0]]));
  const from = {};
  if (!arranged()) return { t, from };
  const done = new Set([stays]); const q = [stays];
  const rels = relsAt(scene, selKey);
  while (q.length) {
    const p = q.shift();
    for (const r of rels) {
      const [a, b] = pairOf(r);
      if (a !== p && b !== p) continue;
      const other = a === p ? b : a;
      if (done.has(other)) continue;
      const o = toView(r.offset);
      const rp = rootAt(p, frames[p]); const ro = rootAt(other, frames[other]);
      const pp = [rp[0] + t[p][0], rp[2] + t[p][1]];
      const want = a === p ? [pp[0] + o[0], pp[1] + o[1]] : [pp[0] - o[0], pp[1] - o[1]];
      t[other] = [want[0] - ro[0], want[1] - ro[2]];
      from[other] = r;
      done.add(other); q.push(other);
    }
  }
  return { t, from };
}
function shownRoot(name, tr) {
  const r = rootAt(name, frames[name]);
  const d = (tr || translations().t)[name];
  return [r[0] + d[0], floorY, r[2] + d[1]];
}

function drawAuthor() {
  const { t } = translations();
  for (const n of names) {
    const rig = authorRigs[n];
    rig.group.position.set(t[n][0], 0, t[n][1]);
    rig.apply(frames[n], floorY);
  }
  requestRender();
}

// ---------------------------------------------------------------- composed view
function buildComposed(body) {
  // (mesh frames stay: they are the shared frame sources' cache)
  if (composed) { scene3.remove(composed.group); composed.group.traverse((o) => { if (o.geometry && o.geometry.userData.points === undefined) o.geometry.dispose(); }); }
  const view = body.view;
  const group = new THREE.Group();
  scene3.add(group);
  const box = new THREE.Box3();
  const paths = addPaths(group, view.performers, view.floor_y || floorY, box);
  const arrows = addRelations(group, view.keyframes, view.performers, view.floor_y || floorY);
  const rigs = [];
  for (const p of view.performers) {
    // the server's topology session: a fixed-topology 3D video sends its faces once
    const meshes = p.mesh ? meshSourceFor(p.name, p, view.topology_session || null) : null;
    for (const mode of ['after', 'before']) {
      const poses = p.skeleton ? new PoseSource(p.skeleton[mode], p.name, mode, () => drawComposed()) : null;
      rigs.push(new Rig(group, p, mode, poses, meshes, requestRender));
    }
  }
  const n = Math.max(1, view.n_frames);
  const prev = composed ? Math.min(composed.frame, n - 1) : 0;
  composed = { body, group, rigs, paths, arrows, n, frame: prev, view };
  stale = false;
  const lane = $('lane-out');
  lane.hidden = false;
  const sc = lane.querySelector('input[type=range]');
  sc.max = String(n - 1); sc.value = String(composed.frame);
  const marks = lane.querySelector('.marks'); marks.textContent = '';
  for (const k of view.keyframes) {
    const m = el('span', { className: 'kmark', textContent: String(k.index), title: `keyframe ${k.index} at ${k.time_s.toFixed(2)} s` });
    m.style.left = `${(100 * Math.min(k.frame, n - 1)) / Math.max(1, n - 1)}%`;
    m.addEventListener('click', () => setOutFrame(k.frame));
    marks.append(m);
  }
  drawOverlapBands(marks, view, n);
  showMetrics(body);
}
// overlaps of bodies in the composed scene (report.json clearance): bands along the bottom
// of the composed lane (light: the bodies overlap; dark: deeper than warn_depth), as the
// viewer's timeline draws them
function drawOverlapBands(marks, view, n) {
  const ov = (view.overlaps && view.overlaps.after) || [];
  for (const pair of ov) {
    for (const [key, colour] of [['frames', 'rgba(214,39,40,0.35)'], ['deep', 'rgba(214,39,40,0.95)']]) {
      for (const [a, b] of pair[key] || []) {
        const band = el('span', { className: `overlap-band ${key}`, title: `${pair.between.join(' and ')} overlap, frames ${a}-${b}${key === 'deep' ? ' (deeper than warn_depth)' : ''}` });
        band.dataset.first = String(a); band.dataset.last = String(b);
        Object.assign(band.style, { position: 'absolute', bottom: '0', height: '5px', pointerEvents: 'none', background: colour,
          left: `${(100 * a) / Math.max(1, n - 1)}%`, width: `${Math.max(0.2, (100 * (b - a + 1)) / Math.max(1, n - 1))}%` });
        marks.append(band);
      }
    }
  }
}
function segmentAt(view, t) {
  const segs = view.segments; const fps = view.output_fps;
  for (let k = 0; k < segs.length; k++) {
    const s = segs[k];
    const end = k === segs.length - 1 ? s.end_s + 0.5 / fps : s.end_s;
    if (t >= s.start_s - 1e-9 && t < end - 1e-9) return s;
  }
  return null;
}
function drawComposed() {
  if (!composed) return;
  const ghost = $('ghost').checked;
  const main = show === 'before' ? 'before' : 'after';
  for (const r of composed.rigs) {
    r.setRole(r.mode === main ? 'main' : (ghost ? 'ghost' : 'hidden'));
    if (r.group.visible) r.apply(composed.frame, composed.view.floor_y || floorY);
  }
  const v = composed.view; const i = composed.frame; const t = i / v.output_fps;
  const seg = main === 'after' ? segmentAt(v, t) : null;
  const parts = [`frame ${i} / ${composed.n - 1}`, `${t.toFixed(3)} s`];
  if (seg) parts.push(`segment ${seg.index}`);
  for (const p of v.performers) {
    const col = v.timeline.source_frame[p.name];
    const sf = main === 'after' ? (i < col.length ? col[i] : null) : (i * p.source_fps) / v.output_fps;
    const sp = main === 'after' && seg && seg.performers[p.name] ? seg.performers[p.name].speed : 1;
    parts.push(`${p.name} ${sf == null ? '–' : sf.toFixed(1)}${sf == null ? '' : ` ×${sp.toFixed(3)}`}`);
  }
  $('lane-out').querySelector('.readout').textContent = parts.join(' · ');
  requestRender();
}
function setOutFrame(i) {
  if (!composed) return;
  composed.frame = Math.max(0, Math.min(composed.n - 1, Math.round(i)));
  $('lane-out').querySelector('input[type=range]').value = String(composed.frame);
  if (show === 'author') setShow('after');
  drawComposed();
}
function setShow(m) {
  show = m;
  for (const r of document.querySelectorAll('input[name=show]')) r.checked = r.value === m;
  authorGroup.visible = m === 'author';
  if (composed) composed.group.visible = m !== 'author';
  $('mode-label').textContent = m === 'author' ? 'authoring' : `composed: ${m}`;
  $('mode-label').className = `mode ${m === 'author' ? 'author' : 'composed'}`;
  if (m === 'author') drawAuthor(); else drawComposed();
}

function table(caption, head, rows) {
  const t = document.createElement('table');
  t.append(el('caption', { textContent: caption }));
  const tr = el('tr'); for (const h of head) tr.append(el('th', { textContent: h })); t.append(tr);
  for (const r of rows) { const x = el('tr'); for (const c of r) x.append(el('td', { textContent: c })); t.append(x); }
  return t;
}
const fmt = (v, d = 2) => (v == null || Number.isNaN(v) ? '–' : Number(v).toFixed(d));
function showMetrics(body) {
  const rep = body.report; const m = rep.metrics || {};
  $('results').hidden = false;
  const w = $('warnings'); w.textContent = '';
  for (const x of body.warnings || []) w.append(el('div', { textContent: `warning: ${x}` }));
  const kr = m.keyframe_residual;
  const rrows = [];
  if (kr) {
    kr.keyframes.forEach((k, j) => rrows.push([String(k), kr.between[j].join('→'),
      `${fmt(kr.before.time_ms[j], 1)} / ${fmt(kr.before.position_cm[j], 1)}`,
      `${fmt(kr.after.time_ms[j], 1)} / ${fmt(kr.after.position_cm[j], 2)}`]));
  }
  $('residuals').replaceWith(Object.assign(table('keyframe residuals (ms / cm)', ['key', 'pair', 'before', 'after'], rrows), { id: 'residuals' }));
  const srows = rep.segments.map((s) => [`${s.index}${s.kind === 'tail' ? ' tail' : ''}`, fmt(s.duration_s, 3),
    ...rep.names.map((n) => `${fmt(s.performers[n].speed, 3)}×${s.performers[n].airborne ? ' ✈' : ''}`)]);
  $('speeds').replaceWith(Object.assign(table('speed factors per segment', ['seg', 'dur s', ...rep.names], srows), { id: 'speeds' }));
  const fs = m.foot_skate || {};
  const lrows = rep.names.map((n) => [n, fs[n] ? fmt(fs[n].added_slide_cm, 1) : '–',
    m.speed_change && m.speed_change[n] ? fmt(100 * m.speed_change[n].max, 1) : '–']);
  if (m.relative_error_cm) {
    lrows.push(['relative error', `before ${fmt(m.relative_error_cm.before_mean, 1)} cm`, `after ${fmt(m.relative_error_cm.after_mean, 1)} cm`]);
  }
  $('slide').replaceWith(Object.assign(table('added foot slide', ['performer', 'cm', 'max speed change %'], lrows), { id: 'slide' }));
  $('compose-time').textContent = `composed in ${fmt(body.seconds.total, 2)} s on the server, ${fmt(hook.lastComposeMs / 1000, 2)} s round trip`;
  hook.report = rep;
}

// ---------------------------------------------------------------- timelines
function laneFor(name, fps, n) {
  const lane = el('div', { className: 'lane', id: `lane-${name}` });
  const play = el('button', { type: 'button', textContent: '▶', title: 'play / pause' });
  const back = el('button', { type: 'button', textContent: '◀︎|', title: 'previous frame' });
  const fwd = el('button', { type: 'button', textContent: '|▶︎', title: 'next frame' });
  const track = el('div', { className: 'track' });
  const marks = el('div', { className: 'marks' });
  const range = el('input', { type: 'range', min: '0', max: String(n - 1), value: '0', step: '1', className: 'scrub' });
  track.append(marks, range);
  const nm = el('div', { className: 'name', textContent: name });
  lane.append(nm, play, back, fwd, track, el('div', { className: 'readout' }));
  return { lane, play, back, fwd, range, marks, nm };
}
const lanes = {};
const playing = {};
function buildLanes() {
  const box = $('lanes');
  for (const t of takes) {
    const L = laneFor(t.name, t.fps, t.n_frames);
    L.nm.style.color = t.color;
    L.range.addEventListener('input', () => { playing[t.name] = false; L.play.textContent = '▶'; setFrame(t.name, Number(L.range.value)); });
    L.back.onclick = () => { playing[t.name] = false; setFrame(t.name, frames[t.name] - 1); };
    L.fwd.onclick = () => { playing[t.name] = false; setFrame(t.name, frames[t.name] + 1); };
    L.play.onclick = () => { playing[t.name] = !playing[t.name]; t.pos = frames[t.name]; L.play.textContent = playing[t.name] ? '❚❚' : '▶'; if (show !== 'author') setShow('author'); };
    lanes[t.name] = L;
    box.append(L.lane);
  }
  const out = laneFor('composed', 0, 1);
  out.lane.id = 'lane-out'; out.lane.classList.add('out'); out.lane.hidden = true;
  out.range.addEventListener('input', () => setOutFrame(Number(out.range.value)));
  out.back.onclick = () => setOutFrame(composed.frame - 1);
  out.fwd.onclick = () => setOutFrame(composed.frame + 1);
  out.play.onclick = () => { playing.out = !playing.out; if (composed) composed.pos = composed.frame; out.play.textContent = playing.out ? '❚❚' : '▶'; if (show === 'author') setShow('after'); };
  box.append(out.lane);
}
function setFrame(name, f, keepSel = false) {
  const t = takes[names.indexOf(name)];
  frames[name] = Math.max(0, Math.min(t.n_frames - 1, Math.round(f)));
  lanes[name].range.value = String(frames[name]);
  if (!keepSel && selKey != null && !arranged()) { selKey = null; refreshKeys(); }
  if (show !== 'author') setShow('author');
  updateReadouts();
  drawAuthor();
  return frames[name];
}
function updateReadouts() {
  for (const t of takes) {
    const f = frames[t.name];
    const kf = scene.performers[names.indexOf(t.name)].keyframes;
    const k = kf.indexOf(f);
    lanes[t.name].lane.querySelector('.readout').textContent =
      `${f} / ${t.n_frames - 1} · ${(f / t.fps).toFixed(3)} s${k >= 0 ? ` · key ${k + 1}` : ''}`;
  }
}
function pct(f, n) { return `${(100 * f) / Math.max(1, n - 1)}%`; }
function refreshMarks() {
  for (const t of takes) {
    const L = lanes[t.name]; L.marks.textContent = '';
    const i = names.indexOf(t.name);
    suggestions.forEach((sg, j) => {
      const f = sg.frames[t.name];
      if (f == null) return;
      const m = el('span', { className: 'smark', title: `suggested keyframe (click to accept): ${t.name} frame ${f}: ${sg.reasons[t.name]}` });
      m.dataset.suggestion = String(j);
      m.style.left = pct(f, t.n_frames);
      m.addEventListener('click', () => acceptSuggestion(j));
      L.marks.append(m);
    });
    scene.performers[i].keyframes.forEach((f, k) => {
      const m = el('span', { className: `kmark${selKey === k + 1 ? ' sel' : ''}`, textContent: String(k + 1), title: `keyframe ${k + 1}: frame ${f}${k ? ' (drag to move, click to select)' : ''}` });
      m.dataset.key = String(k + 1);
      m.style.left = pct(f, t.n_frames);
      m.addEventListener('pointerdown', (e) => startMarkDrag(e, t, k + 1, m));
      L.marks.append(m);
    });
  }
}
function startMarkDrag(e, t, k, m) {
  e.preventDefault();
  const L = lanes[t.name];
  const rect = L.marks.getBoundingClientRect();
  const f0 = scene.performers[names.indexOf(t.name)].keyframes[k - 1];
  let f = f0; let moved = false;
  const move = (ev) => {
    if (k === 1) return;
    const x = Math.max(0, Math.min(1, (ev.clientX - rect.left) / Math.max(1, rect.width)));
    f = Math.round(x * (t.n_frames - 1));
    if (f !== f0) moved = true;
    m.style.left = pct(f, t.n_frames);
    setFrame(t.name, f, true);
  };
  const upH = () => {
    window.removeEventListener('pointermove', move); window.removeEventListener('pointerup', upH);
    if (moved && f !== f0) moveKeyframe(t.name, k, f);
    else selectKey(k);
  };
  window.addEventListener('pointermove', move); window.addEventListener('pointerup', upH);
}

// ---------------------------------------------------------------- panel
function selectKey(k) {
  selKey = k;
  names.forEach((n, i) => setFrame(n, scene.performers[i].keyframes[k - 1], true));
  refresh();
}
function refreshKeys() {
  const head = $('keytable').querySelector('thead');
  head.textContent = '';
  const hr = el('tr', {}, el('th', { textContent: 'key' }));
  for (const n of names) hr.append(el('th', { textContent: `${n} frame` }));
  hr.append(el('th', { textContent: `relation (${groundNames().join(', ')} m)` }), el('th'));
  head.append(hr);
  const body = $('keytable').querySelector('tbody');
  body.textContent = '';
  for (let k = 1; k <= nKeys(scene); k++) {
    const tr = el('tr', { className: selKey === k ? 'sel' : '' });
    tr.dataset.key = String(k);
    tr.append(el('td', { textContent: String(k) }));
    names.forEach((n, i) => {
      const inp = el('input', { type: 'number', value: String(scene.performers[i].keyframes[k - 1]), min: '0', step: '1', disabled: k === 1, className: 'kf-input' });
      inp.style.width = '58px';
      inp.dataset.performer = n;
      inp.addEventListener('change', () => moveKeyframe(n, k, Number(inp.value)));
      inp.addEventListener('click', (e) => e.stopPropagation());
      tr.append(el('td', {}, inp));
    });
    const g = groundNames();
    const rel = relsAt(scene, k).map((r) => { const o = r.offset || [0, 0, 0]; const v = up === 'z' ? [o[0], o[1]] : [o[0], o[2]]; return `${pairOf(r).join('→')}: ${fmt(v[0])}, ${fmt(v[1])}`; });
    tr.append(el('td', { textContent: k === 1 ? '–' : (rel.join('; ') || 'missing'), title: g.join(', ') }));
    const del = el('button', { type: 'button', textContent: '✕', title: `delete keyframe ${k} of every performer`, disabled: k === 1, className: 'del-key' });
    del.addEventListener('click', (e) => { e.stopPropagation(); deleteKeyframe(k); });
    tr.append(el('td', {}, del));
    tr.addEventListener('click', () => selectKey(k));
    body.append(tr);
  }
}
function refreshRelation() {
  const box = $('relation');
  box.hidden = !(selKey != null && selKey >= 2);
  if (box.hidden) return;
  $('rel-k').textContent = String(selKey);
  const rows = $('rel-rows'); rows.textContent = '';
  const g = groundNames();
  for (const r of relsAt(scene, selKey)) {
    const [a, b] = pairOf(r);
    const o = r.offset || [0, 0, 0];
    const gi = up === 'z' ? [0, 1] : [0, 2];
    const row = el('div', { className: 'row rel-row' }, el('span', { textContent: `${b} − ${a}:` }));
    gi.forEach((ax, j) => {
      const inp = el('input', { type: 'number', step: '0.01', value: String(o[ax]), className: `off-${g[j]}` });
      inp.addEventListener('change', () => {
        const v = Number(inp.value);
        if (!Number.isFinite(v)) return;
        const no = o.slice(); while (no.length < 3) no.push(0); no[ax] = v;
        setOffset(selKey, r, no);
      });
      row.append(el('label', { textContent: `${g[j]} ` }, inp));
    });
    row.append(el('span', { className: 'hint', textContent: 'm' }));
    rows.append(row);
  }
  if (!relsAt(scene, selKey).length) rows.append(el('div', { className: 'hint', textContent: 'no relation at this keyframe' }));
}
function refreshSuggestions(note) {
  const box = $('suggestions'); box.textContent = '';
  if (!suggestions.length) { box.textContent = note || 'none found: pick keyframes by hand'; return; }
  suggestions.forEach((sg, j) => {
    const fr = names.map((n) => `${n} ${sg.frames[n]}`).join(', ');
    const taken = names.every((n, i) => scene.performers[i].keyframes.includes(sg.frames[n]));
    const b = el('button', { type: 'button', textContent: taken ? 'accepted' : 'accept', disabled: taken, className: 'accept' });
    b.dataset.suggestion = String(j);
    b.addEventListener('click', () => acceptSuggestion(j));
    const why = names.map((n) => `${n}: ${sg.reasons[n]}`).join('; ');
    box.append(el('div', { className: 'sugg' }, b, el('span', { textContent: fr }), el('span', { className: 'why', textContent: why })));
  });
}
function refresh() {
  if (!scene) return;
  if (takes) {
    refreshMarks(); updateReadouts();
    const opts = $('stays');
    if (opts.options.length !== names.length) {
      opts.textContent = '';
      for (const n of names) opts.append(el('option', { value: n, textContent: n }));
    }
    opts.value = stays;
    refreshSuggestions();
    if (show === 'author') drawAuthor();
  }
  refreshKeys(); refreshRelation(); setStatus();
}

// ---------------------------------------------------------------- dragging a performer
const ray = new THREE.Raycaster();
const floorPlane = () => new THREE.Plane(new THREE.Vector3(0, 1, 0), -floorY);
function floorHit(ev) {
  const r = renderer.domElement.getBoundingClientRect();
  const p = new THREE.Vector2(((ev.clientX - r.left) / r.width) * 2 - 1, -((ev.clientY - r.top) / r.height) * 2 + 1);
  ray.setFromCamera(p, camera);
  const hit = new THREE.Vector3();
  return ray.ray.intersectPlane(floorPlane(), hit) ? hit : null;
}
let drag = null;
function relationFor(name, from) {
  const rels = relsAt(scene, selKey).filter((r) => pairOf(r).includes(name));
  return rels.find((r) => pairOf(r).includes(stays)) || from[name] || rels[0] || null;
}
function onPointerDown(ev) {
  if (show !== 'author' || !arranged() || ev.button !== 0) return;
  const hit = floorHit(ev); if (!hit) return;
  const { t, from } = translations();
  let best = null; let bd = 0.45;
  for (const n of names) {
    if (n === stays) continue;
    const s = shownRoot(n, t);
    const d = Math.hypot(s[0] - hit.x, s[2] - hit.z);
    if (d < bd && relationFor(n, from)) { bd = d; best = n; }
  }
  if (!best) return;
  ev.preventDefault(); ev.stopImmediatePropagation();
  controls.enabled = false;
  const s = shownRoot(best, t);
  drag = { name: best, grab: [hit.x - s[0], hit.z - s[2]], rel: relationFor(best, from), work: clone(scene), moved: false };
  drag.idx = scene.relations.indexOf(drag.rel);
  renderer.domElement.setPointerCapture(ev.pointerId);
}
function onPointerMove(ev) {
  if (!drag) return;
  const hit = floorHit(ev); if (!hit) return;
  const pos = [hit.x - drag.grab[0], hit.z - drag.grab[1]];
  const [a, b] = pairOf(drag.rel);
  const other = a === drag.name ? b : a;
  const { t } = translations();
  const po = shownRoot(other, t);
  const v = a === drag.name ? [po[0] - pos[0], po[2] - pos[1]] : [pos[0] - po[0], pos[1] - po[2]];
  const rel = scene.relations[drag.idx];
  rel.offset = fromView(v, rel.offset);
  drag.moved = true;
  drawAuthor(); refreshRelation();
}
function onPointerUp() {
  if (!drag) return;
  const d = drag; drag = null; controls.enabled = true;
  if (!d.moved) return;
  const s = clone(scene);
  scene = d.work;          // back to the committed state, then commit the drag as one step
  commit(s);
}

// ---------------------------------------------------------------- main
async function compose() {
  const t0 = performance.now();
  $('compose').disabled = true; $('compose').textContent = 'composing…';
  try {
    await queue;
    const body = await api('POST', '/api/compose');
    hook.lastComposeMs = performance.now() - t0;
    buildComposed(body);
    hook.composes++;
    setShow('after');
  } catch (e) {
    showError(e.message);
  } finally {
    $('compose').textContent = 'Compose'; setStatus();
  }
}
async function save() {
  try {
    await queue;
    const r = await api('POST', '/api/save');
    dirty = false; hook.saves++;
    $('status').textContent = `saved ${r.file}`;
    setStatus();
    $('status').textContent = `saved ${r.file} at ${new Date().toLocaleTimeString()}`;
  } catch (e) { showError(e.message); }
}

async function main() {
  const sj = await api('GET', '/api/scene');
  scene = sj.scene;
  $('file').textContent = `${sj.folder}/${sj.file}`;
  document.title = `kinesync studio: ${sj.file}`;
  names = (scene.performers || []).map((p) => p.name);
  stays = names[0];
  hist = sj.history || hist;
  dirty = sj.saved === false;   // after a reload too: the server holds edits not saved yet
  $('undo').onclick = () => travel(-1);
  $('redo').onclick = () => travel(1);
  $('compose').onclick = compose;
  $('save').onclick = save;
  $('add-key').onclick = () => addKeyframe({ ...frames });
  $('stays').onchange = () => { stays = $('stays').value; drawAuthor(); };
  for (const r of document.querySelectorAll('input[name=show]')) r.addEventListener('change', () => setShow(r.value));
  $('ghost').addEventListener('change', () => drawComposed());
  window.addEventListener('keydown', (e) => {
    if (e.target && e.target.tagName === 'INPUT' && e.target.type !== 'range') return;
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === 'z') { travel(e.shiftKey ? 1 : -1); e.preventDefault(); }
    else if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === 'y') { travel(1); e.preventDefault(); }
  });
  if (sj.error) { valid = false; showError(sj.error); }
  setStatus();
  if (!names.length) { hook.ready = true; return; }
  try {
    const tj = await api('GET', '/api/takes');
    up = tj.up;
    topoSession = tj.topology_session || null;
    takes = tj.performers.map((t) => ({ ...t, rootArr: f32(t.roots) }));
    names = takes.map((t) => t.name);
    suggestions = tj.suggestions.pairs;
    floorY = takes.reduce((a, t) => a + t.floor_m, 0) / takes.length;   // view y = world up
    refreshSuggestions(tj.suggestions.note);
  } catch (e) {
    refreshKeys(); setStatus();
    $('loading').textContent = 'the scene cannot be drawn until its error is fixed (see the panel)';
    hook.ready = true;
    return;
  }
  for (const n of names) frames[n] = 0;
  try { initThree(); } catch (e) {
    banner(`WebGL is not available in this browser (${e.message}); try another browser`);
  }
  if (renderer) {
    frameCamera();
    buildAuthorRigs(topoSession);
    renderer.domElement.addEventListener('pointerdown', onPointerDown, { capture: true });
    renderer.domElement.addEventListener('pointermove', onPointerMove);
    renderer.domElement.addEventListener('pointerup', onPointerUp);
  }
  buildLanes();
  refresh();
  setShow('author');
  let last = null;
  const tick = (now) => {
    requestAnimationFrame(tick);
    if (last != null) {
      const dt = (now - last) / 1000;
      for (const t of takes) {
        if (!playing[t.name]) continue;
        t.pos = (t.pos ?? frames[t.name]) + dt * t.fps;
        if (t.pos > t.n_frames - 1) t.pos = 0;
        if (Math.floor(t.pos) !== frames[t.name]) setFrame(t.name, Math.floor(t.pos));
      }
      if (playing.out && composed) {
        composed.pos = (composed.pos ?? composed.frame) + dt * composed.view.output_fps;
        if (composed.pos > composed.n - 1) composed.pos = 0;
        if (Math.floor(composed.pos) !== composed.frame) setOutFrame(Math.floor(composed.pos));
      }
    }
    last = now;
    if (needRender && renderer) { renderer.render(scene3, camera); needRender = false; }
  };
  requestAnimationFrame(tick);

  // test hook
  Object.assign(hook, {
    scene: () => clone(scene),
    frames: () => ({ ...frames }),
    selected: () => selKey,
    arranged,
    valid: () => valid,
    // every queued request done (a step may queue another: wait until none is added)
    settle: async () => { let q; do { q = queue; await q; } while (q !== queue); },
    setFrame,
    selectKey,
    suggestions: () => clone(suggestions),
    composedFrame: () => (composed ? composed.frame : null),
    overlaps: () => (composed && composed.view.overlaps ? clone(composed.view.overlaps) : null),
    setOutFrame,
    history: () => ({ ...hist }),
    undo: () => travel(-1),
    redo: () => travel(1),
    acceptSuggestion,
    // the mesh a performer's rig draws now (authoring: its own timeline; else the composed
    // view shown): its source frame, vertex positions as fetched (view axes) and the matrix
    // that places them, read back from the page's own objects
    meshShown: (name, withPositions = false) => {
      const r = show === 'author' ? authorRigs[name]
        : composed && composed.rigs.find((q) => q.perf.name === name && q.mode === (show === 'before' ? 'before' : 'after'));
      const o = r && r.meshObj && (r.meshObj.visible ? r.meshObj : (r.pointObj.visible ? r.pointObj : null));
      const g = o && o.geometry;
      if (!o || !r.group.visible || !g.attributes.position) return null;   // none drawn yet
      o.updateMatrixWorld(true);
      return { key: r.shownKey, vertices: g.attributes.position.count, bones: !!(r.boneMesh && r.boneMesh.visible), matrix: Array.from(o.matrix.elements),
        world: Array.from(o.matrixWorld.elements), positions: withPositions ? Array.from(g.attributes.position.array) : null };
    },
    meshSettled: () => Promise.all(Object.values(authorRigs).concat(composed ? composed.rigs : []).map((r) => (r.meshes ? Promise.all([...r.meshes.pending.values()]) : null))).then(() => true, () => true),
    // client pixel position of a performer's shown root on the floor (authoring view)
    screenOf: (name) => {
      const s = shownRoot(name);
      const v = new THREE.Vector3(s[0], floorY, s[2]).project(camera);
      const r = renderer.domElement.getBoundingClientRect();
      return { x: r.left + ((v.x + 1) / 2) * r.width, y: r.top + ((1 - v.y) / 2) * r.height };
    },
    worldOfScreen: (x, y) => { const h = floorHit({ clientX: x, clientY: y }); return h ? [h.x, h.z] : null; },
    shownRoot: (name) => shownRoot(name),
    render: () => { if (renderer) renderer.render(scene3, camera); },
  });
  hook.ready = true;
}

main().catch((e) => { showError(e.message || String(e)); hook.failed = e.message || String(e); });
