// imurig viewer: one or two animated characters (glTF/VRM mesh or BVH skeleton), the sensors
// of a recording as boxes in their measured orientation, per-bone errors. Plain ES module, no
// build step; three.js comes from the server under /three/ through the page's import map.
//
// Read-only API for tests and `imurig render`: window.imurigViewer (see the end of the file).
// Quaternions are three.js order [x, y, z, w], world = the glTF frame (y up).
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { BVHLoader } from 'three/addons/loaders/BVHLoader.js';
import { VRMLoaderPlugin } from '@pixiv/three-vrm';
import { VRMAnimationLoaderPlugin, createVRMAnimationClip } from '@pixiv/three-vrm-animation';

const api = { ready: false, error: null };
window.imurigViewer = api;
const $ = (id) => document.getElementById(id);
const query = new URLSearchParams(location.search);
const UP = new THREE.Vector3(0, 1, 0);
const BACKGROUND = 0xdfe2e6;
const MODEL_COLORS = [0x2f64c9, 0xd2383c];
const GHOST_TINT = new THREE.Color(0x3f7fe0); // the second character in the overlay layout
const ERROR_RED_DEG = 20; // error markers: green at 0°, red at >= this many degrees (max error)
const CONTACT_COLOR = 0xf08c00; // the marker under a planted foot
const FOLLOW_SIGMA_S = 0.5;  // the camera follows the hips' path smoothed over this many seconds
const FOLLOW_MIN = 0.25;     // ... when the hips travel more than this share of the height

let resolveReady;
api.whenReady = new Promise((r) => { resolveReady = r; });

function status(text, isError = false) {
  const s = $('status');
  s.textContent = text;
  s.classList.toggle('error', isError);
}

