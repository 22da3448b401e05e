// kinesync viewer: the composed scene before and after the edit (three.js, vendored).
// Data comes from <script id="kinesync-data"> (exported file) or GET ./api/scene (server).
// Positions are metres, Y-up (converted in Python). Test hook: window.kinesync.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const hook = {
  ready: false, frame: 0, errors: [], warnings: [],
  // ms since navigation start at each step of opening (bench/viewer_export.py reads them)
  timings: { script: performance.now() },
  setFrame: () => {}, toggleBefore: () => {}, state: () => null,
};
window.kinesync = hook;

// ---------------------------------------------------------------- banner
const shown = new Set();
export function banner(msg, warn = false) {
  if (shown.has(msg)) return;
  shown.add(msg);
  (warn ? hook.warnings : hook.errors).push(msg);
  const b = $('banner');
  if (b.hidden) { b.hidden = false; b.classList.toggle('warn', warn); }
  else if (!warn) b.classList.remove('warn');
  b.textContent += (b.textContent ? '\n' : '') + (warn ? 'note: ' : 'error: ') + msg;
}
window.addEventListener('error', (e) => banner(`page error: ${e.message}`));
window.addEventListener('unhandledrejection', (e) => banner(`page error: ${e.reason && e.reason.message ? e.reason.message : e.reason}`));

export function bytesOf(b64) {
  const bin = atob(b64);
  const u = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
  return u.buffer;
}
export const f32 = (b64) => { const u = b64bytes(b64); return new Float32Array(u.buffer, u.byteOffset, u.byteLength / 4); };

async function loadData() {
  const el = document.getElementById('kinesync-data');
  if (el) return JSON.parse(el.textContent);
  const r = await fetch('./api/scene');
  if (!r.ok) {
    let msg = `could not load the scene (${r.status})`;
    try { msg = (await r.json()).error || msg; } catch (_) { /* keep */ }
    throw new Error(msg);
  }
  return r.json();
}

async function fetchBinary(url) {
  const r = await fetch(url);
  if (!r.ok) {
    let msg = `${url}: HTTP ${r.status}`;
    try { msg = (await r.json()).error || msg; } catch (_) { /* keep */ }
    throw new Error(msg);
  }
  return r.arrayBuffer();
}

// ---------------------------------------------------------------- poses
export class PoseSource {
  constructor(entry, name, mode, onLoad) {
    Object.assign(this, { name, mode, onLoad, n: entry.n, J: entry.joints, stride: entry.stride || 1 });
    this.data = entry.data ? f32(entry.data) : null;
    this.kept = this.data ? this.data.length / (this.J * 3) : 0;
    this.chunkFrames = entry.chunk_frames;
    this.cache = new Map();
    this.pending = new Map();
  }
  get(frame) {
    const f = Math.max(0, Math.min(this.n - 1, frame));
    const w = this.J * 3;
    if (this.data) {
      const k = Math.min(this.kept - 1, Math.round(f / this.stride));
      return this.data.subarray(k * w, (k + 1) * w);
    }
    const c = Math.floor(f / this.chunkFrames);
    const block = this.cache.get(c);
    if (block) { const o = (f - c * this.chunkFrames) * w; return block.subarray(o, o + w); }
    if (!this.pending.has(c)) {
      const pr = fetchBinary(`./api/pos/${encodeURIComponent(this.name)}/${this.mode}/${c}`)
        .then((buf) => {
          this.cache.set(c, new Float32Array(buf));
          if (this.cache.size > 24) this.cache.delete(this.cache.keys().next().value);
          this.onLoad();
        })
        .catch((e) => banner(e.message))
        .finally(() => this.pending.delete(c));
      this.pending.set(c, pr);
    }
    return null;
  }
  // Promise settled once the chunk holding `frame` is here (resolved at once when inline).
  wait(frame) {
    if (this.data) return Promise.resolve();
    const f = Math.max(0, Math.min(this.n - 1, frame));
    return this.pending.get(Math.floor(f / this.chunkFrames)) || Promise.resolve();
  }
}

// ---------------------------------------------------------------- meshes
// One KMF1 frame (see viewer/meshframe.py): quantised positions, colours, faces inline or a
// topology id. Faces that come inline with an id are kept in `topologies` (id -> index
// array) for later frames that name the id only.
const NO_TOPOLOGY = 0xffffffff;
export function meshHeader(buf) {
  const h = new Uint32Array(buf, 0, 6);
  if (h[0] !== 0x31464d4b) throw new Error('not a kinesync mesh frame (KMF1)');
  return { flags: h[1], nv: h[2], nt: h[3], topo: h[4], inline: !!(h[1] & 2) };
}
export function decodeMesh(buf, topologies) {
  const { flags, nv, nt, topo } = meshHeader(buf);
  const box = new Float32Array(buf, 24, 6);
  let off = 48;
  const q = new Uint16Array(buf, off, nv * 3); off += Math.ceil(nv * 6 / 4) * 4;
  const pos = new Float32Array(nv * 3);
  const s = [0, 1, 2].map((k) => (box[3 + k] - box[k]) / 65535);
  for (let i = 0; i < nv * 3; i += 3) {
    pos[i] = box[0] + q[i] * s[0]; pos[i + 1] = box[1] + q[i + 1] * s[1]; pos[i + 2] = box[2] + q[i + 2] * s[2];
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(pos, 3));
  if (flags & 1) {
    const col = new Uint8Array(buf, off, nv * 3); off += Math.ceil(nv * 3 / 4) * 4;
    g.setAttribute('color', new THREE.BufferAttribute(col, 3, true));
  }
  const Idx = flags & 4 ? Uint32Array : Uint16Array;
  let idx;
  if (flags & 2) {
    idx = new Idx(buf, off, nt * 3);
    if (topologies && topo !== NO_TOPOLOGY && !topologies.has(topo)) topologies.set(topo, idx.slice());
  } else {
    idx = topologies && topologies.get(topo);
    if (!idx) throw new Error(`mesh topology ${topo} is missing`);
    if (topologies.delete(topo)) topologies.set(topo, idx); // most recently used last
  }
  if (nt) {
    g.setIndex(new THREE.BufferAttribute(idx.length === nt * 3 ? idx : idx.subarray(0, nt * 3), 1));
    g.computeVertexNormals();
  }
  g.computeBoundingSphere();
  g.userData = { points: nt === 0, colours: !!(flags & 1), topology: topo === NO_TOPOLOGY ? null : topo, triangles: nt };
  return g;
}

// base64 -> bytes (native where the browser has it); deflated blobs inflate natively
function b64bytes(b64) {
  if (Uint8Array.fromBase64) return Uint8Array.fromBase64(b64);
  return new Uint8Array(bytesOf(b64));
}
async function inflate(bytes) {
  // written straight into the stream (a Blob's stream goes through the browser process)
  const ds = new DecompressionStream('deflate');
  const w = ds.writable.getWriter();
  w.write(bytes); w.close();
  return new Response(ds.readable).arrayBuffer();
}

// An export holds the frames drawn first in its scene data and the others in elements after
// the page's script (which runs while the browser still reads them): read once it has.
let parsed = null;
function documentParsed() {
  if (!parsed) {
    parsed = document.readyState !== 'loading' ? Promise.resolve()
      : new Promise((resolve) => document.addEventListener('DOMContentLoaded', resolve, { once: true }));
    parsed.then(() => { hook.timings.parsed = performance.now(); });
  }
  return parsed;
}

//: face lists a page keeps per performer (the live server is told which: `?have=`)
const MAX_TOPOLOGIES = 32;

