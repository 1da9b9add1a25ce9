#!/usr/bin/env node
// Validate one .glb/.gltf file with the Khronos glTF validator; print the JSON report on stdout.
// Exit code: 0 if the report has no errors, 1 if it has, 2 if the file could not be read.
"use strict";
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

const file = process.argv[2];
if (!file) {
  process.stderr.write("usage: node validate.js FILE.glb|FILE.gltf\n");
  process.exit(2);
}
let bytes;
try {
  bytes = new Uint8Array(fs.readFileSync(file));
} catch (err) {
  process.stderr.write(`${file}: ${err.message}\n`);
  process.exit(2);
}
const dir = path.dirname(path.resolve(file));
validator
  .validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 200,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.join(dir, decodeURIComponent(uri)), (err, data) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(data)),
        );
      }),
  })
  .then((report) => {
    process.stdout.write(JSON.stringify(report, null, 1) + "\n");
    process.exit(report.issues.numErrors > 0 ? 1 : 0);
  })
  .catch((err) => {
    process.stderr.write(`${file}: validator failed: ${err}\n`);
    process.exit(2);
  });