// ---------------------------------------------------------------------------------- renderer
const canvas = $('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.outputColorSpace = THREE.SRGBColorSpace;
renderer.toneMapping = THREE.NeutralToneMapping;
renderer.shadowMap.enabled = true;
renderer.shadowMap.type = THREE.PCFShadowMap;
renderer.autoClear = false;

const scene = new THREE.Scene();
scene.background = new THREE.Color(BACKGROUND);
const overlay = new THREE.Scene(); // sensors and error markers, drawn over the characters
// lights only: an environment map (PMREM) takes seconds to build in a software renderer
scene.add(new THREE.HemisphereLight(0xffffff, 0x8f8a82, 1.7));
const fill = new THREE.DirectionalLight(0xdfe8ff, 0.7);
const rim = new THREE.DirectionalLight(0xffffff, 1.1);
scene.add(fill, fill.target, rim, rim.target);
const sun = new THREE.DirectionalLight(0xffffff, 2.4);
sun.castShadow = true;
sun.shadow.mapSize.set(2048, 2048);
sun.shadow.bias = -0.0004;
sun.shadow.normalBias = 0.02;
scene.add(sun, sun.target);
overlay.add(new THREE.HemisphereLight(0xffffff, 0x80808a, 2.2));
const overlaySun = new THREE.DirectionalLight(0xffffff, 1.6);
overlay.add(overlaySun);

const camera = new THREE.PerspectiveCamera(30, 1, 0.01, 1000);
const controls = new OrbitControls(camera, canvas);
controls.addEventListener('change', () => { needsRender = true; });

const grid = new THREE.Group();
scene.add(grid);
const shadowFloor = new THREE.Mesh(new THREE.PlaneGeometry(1, 1),
  new THREE.ShadowMaterial({ opacity: 0.2 }));
shadowFloor.rotation.x = -Math.PI / 2;
shadowFloor.receiveShadow = true;
scene.add(shadowFloor);

// ------------------------------------------------------------------------------------ state
let cfg = null;
const models = [];
let times = [0];       // frame times of the first model: the master timeline
let current = 0;       // current time in seconds
let frameIndex = 0;
let playing = false;
let speed = 1;
let needsRender = true;
let height = 1.7;      // the characters' size, for helpers and the camera
let floorY = 0;
let cameraPreset = { name: 'front', azimuth: null, elevation: null, phase: 0 };
const show = { grid: true, skeleton: false, axes: false, sensors: true, ui: true, follow: true,
  contact: true, path: true };
const PATH_COLOR = 0x56606c; // the hips' walked path, drawn on the floor
// the camera following the first character: its hips' horizontal path over the clip, smoothed
// (null when the character stays in place); `offset` is where the camera was moved to follow
let follow = null;
const followOffset = new THREE.Vector3();

// ---------------------------------------------------------------------------------- loading
function longestTrackTimes(clip) {
  let best = [0];
  for (const track of clip.tracks) if (track.times.length > best.length) best = track.times;
  return Array.from(best);
}

async function fetchOk(m, as) {
  const r = await fetch(m.url);
  if (!r.ok) throw new Error(`cannot load ${m.name}: HTTP ${r.status}`);
  return r[as]();
}

// A VRM Animation (m.vrma) as a clip of the VRM character `vrm`: three-vrm turns its
// humanoid tracks into tracks of the character's normalised bones (turned for VRM 0.x, the
// hips' translation scaled to its height); vrm.update copies them onto the raw bones.
async function vrmaClip(m, vrm) {
  const r = await fetch(m.vrma);
  if (!r.ok) throw new Error(`cannot load ${m.vrmaName}: HTTP ${r.status}`);
  const loader = new GLTFLoader();
  loader.register((parser) => new VRMAnimationLoaderPlugin(parser));
  const anims = (await loader.parseAsync(await r.arrayBuffer(), '')).userData.vrmAnimations;
  if (!anims || !anims.length) throw new Error(`${m.vrmaName} holds no VRM Animation`);
  return createVRMAnimationClip(anims[0], vrm);
}

// the character at the mixer's time: a VRM's raw bones follow its normalised ones
function pose(model) {
  model.mixer.update(0);
  if (model.vrm) model.vrm.update(0);
}

async function loadModel(m, index) {
  const group = new THREE.Group();
  const model = { cfg: m, index, group, root: null, mixer: null, action: null, duration: 0,
    times: [0], joints: new Map(), nodes: new Map(), bones: [], meshes: [], helpers: {},
    sensors: [], markers: [] };
  let clip = null;
  if (m.kind === 'gltf' || m.kind === 'vrm') {
    const loader = new GLTFLoader();
    if (m.kind === 'vrm') loader.register((parser) => new VRMLoaderPlugin(parser));
    const gltf = await loader.parseAsync(await fetchOk(m, 'arrayBuffer'), '');
    model.root = gltf.scene;
    model.root.traverse((o) => {
      const a = gltf.parser.associations.get(o);
      if (a && a.nodes !== undefined && !model.nodes.has(a.nodes)) model.nodes.set(a.nodes, o);
      if (o.isMesh) {
        // without an environment map fully metallic surfaces render black: cap metalness
        for (const mat of [].concat(o.material)) {
          if (mat.metalness !== undefined) mat.metalness = Math.min(mat.metalness, 0.35);
        }
        o.castShadow = true;
        o.receiveShadow = true;
        o.frustumCulled = false;
        model.meshes.push(o);
      }
    });
    if (m.kind === 'vrm') {
      model.vrm = gltf.userData.vrm;
      clip = await vrmaClip(m, model.vrm);
    } else clip = m.animation === null ? null : gltf.animations[m.animation];
  } else {
    const text = await fetchOk(m, 'text');
    const result = new BVHLoader().parse(text);
    model.root = new THREE.Group();
    model.root.add(result.skeleton.bones[0]);
    clip = result.clip;
    replacePositions(text, result.skeleton.bones, clip);
    for (const b of result.skeleton.bones) {
      if (b.name !== 'ENDSITE' && !model.nodes.has(b.name)) model.nodes.set(b.name, b);
    }
  }
  for (const j of m.joints) {
    const o = m.kind !== 'bvh' && j.node !== null ? model.nodes.get(j.node)
      : model.nodes.get(j.name);
    if (o) model.joints.set(j.name, o);
  }
  model.root.traverse((o) => { if (o.isBone) model.bones.push(o); });
  group.add(model.root);
  scene.add(group);
  model.mixer = new THREE.AnimationMixer(model.root);
  if (clip) {
    model.action = model.mixer.clipAction(clip);
    model.action.play();
    model.duration = clip.duration;
    model.times = longestTrackTimes(clip);
  }
  models.push(model);
  return model;
}

function positionChannels(text) {
  // joint name -> axes (0, 1, 2) that have a position channel, from the BVH HIERARCHY
  const out = new Map();
  let joint = null;
  for (const line of text.split(/\r?\n/)) {
    const t = line.trim().split(/\s+/);
    if (t[0] === 'MOTION') break;
    if (t[0] === 'ROOT' || t[0] === 'JOINT') joint = t.slice(1).join(' ');
    else if (t[0] === 'End') joint = null;
    else if (t[0] === 'CHANNELS' && joint !== null) {
      const axes = t.slice(2).filter((c) => /position$/i.test(c))
        .map((c) => 'xyz'.indexOf(c[0].toLowerCase()));
      if (axes.length) out.set(joint, axes);
    }
  }
  return out;
}

function replacePositions(text, bones, clip) {
  // imurig (like Blender) reads a BVH position channel as the joint's position in its parent,
  // replacing its OFFSET; three.js' BVHLoader adds the two. Take the OFFSET back out.
  const channels = positionChannels(text);
  for (const track of clip.tracks) {
    const name = track.name.slice(0, track.name.lastIndexOf('.'));
    const axes = channels.get(name);
    const bone = bones.find((b) => b.name === name);
    if (!track.name.endsWith('.position') || !axes || !bone) continue;
    const off = bone.position.toArray();
    for (let i = 0; i < track.values.length; i += 3) {
      for (const a of axes) track.values[i + a] -= off[a];
    }
  }
}

function boneSticks(model, unit) {
  // BVH has no mesh: a cylinder from every bone to each child, and a ball at every joint
  const mat = new THREE.MeshStandardMaterial({ color: 0x8ea3bf, roughness: 0.55 });
  const jointMat = new THREE.MeshStandardMaterial({ color: 0x44536a, roughness: 0.5 });
  const r = unit * 0.018;
  const ball = new THREE.SphereGeometry(r * 1.5, 16, 12);
  for (const b of model.bones) {
    const s = new THREE.Vector3();
    b.getWorldScale(s);
    if (b.name !== 'ENDSITE') {
      const m = new THREE.Mesh(ball, jointMat);
      m.scale.setScalar(1 / s.x);
      m.castShadow = true;
      b.add(m);
    }
    for (const c of b.children) {
      if (!c.isBone || c.position.length() === 0) continue;
      const len = c.position.length();
      const geo = new THREE.CylinderGeometry(r / s.x, r / s.x, len, 12);
      const stick = new THREE.Mesh(geo, mat);
      stick.position.copy(c.position).multiplyScalar(0.5);
      stick.quaternion.setFromUnitVectors(UP, c.position.clone().normalize());
      stick.castShadow = true;
      b.add(stick);
      model.meshes.push(stick);
    }
  }
}

// ------------------------------------------------------------------------------------ time
function nearest(list, t) {
  // index of the value of the increasing `list` nearest to t
  let lo = 0, hi = list.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (list[mid] <= t) lo = mid; else hi = mid;
  }
  return (t - list[lo] <= list[hi] - t) ? lo : hi;
}

function frameOf(t) { return nearest(times, t); } // nearest frame of the master timeline