export class MeshSource {
  // `session`: the live server's topology_session (its topology ids); none for the export
  // (whose face lists are in the data) and the studio (whose frames carry their faces)
  constructor(perf, exported, session = null) {
    this.p = perf; this.exported = exported; this.session = session;
    this.cache = new Map(); // key -> geometry
    this.pending = new Map();
    this.topologies = new Map(); // topology id -> index array
    this.topoPending = new Map();
    this.inlineKeys = {};
    if (perf.mesh.inline) {
      for (const mode of ['after', 'before']) {
        this.inlineKeys[mode] = perf.mesh.inline_keys ? perf.mesh.inline_keys[mode]
          : Object.keys(perf.mesh.inline[mode] || {}).map(Number).sort((a, b) => a - b);
      }
    }
  }
  // the export's face list `id` (deflated, delta-coded), inflated the first time a frame needs it
  exportTopology(id) {
    if (this.topologies.has(id)) return Promise.resolve();
    if (!this.topoPending.has(id)) {
      const b64 = (this.p.mesh.topologies || {})[String(id)];
      if (b64 == null) return Promise.reject(new Error(`mesh topology ${id} is missing from this export`));
      const bits = (this.p.mesh.topology_bits || {})[String(id)];
      this.topoPending.set(id, inflate(b64bytes(b64)).then((b) => {
        // a running sum (typed arrays wrap as the Python side did)
        const a = bits === 32 ? new Uint32Array(b) : new Uint16Array(b);
        for (let i = 1; i < a.length; i++) a[i] += a[i - 1];
        this.topologies.set(id, a); // the export's are few and small: all kept
      }).finally(() => this.topoPending.delete(id)));
    }
    return this.topoPending.get(id);
  }
  beforeKeys() {
    if (!this._beforeKeys) {
      const moved = Object.keys(this.p.mesh.before_from_after || {}).map(Number);
      this._beforeKeys = [...new Set([...this.inlineKeys.before, ...moved])].sort((a, b) => a - b);
    }
    return this._beforeKeys;
  }
  // The mode whose frames are fetched: a composition held in memory (the studio) and the
  // authoring view draw the untransformed source frames (the same bytes for every compose)
  // under a rigid map set on the GPU (placed()); else the mode's own frames.
  fetchMode(mode) {
    return mode === 'source' || (this.p.mesh.transform && (mode === 'after' || mode === 'before')) ? 'source' : mode;
  }
  // The rigid map (yaw about the up axis, then a shift; input axes, metres) that places
  // source frame s in mode, as a Matrix4 in the viewer's Y-up axes, or null (identity:
  // the frame comes placed). In view axes a turn about the up axis is a turn about Y by
  // the same angle, whichever axis is up (see meshframe.to_view_axes).
  placed(mode, s) {
    const tr = this.p.mesh.transform; const pl = this.p.mesh.place;
    let yaw; let sh; let up;
    if (mode === 'source' && pl) { yaw = pl.yaw_deg; sh = pl.shift_m; up = pl.up; }
    else if (tr && mode === 'before') { yaw = tr.before.yaw_deg; sh = tr.before.shift_m; up = tr.up; }
    else if (tr && mode === 'after') {
      if (!this._afterAt) this._afterAt = new Map(tr.frames.map((f, k) => [f, k]));
      const k = this._afterAt.get(s);
      if (k == null) return null;
      yaw = tr.yaw_deg[k]; sh = tr.shift_m[k]; up = tr.up;
    } else return null;
    const t = up === 'z' ? [sh[0], sh[2], -sh[1]] : [sh[0], sh[1], sh[2]];
    return new THREE.Matrix4().makeRotationY((yaw * Math.PI) / 180).setPosition(t[0], t[1], t[2]);
  }
  sourceFrame(mode, i) {
    if (mode === 'source') return Math.max(0, Math.min(this.p.mesh.n_sources - 1, Math.round(i)));
    const list = mode === 'after' ? this.p.mesh.after.slice(0, this.p.mesh.after_n || this.p.mesh.after.length) : this.p.mesh.before;
    if (!list.length) return null;
    let s = list[Math.max(0, Math.min(list.length - 1, i))];
    if (s == null) { for (let k = Math.min(i, list.length - 1); k >= 0; k--) if (list[k] != null) { s = list[k]; break; } }
    if (s == null) return null;
    if (this.p.mesh.inline) {
      const keys = mode === 'before' ? this.beforeKeys() : this.inlineKeys[mode];
      if (!keys.length) return null;
      let best = keys[0];
      for (const k of keys) if (Math.abs(k - s) < Math.abs(best - s)) best = k;
      s = best;
    }
    return s;
  }
  // The unedited scene's frame s in an export: the edited frame s moved by a rigid map
  // (3x4, row-major) when the export holds it that way, else null.
  movedFrom(mode, s) {
    const m = mode === 'before' && this.p.mesh.before_from_after ? this.p.mesh.before_from_after[String(s)] : null;
    if (!m) return null;
    return new THREE.Matrix4().set(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11], 0, 0, 0, 1);
  }
  // a decoded frame (timed for the bench: fetch / inflate, then decode)
  decode(buf, t0) {
    const t1 = performance.now();
    const g = decodeMesh(buf, this.topologies);
    const tm = hook.timings;
    tm.fetch_ms = (tm.fetch_ms || 0) + (t1 - t0); tm.decode_ms = (tm.decode_ms || 0) + (performance.now() - t1);
    return g;
  }
  // the live server's frame: its faces are left out when its topology id is one this page
  // says it holds (checked and decoded in one step, so no other frame drops it meanwhile)
  async live(mode, s, have = true) {
    const t0 = performance.now();
    // holding no face list yet (the first frames, after and before at once): wait for the
    // first answer, whose faces the others most likely share
    if (this.session && !this.topologies.size) {
      if (this.first) await this.first.catch(() => {});
      else {
        this.first = fetchBinary(this.url(mode, s, false)).then((b) => this.liveDecode(mode, s, b, t0));
        return this.first;
      }
    }
    return this.liveDecode(mode, s, await fetchBinary(this.url(mode, s, have)), t0);
  }
  url(mode, s, have) {
    let url = `./api/mesh/${encodeURIComponent(this.p.name)}/${mode}/${s}`;
    if (this.session) url += `?session=${encodeURIComponent(this.session)}&have=${have ? [...this.topologies.keys()].join(',') : ''}`;
    return url;
  }
  async liveDecode(mode, s, buf, t0) {
    const h = meshHeader(buf);
    if (!h.inline && !this.topologies.has(h.topo)) return this.liveDecode(mode, s, await fetchBinary(this.url(mode, s, false)), t0);
    const g = this.decode(buf, t0);
    while (this.topologies.size > MAX_TOPOLOGIES) this.topologies.delete(this.topologies.keys().next().value);
    return g;
  }
  // the export's frame s of mode (a KMF1 mesh frame or a KSP1 splat frame), inflated
  async inlineFrame(mode, s) {
    let b64 = (this.p.mesh.inline[mode] || {})[String(s)];
    if (b64 == null && this.p.mesh.export_id != null) { // one of the frames after the page's script
      await documentParsed();
      const el = document.getElementById(`kmf-${this.p.mesh.export_id}-${mode}-${s}`);
      if (el) b64 = el.textContent;
    }
    if (!b64) throw new Error(`${this.p.mesh.splat ? 'splat' : 'mesh'} frame ${s} (${mode}) of '${this.p.name}' is not in this export`);
    return inflate(b64bytes(b64));
  }
  // the export's frame: inflated, then its face list (inflated the first time it is needed)
  async inlined(mode, s) {
    const t0 = performance.now();
    const buf = await this.inlineFrame(mode, s);
    const h = meshHeader(buf);
    if (!h.inline && h.topo !== NO_TOPOLOGY) await this.exportTopology(h.topo);
    return this.decode(buf, t0);
  }
  // Promise of a geometry (cached, at most 48 per performer).
  get(mode, s) {
    if (this.movedFrom(mode, s)) mode = 'after';
    mode = this.fetchMode(mode);
    const key = `${mode}:${s}`;
    if (this.cache.has(key)) return Promise.resolve(this.cache.get(key));
    if (this.pending.has(key)) return this.pending.get(key);
    const pr = (this.p.mesh.inline ? this.inlined(mode, s) : this.live(mode, s)).then((g) => {
      this.cache.set(key, g);
      if (this.cache.size > 48) {
        const [k0, g0] = this.cache.entries().next().value;
        this.cache.delete(k0); g0.dispose();
      }
      return g;
    }).finally(() => this.pending.delete(key));
    this.pending.set(key, pr);
    return pr;
  }
}

