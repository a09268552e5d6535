// gltf-validator (npm, offline) on each file given; prints one JSON report summary per file:
//   node validate.mjs A.glb B.glb ... > OUT.json
// [{"file", "numErrors", "numWarnings", "errors": [{"code", "message", "pointer"}], ...}]
import { readFileSync } from "node:fs";
import { basename, dirname, join } from "node:path";
import validator from "gltf-validator";

const out = [];
for (const file of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
    uri: basename(file),
    maxIssues: 0,
    // a .gltf's own .bin beside it; nothing else (no paths, no other folders)
    externalResourceFunction: (uri) => /^[^/\\:]+\.bin$/.test(decodeURIComponent(uri))
      ? Promise.resolve(new Uint8Array(readFileSync(join(dirname(file), decodeURIComponent(uri)))))
      : Promise.reject(new Error("external resources not allowed")),
  });
  const pick = (sev) => report.issues.messages.filter((m) => m.severity === sev)
    .map((m) => ({ code: m.code, message: m.message, pointer: m.pointer }));
  out.push({ file, validatorVersion: report.validatorVersion,
             numErrors: report.issues.numErrors, numWarnings: report.issues.numWarnings,
             numInfos: report.issues.numInfos, errors: pick(0), warnings: pick(1) });
}
process.stdout.write(JSON.stringify(out));
