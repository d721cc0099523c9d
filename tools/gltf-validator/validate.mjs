// Validate glTF 2.0 files (.glb or .gltf) with the Khronos glTF validator.
//
// Usage: node validate.mjs FILE [FILE ...]
//
// With one FILE, prints its validation report (JSON, as documented in
// node_modules/gltf-validator/README.md) to stdout; with several, prints a
// JSON list of their reports in argument order. Exits 0 whatever the reports
// say: the caller reads report.issues.numErrors. Exits 1 when a file cannot be
// read or the validator rejects it outright (not glTF or GLB at all), and 2
// on a usage error. Install the pinned validator first: `npm ci` in this folder.

import { readFile } from "node:fs/promises";
import validator from "gltf-validator";

async function validate(path) {
  const bytes = await readFile(path);
  // No timestamp, so the same file gives the same report.
  return validator.validateBytes(new Uint8Array(bytes), {
    uri: path,
    maxIssues: 1000,
    writeTimestamp: false,
  });
}

const paths = process.argv.slice(2);
if (paths.length === 0) {
  console.error("usage: node validate.mjs FILE [FILE ...]");
  process.exit(2);
}
try {
  const reports = [];
  for (const path of paths) {
    reports.push(await validate(path));
  }
  const out = paths.length === 1 ? reports[0] : reports;
  process.stdout.write(JSON.stringify(out, null, 2) + "\n");
} catch (error) {
  console.error(`validate.mjs: ${error}`);
  process.exit(1);
}