// ---------------------------------------------------------------- 3D Gaussian splats
// A splat performer (perf.mesh.splat): its frames drawn by Spark (vendor/spark, imported on
// first use through the page's import map: the live pages' file, the export's data: URL)
// from KSP1 frames: a JSON header (the frame's matrix into the scene, its opacity-weighted
// root) and the PLY file as stored (viewer/frames.py splat_frame), fetched from
// GET ./api/splat/<name>/<mode>/<frame> or, in an export, inlined (deflated, as its mesh
// frames). The studio's source frames are placed by MeshSource.placed() on top of that
// matrix, as its mesh frames are; an export's before frame held as the edited frame moved
// (MeshSource.movedFrom) is that frame under the move.
let sparkModule = null;
function spark() {
  if (!sparkModule) sparkModule = import('@sparkjsdev/spark');
  return sparkModule;
}
export function decodeSplatFrame(buf) {
  const u8 = new Uint8Array(buf);
  if (u8.length < 8 || String.fromCharCode(u8[0], u8[1], u8[2], u8[3]) !== 'KSP1') throw new Error('not a kinesync splat frame (KSP1)');
  const n = new DataView(buf).getUint32(4, true);
  const head = JSON.parse(new TextDecoder().decode(u8.subarray(8, 8 + n)));
  return { head, ply: u8.slice(8 + n) };
}
export class SplatView {
  constructor(group, perf, meshes, requestRender) {
    Object.assign(this, { group, perf, meshes, requestRender });
    this.cache = new Map(); // key -> { mesh (a Spark SplatMesh), base (Matrix4), root }
    this.pending = new Map();
    this.shown = null; this.want = null; this.ghost = false;
  }
  load(mode, s) {
    const fm = this.meshes.fetchMode(mode);
    const key = `${fm}:${s}`;
    if (this.cache.has(key)) return Promise.resolve(this.cache.get(key));
    if (!this.pending.has(key)) {
      const bytes = this.meshes.p.mesh.inline ? this.meshes.inlineFrame(fm, s)
        : fetchBinary(`./api/splat/${encodeURIComponent(this.perf.name)}/${fm}/${s}`);
      this.pending.set(key, Promise.all([spark(), bytes]).then(async ([mod, buf]) => {
        const { head, ply } = decodeSplatFrame(buf);
        const mesh = new mod.SplatMesh({ fileBytes: ply });
        await mesh.initialized;
        mesh.visible = false; mesh.matrixAutoUpdate = false; mesh.frustumCulled = false;
        mesh.name = `${this.perf.name}-splats-${key}`;
        const item = { mesh, base: new THREE.Matrix4().fromArray(head.matrix), root: head.root, n: mesh.packedSplats ? mesh.packedSplats.numSplats : 0 };
        this.group.add(mesh);
        this.cache.set(key, item);
        if (this.cache.size > 24) {
          const [k0, o] = this.cache.entries().next().value;
          if (o !== this.shown) { this.cache.delete(k0); this.group.remove(o.mesh); if (o.mesh.dispose) o.mesh.dispose(); }
        }
        return item;
      }).finally(() => this.pending.delete(key)));
    }
    return this.pending.get(key);
  }
  hide() { if (this.shown) this.shown.mesh.visible = false; this.shown = null; }
  // Spark sorts the splats in a worker after a render and shows that order on a later
  // render: draw again while it settles, for 5 s (20 000 splats a frame in a software
  // WebGL took more than a second; nothing here says when a sort is done)
  settle() {
    clearTimeout(this.settling);
    const t0 = performance.now();
    const tick = () => {
      this.requestRender();
      const age = performance.now() - t0;
      if (age < 5000) this.settling = setTimeout(tick, age < 1000 ? 100 : 500);
    };
    this.settling = setTimeout(tick, 30);
  }
  setGhost(ghost) { this.ghost = ghost; if (this.shown) this.shown.mesh.opacity = ghost ? 0.28 : 1; }
  // Rig.apply for a splat performer: show the source frame of output frame `frame`
  apply(rig, frame, floorY) {
    const sf = this.meshes.sourceFrame(rig.mode, frame);
    this.want = frame;
    if (rig.meshObj) { rig.meshObj.visible = false; rig.pointObj.visible = false; }
    if (sf == null) { this.hide(); return Promise.resolve(); }
    const moved = this.meshes.movedFrom(rig.mode, sf);
    return this.load(moved ? 'after' : rig.mode, sf).then((item) => {
      if (this.want !== frame) return;
      if (this.shown && this.shown !== item) this.shown.mesh.visible = false;
      const mv = moved || this.meshes.placed(rig.mode, sf);
      item.mesh.matrix.copy(mv ? mv.clone().multiply(item.base) : item.base);
      item.mesh.matrixWorldNeedsUpdate = true;
      item.mesh.opacity = this.ghost ? 0.28 : 1;
      item.mesh.visible = true; this.shown = item;
      const r = new THREE.Vector3(...item.root); if (mv) r.applyMatrix4(mv);
      hook.splats = hook.splats || {};
      // test hook: the source frame shown, its splats and its root (in the rig's group)
      hook.splats[`${this.perf.name}-${rig.mode}`] = { frame: sf, splats: item.n, root: [r.x, r.y, r.z] };
      this.settle();
      if (!rig.poses) { rig.root = [r.x, r.y, r.z]; rig.place(floorY); }
      this.requestRender();
    }).catch((e) => { banner(e.message); this.hide(); this.requestRender(); });
  }
}

// ---------------------------------------------------------------- rigs
const UP = new THREE.Vector3(0, 1, 0);
const tmp = { a: new THREE.Vector3(), b: new THREE.Vector3(), d: new THREE.Vector3(), m: new THREE.Matrix4(), q: new THREE.Quaternion(), s: new THREE.Vector3() };