function sampleOf(t) { return nearest(cfg.sensorTimes, t); }

function applyTime(t) {
  current = t;
  for (const model of models) {
    if (model.action) {
      model.action.time = Math.min(Math.max(t, 0), model.duration);
      pose(model);
    }
  }
  scene.updateMatrixWorld(true);
  followCamera();
  updateOverlay();
  needsRender = true;
}

function setFrame(i) {
  frameIndex = Math.max(0, Math.min(times.length - 1, Math.round(i)));
  applyTime(times[frameIndex]);
  updateClock();
  render();
  return frameIndex;
}

// ------------------------------------------------------------------------ sensors, markers
const _a = new THREE.Vector3();
const _b = new THREE.Vector3();

function sensorBoxGeometry(unit) {
  // box ~ an IMU (long along +x, thin along z), faces coloured +x red, +y green, +z blue
  const geo = new THREE.BoxGeometry(unit * 0.085, unit * 0.056, unit * 0.026);
  const faces = [0xd2383c, 0x6e1c1e, 0x3a9a3f, 0x1d4e20, 0x2f64c9, 0x183366];
  const mats = faces.map((c) => new THREE.MeshStandardMaterial({ color: c, roughness: 0.45 }));
  return { geo, mats };
}

function buildSensors(model, unit) {
  const { geo, mats } = sensorBoxGeometry(unit);
  const edges = new THREE.EdgesGeometry(geo);
  const edgeMat = new THREE.LineBasicMaterial({ color: 0x111111 });
  for (const s of model.cfg.sensors) {
    const joint = model.joints.get(s.joint);
    if (!joint) continue;
    const box = new THREE.Mesh(geo, mats);
    box.add(new THREE.LineSegments(edges, edgeMat));
    box.name = 'sensor:' + s.id;
    overlay.add(box);
    model.sensors.push({ cfg: s, box, joint, tip: s.tip ? model.joints.get(s.tip) : null });
  }
}

function errorColor(deg) {
  const u = Math.min(Math.max(deg / ERROR_RED_DEG, 0), 1);
  return new THREE.Color().setHSL((1 - u) * 0.33, 0.8, 0.45);
}

function buildErrors(unit) {
  const e = cfg.errors;
  if (!e) return;
  const model = models[e.model];
  const ball = new THREE.SphereGeometry(unit * 0.016, 20, 14);
  const rows = Object.entries(e.bones).sort((p, q) => q[1].max - p[1].max);
  for (const [bone, err] of rows) {
    const name = model.cfg.humanoid[bone] || bone;
    const joint = model.joints.get(name);
    if (!joint) continue;
    const m = new THREE.Mesh(ball, new THREE.MeshStandardMaterial({ color: errorColor(err.max),
      roughness: 0.4 }));
    overlay.add(m);
    model.markers.push({ bone, mesh: m, joint });
  }
  const box = $('errors');
  const table = document.createElement('table');
  const head = table.insertRow();
  for (const h of ['bone', 'rms °', 'p95 °', 'max °']) {
    const th = document.createElement('th');
    th.textContent = h;
    head.appendChild(th);
  }
  for (const [bone, err] of rows) {
    const tr = table.insertRow();
    const td = tr.insertCell();
    const sw = document.createElement('span');
    sw.className = 'swatch';
    sw.style.background = '#' + errorColor(err.max).getHexString();
    td.append(sw, bone);
    for (const k of ['rms', 'p95', 'max']) tr.insertCell().textContent = err[k].toFixed(2);
  }
  const caption = document.createElement('div');
  caption.textContent = `error of ${model.cfg.name} (${e.source})`;
  box.append(caption, table);
  box.hidden = !show.ui;
}

function updateOverlay() {
  const k = cfg.sensorTimes ? sampleOf(current) : 0;
  for (const model of models) {
    for (const s of model.sensors) {
      const q = s.cfg.q[Math.min(k, s.cfg.q.length - 1)];
      s.joint.getWorldPosition(_a);
      if (s.tip) _a.lerp(s.tip.getWorldPosition(_b), 0.5);
      s.box.position.copy(_a);
      if (q) s.box.quaternion.set(q[0], q[1], q[2], q[3]);
      s.box.visible = show.sensors && q !== null;
      s.box.updateMatrixWorld(true);
    }
    for (const mk of model.markers) {
      mk.joint.getWorldPosition(mk.mesh.position);
      mk.mesh.updateMatrixWorld(true);
    }
  }
  updateContacts();
}

// ----------------------------------------------------------------- follow camera, contact
function buildFollow() {
  // the first character's hips (its root joint without a humanoid map) at every frame (at
  // most 4000 of them), smoothed with a Gaussian of FOLLOW_SIGMA_S: the camera glides along
  // the walked path instead of bobbing with each step
  const m = models[0];
  const hips = nodeOf(0, 'hips') || (m.cfg.joints.length ? m.joints.get(m.cfg.joints[0].name)
    : null);
  if (!hips || !m.action || times.length < 2) return null;
  const step = Math.max(1, Math.ceil(times.length / 4000));
  const ts = [], xs = [], zs = [];
  const p = new THREE.Vector3();
  for (let f = 0; f < times.length; f += step) {
    m.action.time = Math.min(times[f], m.duration);
    pose(m);
    m.group.updateMatrixWorld(true);
    hips.getWorldPosition(p);
    ts.push(times[f]); xs.push(p.x); zs.push(p.z);
  }
  const bounds = new THREE.Box3();
  for (let i = 0; i < ts.length; i++) bounds.expandByPoint(new THREE.Vector3(xs[i], 0, zs[i]));
  const size = bounds.getSize(new THREE.Vector3());
  if (Math.max(size.x, size.z) < FOLLOW_MIN * height) return null;
  // past either end the path is mirrored through its end point (odd reflection), so that a
  // walk at constant speed stays a straight line to its last frame instead of lagging
  const n = ts.length;
  const at = (a, k) => (k < 0 ? 2 * a[0] - a[-k] : k >= n ? 2 * a[n - 1] - a[2 * n - 2 - k]
    : a[k]);
  const reach = Math.max(1, Math.ceil(3 * FOLLOW_SIGMA_S / ((ts[n - 1] - ts[0]) / (n - 1))));
  const sx = [], sz = [];
  for (let i = 0; i < n; i++) {
    let w = 0, x = 0, z = 0;
    for (let k = i - reach; k <= i + reach; k++) {
      if (k <= -n || k >= 2 * n - 1) continue;
      const g = Math.exp(-0.5 * ((at(ts, k) - ts[i]) / FOLLOW_SIGMA_S) ** 2);
      w += g; x += g * at(xs, k); z += g * at(zs, k);
    }
    sx.push(x / w); sz.push(z / w);
  }
  return { live: false, times: ts, x: sx, z: sz, bounds, joint: hips, raw: [xs, zs] };
}

