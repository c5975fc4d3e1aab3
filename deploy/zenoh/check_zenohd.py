"""Check deploy/zenoh/router.json5 under the official zenohd (not run by the tests: building
zenohd takes ~10 min).  cargo install zenohd --version 1.10.2 --locked --root /tmp/zenohd
then: .venv/bin/python deploy/zenoh/check_zenohd.py [/tmp/zenohd/bin/zenohd]
"""

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from services.ops.acl_probe import (
    MONITOR,
    ROUTER_CONFIG,
    SERVICES,
    client,
    free_port,
    write_dictionary,
)

work = Path(tempfile.mkdtemp())
d = write_dictionary(work)
ZENOHD = sys.argv[1] if len(sys.argv) > 1 else "/tmp/zenohd/bin/zenohd"
port = free_port()
ep = f"tcp/127.0.0.1:{port}"
argv = [
    ZENOHD,
    "-c",
    str(ROUTER_CONFIG),
    "--cfg",
    f'listen/endpoints:["{ep}"]',
    "--cfg",
    f'transport/auth/usrpwd/dictionary_file:"{d}"',
]
proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
time.sleep(2.0)
print("zenohd running:", proc.poll() is None)
got = []
svc = client(ep, *SERVICES)
mon = client(ep, *MONITOR)
sub = svc.declare_subscriber(
    "carmi/carmi/cmd/drive", lambda s: got.append(("svc-sub", s.payload.to_bytes()))
)
msub = mon.declare_subscriber("carmi/**", lambda s: got.append(("mon-sub", str(s.key_expr))))
time.sleep(1.0)
mon.put("carmi/carmi/cmd/drive", b"from-monitor")
svc.put("carmi/carmi/cmd/drive", b"from-services")
time.sleep(1.0)
to_services = [payload for who, payload in got if who == "svc-sub"]
monitor_saw = [key for who, key in got if who == "mon-sub"]
refused = False
try:
    client(ep, SERVICES[0], "wrong-password").close()
except Exception:  # zenoh.ZError: the router refused the login
    refused = True
svc.close()
mon.close()
proc.terminate()
proc.communicate(timeout=10)
checks = {
    "the monitor's put on cmd/drive never reaches a subscriber": to_services == [b"from-services"],
    "the monitor receives the services' traffic": len(monitor_saw) >= 1,
    "a wrong password is refused": refused,
}
for what, ok in checks.items():
    print(("ok   " if ok else "FAIL ") + what)
sys.exit(0 if all(checks.values()) else 1)