export class Rig {
  // One performer in one mode (after / before): skeleton and/or mesh.
  // `last`: the last output frame this mode was computed for; past it the rig shows nothing
  constructor(scene, perf, mode, poses, meshes, requestRender, last = Infinity) {
    Object.assign(this, { perf, mode, poses, meshes, requestRender, last });
    const color = new THREE.Color(perf.color);
    this.group = new THREE.Group();
    this.group.name = `${perf.name}-${mode}`;
    scene.add(this.group);
    this.mats = [];
    const mk = (m) => { m.userData.baseOpacity = 1; this.mats.push(m); return m; };
    if (poses) {
      const sk = perf.skeleton;
      this.bones = sk.bones;
      const boneGeom = new THREE.CylinderGeometry(0.022, 0.022, 1, 8);
      const jointGeom = new THREE.SphereGeometry(0.034, 10, 8);
      this.boneMesh = new THREE.InstancedMesh(boneGeom, mk(new THREE.MeshBasicMaterial({ color })), Math.max(1, sk.bones.length));
      this.jointMesh = new THREE.InstancedMesh(jointGeom, mk(new THREE.MeshBasicMaterial({ color })), Math.max(1, poses.J));
      for (const m of [this.boneMesh, this.jointMesh]) { m.frustumCulled = false; this.group.add(m); }
    }
    if (meshes) {
      const hasCol = true;
      this.meshMat = mk(new THREE.MeshLambertMaterial({ color: 0xffffff, vertexColors: hasCol, side: THREE.DoubleSide }));
      this.pointMat = mk(new THREE.PointsMaterial({ size: 0.012, vertexColors: true }));
      this.meshObj = new THREE.Mesh(new THREE.BufferGeometry(), this.meshMat);
      this.pointObj = new THREE.Points(new THREE.BufferGeometry(), this.pointMat);
      this.meshObj.frustumCulled = false; this.pointObj.frustumCulled = false;
      this.group.add(this.meshObj, this.pointObj);
      this.shownKey = null;
    }
    this.splats = meshes && perf.mesh && perf.mesh.splat ? new SplatView(this.group, perf, meshes, requestRender) : null;
    this.ring = new THREE.Mesh(new THREE.RingGeometry(0.16, 0.21, 32), mk(new THREE.MeshBasicMaterial({ color, side: THREE.DoubleSide })));
    this.ring.rotation.x = -Math.PI / 2;
    this.group.add(this.ring);
    this.root = null;
  }
  setRole(role) {
    this.group.visible = role !== 'hidden';
    const ghost = role === 'ghost';
    for (const m of this.mats) {
      m.transparent = ghost; m.opacity = ghost ? 0.28 : 1; m.depthWrite = !ghost; m.needsUpdate = true;
    }
    this.group.renderOrder = ghost ? 10 : 0;
    this.group.traverse((o) => { o.renderOrder = ghost ? 10 : 0; });
    if (this.splats) this.splats.setGhost(ghost);
  }
  apply(frame, floorY) {
    if (frame > this.last) { // past the end of this view's timeline: nothing was computed there
      if (this.boneMesh) this.boneMesh.visible = this.jointMesh.visible = false;
      if (this.meshObj) { this.meshObj.visible = false; this.pointObj.visible = false; this.wantFrame = frame; }
      if (this.splats) { this.splats.want = frame; this.splats.hide(); }
      this.root = null;
      this.place(floorY);
      return Promise.resolve();
    }
    const waits = [];
    if (this.poses) {
      const p = this.poses.get(frame);
      if (p) {
        const { a, b, d, m, q, s } = tmp;
        this.bones.forEach(([i, j], k) => {
          a.set(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
          b.set(p[3 * j], p[3 * j + 1], p[3 * j + 2]);
          d.subVectors(b, a);
          const len = d.length();
          q.setFromUnitVectors(UP, len > 1e-9 ? d.divideScalar(len) : UP);
          s.set(1, Math.max(len, 1e-6), 1);
          m.compose(a.add(b).multiplyScalar(0.5), q, s);
          this.boneMesh.setMatrixAt(k, m);
        });
        for (let j = 0; j < this.poses.J; j++) {
          m.makeTranslation(p[3 * j], p[3 * j + 1], p[3 * j + 2]);
          this.jointMesh.setMatrixAt(j, m);
        }
        this.boneMesh.instanceMatrix.needsUpdate = true;
        this.jointMesh.instanceMatrix.needsUpdate = true;
        this.root = [p[0], p[1], p[2]];
        this.hasPose = true;
      } else {
        waits.push(this.poses.wait(frame));
      }
      this.boneMesh.visible = this.jointMesh.visible = !!this.hasPose;
    }
    if (this.splats) waits.push(this.splats.apply(this, frame, floorY));
    else if (this.meshes) {
      const sf = this.meshes.sourceFrame(this.mode, frame);
      if (sf == null) { this.meshObj.visible = false; this.pointObj.visible = false; }
      else {
        const key = `${this.meshes.fetchMode(this.mode)}:${sf}`;
        const want = frame;
        waits.push(this.meshes.get(this.mode, sf).then((g) => {
          if (this.wantFrame !== want) return;
          this.shownKey = key;
          const pts = g.userData.points;
          const obj = pts ? this.pointObj : this.meshObj;
          obj.geometry = g;
          const mv = this.meshes.movedFrom(this.mode, sf) || this.meshes.placed(this.mode, sf);
          for (const o of [this.meshObj, this.pointObj]) {
            o.matrixAutoUpdate = false;
            if (mv) o.matrix.copy(mv); else o.matrix.identity();
            o.matrixWorldNeedsUpdate = true;
          }
          this.meshObj.visible = !pts; this.pointObj.visible = pts;
          const mat = pts ? this.pointMat : this.meshMat;
          const vc = g.userData.colours;
          if (mat.vertexColors !== vc) { mat.vertexColors = vc; mat.color.set(vc ? 0xffffff : this.perf.color); mat.needsUpdate = true; }
          if (!this.poses) { const c = g.boundingSphere.center.clone(); if (mv) c.applyMatrix4(mv); this.root = [c.x, c.y, c.z]; }
          this.place(floorY);
          this.requestRender();
        }).catch((e) => { banner(e.message); this.meshObj.visible = false; this.pointObj.visible = false; this.requestRender(); }));
      }
      this.wantFrame = frame;
    }
    this.place(floorY);
    return Promise.all(waits);
  }
  place(floorY) {
    this.ring.visible = !!this.root;
    if (this.root) this.ring.position.set(this.root[0], floorY + 0.006, this.root[2]);
  }
}

// Root paths on the floor (after solid, before dashed) of the performers of the scene data;
// grows `box` by every root. Returns the group (added to `scene`).
export function addPaths(scene, performers, floorY, box) {
  const pathGroup = new THREE.Group(); scene.add(pathGroup);
  for (const p of performers) {
    for (const mode of ['after', 'before']) {
      if (!p.paths[mode]) continue;
      const a = f32(p.paths[mode]);
      if (a.length < 6) continue;
      const flat = new Float32Array(a.length);
      for (let i = 0; i < a.length; i += 3) {
        flat[i] = a[i]; flat[i + 1] = floorY + (mode === 'after' ? 0.004 : 0.003); flat[i + 2] = a[i + 2];
        box.expandByPoint(tmp.a.set(a[i], a[i + 1], a[i + 2]));
      }
      const g = new THREE.BufferGeometry(); g.setAttribute('position', new THREE.BufferAttribute(flat, 3));
      const mat = mode === 'after'
        ? new THREE.LineBasicMaterial({ color: p.color })
        : new THREE.LineDashedMaterial({ color: p.color, dashSize: 0.08, gapSize: 0.06, transparent: true, opacity: 0.75 });
      const line = new THREE.Line(g, mat);
      if (mode === 'before') line.computeLineDistances();
      line.name = `path-${p.name}-${mode}`;
      line.userData.performer = p.name;
      pathGroup.add(line);
    }
  }
  return pathGroup;
}

// Event root markers and the desired relations at events (arrows) of the scene data.
export function addRelations(scene, events, performers, floorY) {
  const arrowGroup = new THREE.Group(); scene.add(arrowGroup);
  const colorOf = Object.fromEntries(performers.map((p) => [p.name, p.color]));
  for (const k of events) {
    for (const [name, r] of Object.entries(k.roots)) {
      const dot = new THREE.Mesh(new THREE.CircleGeometry(0.05, 16), new THREE.MeshBasicMaterial({ color: colorOf[name] || '#444', side: THREE.DoubleSide }));
      dot.rotation.x = -Math.PI / 2; dot.position.set(r[0], floorY + 0.008, r[2]);
      arrowGroup.add(dot);
    }
    (k.relations || []).forEach((rel, j) => {
      const from = new THREE.Vector3(rel.from[0], floorY + 0.012, rel.from[2]);
      const to = new THREE.Vector3(rel.to[0], floorY + 0.012, rel.to[2]);
      const dir = to.clone().sub(from); const len = dir.length();
      if (len < 1e-6) return;
      const arrow = new THREE.ArrowHelper(dir.normalize(), from, len, 0x222222, Math.min(0.18, len * 0.3), Math.min(0.1, len * 0.2));
      arrow.name = j === 0 ? `relation-${k.index}` : `relation-${k.index}-${j + 1}`;
      arrowGroup.add(arrow);
    });
  }
  return arrowGroup;
}

// ---------------------------------------------------------------- sound
// The scene's sound (data.sound, kinesync.sound): one mix per view, the composition's
// ("after") and the takes' as captured ("before"), played in step with the scrubber. While
// it plays the page's clock is the sound's, so picture and sound never drift apart; a
// scrub, a step or a pause stops it, play starts it at the frame shown, B switches to the
// other view's mix at the same instant. Speeds other than 1x keep the pitch (the browser's
// preservesPitch). Past a mix's end (the unedited takes may run longer) the page is silent.
export class SoundPlayer {
  constructor(sound, onError = () => {}) {
    this.els = {}; this.mode = null; this.on = true; this.error = null; this.loaded = {};
    this.onError = onError;
    for (const m of ['after', 'before']) {
      const s = sound && sound[m];
      if (!s) continue;
      const a = new Audio();
      a.preload = 'auto'; a.preservesPitch = true;
      this.els[m] = a;
      this.loaded[m] = this.load(a, s).then(() => true, (e) => this.fail(`the sound of the ${m} view cannot be played: ${e.message || e}`));
    }
  }
  // a served mix is fetched whole (a blob: it seeks without range requests); an exported
  // one is its data: URL
  async load(a, s) {
    let src = s.data;
    if (!src) {
      const r = await fetch(s.url, { credentials: 'same-origin' });
      if (!r.ok) throw new Error(`${s.url}: HTTP ${r.status}`);
      src = URL.createObjectURL(await r.blob());
    }
    await new Promise((resolve, reject) => {
      a.addEventListener('loadedmetadata', resolve, { once: true });
      a.addEventListener('error', () => reject(new Error(a.error ? `media error ${a.error.code}` : 'media error')), { once: true });
      a.src = src;
    });
  }
  fail(msg) { this.error = msg; this.onError(msg); return false; }
  get available() { return Object.keys(this.els).length > 0; }
  // play the mode's mix from output time t (s) at the playback speed rate
  start(mode, t, rate = 1) {
    this.stop();
    const a = this.els[mode];
    if (!a || !this.on) return;
    this.mode = mode;
    a.playbackRate = rate;
    if (Number.isFinite(a.duration) && t >= a.duration) return; // past its end: silent
    a.currentTime = Math.max(0, t);
    const p = a.play();
    if (p) p.catch((e) => { if (this.mode === mode) this.error = `sound: ${e.message || e}`; });
  }
  stop() { for (const a of Object.values(this.els)) if (!a.paused) a.pause(); this.mode = null; }
  // the output time the sound is at while it plays, else null (the page's own clock runs)
  clock() {
    const a = this.mode ? this.els[this.mode] : null;
    if (!a || a.paused || a.ended || a.seeking || a.readyState < 2) return null;
    return a.currentTime;
  }
  close() { this.stop(); for (const a of Object.values(this.els)) { if (a.src.startsWith('blob:')) URL.revokeObjectURL(a.src); a.removeAttribute('src'); } }
  state() {
    const a = this.mode ? this.els[this.mode] : null;
    return { available: this.available, on: this.on, mode: this.mode, error: this.error,
      playing: !!a && !a.paused && !a.ended, time: a ? a.currentTime : null, rate: a ? a.playbackRate : null,
      durations: Object.fromEntries(Object.entries(this.els).map(([m, e]) => [m, Number.isFinite(e.duration) ? e.duration : null])) };
  }
}

// the panel's "sound" switch, after the other view options
export function soundSwitch(player, after) {
  const label = document.createElement('label');
  label.innerHTML = '<input type="checkbox" id="sound" checked> sound';
  label.title = 'play each performer\'s sound (and the music) in step with the scene';
  after.insertAdjacentElement('afterend', label);
  const box = label.querySelector('input');
  box.addEventListener('change', () => { player.on = box.checked; if (!box.checked) player.stop(); });
  return box;
}

// Contact marks: at each contact of an event, a ring at each of the two joints and a line
// between them, shown in a view around the event's moment (CONTACT_S on either side).
export const CONTACT_S = 0.4;
export function addContacts(scene, events) {
  const group = new THREE.Group(); group.name = 'contacts'; scene.add(group);
  const marks = [];
  for (const k of events) {
    (k.contacts || []).forEach((c, j) => {
      for (const mode of ['after', 'before']) {
        const pts = c.points && c.points[mode];
        if (!pts) continue;
        const g = new THREE.Group();
        g.name = `contact-${k.index}-${j + 1}-${mode}`;
        const mat = new THREE.MeshBasicMaterial({ color: 0xe8590c, depthTest: false, transparent: true, opacity: 0.9 });
        for (const q of pts) {
          const ball = new THREE.Mesh(new THREE.SphereGeometry(0.035, 16, 12), mat);
          ball.position.set(q[0], q[1], q[2]); ball.renderOrder = 10; g.add(ball);
        }
        const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts.map((q) => new THREE.Vector3(...q))),
          new THREE.LineBasicMaterial({ color: 0xe8590c, depthTest: false }));
        line.renderOrder = 10; g.add(line);
        g.visible = false; group.add(g);
        const mid = pts.reduce((a, q) => [a[0] + q[0] / pts.length, a[1] + q[1] / pts.length, a[2] + q[2] / pts.length], [0, 0, 0]);
        marks.push({ event: k, contact: c, mode, group: g, mid });
      }
    });
  }
  return { group, marks };
}