let pathMesh = null;
function buildPath() {
  // the first character's hips path on the floor (a thin tube, so that it shows in a small
  // picture too): where the take walked, its turns included
  if (!follow || follow.live) return;
  const [xs, zs] = follow.raw;
  const step = Math.max(1, Math.floor(xs.length / 1500));
  const pts = [];
  for (let i = 0; i < xs.length; i += step) {
    pts.push(new THREE.Vector3(xs[i], floorY + height * 0.003, zs[i]));
  }
  if (pts.length < 2) return;
  const curve = new THREE.CatmullRomCurve3(pts);
  const geo = new THREE.TubeGeometry(curve, Math.min(pts.length * 2, 3000), height * 0.005,
    6, false);
  pathMesh = new THREE.Mesh(geo, new THREE.MeshBasicMaterial({ color: PATH_COLOR }));
  pathMesh.name = 'path';
  pathMesh.visible = show.path;
  scene.add(pathMesh);
}

function followAt(t, out = new THREE.Vector3()) {
  // the camera's horizontal offset at clip time t (zero without a path to follow)
  if (!follow || !show.follow) return out.set(0, 0, 0);
  if (follow.live) return out.copy(follow.live);
  const ts = follow.times;
  let i = 0, hi = ts.length - 1; // ts[i] <= t < ts[hi], linear in between
  while (hi - i > 1) {
    const mid = (i + hi) >> 1;
    if (ts[mid] <= t) i = mid; else hi = mid;
  }
  const u = Math.min(Math.max((t - ts[i]) / (ts[hi] - ts[i]), 0), 1);
  return out.set(follow.x[i] + u * (follow.x[hi] - follow.x[i]), 0,
    follow.z[i] + u * (follow.z[hi] - follow.z[i]));
}

const _follow = new THREE.Vector3();
function followCamera() {
  // move the camera, its orbit target and the lights by how far the followed point went
  // since the last frame: an orbit or zoom the user made is kept
  followAt(current, _follow);
  const d = _follow.clone().sub(followOffset);
  if (d.lengthSq() === 0) return;
  followOffset.copy(_follow);
  camera.position.add(d);
  controls.target.add(d);
  for (const o of [sun, sun.target, fill, fill.target, rim, rim.target]) o.position.add(d);
  sun.target.updateMatrixWorld();
  if (follow && follow.live && grid.children.length) {
    // live, the walk's extent is not known: the grid and the shadow floor go along, the grid
    // by whole cells so that its lines stay put on the floor
    const cell = grid.userData.cell;
    const g = grid.children[0];
    g.position.x = Math.round(controls.target.x / cell) * cell;
    g.position.z = Math.round(controls.target.z / cell) * cell;
    shadowFloor.position.x = controls.target.x;
    shadowFloor.position.z = controls.target.z;
  }
  controls.update();
}

function buildContacts(unit) {
  // a flat ring on the floor under each foot the scene has stance flags for
  const geo = new THREE.RingGeometry(unit * 0.035, unit * 0.055, 40);
  geo.rotateX(-Math.PI / 2);
  const mat = new THREE.MeshBasicMaterial({ color: CONTACT_COLOR, side: THREE.DoubleSide });
  for (const m of models) {
    m.contacts = [];
    if (!m.cfg.contact && !(cfg.live && m.index === 0)) continue;
    (m.cfg.feet || []).forEach((foot, i) => {
      const joint = m.joints.get(foot.joint);
      if (!joint) return;
      const mesh = new THREE.Mesh(geo, mat);
      mesh.name = 'contact:' + foot.side;
      mesh.visible = false;
      overlay.add(mesh);
      m.contacts.push({ side: foot.side, index: i, joint, mesh, live: false });
    });
  }
}

function planted(m, c) {
  const cc = m.cfg.contact;
  if (cfg.live) return c.live;
  if (!cc.times || !cc.times.length) return false;
  return Boolean(cc.planted[c.index][nearest(cc.times, current)]);
}

function updateContacts() {
  for (const m of models) {
    for (const c of m.contacts || []) {
      c.joint.getWorldPosition(c.mesh.position);
      c.mesh.position.y = floorY + height * 0.002;
      c.mesh.visible = show.contact && m.group.visible && planted(m, c);
      c.mesh.updateMatrixWorld(true);
    }
  }
}

// ------------------------------------------------------------------------------ helpers
function buildHelpers(model, unit) {
  const sk = new THREE.SkeletonHelper(model.root);
  sk.material.color.set(MODEL_COLORS[model.index % 2]);
  sk.visible = show.skeleton;
  scene.add(sk);
  model.helpers.skeleton = sk;
  model.helpers.axes = [];
  for (const o of model.joints.values()) {
    const s = new THREE.Vector3();
    o.getWorldScale(s);
    const ax = new THREE.AxesHelper(unit * 0.07 / (s.x || 1));
    ax.material.depthTest = false;
    ax.renderOrder = 5;
    ax.visible = show.axes;
    o.add(ax);
    model.helpers.axes.push(ax);
  }
}

