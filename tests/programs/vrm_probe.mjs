// three-vrm side of the VRM Animation checks, in node (no browser: the files have no
// textures): @pixiv/three-vrm-animation reads a .vrma with three's GLTFLoader, and optionally
// plays it on a VRM through @pixiv/three-vrm (createVRMAnimationClip, AnimationMixer,
// vrm.update), and a GLB export through a plain AnimationMixer, for comparison.
//
//   node vrm_probe.mjs JOBS.json OUT.json
//
// JOBS.json: [{"vrma": path, "vrm": path or null, "glb": path or null, "clip": "imurig",
//              "nodes": {bone: glTF node index in the GLB}, "times": [s, ...]}]
// OUT.json per job: {"ok": true, "revision", "rotation": [bones with a rotation track],
// "translation": [bones with a translation track], "duration", "restHips": [x, y, z],
// "vrm": {bone: [[x, y, z, w] world per time]} (raw bones), "vrmPositions": {bone: [[x, y, z]
// world per time]}, "vrmRestHips": [x, y, z], "metaVersion", "glb": {bone: [...]}}
// or {"ok": false, "error"}.
import { readFileSync, writeFileSync } from "node:fs";
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { VRMLoaderPlugin } from "@pixiv/three-vrm";
import { VRMAnimationLoaderPlugin, createVRMAnimationClip } from "@pixiv/three-vrm-animation";

const [jobsPath, outPath] = process.argv.slice(2);
const jobs = JSON.parse(readFileSync(jobsPath, "utf8"));

function bytes(path) {
  const b = readFileSync(path);
  return b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength);
}

async function parse(path, plugin) {
  const loader = new GLTFLoader();
  if (plugin) loader.register(plugin);
  return loader.parseAsync(bytes(path), "");
}

// once, held at the end (the last key time, stored in float32, can lie a hair before the
// last time asked for; a looping action would wrap to the start there)
function play(mixer, clip) {
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
}

// world quaternions {key: [[x, y, z, w] per time]} and positions {key: [[x, y, z] per time]}
function sample(root, mixer, times, objects, update) {
  const rot = {};
  const pos = {};
  for (const k of Object.keys(objects)) { rot[k] = []; pos[k] = []; }
  const q = new THREE.Quaternion();
  const p = new THREE.Vector3();
  for (const t of times) {
    mixer.setTime(t);
    if (update) update();
    root.updateMatrixWorld(true);
    for (const [k, o] of Object.entries(objects)) {
      o.getWorldQuaternion(q);
      rot[k].push([q.x, q.y, q.z, q.w]);
      o.getWorldPosition(p);
      pos[k].push([p.x, p.y, p.z]);
    }
  }
  return { rot, pos };
}

const results = [];
for (const job of jobs) {
  try {
    const g = await parse(job.vrma, (p) => new VRMAnimationLoaderPlugin(p));
    const anim = g.userData.vrmAnimations[0];
    const r = { ok: true, revision: THREE.REVISION, duration: anim.duration,
                rotation: [...anim.humanoidTracks.rotation.keys()],
                translation: [...anim.humanoidTracks.translation.keys()],
                restHips: anim.restHipsPosition.toArray() };
    if (job.vrm) {
      const v = await parse(job.vrm, (p) => new VRMLoaderPlugin(p));
      const vrm = v.userData.vrm;
      const clip = createVRMAnimationClip(anim, vrm);
      const mixer = new THREE.AnimationMixer(vrm.scene);
      play(mixer, clip);
      const raw = {};
      for (const b of r.rotation) {
        const o = vrm.humanoid.getRawBoneNode(b);
        if (o) raw[b] = o;
      }
      r.metaVersion = vrm.meta.metaVersion;
      const v2 = sample(vrm.scene, mixer, job.times, raw, () => vrm.update(0));
      r.vrm = v2.rot;
      r.vrmPositions = v2.pos;
      r.vrmRestHips = vrm.humanoid.normalizedRestPose.hips.position;
    }
    if (job.glb) {
      const s = await parse(job.glb);
      const clip = s.animations.find((c) => c.name === job.clip);
      if (!clip) throw new Error(`no animation ${job.clip}`);
      const mixer = new THREE.AnimationMixer(s.scene);
      play(mixer, clip);
      const objs = {};
      for (const [b, n] of Object.entries(job.nodes)) objs[b] = await s.parser.getDependency("node", n);
      r.glb = sample(s.scene, mixer, job.times, objs, null).rot;
    }
    results.push(r);
  } catch (e) {
    results.push({ ok: false, error: String(e && e.stack || e) });
  }
}
writeFileSync(outPath, JSON.stringify(results));
