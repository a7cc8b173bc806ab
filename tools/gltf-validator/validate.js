// Runs the Khronos glTF validator (npm gltf-validator) over the GLBs the tests wrote and fails on
// any error that the inputs the project accepts do not already have.
//
//   node tools/gltf-validator/validate.js [--require] --inputs DIR OUTPUTS_DIR
//
// Every .glb/.gltf under --inputs (the shared test assets) is validated first; the error codes
// found there are the "already had" set (e.g. quaternius' SKIN_SKELETON_INVALID, which the loader
// reports as a warning). Every .glb under OUTPUTS_DIR is then validated; an error with any other
// code fails the run (exit 1) naming the file, the code and where. Warnings are counted, not fatal.
// --require: finding no GLB at all is a failure too (a full test run always writes some).
"use strict";
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

function files(dir, extensions) {
  const out = [];
  if (!fs.existsSync(dir)) return out;
  for (const entry of fs.readdirSync(dir, { withFileTypes: true })) {
    const full = path.join(dir, entry.name);
    if (entry.isDirectory()) out.push(...files(full, extensions));
    else if (extensions.some((e) => entry.name.toLowerCase().endsWith(e))) out.push(full);
  }
  return out.sort();
}

async function validate(file) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  return validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 1000,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (err, data) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(data)));
      }),
  });
}

function errors(report) {
  return (report.issues.messages || []).filter((m) => m.severity === 0);
}

async function main() {
  const args = process.argv.slice(2);
  const require_some = args[0] === "--require";
  if (require_some) args.shift();
  if (args.length !== 3 || args[0] !== "--inputs") {
    console.error("usage: validate.js [--require] --inputs DIR OUTPUTS_DIR");
    process.exit(2);
  }
  const [, inputs, outputs] = args;
  const known = new Map();  // code -> first input that has it
  for (const file of files(inputs, [".glb", ".gltf"])) {
    for (const m of errors(await validate(file))) if (!known.has(m.code)) known.set(m.code, file);
  }
  for (const [code, file] of known) console.log(`inputs already have ${code} (e.g. ${path.relative(inputs, file)})`);
  // Tests also write deliberately broken files named .glb (truncated, empty, not glTF at all) to
  // check that they are refused; those are inputs, not outputs. The project's saver always starts
  // a GLB with its magic, so a file without it is counted and left out, and every file with it is
  // validated (a truncated output still has the magic and fails here).
  const written = files(outputs, [".glb"]).filter((file) => {
    const head = Buffer.alloc(4);
    const fd = fs.openSync(file, "r");
    const n = fs.readSync(fd, head, 0, 4, 0);
    fs.closeSync(fd);
    return n === 4 && head.toString("latin1") === "glTF";
  });
  const skipped = files(outputs, [".glb"]).length - written.length;
  if (skipped) console.log(`left out ${skipped} files named .glb without the GLB magic (the tests' broken inputs)`);
  let failed = 0, warnings = 0;
  for (const file of written) {
    const report = await validate(file);
    warnings += report.issues.numWarnings;
    const fresh = errors(report).filter((m) => !known.has(m.code));
    if (fresh.length === 0) continue;
    failed++;
    for (const m of fresh.slice(0, 5)) console.log(`${file}: ${m.code} at ${m.pointer || "?"}: ${m.message}`);
  }
  console.log(`validated ${written.length} GLBs the tests wrote: ${failed} with new errors, ${warnings} warnings`);
  if (written.length === 0 && require_some) {
    console.error(`no GLBs under ${outputs}: did the tests run with A3D_KEEP_GLBS_DIR set?`);
    process.exit(1);
  }
  process.exit(failed ? 1 : 0);
}

main().catch((e) => {
  console.error(`validate.js: ${e}`);
  process.exit(1);
});
