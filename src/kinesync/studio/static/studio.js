// kinesync studio: author a scene (keyframes or events, relations) and recompose it live.
// Drawing is the viewer's (viewer.js: Rig, PoseSource, MeshSource, addPaths, addRelations);
// the scene lives on the server (JSON API, see the README), this page edits a copy and
// PUTs every change; the server validates it with the CLI's own checks.
// Positions are metres in the viewer's Y-up axes; offsets in the scene are world axes.
// Test hook: window.studio.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';
import { banner, f32, PoseSource, MeshSource, Rig, SoundPlayer, addPaths, addRelations, addContacts, CONTACT_S, CROWD } from './viewer.js';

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
let selKey = null;         // selected moment: a keyframe or an event (1-based, as the report numbers events)
let picking = null;        // picking a contact's joints: {rel, pair, joints: []}
let stays = null;          // the performer that stays put when a relation is dragged
let show = 'author';       // 'author' | 'after' | 'before'
let composed = null;       // last compose: {body, group, rigs, frame, n}
let stale = false;
let queue = Promise.resolve();   // PUTs in order
let topoSession = null;    // the server's topology ids (a 3D video's faces are sent once)

const clone = (o) => JSON.parse(JSON.stringify(o));
const shared = (s) => Array.isArray(s.performers[0] && s.performers[0].keyframes);
const nKeys = (s) => (shared(s) ? s.performers[0].keyframes.length : 0);
const relsAt = (s, k) => (s.relations || []).filter((r) => r.keyframe === k);
const pairOf = (r) => r.between || [names[0], names[1]];
const usesBetween = (s) => names.length > 2 || (s.relations || []).some((r) => r.between);
const KINDS = ['offset', 'contact', 'distance'];
const kindOf = (r) => KINDS.find((k) => r[k] !== undefined) || null;
// the relations of an event: {ref: the table holding offset|contact|distance, pair}
function eventRels(e) {
  const who = Object.keys(e.at || {});
  if (Array.isArray(e.relations)) return e.relations.map((r) => ({ ref: r, pair: r.between || who }));
  return kindOf(e) ? [{ ref: e, pair: who }] : [];
}
// every moment of the scene as the report numbers them (scene.all_events): the shared
// keyframes, then the [[events]]; each {index, key | event, label, frames, rels}
function moments(s) {
  const out = [];
  if (shared(s)) {
    for (let k = 1; k <= nKeys(s); k++) {
      out.push({ index: out.length + 1, key: k, label: `keyframe ${k}`,
        frames: Object.fromEntries(s.performers.map((p) => [p.name, p.keyframes[k - 1]])),
        rels: relsAt(s, k).map((r) => ({ ref: r, pair: pairOf(r) })) });
    }
  }
  (s.events || []).forEach((e, j) => out.push({ index: out.length + 1, event: j,
    label: e.label || `events[${j + 1}]`, frames: { ...(e.at || {}) }, rels: eventRels(e) }));
  return out;
}
const momentAt = (s, k) => (k == null ? null : moments(s)[k - 1] || null);
// the two joints of a contact, in the pair's order
function contactJoints(r, pair) {
  const c = r.contact;
  return Array.isArray(c) ? c : [c[pair[0]], c[pair[1]]];
}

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
    if (selKey != null && selKey > moments(scene).length) selKey = null;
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
  if (!shared(scene)) return addEvent(fr, offsets);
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
// an event of every performer at frames {name: frame}, each after the first related to the
// one before it as they stand now (or as `offsets` {"a|b": offset} say)
function addEvent(fr, offsets = {}) {
  const s = clone(scene);
  const at = Object.fromEntries(names.map((n) => [n, Math.round(fr[n])]));
  const e = { at };
  const rels = [];
  for (let j = 1; j < names.length; j++) {
    const a = names[j - 1]; const b = names[j];
    rels.push({ between: [a, b], offset: offsets[`${a}|${b}`] || currentOffset(a, b, fr[a], fr[b]) });
  }
  if (rels.length === 1) e.offset = rels[0].offset; else e.relations = rels;
  s.events = [...(s.events || []), e];
  const done = commit(s);
  selectKey(moments(s).length);
  return done;
}
function deleteMoment(k) {
  const m = momentAt(scene, k);
  if (!m) return null;
  if (m.key != null) return deleteKeyframe(m.key);
  const s = clone(scene);
  s.events.splice(m.event, 1);
  if (!s.events.length) delete s.events;
  if (selKey === k) selKey = null; else if (selKey > k) selKey -= 1;
  return commit(s);
}
// move performer `name`'s frame of moment k (a shared keyframe or an event)
function moveMoment(name, k, frame) {
  const m = momentAt(scene, k);
  if (!m) return null;
  if (m.key != null) return moveKeyframe(name, m.key, frame);
  const s = clone(scene);
  s.events[m.event].at[name] = Math.round(frame);
  return commit(s);
}
// the held copy of relation r (a table of the scene) in the clone s
function relIn(s, r) {
  for (const m of moments(scene)) {
    const j = m.rels.findIndex((x) => x.ref === r);
    if (j < 0) continue;
    if (m.key != null) return s.relations[scene.relations.indexOf(r)];
    const e = s.events[m.event];
    return Array.isArray(e.relations) ? e.relations[j] : e;
  }
  return null;
}
// the relation r becomes a `kind` with `values` ({offset}, {contact, gap} or {distance})
function setRelation(r, values) {
  const s = clone(scene);
  const t = relIn(s, r);
  if (!t) return null;
  for (const k of [...KINDS, 'gap']) delete t[k];
  Object.assign(t, values);
  return commit(s);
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
  relIn(s, rel).offset = offset;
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
  scene3.add(pickGroup);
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
    poseOf[t.name] = poses;
    const perf = { name: t.name, color: t.color, skeleton: { bones: t.bones }, mesh: t.mesh };
    authorRigs[t.name] = new Rig(authorGroup, perf, 'source', poses, meshes, requestRender);
  }
}