function makeGhost(model, ghost) {
  // overlay layout: the second character drawn translucent over the first
  for (const mesh of model.meshes) {
    if (!mesh.userData.solid) {
      mesh.userData.solid = mesh.material;
      const mats = Array.isArray(mesh.material) ? mesh.material : [mesh.material];
      const ghosts = mats.map((mat) => {
        const g = mat.clone();
        if (g.color) g.color.lerp(GHOST_TINT, 0.8);
        if (g.map) g.map = null;
        g.transparent = true;
        g.opacity = 0.5;
        g.depthWrite = false;
        return g;
      });
      mesh.userData.ghost = Array.isArray(mesh.material) ? ghosts : ghosts[0];
    }
    mesh.material = ghost ? mesh.userData.ghost : mesh.userData.solid;
    mesh.renderOrder = ghost ? 2 : 0;
    mesh.castShadow = !ghost;
  }
}

// ------------------------------------------------------------------------- layout, camera
function facing() {
  const f = models.length ? models[0].cfg.facing : [0, 0, 1];
  const v = new THREE.Vector3(f[0], 0, f[2]);
  return v.lengthSq() > 1e-9 ? v.normalize() : new THREE.Vector3(0, 0, 1);
}

function pointsOf(objects, frames, followed = false) {
  // world points that bound the characters over some frames: the corners of every mesh's
  // box (skinned meshes in their animated pose) and every bone; `followed`: each frame's
  // points relative to where the camera follows the character then (the character's size,
  // not the length of its walk)
  const pts = [];
  const keep = current;
  const b = new THREE.Box3();
  const off = new THREE.Vector3();
  for (const f of frames) {
    applyTime(times[f]);
    const first = pts.length;
    for (const model of objects) {
      for (const mesh of model.meshes) {
        if (mesh.isSkinnedMesh) mesh.boundingBox = null;
        b.makeEmpty().expandByObject(mesh);
        if (b.isEmpty()) continue;
        for (let i = 0; i < 8; i++) {
          pts.push(new THREE.Vector3(i & 1 ? b.max.x : b.min.x, i & 2 ? b.max.y : b.min.y,
            i & 4 ? b.max.z : b.min.z));
        }
      }
      for (const bone of model.bones) pts.push(bone.getWorldPosition(new THREE.Vector3()));
    }
    if (followed) {
      followAt(times[f], off);
      for (let i = first; i < pts.length; i++) pts[i].sub(off);
    }
  }
  applyTime(keep);
  return pts;
}

function boxOf(objects, frames) {
  return new THREE.Box3().setFromPoints(pointsOf(objects, frames));
}

function sampleFrames(from = 0, to = times.length - 1, n = 16) {
  const out = new Set([from, to]);
  for (let i = 1; i < n; i++) out.add(Math.round(from + (to - from) * i / n));
  return [...out];
}

function setLayout(layout) {
  cfg.layout = layout;
  for (const m of models) m.group.position.set(0, 0, 0);
  scene.updateMatrixWorld(true);
  if (layout === 'side' && models.length > 1) {
    // side by side across the view from the front, the first on the left
    const left = new THREE.Vector3().crossVectors(UP, facing());
    const rest = models.map((m) => boxOf([m], [0]));
    const width = Math.max(...rest.map((b) => Math.max(b.max.x - b.min.x, b.max.z - b.min.z)));
    models.forEach((m, i) => {
      const c = rest[i].getCenter(new THREE.Vector3());
      const slot = (i - (models.length - 1) / 2) * width * 1.05;
      m.group.position.copy(left).multiplyScalar(slot);
      m.group.position.x -= c.x;
      m.group.position.z -= c.z;
    });
  }
  models.forEach((m, i) => { if (i > 0) makeGhost(m, layout === 'overlay'); });
  scene.updateMatrixWorld(true);
  updateOverlay();
  $('layout').textContent = layout === 'side' ? 'overlay' : 'side by side';
  needsRender = true;
}

function cameraDirection(azimuthDeg, elevationDeg) {
  const f = facing();
  const right = new THREE.Vector3().crossVectors(f, UP);
  const az = THREE.MathUtils.degToRad(azimuthDeg);
  const el = THREE.MathUtils.degToRad(elevationDeg);
  const h = f.clone().multiplyScalar(Math.cos(az)).addScaledVector(right, Math.sin(az));
  return h.multiplyScalar(Math.cos(el)).addScaledVector(UP, Math.sin(el)).normalize();
}

// [azimuth from the character's front towards its right, elevation] in degrees
const PRESETS = { front: [0, 10], side: [90, 10], orbit: [35, 14] };

function fitCamera(points, dirs, margin = 1.08) {
  // target and distance at which every point is inside the view, from each direction
  const box = new THREE.Box3().setFromPoints(points);
  const center = box.getCenter(new THREE.Vector3());
  const ty = Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2) / margin;
  const tx = ty * camera.aspect;
  let dist = 0;
  for (const d of dirs) {
    const right = new THREE.Vector3().crossVectors(UP, d).normalize();
    const up = new THREE.Vector3().crossVectors(d, right);
    const rel = points.map((p) => p.clone().sub(center));
    let shift = [0, 0], D = 0;
    for (let iter = 0; iter < 4; iter++) {
      D = 0;
      for (const p of rel) {
        const z = p.dot(d);
        D = Math.max(D, z + Math.abs(p.dot(right) - shift[0]) / tx,
          z + Math.abs(p.dot(up) - shift[1]) / ty);
      }
      if (dirs.length > 1) break; // an orbit turns about the box centre
      let lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
      for (const p of rel) {
        const k = D / (D - p.dot(d));
        const s = [p.dot(right) * k, p.dot(up) * k];
        lo = [Math.min(lo[0], s[0]), Math.min(lo[1], s[1])];
        hi = [Math.max(hi[0], s[0]), Math.max(hi[1], s[1])];
      }
      shift = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2];
    }
    dist = Math.max(dist, D);
    if (dirs.length === 1) center.addScaledVector(right, shift[0]).addScaledVector(up, shift[1]);
  }
  return { center, dist, box };
}