// ---------------------------------------------------------------- a crowd's legend
// Past CROWD performers the legend and the per-performer table fold into a list that
// opens on a click, with a filter by name (a part of it, or several separated by commas)
// and a box per performer that shows or hides it (its bodies and paths; `toggle(name, on)`).
// Returns { hidden }: the names left out. With fewer performers nothing changes.
export const CROWD = 10;
export function crowdLegend(performers, toggle) {
  const hidden = new Set();
  if (performers.length <= CROWD) return { hidden };
  const legend = $('legend'); const table = $('performers');
  const box = document.createElement('details');
  box.id = 'crowd';
  const sum = document.createElement('summary');
  const said = () => { sum.textContent = `${performers.length} performers (${performers.length - hidden.size} shown)`; };
  said();
  const bar = document.createElement('div');
  bar.className = 'crowd-bar';
  bar.innerHTML = '<input id="crowd-filter" type="search" placeholder="filter: name, or a,b,…"> '
    + '<button type="button" id="crowd-all">all</button> <button type="button" id="crowd-none">none</button>';
  box.append(sum, bar);
  legend.parentNode.insertBefore(box, legend);
  box.append(legend, table);
  const rows = [...legend.children];
  const trs = [...table.querySelector('tbody').children];
  rows.forEach((d, i) => {
    const name = performers[i].name;
    const cb = document.createElement('input');
    cb.type = 'checkbox'; cb.checked = true; cb.title = `show ${name}`; cb.dataset.performer = name;
    cb.addEventListener('change', () => {
      if (cb.checked) hidden.delete(name); else hidden.add(name);
      said(); toggle(name, cb.checked);
    });
    d.prepend(cb);
  });
  const matches = (name, q) => !q || q.split(',').map((x) => x.trim()).filter(Boolean)
    .some((x) => name.toLowerCase().includes(x.toLowerCase()));
  const filter = () => {
    const q = $('crowd-filter').value;
    rows.forEach((d, i) => { d.style.display = matches(performers[i].name, q) ? '' : 'none'; });
    trs.forEach((tr, i) => { tr.style.display = matches(performers[i].name, q) ? '' : 'none'; });
  };
  $('crowd-filter').addEventListener('input', filter);
  const all = (on) => {   // every performer the filter shows
    rows.forEach((d) => {
      const cb = d.querySelector('input');
      if (d.style.display === 'none' || cb.checked === on) return;
      cb.checked = on; cb.dispatchEvent(new Event('change'));
    });
  };
  $('crowd-all').onclick = () => all(true);
  $('crowd-none').onclick = () => all(false);
  return { hidden };
}

