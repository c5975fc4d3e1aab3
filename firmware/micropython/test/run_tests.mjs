// Runs the MicroPython firmware's tests under the real MicroPython interpreter (WebAssembly).
// node firmware/micropython/test/run_tests.mjs   -> exit 0 only if every test passed.
import { readFileSync, readdirSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";

const here = dirname(fileURLToPath(import.meta.url));
const fwDir = dirname(here);
const root = dirname(dirname(fwDir));
const lines = [];
const mp = await loadMicroPython({
  stdout: (s) => lines.push(s),
  stderr: (s) => lines.push(s),
  linebuffer: true,
});
try { mp.FS.mkdir("/lib"); } catch (e) { /* exists */ }
const copy = (dir, name) => mp.FS.writeFile(`/lib/${name}`, readFileSync(join(dir, name), "utf8"));
for (const f of readdirSync(fwDir)) {
  if (f.endsWith(".py") && f !== "main.py" && f !== "hal.py") copy(fwDir, f);
}
for (const f of readdirSync(here)) if (f.endsWith(".py")) copy(here, f);
mp.FS.writeFile("/serial_vectors.json", readFileSync(join(root, "schemas", "serial_vectors.json"), "utf8"));
let failed = 1;
try {
  mp.runPython(`
import sys
print(sys.implementation.name, sys.version)
import runner, test_proto, test_board
test_proto.VECTORS_PATH = "/serial_vectors.json"
_failed = runner.run([test_proto, test_board])
`);
  failed = mp.globals.get("_failed");
} catch (e) {
  lines.push(String(e));
}
console.log(lines.join("\n"));
process.exit(failed === 0 ? 0 : 1);
