// three.js's BVHLoader and AnimationMixer in node (no browser needed: both are plain JS).
//
//   node bvh_mixer_probe.mjs JOBS.json OUT.json
//
// JOBS.json: [{"file": path, "times": [s, ...]}]; OUT.json gets per job {"names": [bone
// names in file order], "world": {name: [[x, y, z, w] per time]}, "position": {name: [[x, y,
// z] per time]}, "messages": [what three.js warned while binding and playing]}.
import { readFileSync, writeFileSync } from "node:fs";
import { AnimationMixer, Quaternion, Vector3 } from "three";
import { BVHLoader } from "three/examples/jsm/loaders/BVHLoader.js";

const [jobsPath, outPath] = process.argv.slice(2);
const jobs = JSON.parse(readFileSync(jobsPath, "utf8"));
const results = [];
for (const job of jobs) {
  const messages = [];
  const saved = [console.warn, console.error];
  console.warn = (...a) => messages.push(a.join(" "));
  console.error = (...a) => messages.push(a.join(" "));
  try {
    const bvh = new BVHLoader().parse(readFileSync(job.file, "utf8"));
    const bones = bvh.skeleton.bones.filter((b) => b.name !== "ENDSITE");
    const root = bvh.skeleton.bones[0];
    const mixer = new AnimationMixer(root);
    mixer.clipAction(bvh.clip).play();
    const world = {}, position = {};
    for (const b of bones) { world[b.name] = []; position[b.name] = []; }
    for (const t of job.times) {
      mixer.setTime(t);
      root.updateMatrixWorld(true);
      for (const b of bones) {
        const q = b.getWorldQuaternion(new Quaternion());
        const p = b.getWorldPosition(new Vector3());
        world[b.name].push([q.x, q.y, q.z, q.w]);
        position[b.name].push([p.x, p.y, p.z]);
      }
    }
    results.push({ names: bones.map((b) => b.name), world, position, messages });
  } finally {
    [console.warn, console.error] = saved;
  }
}
writeFileSync(outPath, JSON.stringify(results));