// ---------------------------------------------------------------- main
async function main() {
  let data;
  try { data = await loadData(); } catch (e) { $('loading').textContent = 'no scene'; banner(e.message); return; }
  hook.timings.data = performance.now();
  for (const w of data.warnings || []) banner(w, true);
  const fps = data.output_fps;
  const N = Math.max(1, data.n_frames);
  const NM = data.n_frames_mode || { after: N, before: N }; // frames each view holds
  const floorY = data.floor_y || 0;

  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    $('loading').textContent = 'WebGL unavailable';
    banner(`WebGL is not available in this browser (${e.message}); try another browser or enable hardware acceleration`);
    return;
  }
  const view = $('view');
  $('loading').remove();
  view.appendChild(renderer.domElement);
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xe9ecf1);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8f99, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.2); sun.position.set(3, 6, 4); scene.add(sun);
  const camera = new THREE.PerspectiveCamera(45, 1, 0.02, 500);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;

  let dirty = true;
  const requestRender = () => { dirty = true; };
  controls.addEventListener('change', requestRender);

  // root paths, bounds
  const box = new THREE.Box3();
  const pathGroup = addPaths(scene, data.performers, floorY, box);
  // every performer whole over the take (joints / mesh extents from the data, both modes)
  if (data.bounds) {
    box.expandByPoint(new THREE.Vector3(...data.bounds.min));
    box.expandByPoint(new THREE.Vector3(...data.bounds.max));
  }
  if (box.isEmpty()) box.set(new THREE.Vector3(-1, 0, -1), new THREE.Vector3(1, 2, 1));
  const bodyBox = box.clone();
  const center = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3());
  const extent = Math.max(2, size.x, size.z);
  const gridSize = 2 * Math.ceil(extent + 3);
  const grid = new THREE.GridHelper(gridSize, gridSize * 2, 0x7a808c, 0xc3c8d0);
  grid.position.set(Math.round(center.x), floorY, Math.round(center.z));
  scene.add(grid);

  // relations at events (arrows), event root markers and contact marks
  const events = data.events || [];
  const arrowGroup = addRelations(scene, events, data.performers, floorY);
  const contacts = addContacts(scene, events);
  let contactsOn = true;

  // performers
  const exported = !!data.exported;
  const rigs = [];
  for (const p of data.performers) {
    const meshes = p.mesh ? new MeshSource(p, exported, data.topology_session || null) : null;
    for (const mode of ['after', 'before']) {
      const poses = p.skeleton ? new PoseSource(p.skeleton[mode], p.name, mode, () => applyFrame(hook.frame)) : null;
      rigs.push(new Rig(scene, p, mode, poses, meshes, requestRender, NM[mode] - 1));
    }
  }

  // legend and readouts
  const tbody = $('performers').querySelector('tbody');
  for (const p of data.performers) {
    const d = document.createElement('div');
    d.innerHTML = `<span class="swatch"></span><b></b> <span class="kind"></span>`;
    d.querySelector('.swatch').style.background = p.color;
    d.querySelector('b').textContent = p.name;
    const video = p.mesh && p.mesh.splat ? '3D Gaussian splats' : '3D video';
    const kind = p.mesh ? (p.skeleton ? `${video} + skeleton` : video) : 'skeleton';
    d.querySelector('.kind').textContent = `(${kind}, ${p.source_fps} fps)`;
    $('legend').appendChild(d);
    const tr = document.createElement('tr');
    tr.innerHTML = '<th></th><td></td><td></td>';
    tr.children[0].textContent = p.name; tr.children[0].style.color = p.color;
    tr.children[1].id = `src-${p.name}`; tr.children[2].id = `speed-${p.name}`;
    tbody.appendChild(tr);
  }
  const crowd = crowdLegend(data.performers, (who, on) => {
    for (const r of rigs) if (r.perf.name === who && !on) r.group.visible = false;
    for (const line of pathGroup.children) if (line.userData.performer === who) line.visible = on;
    roles(); applyFrame(hook.frame);
  });
  hook.shown = () => data.performers.map((p) => p.name).filter((n) => !crowd.hidden.has(n));
  const scrub = $('scrub');
  scrub.max = String(N - 1);
  for (const k of events) {
    const m = document.createElement('span');
    m.className = 'marker'; m.textContent = k.index;
    const who = Object.entries(k.source_frames).map(([n, f]) => `${n} ${f}`).join(', ');
    m.title = `${k.title} at ${k.time_s.toFixed(2)} s (frame ${k.frame}; source frames ${who})`
      + ((k.contacts || []).length ? ' · contact: click, then C to frame it' : '');
    m.style.left = `${(100 * Math.min(k.frame, N - 1)) / Math.max(1, N - 1)}%`;
    m.dataset.frame = k.frame;
    m.addEventListener('click', () => { pause(); setFrame(k.frame); });
    $('markers').appendChild(m);
  }
  if (NM.after < N) { // the unedited takes run on past the edit: say where the edit ends
    const m = document.createElement('span');
    m.className = 'marker end'; m.textContent = 'end';
    m.title = `the edit ends at frame ${NM.after - 1} (${((NM.after - 1) / fps).toFixed(2)} s); the unedited takes run on to frame ${N - 1}`;
    m.style.left = `${(100 * (NM.after - 1)) / Math.max(1, N - 1)}%`;
    m.addEventListener('click', () => { pause(); setFrame(NM.after - 1); });
    $('markers').appendChild(m);
  }

  let mode = 'after';
  let ghost = $('ghost').checked;
  const roles = () => {
    for (const r of rigs) {
      r.setRole(r.mode === mode ? 'main' : (ghost ? 'ghost' : 'hidden'));
      if (crowd.hidden.has(r.perf.name)) r.group.visible = false;   // left out in the legend
    }
    $('mode-label').textContent = mode; $('mode-label').className = `mode ${mode}`;
    $('before').checked = mode === 'before';
    if (typeof drawOverlaps === 'function') drawOverlaps();
    requestRender();
  };

  // overlaps of bodies (report.json clearance): bands on the timeline of the shown view
  // (frames where two bodies overlap; darker: deeper than warn_depth), and an option to
  // highlight the bodies involved at the current frame
  const OV = data.overlaps || null;
  const ovWrap = document.createElement('div');
  ovWrap.id = 'overlaps';
  Object.assign(ovWrap.style, { position: 'absolute', left: '8px', right: '8px', bottom: '0', height: '5px', pointerEvents: 'none' });
  $('markers').parentElement.appendChild(ovWrap);
  const ovLabel = document.createElement('label');
  ovLabel.innerHTML = '<input type="checkbox" id="overlap-highlight"> highlight overlaps';
  ovLabel.title = 'tint the bodies of two performers red at the frames where they overlap';
  $('ghost').closest('label').insertAdjacentElement('afterend', ovLabel);
  function drawOverlaps() {
    ovWrap.replaceChildren();
    if (!OV || !OV[mode]) return;
    for (const pair of OV[mode]) {
      for (const [key, colour] of [['frames', 'rgba(214,39,40,0.35)'], ['deep', 'rgba(214,39,40,0.95)']]) {
        for (const [a, b] of pair[key] || []) {
          const band = document.createElement('span');
          band.className = `overlap-band ${key}`;
          band.dataset.first = a; band.dataset.last = b;
          band.title = `${pair.between.join(' and ')} overlap, frames ${a}-${b}`;
          Object.assign(band.style, { position: 'absolute', top: '0', height: '100%', background: colour,
            left: `${(100 * a) / Math.max(1, N - 1)}%`, width: `${Math.max(0.2, (100 * (b - a + 1)) / Math.max(1, N - 1))}%` });
          ovWrap.appendChild(band);
        }
      }
    }
  }
  function overlapping(i) {
    const out = new Set();
    if (!OV || !OV[mode]) return out;
    for (const pair of OV[mode]) {
      if ((pair.frames || []).some(([a, b]) => i >= a && i <= b)) for (const n of pair.between) out.add(n);
    }
    return out;
  }
  function highlightOverlap(i) {
    const on = $('overlap-highlight').checked;
    const who = on ? overlapping(i) : new Set();
    hook.highlighted = [...who];
    for (const r of rigs) {
      const hot = r.mode === mode && who.has(r.perf.name);
      for (const m of r.mats) {
        if (!m.color) continue;
        if (!m.userData.base) m.userData.base = m.color.clone();
        m.color.copy(hot ? new THREE.Color(0xd62728) : m.userData.base);
      }
    }
  }
  $('overlap-highlight').addEventListener('change', () => { applyFrame(hook.frame); render(); });
  hook.overlaps = () => OV;

  function segmentAt(t) {
    if (mode !== 'after') return null;
    const segs = data.segments;
    for (let k = 0; k < segs.length; k++) {
      const s = segs[k];
      const end = k === segs.length - 1 ? s.end_s + 0.5 / fps : s.end_s;
      if (t >= s.start_s - 1e-9 && t < end - 1e-9) return s;
    }
    return null;
  }
  function state(i = hook.frame) {
    const t = i / fps;
    const seg = segmentAt(t);
    const performers = data.performers.map((p) => {
      let sf = null; let speed = null;
      if (mode === 'after') {
        const col = data.timeline.source_frame[p.name];
        sf = i < col.length ? col[i] : null;
        if (sf != null) speed = seg && seg.performers[p.name] ? seg.performers[p.name].speed : null;
      } else {
        sf = (i * p.source_fps) / fps;
        if (sf > p.source_frames - 1 + 1e-6) sf = null;
        else speed = 1;
      }
      return { name: p.name, source_frame: sf, speed };
    });
    return { frame: i, time: t, segment: seg ? seg.index : null, performers, mode, past_end: i > NM[mode] - 1 };
  }

  let pending = Promise.resolve();
  function applyFrame(i) {
    const st = state(i);
    $('frame').textContent = `${i} / ${N - 1}`;
    $('time').textContent = `${st.time.toFixed(3)} s`;
    $('segment').textContent = st.past_end
      ? `– (past the end of the ${mode === 'after' ? 'edit' : 'unedited takes'}, frame ${NM[mode] - 1})`
      : mode === 'before' ? '– (original timing)' : (st.segment == null ? '–' : `${st.segment} of ${data.segments.length}`);
    for (const p of st.performers) {
      $(`src-${p.name}`).textContent = p.source_frame == null ? '–' : p.source_frame.toFixed(2);
      $(`speed-${p.name}`).textContent = p.speed == null ? '–' : `${p.speed.toFixed(3)}×`;
    }
    for (const c of contacts.marks) {
      c.group.visible = contactsOn && c.mode === mode && mode === 'after'
        && Math.abs(i - c.event.frame) <= CONTACT_S * fps;
    }
    const ps = [];
    for (const r of rigs) if (r.group.visible) ps.push(r.apply(i, floorY));
    pending = Promise.all(ps);
    highlightOverlap(i);
    if (following) follow();
    requestRender();
  }
  function setFrame(i) {
    i = Math.max(0, Math.min(N - 1, Math.round(Number(i) || 0)));
    hook.frame = i; scrub.value = String(i);
    applyFrame(i);
    render();
    return i;
  }

  // camera: each preset looks at the centre of every performer's box from its direction, at
  // the distance where the box's bounding sphere fits the narrower field of view (a margin)
  let following = false;
  const sphere = bodyBox.getBoundingSphere(new THREE.Sphere());
  function fitDistance(radius) {
    const v = THREE.MathUtils.degToRad(camera.fov) / 2;
    const h = Math.atan(Math.tan(v) * camera.aspect);
    return (radius * 1.08) / Math.sin(Math.min(v, h));
  }
  const DIRS = { top: [0, 1, 0.001], side: [0, 0.12, 1], follow: [0.4, 0.45, 0.8], free: [0.35, 0.45, 0.95] };
  function preset(kind) {
    following = kind === 'follow';
    $('cam-follow').classList.toggle('active', following);
    const c = sphere.center.clone();
    const r = kind === 'follow' ? Math.min(sphere.radius, 2.2) : sphere.radius;
    const dir = new THREE.Vector3(...(DIRS[kind] || DIRS.free)).normalize();
    camera.position.copy(c).addScaledVector(dir, fitDistance(r));
    camera.near = Math.max(0.01, fitDistance(r) / 500); camera.far = fitDistance(r) * 20 + 50;
    camera.updateProjectionMatrix();
    controls.target.copy(c);
    if (following) follow();
    controls.update(); requestRender();
  }
  // test hook: the corners of every performer's box in normalised device coordinates
  function boxInView() {
    camera.updateMatrixWorld(); const out = [];
    for (const x of [bodyBox.min.x, bodyBox.max.x]) for (const y of [bodyBox.min.y, bodyBox.max.y]) for (const z of [bodyBox.min.z, bodyBox.max.z]) {
      const q = new THREE.Vector3(x, y, z).project(camera); out.push([q.x, q.y, q.z]);
    }
    return out;
  }
  function follow() {
    const pts = rigs.filter((r) => r.mode === mode && r.root).map((r) => r.root);
    if (!pts.length) return;
    const mid = new THREE.Vector3();
    for (const p of pts) mid.add(tmp.a.set(p[0], sphere.center.y, p[2]));
    mid.divideScalar(pts.length);
    const delta = mid.sub(controls.target);
    camera.position.add(delta); controls.target.add(delta);
    controls.update();
  }
  // frame a contact: the camera looks at the two joints from close by, from the side of
  // the preset direction; the contact nearest the current frame (of the view shown)
  function nearestContact(i = hook.frame) {
    let best = null;
    for (const c of contacts.marks) {
      if (c.mode !== 'after') continue;
      if (!best || Math.abs(c.event.frame - i) < Math.abs(best.event.frame - i)) best = c;
    }
    return best;
  }
  function frameContact(c = nearestContact()) {
    if (!c) return null;
    following = false; $('cam-follow').classList.remove('active');
    if (mode !== 'after') toggleBefore();
    setFrame(c.event.frame);
    const mid = new THREE.Vector3(...c.mid);
    const pts = c.contact.points.after.map((q) => new THREE.Vector3(...q));
    const r = Math.max(0.9, pts[0].distanceTo(pts[1]) * 2);   // both upper bodies around the joints
    const dir = new THREE.Vector3(...DIRS.free).normalize();
    camera.position.copy(mid).addScaledVector(dir, fitDistance(r));
    camera.near = 0.01; camera.far = fitDistance(r) * 50 + 50; camera.updateProjectionMatrix();
    controls.target.copy(mid); controls.update(); requestRender();
    return { event: c.event.index, joints: c.contact.joints, between: c.contact.between };
  }
  if (!contacts.marks.length) $('cam-contact').disabled = true;
  $('cam-contact').onclick = () => frameContact();
  $('contacts').addEventListener('change', () => { contactsOn = $('contacts').checked; applyFrame(hook.frame); });
  $('cam-top').onclick = () => preset('top');
  $('cam-side').onclick = () => preset('side');
  $('cam-follow').onclick = () => preset(following ? 'free' : 'follow');

  // playback (with the scene's sound, when it has one: its clock leads while it plays)
  let playing = false; let pos = 0; let last = null;
  const speedSel = $('speed');
  const sound = data.sound ? new SoundPlayer(data.sound, (m) => banner(m, true)) : null;
  if (sound) soundSwitch(sound, $('arrows').closest('label'));
  const hear = () => { if (sound && playing) sound.start(mode, pos / fps, Number(speedSel.value)); };
  function play() { if (hook.frame >= N - 1 && !$('loop').checked) setFrame(0); playing = true; pos = hook.frame; last = null; $('play').textContent = '❚❚'; hear(); }
  function pause() { playing = false; $('play').textContent = '▶'; if (sound) sound.stop(); }
  speedSel.addEventListener('change', hear);
  $('play').onclick = () => (playing ? pause() : play());
  $('step-back').onclick = () => { pause(); setFrame(hook.frame - 1); };
  $('step-fwd').onclick = () => { pause(); setFrame(hook.frame + 1); };
  scrub.addEventListener('input', () => { pause(); setFrame(Number(scrub.value)); });
  function toggleBefore() { mode = mode === 'after' ? 'before' : 'after'; roles(); applyFrame(hook.frame); render(); hear(); return mode; }
  $('before').addEventListener('change', () => { if (($('before').checked ? 'before' : 'after') !== mode) toggleBefore(); });
  $('ghost').addEventListener('change', () => { ghost = $('ghost').checked; roles(); applyFrame(hook.frame); });
  $('paths').addEventListener('change', () => { pathGroup.visible = $('paths').checked; requestRender(); });
  $('arrows').addEventListener('change', () => { arrowGroup.visible = $('arrows').checked; requestRender(); });
  window.addEventListener('keydown', (e) => {
    if (e.target && (e.target.tagName === 'SELECT' || (e.target.tagName === 'INPUT' && e.target.type !== 'range' && e.target.type !== 'checkbox'))) return;
    if (e.key === 'ArrowRight') { pause(); setFrame(hook.frame + 1); e.preventDefault(); }
    else if (e.key === 'ArrowLeft') { pause(); setFrame(hook.frame - 1); e.preventDefault(); }
    else if (e.key === ' ') { playing ? pause() : play(); e.preventDefault(); }
    else if (e.key === 'b' || e.key === 'B') toggleBefore();
    else if (e.key === 'g' || e.key === 'G') { $('ghost').checked = !$('ghost').checked; $('ghost').dispatchEvent(new Event('change')); }
    else if (e.key === 'c' || e.key === 'C') frameContact();
  });

  function resize() {
    const w = Math.max(1, view.clientWidth); const h = Math.max(1, view.clientHeight);
    renderer.setSize(w, h, false);
    camera.aspect = w / h; camera.updateProjectionMatrix(); requestRender();
  }
  new ResizeObserver(resize).observe(view);
  resize();

  hook.renders = 0; // test hook: frames drawn so far (the page draws only when asked)
  function render() { renderer.render(scene, camera); dirty = false; hook.renders += 1; }
  function tick(now) {
    requestAnimationFrame(tick);
    if (playing) {
      if (last != null) {
        const heard = sound ? sound.clock() : null;
        pos = heard != null ? heard * fps : pos + ((now - last) / 1000) * fps * Number(speedSel.value);
        let f = Math.floor(pos);
        if (f > N - 1) {
          if ($('loop').checked) { pos -= N; f = Math.max(0, Math.floor(pos)); hear(); } else { f = N - 1; pause(); }
        }
        if (heard != null) hook.heard = { time: heard, frame: f }; // test hook: the clock used
        if (f !== hook.frame) { hook.frame = f; scrub.value = String(f); applyFrame(f); }
      }
      last = now;
    }
    if (dirty) render();
  }

  hook.sound = () => (sound ? { ...sound.state(), page_playing: playing, frame: hook.frame } : null);
  hook.play = play; hook.pause = pause;
  hook.setFrame = setFrame;
  hook.toggleBefore = toggleBefore;
  hook.state = () => state(hook.frame);
  hook.boxInView = boxInView;
  hook.preset = preset;
  hook.frameContact = frameContact;
  // test hook: the contact marks shown now (event, joints, view)
  hook.contactsShown = () => contacts.marks.filter((c) => c.group.visible).map((c) => ({ event: c.event.index, joints: c.contact.joints, mode: c.mode }));
  // test hook: the shown contact marks' points in normalised device coordinates
  hook.contactMarks = () => {
    camera.updateMatrixWorld(); const out = [];
    for (const c of contacts.marks) if (c.group.visible) for (const q of c.contact.points[c.mode]) { const v = new THREE.Vector3(...q).project(camera); out.push([v.x, v.y]); }
    return out;
  };
  hook.meshFrame = (name, m, i) => { const r = rigs.find((q) => q.perf.name === name && q.meshes); return r ? r.meshes.sourceFrame(m, i) : null; };
  hook.data = { names: data.names, n_frames: N, n_frames_mode: NM, output_fps: fps, bounds: data.bounds };
  // test hook: whether a performer of the view shown draws anything now (bones, a mesh or splats)
  hook.drawn = (name) => rigs.some((r) => r.perf.name === name && r.mode === mode && r.group.visible
    && ((r.boneMesh && r.boneMesh.visible) || (r.meshObj && (r.meshObj.visible || r.pointObj.visible))
      || (r.splats && !!r.splats.shown)));
  // test hooks: settled once the frame set last is drawn; the mesh a performer shows now
  hook.settled = () => pending.then(() => true, () => true);
  hook.meshShown = (name) => {
    const r = rigs.find((q) => q.perf.name === name && q.mode === mode && q.meshes);
    const g = r && (r.meshObj.visible ? r.meshObj : r.pointObj.visible ? r.pointObj : null);
    if (!g) return null;
    const geo = g.geometry;
    return { key: r.shownKey, vertices: geo.attributes.position.count, triangles: geo.userData.triangles,
      topology: geo.userData.topology, index: geo.index ? Array.from(geo.index.array) : [] };
  };
  preset('free');
  roles();
  hook.timings.setup = performance.now();
  // the first frame is drawn once, when its meshes are here (no draw of an empty scene first)
  hook.frame = 0; scrub.value = '0';
  applyFrame(0);
  await pending.catch(() => {});
  hook.timings.meshes = performance.now();
  render();
  renderer.getContext().finish();
  hook.timings.drawn = performance.now();
  // on screen: the next frame's commit, after which a task posted from its callback runs
  requestAnimationFrame(() => { setTimeout(() => { hook.timings.shown = performance.now(); }, 0); });
  requestAnimationFrame(tick);
  hook.ready = true;
}

// The studio (kinesync studio) imports the pieces above and runs its own page.
if (!window.KINESYNC_STUDIO) main().catch((e) => banner(e.message || String(e)));