let fitted = null; // {box, dist, center} of the last framing

function setCamera(name = 'front', opts = {}) {
  const preset = PRESETS[name] || PRESETS.front;
  const az0 = opts.azimuth ?? preset[0];
  const el = opts.elevation ?? preset[1];
  const phase = opts.phase ?? 0;
  cameraPreset = { name, azimuth: az0, elevation: el, phase };
  const frames = opts.frames ? sampleFrames(opts.frames[0], opts.frames[1])
    : sampleFrames();
  const points = opts.keepBox && fitted ? fitted.points : pointsOf(models, frames, true);
  // an orbit keeps one distance all the way round
  const dirs = name === 'orbit' && !opts.still
    ? [0, 45, 90, 135, 180, 225, 270, 315].map((a) => cameraDirection(a, el))
    : [cameraDirection(az0, el)];
  // with the panels showing, leave them some room
  const margin = opts.margin ?? (show.ui ? 1.3 : 1.12);
  const fit = fitCamera(points, dirs, margin);
  const { dist, box } = fit;
  // the fit is relative to the followed path: put it where the character is now
  const center = fit.center.clone().add(followAt(current, followOffset));
  fitted = { points, box, dist, center };
  const az = name === 'orbit' ? az0 + 360 * phase : az0;
  camera.position.copy(center).addScaledVector(cameraDirection(az, el), dist);
  camera.near = Math.max(dist / 100, 1e-3);
  camera.far = dist * 100;
  // the floor fades into the background beyond the characters
  const reach = box.getSize(new THREE.Vector3()).length();
  scene.fog = new THREE.Fog(BACKGROUND, dist + reach * 0.6, dist + reach * 2.2);
  camera.updateProjectionMatrix();
  controls.target.copy(center);
  controls.update();
  placeGround(box.clone().translate(followOffset));
  needsRender = true;
  render();
  return { center: center.toArray(), distance: dist };
}

function placeGround(box) {
  const size = box.getSize(new THREE.Vector3());
  const span = Math.max(size.x, size.z, height) * 3;
  // the grid and the shadow floor reach over the whole walked path, the lights stay on the
  // character (followCamera moves them along)
  const ground = box.clone();
  if (follow && follow.bounds) ground.union(follow.bounds.clone().expandByScalar(span / 2));
  const gsize = ground.getSize(new THREE.Vector3());
  const gspan = Math.max(gsize.x, gsize.z, span);
  const gc = ground.getCenter(new THREE.Vector3());
  grid.clear();
  const cell = Math.pow(10, Math.round(Math.log10(height / 4)));
  grid.userData.cell = cell;
  const n = Math.max(4, Math.round(gspan / cell / 2) * 2);
  const g = new THREE.GridHelper(n * cell, n, 0x8f969f, 0xc3c7cc);
  g.material.transparent = true;
  g.material.opacity = 0.9;
  const c = box.getCenter(new THREE.Vector3());
  g.position.set(Math.round(gc.x / cell) * cell, floorY, Math.round(gc.z / cell) * cell);
  grid.add(g);
  grid.visible = show.grid;
  shadowFloor.scale.set(gspan * 2, gspan * 2, 1);
  shadowFloor.position.set(gc.x, floorY - height * 0.0005, gc.z);
  // key light from the front-right, above; shadow camera around the characters
  const key = cameraDirection(-35, 55);
  sun.position.copy(c).addScaledVector(key, span);
  sun.target.position.copy(c);
  const sc = sun.shadow.camera;
  const r = Math.max(size.x, size.y, size.z) * 0.9;
  sc.left = -r; sc.right = r; sc.top = r; sc.bottom = -r;
  sc.near = span * 0.2; sc.far = span * 2;
  sc.updateProjectionMatrix();
  fill.position.copy(c).addScaledVector(cameraDirection(60, 20), span);
  fill.target.position.copy(c);
  rim.position.copy(c).addScaledVector(cameraDirection(160, 35), span);
  rim.target.position.copy(c);
  overlaySun.position.copy(cameraDirection(-20, 40));
}

// ---------------------------------------------------------------------------------- render
function resize() {
  const w = window.innerWidth, h = window.innerHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  needsRender = true;
}

function render() {
  renderer.clear();
  renderer.render(scene, camera);
  renderer.clearDepth();
  renderer.render(overlay, camera);
  needsRender = false;
}

let last = performance.now();
function loop(now) {
  const dt = Math.min((now - last) / 1000, 0.1);
  last = now;
  if (playing && times.length > 1) {
    const end = times[times.length - 1];
    let t = current + dt * speed;
    if (t > end) t = times[0];
    applyTime(t);
    frameIndex = frameOf(t);
    updateClock();
  }
  if (needsRender) render();
  requestAnimationFrame(loop);
}

// ---------------------------------------------------------------------------------- the HUD
function updateClock() {
  $('clock').textContent = `t = ${current.toFixed(2)} s · frame ${frameIndex} / ` +
    `${times.length - 1}`;
  $('scrub').value = String(frameIndex);
}

function setPlaying(on) {
  playing = on && times.length > 1;
  $('play').textContent = playing ? '❚❚' : '▶';
}

