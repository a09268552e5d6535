// Node driver of three_probe.html: headless Chromium (playwright-core, the system's
// /usr/bin/chromium), files served through page.route from node_modules and the disk only.
//
//   node three_probe.mjs JOBS.json OUT.json
//
// JOBS.json: [{"file": path, "clip": name, "times": [s, ...]}]; OUT.json gets per job
// {"ok": true, "revision", "nodes": {nodeIndex: [[x, y, z, w] per time]}} or {"ok": false,
// "error"}.
import { chromium } from "playwright-core";
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const repo = resolve(here, "..", "..");
const threeDir = join(repo, "node_modules", "three");
const [jobsPath, outPath] = process.argv.slice(2);
const jobs = JSON.parse(readFileSync(jobsPath, "utf8"));
const ORIGIN = "http://imurig.test";
const TYPES = { ".js": "text/javascript", ".html": "text/html", ".glb": "model/gltf-binary" };

const userDataDir = mkdtempSync(join(tmpdir(), "imurig-chromium-"));
const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"],
});
const results = [];
try {
  const page = context.pages()[0] || (await context.newPage());
  const files = new Map();
  jobs.forEach((j, i) => files.set(`/file/${i}.glb`, resolve(j.file)));
  await page.route("**/*", (route) => {
    const url = new URL(route.request().url());
    if (url.origin !== ORIGIN) return route.abort();
    let path = null;
    if (url.pathname === "/") path = join(here, "three_probe.html");
    else if (url.pathname.startsWith("/three/")) path = join(threeDir, url.pathname.slice(7));
    else if (files.has(url.pathname)) path = files.get(url.pathname);
    if (!path) return route.fulfill({ status: 404, body: "not found" });
    const ext = path.slice(path.lastIndexOf("."));
    return route.fulfill({ status: 200, body: readFileSync(path),
                           contentType: TYPES[ext] || "application/octet-stream" });
  });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.goto(ORIGIN + "/");
  await page.waitForFunction(() => window.probeReady === true, null, { timeout: 30000 });
  for (let i = 0; i < jobs.length; i++) {
    try {
      const r = await page.evaluate(([u, c, t]) => window.probe(u, c, t),
                                    [`${ORIGIN}/file/${i}.glb`, jobs[i].clip, jobs[i].times]);
      results.push({ ok: true, ...r });
    } catch (e) {
      results.push({ ok: false, error: String(e), pageErrors: errors.slice() });
    }
  }
} finally {
  await context.close();
  rmSync(userDataDir, { recursive: true, force: true });
}
writeFileSync(outPath, JSON.stringify(results));
