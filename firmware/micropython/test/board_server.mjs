// The MicroPython board in lock-step under the real MicroPython interpreter (WebAssembly).
// stdin lines as the simavr harness takes them: R d0..d7 | E l r | S us | X | Q, plus
// W <hex> (bytes from the PC to the board). Output: "READY", then per S: "U <hex>" (bytes
// from the board, if any) and "OK t_us=.. servo_us=.. left_duty=.. ...".
import { readFileSync, readdirSync } from "node:fs";
import { dirname, join } from "node:path";
import { createInterface } from "node:readline";
import { fileURLToPath } from "node:url";
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";

const here = dirname(fileURLToPath(import.meta.url));
const fwDir = dirname(here);
const mp = await loadMicroPython({ stdout: (s) => process.stderr.write(s + "\n"), linebuffer: true });
try { mp.FS.mkdir("/lib"); } catch (e) { /* exists */ }
for (const f of readdirSync(fwDir)) {
  if (f.endsWith(".py") && f !== "main.py" && f !== "hal.py") {
    mp.FS.writeFile(`/lib/${f}`, readFileSync(join(fwDir, f), "utf8"));
  }
}
mp.FS.writeFile("/lib/sim_hal.py", readFileSync(join(here, "sim_hal.py"), "utf8"));
mp.runPython(`
import binascii, board, sim_hal
_sim = sim_hal.SimBoard(board)
def _take():
    out = binascii.hexlify(bytes(_sim.line.to_pc)).decode()
    _sim.line.to_pc = bytearray()
    return out
def _ok(s):
    return "OK " + " ".join("%s=%s" % (k, s[k]) for k in ("t_us", "servo_us", "left_duty", "left_dir", "right_duty", "right_dir"))
`);
console.log("READY");

const py = (code) => mp.runPython(code);
const rl = createInterface({ input: process.stdin });
for await (const line of rl) {
  const [cmd, ...args] = line.trim().split(/\s+/);
  try {
    if (cmd === "R" && args.length === 8) py(`_sim.set_ranges([${args.map(Number).join(",")}])`);
    else if (cmd === "E" && args.length === 2) py(`_sim.pulse_encoders(${Number(args[0])}, ${Number(args[1])})`);
    else if (cmd === "W" && /^[0-9a-f]*$/i.test(args[0] || "")) py(`_sim.line.to_board += binascii.unhexlify("${args[0] || ""}")`);
    else if (cmd === "S" && args.length === 1) {
      py(`_state = _sim.step(${Math.round(Number(args[0]))})\n_bytes = _take()`);
      const bytes = mp.globals.get("_bytes");
      if (bytes) console.log(`U ${bytes}`);
      py("_line = _ok(_state)");
      console.log(mp.globals.get("_line").replace(/True/g, "1").replace(/False/g, "0"));
    } else if (cmd === "X") { py("_sim.reset()"); console.log("RESET"); }
    else if (cmd === "Q") break;
    else if (cmd) console.log(`ERR ${line}`);
  } catch (e) {
    console.log(`CRASHED ${String(e).split("\n").slice(-2).join(" ")}`);
  }
}
process.exit(0);