function setOption(name, value) {
  show[name] = Boolean(value);
  for (const m of models) {
    if (name === 'skeleton') m.helpers.skeleton.visible = show.skeleton;
    if (name === 'axes') for (const ax of m.helpers.axes) ax.visible = show.axes;
  }
  if (name === 'grid') grid.visible = show.grid;
  if (name === 'follow') followCamera();
  if (name === 'path' && pathMesh) pathMesh.visible = show.path;
  if (name === 'sensors' || name === 'contact') updateOverlay();
  if (name === 'ui') {
    $('hud').hidden = !show.ui;
    $('errors').hidden = !show.ui || !cfg.errors;
  }
  const box = document.querySelector(`[data-show="${name}"]`);
  if (box) box.checked = show[name];
  needsRender = true;
  render();
}

function wireHud() {
  $('title').textContent = cfg.title + (cfg.recording ? ` · sensors from ${cfg.recording}` : '');
  const scrub = $('scrub');
  scrub.max = String(times.length - 1);
  scrub.addEventListener('input', () => { setPlaying(false); setFrame(Number(scrub.value)); });
  $('play').addEventListener('click', () => setPlaying(!playing));
  $('speed').addEventListener('change', (e) => { speed = Number(e.target.value); });
  for (const box of document.querySelectorAll('[data-show]')) {
    box.checked = show[box.dataset.show];
    box.addEventListener('change', () => setOption(box.dataset.show, box.checked));
  }
  for (const b of document.querySelectorAll('[data-camera]')) {
    b.addEventListener('click', () => setCamera(b.dataset.camera));
  }
  $('layout').addEventListener('click',
    () => setLayout(cfg.layout === 'side' ? 'overlay' : 'side'));
  const hasSensors = models.some((m) => m.sensors.length);
  for (const el of document.querySelectorAll('[data-needs="sensors"]')) el.hidden = !hasSensors;
  for (const el of document.querySelectorAll('[data-needs="two"]')) {
    el.hidden = models.length < 2;
  }
  const walks = Boolean(follow) || Boolean(cfg.live && models[0].cfg.rootJoint);
  for (const el of document.querySelectorAll('[data-needs="follow"]')) el.hidden = !walks;
  for (const el of document.querySelectorAll('[data-needs="path"]')) el.hidden = !pathMesh;
  const contact = models.some((m) => m.contacts && m.contacts.length);
  for (const el of document.querySelectorAll('[data-needs="contact"]')) el.hidden = !contact;
  // live: the stream drives the pose, so the clip's play, timeline and speed mean nothing
  for (const el of document.querySelectorAll('[data-needs="clip"]')) el.hidden = !!cfg.live;
  window.addEventListener('keydown', (e) => {
    if (e.target.tagName === 'INPUT' && e.target.type === 'range') return;
    if (e.key === 'h') setOption('ui', !show.ui);
    if (cfg.live) return;
    if (e.key === ' ') { setPlaying(!playing); e.preventDefault(); }
    if (e.key === 'ArrowRight') { setPlaying(false); setFrame(frameIndex + 1); }
    if (e.key === 'ArrowLeft') { setPlaying(false); setFrame(frameIndex - 1); }
  });
  $('hud').hidden = !show.ui;
}

// ------------------------------------------------------------------------------- start up
async function start() {
  cfg = await (await fetch('/config.json')).json();
  Object.assign(show, cfg.show);
  for (const key of Object.keys(show)) {
    if (query.has(key)) show[key] = query.get(key) !== '0';
  }
  document.title = 'imurig · ' + cfg.title;
  status('loading ' + cfg.models.map((m) => m.name).join(', ') + ' …');
  for (let i = 0; i < cfg.models.length; i++) await loadModel(cfg.models[i], i);
  times = models[0].times.length > 1 ? models[0].times
    : (models.find((m) => m.times.length > 1) || models[0]).times;
  applyTime(times[0]);
  // a common size: heights at the first frame; a model in other units is scaled to the first
  const heights = models.map((m) => {
    const b = boxOf([m], [0]);
    return Math.max(b.max.y - b.min.y, 1e-6);
  });
  models.forEach((m, i) => {
    const ratio = heights[0] / heights[i];
    if (i > 0 && (ratio > 2 || ratio < 0.5)) {
      m.group.scale.setScalar(ratio);
      $('note').textContent = `${m.cfg.name} scaled ×${ratio.toPrecision(3)} to match`;
    }
  });
  scene.updateMatrixWorld(true);
  height = heights[0];
  for (const m of models) {
    if (m.cfg.kind === 'bvh') boneSticks(m, height);
    buildHelpers(m, height);
    buildSensors(m, height);
  }
  buildErrors(height);
  buildContacts(height);
  setLayout(cfg.layout || 'side');
  // the floor: the first character's rest floor where the scene knows it (root motion puts
  // the planted foot there), else under the lowest point of the whole clip (it does not
  // follow a jump)
  const rigFloor = models[0].cfg.floor;
  floorY = typeof rigFloor === 'number' ? rigFloor
    : boxOf(models, sampleFrames(0, times.length - 1, 32)).min.y;
  follow = cfg.live ? null : buildFollow();
  buildPath();
  applyTime(current);
  wireHud();
  resize();
  window.addEventListener('resize', () => { resize(); render(); });
  const q = Number(query.get('frame') || 0);
  setFrame(q);
  setCamera(query.get('camera') || 'front');
  if (cfg.live) startLive(cfg.live.ws);
  status(cfg.live ? 'live: waiting for frames' : '');
  api.ready = true;
  resolveReady(true);
  requestAnimationFrame(loop);
}

