// node validate.mjs FILE.glb|.gltf: the Khronos glTF-Validator's report as JSON on stdout.
// Exit code 0 when it found no errors, 1 when it did, 2 when it could not run.
import { readFile } from "node:fs/promises";
import { dirname, join } from "node:path";
import validator from "gltf-validator";

const file = process.argv[2];
try {
  const bytes = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(bytes, {
    uri: file,
    maxIssues: 1000,
    externalResourceFunction: (uri) => readFile(join(dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
  });
  process.stdout.write(JSON.stringify(report, null, 1));
  process.exit(report.issues.numErrors > 0 ? 1 : 0);
} catch (err) {
  console.error(`glTF-Validator could not check ${file}: ${err}`);
  process.exit(2);
}