// arranged = every performer of the selected moment (a keyframe or an event with relations)
// on its frame: relations are shown
function arranged() {
  const m = scene && momentAt(scene, selKey);
  return !!m && m.rels.length > 0 && Object.entries(m.frames).every(([n, f]) => frames[n] === f);
}
// the joint positions of a performer at a source frame (view axes, placed as the scene
// places the take), or null while its pose is not here
const poseOf = {};
function jointAt(name, joint, f) {
  if (joint === 'root') { const r = rootAt(name, f); return [r[0], r[2]]; }
  const t = takes[names.indexOf(name)]; const j = (t.joint_names || []).indexOf(joint);
  const pose = poseOf[name] && poseOf[name].get(f);
  if (j < 0 || !pose) return null;
  return [pose[3 * j], pose[3 * j + 2]];
}
// what a relation asks of the roots on the floor (view axes, root(b) - root(a)): an
// offset as given, a distance along the placed roots' line, a contact from its joints'
// offsets at the moment's frames (method/relations.py's L = c (|c| + gap) / |c|)
function relOffsetView(m, x) {
  const r = x.ref; const [a, b] = x.pair;
  if (r.offset) return toView(r.offset);
  const ra = rootAt(a, m.frames[a]); const rb = rootAt(b, m.frames[b]);
  const line = [rb[0] - ra[0], rb[2] - ra[2]]; const ll = Math.hypot(...line) || 1;
  if (r.distance != null) return [(r.distance * line[0]) / ll, (r.distance * line[1]) / ll];
  const [ja, jb] = contactJoints(r, x.pair);
  const pa = jointAt(a, ja, m.frames[a]); const pb = jointAt(b, jb, m.frames[b]);
  if (!pa || !pb) return line;
  const c = [pa[0] - ra[0] - (pb[0] - rb[0]), pa[1] - ra[2] - (pb[1] - rb[2])];
  const cl = Math.hypot(...c); const g = Number(r.gap || 0);
  if (cl < 1e-6) return [(g * line[0]) / ll, (g * line[1]) / ll];
  return [(c[0] * (cl + g)) / cl, (c[1] * (cl + g)) / cl];
}
// view-space ground translation of every performer so the relations of the selected moment
// hold, starting from the one that stays put (breadth first over the relation graph); the
// performers outside the moment are not drawn meanwhile
function translations() {
  const t = Object.fromEntries(names.map((n) => [n, [0, 0]]));
  const from = {};
  if (!arranged()) return { t, from };
  const m = momentAt(scene, selKey);
  const start = m.frames[stays] !== undefined ? stays : Object.keys(m.frames)[0];
  const done = new Set([start]); const q = [start];
  while (q.length) {
    const p = q.shift();
    for (const x of m.rels) {
      const r = x.ref;
      const [a, b] = x.pair;
      if (a !== p && b !== p) continue;
      const other = a === p ? b : a;
      if (done.has(other)) continue;
      const o = relOffsetView(m, x);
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
  const m = arranged() ? momentAt(scene, selKey) : null;
  for (const n of names) {
    const rig = authorRigs[n];
    rig.group.position.set(t[n][0], 0, t[n][1]);
    rig.group.visible = !m || m.frames[n] !== undefined;   // an event shows its performers
    rig.apply(frames[n], floorY);
  }
  drawPickMarks();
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
  const arrows = addRelations(group, view.events, view.performers, view.floor_y || floorY);
  const contacts = addContacts(group, view.events);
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
  composed = { body, group, rigs, paths, arrows, contacts, n, frame: prev, view };
  stale = false;
  const lane = $('lane-out');
  lane.hidden = false;
  const sc = lane.querySelector('input[type=range]');
  sc.max = String(n - 1); sc.value = String(composed.frame);
  const marks = lane.querySelector('.marks'); marks.textContent = '';
  for (const k of view.events) {
    const m = el('span', { className: 'kmark', textContent: String(k.index), title: `${k.title} at ${k.time_s.toFixed(2)} s${(k.contacts || []).length ? ' (a contact: marked at its moment)' : ''}` });
    m.style.left = `${(100 * Math.min(k.frame, n - 1)) / Math.max(1, n - 1)}%`;
    m.addEventListener('click', () => setOutFrame(k.frame));
    marks.append(m);
  }
  drawOverlapBands(marks, view, n);
  showMetrics(body);
  composedSound(view);
}
// ---------------------------------------------------------------- composed sound
// the composed scene's sound (the viewer's SoundPlayer): the composition's mix under
// "after", the takes' as captured under "before", silent while authoring; it plays while
// the composed lane plays, from the frame shown, and its clock leads the lane's
let heard = null;
function composedSound(view) {
  if (heard) heard.close();
  heard = view.sound ? new SoundPlayer(view.sound, (m) => banner(m, true)) : null;
  hearComposed();
}
function hearComposed() {
  if (!heard) return;
  if (playing.out && composed && show !== 'author') {
    heard.start(show === 'before' ? 'before' : 'after', (composed.pos ?? composed.frame) / composed.view.output_fps);
  } else heard.stop();
}
function heardPos(dt) {
  const c = heard ? heard.clock() : null;
  if (c != null) hook.heard = { time: c, frame: Math.floor(c * composed.view.output_fps) }; // test hook
  return c != null ? c * composed.view.output_fps : (composed.pos ?? composed.frame) + dt * composed.view.output_fps;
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
  for (const c of composed.contacts.marks) {   // a contact shows around its moment, after
    c.group.visible = c.mode === 'after' && main === 'after'
      && Math.abs(composed.frame - c.event.frame) <= CONTACT_S * composed.view.output_fps;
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
// frame the composed contact nearest the composed frame: its moment, the camera close by
function frameContact() {
  if (!composed) return null;
  const ms = composed.contacts.marks.filter((c) => c.mode === 'after');
  if (!ms.length) return null;
  const c = ms.reduce((a, b) => (Math.abs(b.event.frame - composed.frame) < Math.abs(a.event.frame - composed.frame) ? b : a));
  setShow('after');
  setOutFrame(c.event.frame);
  const mid = new THREE.Vector3(...c.mid);
  const d = 2.2;
  camera.position.set(mid.x + 0.35 * d, mid.y + 0.45 * d, mid.z + 0.95 * d);
  controls.target.copy(mid); controls.update(); requestRender();
  return { event: c.event.index, joints: c.contact.joints };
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
  hearComposed();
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
  const kr = m.relation_residual;
  const rrows = [];
  if (kr) {
    kr.events.forEach((k, j) => {
      const jd = kr.kind[j] === 'contact' ? ` · joints ${fmt(kr.before.joint_distance_cm[j], 1)}` : '';
      const ja = kr.kind[j] === 'contact' ? ` · joints ${fmt(kr.after.joint_distance_cm[j], 1)}` : '';
      rrows.push([String(k), kr.between[j].join('→'),
        `${fmt(kr.before.time_ms[j], 1)} / ${fmt(kr.before.position_cm[j], 1)}${jd}`,
        `${fmt(kr.after.time_ms[j], 1)} / ${fmt(kr.after.position_cm[j], 2)}${ja}`]);
    });
  }
  $('residuals').replaceWith(Object.assign(table('relation residuals (ms / cm)', ['event', 'pair', 'before', 'after'], rrows), { id: 'residuals' }));
  const srows = rep.segments.map((s) => [`${s.index}${s.kind === 'tail' ? ' tail' : s.kind === 'head' ? ' head' : ''}`, fmt(s.duration_s, 3),
    ...rep.names.map((n) => (s.performers[n] ? `${fmt(s.performers[n].speed, 3)}×${s.performers[n].airborne ? ' ✈' : ''}` : '–'))]);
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
// past CROWD performers the lanes fold: a bar with a filter by name (a part of it, or several
// separated by commas, as the viewer's legend) shows the lanes it matches; with no filter,
// the lanes of the selected moment's performers (a performer's own lane on demand)
let laneFilter = '';
const laneMatches = (name, q) => q.split(',').map((x) => x.trim()).filter(Boolean)
  .some((x) => name.toLowerCase().includes(x.toLowerCase()));
function showLanes() {
  if (!takes || takes.length <= CROWD) return;
  const m = momentAt(scene, selKey);
  let shown = 0;
  for (const t of takes) {
    const on = laneFilter.trim() ? laneMatches(t.name, laneFilter) : !!(m && m.frames[t.name] !== undefined);
    lanes[t.name].lane.hidden = !on;
    shown += on;
  }
  $('lane-bar').querySelector('.count').textContent = `${shown} of ${takes.length} lanes`
    + (laneFilter.trim() ? ' (filtered)' : (m ? ` (${m.label}'s performers)` : ': select an event, or filter'));
  hook.lanesShown = () => takes.filter((t) => !lanes[t.name].lane.hidden).map((t) => t.name);
}
function buildLanes() {
  const box = $('lanes');
  if (takes.length > CROWD) {
    const bar = el('div', { className: 'lane crowd-bar', id: 'lane-bar' },
      el('div', { className: 'name', textContent: `${takes.length} performers` }),
      el('input', { type: 'search', id: 'lane-filter', placeholder: 'lanes of: name, or a,b,…' }),
      el('span', { className: 'count hint' }));
    bar.querySelector('input').addEventListener('input', (e) => { laneFilter = e.target.value; showLanes(); });
    box.append(bar);
  }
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
  const moved = () => { if (composed) composed.pos = composed.frame; hearComposed(); };
  out.range.addEventListener('input', () => { setOutFrame(Number(out.range.value)); moved(); });
  out.back.onclick = () => { setOutFrame(composed.frame - 1); moved(); };
  out.fwd.onclick = () => { setOutFrame(composed.frame + 1); moved(); };
  out.play.onclick = () => { playing.out = !playing.out; if (composed) composed.pos = composed.frame; out.play.textContent = playing.out ? '❚❚' : '▶'; if (show === 'author') setShow('after'); else hearComposed(); };
  box.append(out.lane);
  showLanes();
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
  const ms = moments(scene);
  for (const t of takes) {
    const f = frames[t.name];
    const m = ms.find((x) => x.frames[t.name] === f);
    const tag = !m ? '' : (m.key != null ? ` · key ${m.key}` : ` · event ${m.index}`);
    lanes[t.name].lane.querySelector('.readout').textContent =
      `${f} / ${t.n_frames - 1} · ${(f / t.fps).toFixed(3)} s${tag}`;
  }
}
function pct(f, n) { return `${(100 * f) / Math.max(1, n - 1)}%`; }
function refreshMarks() {
  for (const t of takes) {
    const L = lanes[t.name]; L.marks.textContent = '';
    suggestions.forEach((sg, j) => {
      const f = sg.frames[t.name];
      if (f == null) return;
      const m = el('span', { className: 'smark', title: `suggested keyframe (click to accept): ${t.name} frame ${f}: ${sg.reasons[t.name]}` });
      m.dataset.suggestion = String(j);
      m.style.left = pct(f, t.n_frames);
      m.addEventListener('click', () => acceptSuggestion(j));
      L.marks.append(m);
    });
    // the performer's own moments only: every shared keyframe, the events it is in
    for (const mo of moments(scene)) {
      const f = mo.frames[t.name];
      if (f === undefined) continue;
      const k = mo.index;
      const what = mo.key != null ? `keyframe ${mo.key}` : `event ${k} (${mo.label}: ${Object.keys(mo.frames).join(', ')})`;
      const m = el('span', { className: `kmark${mo.key == null ? ' ev' : ''}${selKey === k ? ' sel' : ''}`, textContent: String(k), title: `${what}: frame ${f}${mo.key !== 1 ? ' (drag to move, click to select)' : ''}` });
      m.dataset.key = String(k);
      m.style.left = pct(f, t.n_frames);
      m.addEventListener('pointerdown', (e) => startMarkDrag(e, t, k, m));
      L.marks.append(m);
    }
  }
}
function startMarkDrag(e, t, k, m) {
  e.preventDefault();
  const L = lanes[t.name];
  const rect = L.marks.getBoundingClientRect();
  const mo = momentAt(scene, k);
  const f0 = mo.frames[t.name];
  let f = f0; let moved = false;
  const move = (ev) => {
    if (mo.key === 1) return;
    const x = Math.max(0, Math.min(1, (ev.clientX - rect.left) / Math.max(1, rect.width)));
    f = Math.round(x * (t.n_frames - 1));
    if (f !== f0) moved = true;
    m.style.left = pct(f, t.n_frames);
    setFrame(t.name, f, true);
  };
  const upH = () => {
    window.removeEventListener('pointermove', move); window.removeEventListener('pointerup', upH);
    if (moved && f !== f0) moveMoment(t.name, k, f);
    else selectKey(k);
  };
  window.addEventListener('pointermove', move); window.addEventListener('pointerup', upH);
}

// ---------------------------------------------------------------- panel
function selectKey(k) {
  selKey = k; picking = null;
  const m = momentAt(scene, k);
  if (m) for (const [n, f] of Object.entries(m.frames)) setFrame(n, f, true);
  refresh();
}
function relText(x) {
  const r = x.ref; const [a, b] = x.pair;
  if (r.offset) { const v = toView(r.offset); return `${a}→${b}: ${fmt(v[0])}, ${fmt(v[1])}`; }
  if (r.distance != null) return `${a}↔${b}: ${fmt(r.distance)} m apart`;
  const [ja, jb] = contactJoints(r, x.pair);
  return `${a}.${ja} meets ${b}.${jb}${r.gap ? ` (${fmt(100 * r.gap, 0)} cm)` : ''}`;
}
function refreshKeys() {
  const head = $('keytable').querySelector('thead');
  head.textContent = '';
  const hr = el('tr', {}, el('th', { textContent: shared(scene) ? 'key' : 'event' }));
  for (const n of names) hr.append(el('th', { textContent: `${n} frame` }));
  hr.append(el('th', { textContent: `relation (${groundNames().join(', ')} m)` }), el('th'));
  head.append(hr);
  const body = $('keytable').querySelector('tbody');
  body.textContent = '';
  for (const mo of moments(scene)) {
    const k = mo.index;
    const first = mo.key === 1;
    const tr = el('tr', { className: selKey === k ? 'sel' : '' });
    tr.dataset.key = String(k);
    tr.append(el('td', { textContent: String(k), title: mo.label }));
    names.forEach((n) => {
      if (mo.frames[n] === undefined) { tr.append(el('td', { textContent: '–', className: 'absent' })); return; }
      const inp = el('input', { type: 'number', value: String(mo.frames[n]), min: '0', step: '1', disabled: first, className: 'kf-input' });
      inp.style.width = '58px';
      inp.dataset.performer = n;
      inp.addEventListener('change', () => moveMoment(n, k, Number(inp.value)));
      inp.addEventListener('click', (e) => e.stopPropagation());
      tr.append(el('td', {}, inp));
    });
    const rel = mo.rels.map(relText);
    tr.append(el('td', { textContent: first ? '–' : (rel.join('; ') || (mo.key != null ? 'missing' : 'in time only')), title: groundNames().join(', ') }));
    const del = el('button', { type: 'button', textContent: '✕', title: mo.key != null ? `delete keyframe ${mo.key} of every performer` : `delete event ${k}`, disabled: first, className: 'del-key' });
    del.addEventListener('click', (e) => { e.stopPropagation(); deleteMoment(k); });
    tr.append(el('td', {}, del));
    tr.addEventListener('click', () => selectKey(k));
    body.append(tr);
  }
  $('add-key').textContent = shared(scene) ? '+ keyframe at current frames' : '+ event at current frames';
  $('moments-title').textContent = shared(scene) ? (scene.events && scene.events.length ? 'Keyframes and events' : 'Keyframes') : 'Events';
}
function refreshRelation() {
  const box = $('relation');
  const m = momentAt(scene, selKey);
  box.hidden = !m || m.key === 1;
  if (box.hidden) return;
  $('rel-k').textContent = m.key != null ? `keyframe ${m.key}` : `event ${m.index} (${m.label})`;
  const rows = $('rel-rows'); rows.textContent = '';
  const g = groundNames();
  for (const x of m.rels) {
    const r = x.ref; const [a, b] = x.pair;
    const kind = kindOf(r);
    const row = el('div', { className: `row rel-row kind-${kind}` });
    const sel = el('select', { className: 'rel-kind', title: 'what holds at this moment' });
    for (const k of KINDS) sel.append(el('option', { value: k, textContent: k, selected: k === kind }));
    sel.addEventListener('change', () => changeKind(m, x, sel.value));
    row.append(sel);
    if (kind === 'offset') {
      const o = r.offset;
      const gi = up === 'z' ? [0, 1] : [0, 2];
      row.append(el('span', { textContent: `${b} − ${a}:` }));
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
    } else if (kind === 'distance') {
      const inp = el('input', { type: 'number', step: '0.05', min: '0', value: String(r.distance), className: 'rel-distance' });
      inp.addEventListener('change', () => { const v = Number(inp.value); if (Number.isFinite(v) && v >= 0) setRelation(r, { distance: v }); });
      row.append(el('span', { textContent: `${a} ↔ ${b}` }), inp, el('span', { className: 'hint', textContent: 'm apart' }));
    } else {
      const [ja, jb] = contactJoints(r, x.pair);
      const gap = el('input', { type: 'number', step: '0.01', min: '0', value: String(r.gap || 0), className: 'rel-gap', title: 'the joints this far apart along the line between the roots (m)' });
      gap.addEventListener('change', () => { const v = Number(gap.value); if (Number.isFinite(v) && v >= 0) setRelation(r, { contact: r.contact, ...(v ? { gap: v } : {}) }); });
      row.append(el('span', { className: 'rel-joints', textContent: `${a}.${ja} ↔ ${b}.${jb}` }), el('label', { textContent: 'gap ' }, gap));
    }
    const pick = el('button', { type: 'button', className: 'pick', textContent: picking && picking.rel === r ? `pick ${picking.joints.length ? b : a}'s joint…` : 'pick joints',
      title: `make this a contact: click a joint of ${a}, then one of ${b}, in the view` });
    pick.addEventListener('click', () => startPicking(m, x));
    row.append(pick);
    rows.append(row);
  }
  if (!m.rels.length) rows.append(el('div', { className: 'hint', textContent: m.key != null ? 'no relation at this keyframe' : 'a moment in time only (no relation)' }));
}
// a relation changes kind: an offset or a distance as the performers stand now (arranged),
// a contact by picking its joints
function changeKind(m, x, kind) {
  if (kind === 'contact') { startPicking(m, x); return; }
  const o = relOffsetView(m, x);
  if (kind === 'offset') setRelation(x.ref, { offset: fromView(o, [0, 0, 0]) });
  else setRelation(x.ref, { distance: Math.round(Math.hypot(o[0], o[1]) * 1e4) / 1e4 });
}
function startPicking(m, x) {
  picking = { rel: x.ref, pair: x.pair, moment: m.index, joints: [] };
  if (!arranged()) selectKey(m.index);
  hook.picking = () => (picking ? { pair: picking.pair, joints: picking.joints.slice() } : null);
  $('accept-note').textContent = `contact: click a joint of ${x.pair[0]} in the view (its joints are marked), then one of ${x.pair[1]}`;
  $('accept-note').hidden = false;
  refreshRelation(); drawAuthor();
}
// the joint of `name` nearest the pointer on screen (within 40 px), from its pose as shown
function jointUnder(ev, name) {
  const t = takes[names.indexOf(name)];
  const pose = poseOf[name] && poseOf[name].get(frames[name]);
  const { t: tr } = translations();
  const r = renderer.domElement.getBoundingClientRect();
  const cand = [];
  if (pose && t.joint_names && t.joint_names.length) {
    t.joint_names.forEach((jn, j) => { if (!jn.startsWith('EndSite')) cand.push([jn, pose[3 * j] + tr[name][0], pose[3 * j + 1], pose[3 * j + 2] + tr[name][1]]); });
  } else {
    const s = shownRoot(name, tr); cand.push(['root', s[0], floorY + 0.9, s[2]]);
  }
  let best = null; let bd = 40;
  for (const [jn, x, y, z] of cand) {
    const v = new THREE.Vector3(x, y, z).project(camera);
    const px = r.left + ((v.x + 1) / 2) * r.width; const py = r.top + ((1 - v.y) / 2) * r.height;
    const d = Math.hypot(px - ev.clientX, py - ev.clientY);
    if (d < bd) { bd = d; best = jn; }
  }
  return best;
}
const pickGroup = new THREE.Group();
function drawPickMarks() {
  pickGroup.clear();
  if (!picking || !takes) return;
  const name = picking.pair[picking.joints.length ? 1 : 0];
  const t = takes[names.indexOf(name)];
  const pose = poseOf[name] && poseOf[name].get(frames[name]);
  const { t: tr } = translations();
  const mat = new THREE.MeshBasicMaterial({ color: 0xe8590c, depthTest: false });
  const geo = new THREE.SphereGeometry(0.03, 10, 8);
  const add = (x, y, z) => { const b = new THREE.Mesh(geo, mat); b.position.set(x, y, z); b.renderOrder = 10; pickGroup.add(b); };
  if (pose && t.joint_names && t.joint_names.length) {
    t.joint_names.forEach((jn, j) => { if (!jn.startsWith('EndSite')) add(pose[3 * j] + tr[name][0], pose[3 * j + 1], pose[3 * j + 2] + tr[name][1]); });
  } else { const s = shownRoot(name, tr); add(s[0], floorY + 0.9, s[2]); }
}
function pickAt(ev) {
  const name = picking.pair[picking.joints.length ? 1 : 0];
  const j = jointUnder(ev, name);
  if (!j) return false;
  picking.joints.push(j);
  if (picking.joints.length < 2) { $('accept-note').textContent = `contact: ${name}.${j}; now click a joint of ${picking.pair[1]}`; drawAuthor(); refreshRelation(); return true; }
  const { rel, pair, joints } = picking;
  picking = null;
  const m = moments(scene).find((x) => x.rels.some((y) => y.ref === rel));
  const contact = m && m.key != null ? [joints[0], joints[1]] : { [pair[0]]: joints[0], [pair[1]]: joints[1] };
  $('accept-note').textContent = `contact: ${pair[0]}.${joints[0]} meets ${pair[1]}.${joints[1]}`;
  setRelation(rel, { contact, ...(rel.gap ? { gap: rel.gap } : {}) });
  return true;
}
function refreshSuggestions(note) {
  const box = $('suggestions'); box.textContent = '';
  if (!suggestions.length) { box.textContent = note || 'none found: pick keyframes by hand'; return; }
  suggestions.forEach((sg, j) => {
    const fr = names.map((n) => `${n} ${sg.frames[n]}`).join(', ');
    const taken = moments(scene).some((m) => names.every((n) => m.frames[n] === sg.frames[n]));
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
  if (takes) showLanes();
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
// the relation a drag of performer `name` changes: an offset or a distance (a contact is
// its joints: picked, not dragged)
function relationFor(name, from) {
  const m = momentAt(scene, selKey);
  const rels = (m ? m.rels : []).filter((x) => x.pair.includes(name) && kindOf(x.ref) !== 'contact');
  const x = rels.find((y) => y.pair.includes(stays)) || rels.find((y) => y.ref === from[name]) || rels[0];
  return x || null;
}
function onPointerDown(ev) {
  if (show !== 'author' || ev.button !== 0) return;
  if (picking) { if (pickAt(ev)) { ev.preventDefault(); ev.stopImmediatePropagation(); } return; }
  if (!arranged()) return;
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
  const x = relationFor(best, from);
  drag = { name: best, grab: [hit.x - s[0], hit.z - s[2]], rel: x.ref, pair: x.pair, work: clone(scene), moved: false };
  renderer.domElement.setPointerCapture(ev.pointerId);
}
function onPointerMove(ev) {
  if (!drag) return;
  const hit = floorHit(ev); if (!hit) return;
  const pos = [hit.x - drag.grab[0], hit.z - drag.grab[1]];
  const [a, b] = drag.pair;
  const other = a === drag.name ? b : a;
  const { t } = translations();
  const po = shownRoot(other, t);
  const v = a === drag.name ? [po[0] - pos[0], po[2] - pos[1]] : [pos[0] - po[0], pos[1] - po[2]];
  const rel = drag.rel;
  if (rel.distance != null) rel.distance = Math.round(Math.hypot(v[0], v[1]) * 1e4) / 1e4;
  else rel.offset = fromView(v, rel.offset);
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
  $('frame-contact').onclick = () => frameContact();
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
        composed.pos = heardPos(dt);
        if (composed.pos > composed.n - 1) { composed.pos = 0; hearComposed(); }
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
    moments: () => moments(scene).map((m) => ({ index: m.index, key: m.key ?? null, event: m.event ?? null, label: m.label, frames: m.frames, rels: m.rels.map((x) => ({ pair: x.pair, kind: kindOf(x.ref) })) })),
    startPicking: (k, j = 0) => { const m = momentAt(scene, k); startPicking(m, m.rels[j]); },
    // client pixel position of a joint of a performer as shown (authoring view)
    screenOfJoint: (name, joint) => {
      const t = takes[names.indexOf(name)]; const j = t.joint_names.indexOf(joint);
      const pose = poseOf[name].get(frames[name]); const { t: tr } = translations();
      const v = new THREE.Vector3(pose[3 * j] + tr[name][0], pose[3 * j + 1], pose[3 * j + 2] + tr[name][1]).project(camera);
      const r = renderer.domElement.getBoundingClientRect();
      return { x: r.left + ((v.x + 1) / 2) * r.width, y: r.top + ((1 - v.y) / 2) * r.height };
    },
    frameContact,
    composedContacts: () => (composed ? composed.contacts.marks.filter((c) => c.group.visible).map((c) => ({ event: c.event.index, joints: c.contact.joints })) : null),
    suggestions: () => clone(suggestions),
    composedFrame: () => (composed ? composed.frame : null),
    overlaps: () => (composed && composed.view.overlaps ? clone(composed.view.overlaps) : null),
    setOutFrame,
    sound: () => (heard ? { ...heard.state(), lane_playing: !!playing.out, frame: composed ? composed.frame : null } : null),
    playComposed: (on = true) => { if (!!playing.out !== on) $('lane-out').querySelector('button').click(); },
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