// ------------------------------------------------------------------------------ live mode
// `imurig live --view` streams {t, bones: {joint: [x, y, z, w]}} local rotations of the first
// model's joints, with root motion also "root": [x, y, z] (the root joint's position in its
// parent node) and "contact": [planted per foot of the config's contact.feet]; the stream
// drives the pose instead of the clip, and the camera follows the hips (smoothed over
// FOLLOW_SIGMA_S as they arrive).
function startLive(url) {
  setPlaying(false);
  const m = models[0];
  if (m.action) m.action.stop();
  api.live = { frames: 0, t: null };
  const root = m.cfg.rootJoint ? m.joints.get(m.cfg.rootJoint) : null;
  const hips = nodeOf(0, 'hips') || root;
  const p = new THREE.Vector3();
  const ws = new WebSocket(url);
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    for (const [name, q] of Object.entries(msg.bones)) {
      const o = m.joints.get(name);
      if (o) o.quaternion.set(q[0], q[1], q[2], q[3]);
    }
    if (root && Array.isArray(msg.root)) root.position.fromArray(msg.root);
    for (const c of m.contacts || []) c.live = Boolean(msg.contact && msg.contact[c.index]);
    scene.updateMatrixWorld(true);
    if (hips && Array.isArray(msg.root)) {
      hips.getWorldPosition(p).setY(0);
      const dt = api.live.t === null ? Infinity : Math.max(msg.t - api.live.t, 0);
      if (!follow) follow = { live: p.clone() };
      follow.live.lerp(p, 1 - Math.exp(-dt / FOLLOW_SIGMA_S));
      followCamera();
    }
    api.live.frames += 1;
    api.live.t = msg.t;
    if (api.live.frames === 1) status('');
    updateOverlay();
    needsRender = true;
  };
  ws.onclose = () => status('live stream ended');
}

// ------------------------------------------------------------------------------------ API
function nodeOf(model, name) {
  const m = models[model];
  return m.joints.get(m.cfg.humanoid[name] || name) || null;
}

function worldQuaternions(model, map) {
  const out = {};
  const q = new THREE.Quaternion();
  for (const [key, o] of map) { o.getWorldQuaternion(q); out[key] = q.toArray(); }
  return out;
}

function toBase64(bytes) {
  let s = '';
  for (let i = 0; i < bytes.length; i += 0x8000) {
    s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  }
  return btoa(s);
}

Object.defineProperties(api, {
  frameCount: { get: () => times.length },
  frame: { get: () => frameIndex },
  time: { get: () => current },
  times: { get: () => times.slice() },
  models: {
    get: () => models.map((m) => ({ name: m.cfg.name, kind: m.cfg.kind, joints: m.joints.size,
      sensors: m.sensors.length, markers: m.markers.length, duration: m.duration })),
  },
  camera: {
    get: () => ({ ...cameraPreset, position: camera.position.toArray(),
      box: fitted ? [fitted.box.min.toArray(), fitted.box.max.toArray()] : null }),
  },
});

Object.assign(api, {
  setFrame,
  setTime(t) { applyTime(t); frameIndex = frameOf(t); updateClock(); render(); return current; },
  play() { setPlaying(true); },
  pause() { setPlaying(false); },
  setCamera,
  setLayout(layout) { setLayout(layout); render(); return cfg.layout; },
  setOption,
  setVisible(model, visible) {
    models[model].group.visible = Boolean(visible);
    for (const s of models[model].sensors) s.box.visible = visible && show.sensors;
    for (const mk of models[model].markers) mk.mesh.visible = Boolean(visible);
    render();
  },
  // {jointName: [x, y, z, w]} world rotations of the joints imurig knows (its names)
  boneWorldQuaternions(model = 0) { return worldQuaternions(model, models[model].joints); },
  // {sensorId: [x, y, z, w]} world rotations of the sensor boxes
  sensorWorldQuaternions(model = 0) {
    return worldQuaternions(model, models[model].sensors.map((s) => [s.cfg.id, s.box]));
  },
  bonePosition(model, name) {
    const o = nodeOf(model, name);
    return o ? o.getWorldPosition(new THREE.Vector3()).toArray() : null;
  },
  // the floor grid's height, the camera's orbit target and whether it follows the character
  ground() {
    return { floor: floorY, grid: grid.children.length ? grid.children[0].position.toArray()
      : null, target: controls.target.toArray(), following: Boolean(follow && show.follow),
      path: Boolean(pathMesh && pathMesh.visible) };
  },
  // the contact markers of a model: [{side, visible, position}]
  contactMarkers(model = 0) {
    return (models[model].contacts || []).map((c) => ({ side: c.side, visible: c.mesh.visible,
      position: c.mesh.position.toArray() }));
  },
  // canvas pixel (x right, y down) of a joint (imurig or humanoid name) of a model
  project(model, name) {
    const o = nodeOf(model, name);
    if (!o) return null;
    const p = o.getWorldPosition(new THREE.Vector3()).project(camera);
    return [(p.x + 1) / 2 * canvas.clientWidth, (1 - p.y) / 2 * canvas.clientHeight];
  },
  // the canvas as RGBA rows, top row first, base64
  readPixels() {
    render();
    const gl = renderer.getContext();
    const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
    const px = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const flipped = new Uint8Array(px.length);
    for (let y = 0; y < h; y++) {
      flipped.set(px.subarray((h - 1 - y) * w * 4, (h - y) * w * 4), y * w * 4);
    }
    return { width: w, height: h, data: toBase64(flipped) };
  },
  // resolves after the page has drawn a frame (for screenshots)
  nextFrame() {
    return new Promise((r) => requestAnimationFrame(() => { render(); requestAnimationFrame(r); }));
  },
});

start().catch((e) => {
  api.error = String((e && e.message) || e);
  status('imurig viewer: ' + api.error, true);
  console.error('imurig viewer:', e);
  resolveReady(false);
});
