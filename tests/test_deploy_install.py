"""deploy/install.sh in a dry run into a temporary root: files, modes, consistent passwords."""

import os
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "deploy" / "install.sh"
DRY = {"CARMI_SKIP_USER": "1", "CARMI_SKIP_VENV": "1", "CARMI_SKIP_SYSTEMCTL": "1"}


def install(root: Path, **env) -> str:
    done = subprocess.run(
        ["bash", str(SCRIPT)],
        env={**os.environ, **DRY, "DESTDIR": str(root), **env},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def password_in(json5: Path) -> str:
    return re.search(r'password: "([^"]*)"', json5.read_text()).group(1)


@pytest.fixture
def root(tmp_path):
    install(tmp_path, CARMI_ROBOT="carmi7")
    return tmp_path


def test_units_schemas_and_configs_are_in_place(root):
    units = sorted(p.name for p in (root / "etc/systemd/system").iterdir())
    committed = sorted(p.name for p in (REPO / "deploy/systemd").iterdir())
    assert units == committed
    assert (root / "opt/carmi/schemas/cmd.drive.schema.json").exists()
    etc = root / "etc/carmi"
    for name in ("router.json5", "router-tls.json5", "zenoh.json5", "monitor.json5", "carmi.env"):
        assert (etc / name).exists(), name
    assert (
        etc / "carmi.env"
    ).read_text() == "CARMI_ROBOT=carmi7\nCARMI_SCHEMAS=/opt/carmi/schemas\n"


def test_passwords_are_fresh_and_agree_with_the_dictionary(root):
    etc = root / "etc/carmi"
    lines = (etc / "zenoh-credentials.txt").read_text().split()
    users = dict(line.split(":", 1) for line in lines)
    assert set(users) == {"services", "monitor"}
    assert password_in(etc / "zenoh.json5") == users["services"]
    assert password_in(etc / "monitor.json5") == users["monitor"]
    assert users["services"] != users["monitor"]
    assert re.fullmatch(r"[0-9a-f]{32}", users["services"])
    assert "CHANGE-ME" not in (etc / "zenoh.json5").read_text()


def test_secrets_are_not_world_readable(root):
    for name in ("zenoh-credentials.txt", "zenoh.json5", "monitor.json5"):
        mode = (root / "etc/carmi" / name).stat().st_mode & 0o777
        assert mode == 0o640, (name, oct(mode))


def test_a_second_run_keeps_the_passwords(root):
    before = (root / "etc/carmi/zenoh-credentials.txt").read_text()
    install(root)
    assert (root / "etc/carmi/zenoh-credentials.txt").read_text() == before
    assert "CARMI_ROBOT=carmi7" in (root / "etc/carmi/carmi.env").read_text()


def test_script_parses():
    assert subprocess.run(["bash", "-n", str(SCRIPT)]).returncode == 0


def test_installed_session_config_logs_in_to_the_installed_router(root):
    from services.common import bus
    from services.ops.acl_probe import free_port, start_router, stop

    etc = root / "etc/carmi"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(etc / "router.json5", endpoint, etc / "zenoh-credentials.txt")
    try:
        for config in ("zenoh.json5", "monitor.json5"):
            conf = bus.build_config(
                etc / config, connect=[endpoint], cfg=["connect/timeout_ms:2000"]
            )
            bus.open_session(conf).close()
    finally:
        assert stop(proc) == 0
