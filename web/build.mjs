// Builds the viewer's three.js bundle from the versions pinned in package-lock.json:
// `npm run build` writes src/imurig/viewer/three/three.js (three.js and the addons the page
// imports, one ES module) and the licences of what it bundles (LICENSE) beside it, so that an installed wheel serves
// the viewer with no node_modules. The specifiers come from the page's import map (every
// entry that points at /three/three.js), so the map is the one list of what the page imports.
// `node web/build.mjs OUTDIR` writes to another folder (tests/test_package_bundle.py rebuilds
// there and compares bytes with the checked-in files).
import { build } from "esbuild";
import { mkdirSync, readFileSync, writeFileSync } from "node:fs";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";

const root = resolve(dirname(fileURLToPath(import.meta.url)), "..");
const out = resolve(process.argv[2] || join(root, "src", "imurig", "viewer", "three"));
const html = readFileSync(join(root, "src", "imurig", "viewer", "index.html"), "utf8");
const map = JSON.parse(/<script type="importmap">(.*?)<\/script>/s.exec(html)[1]).imports;
const specifiers = Object.keys(map).filter((s) => map[s] === "/three/three.js").sort();
if (!specifiers.includes("three")) throw new Error("the import map does not map 'three'");
const three = JSON.parse(readFileSync(join(root, "node_modules", "three", "package.json")));

mkdirSync(out, { recursive: true });
const result = await build({
  stdin: {
    contents: specifiers.map((s) => `export * from ${JSON.stringify(s)};`).join("\n"),
    resolveDir: root,
    sourcefile: "three-entry.js",
  },
  bundle: true,
  format: "esm",
  minify: true,
  legalComments: "eof",
  target: "es2020",
  banner: { js: `// three.js ${three.version} (MIT, see LICENSE beside this file) and its addons ` +
                `${specifiers.filter((s) => s !== "three").join(", ")}; built by web/build.mjs` },
  outfile: join(out, "three.js"),
  logLevel: "error",
  metafile: true,
});
// LICENSE: three's, then that of every other package the bundle takes code from (three-vrm...)
// (the packages of the files esbuild took, from its metafile)
const packages = [...new Set(Object.keys(result.metafile.inputs)
  .map((f) => /node_modules\/((?:@[^/]+\/)?[^/]+)\//.exec(f))
  .filter((m) => m).map((m) => m[1]))].filter((p) => p !== "three").sort();
const licence = [readFileSync(join(root, "node_modules", "three", "LICENSE"), "utf8")];
for (const p of packages) {
  const meta = JSON.parse(readFileSync(join(root, "node_modules", p, "package.json")));
  licence.push(`\n---\n\n${p} ${meta.version} (${meta.license}):\n\n` +
               readFileSync(join(root, "node_modules", p, "LICENSE"), "utf8"));
}
writeFileSync(join(out, "LICENSE"), licence.join(""));
