"""The camera sources on the robot: udev rules and configs from install.sh, the units' access."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from services.ops import systemd
from tests.test_deploy_install import DRY, SCRIPT, install

REPO = Path(__file__).resolve().parents[1]
UDEVADM = shutil.which("udevadm")


def udevadm_verifies() -> bool:
    """`udevadm verify` came with systemd 253 (Debian 12 has 252)."""
    if UDEVADM is None:
        return False
    done = subprocess.run([UDEVADM, "verify", "--help"], capture_output=True, timeout=30)
    return done.returncode == 0


def test_install_puts_the_rules_and_the_source_configs_in_place(tmp_path):
    out = install(tmp_path, CARMI_IRCAM_USB="0c45:6366")
    rules = tmp_path / "etc/udev/rules.d"
    assert sorted(p.name for p in rules.iterdir()) == [
        "99-carmi-board.rules",
        "99-carmi-cameras.rules",
        "99-carmi-ircam.rules",
    ]
    ircam = (rules / "99-carmi-ircam.rules").read_text()
    assert 'ATTRS{idVendor}=="0c45", ATTRS{idProduct}=="6366"' in ircam
    assert 'SYMLINK+="carmi-ircam"' in ircam and "@" not in ircam
    for name in ("ircam", "depthcam"):
        shipped = (REPO / f"services/{name}/config.toml").read_text()
        assert (tmp_path / f"etc/carmi/{name}.toml").read_text() == shipped
    assert "udev rules in" in out


def test_without_the_ir_cameras_ids_install_says_so_and_writes_no_ircam_rule(tmp_path):
    out = install(tmp_path)
    assert not (tmp_path / "etc/udev/rules.d/99-carmi-ircam.rules").exists()
    assert "no CARMI_IRCAM_USB=vendor:product" in out


def test_a_malformed_usb_id_is_refused(tmp_path):
    done = subprocess.run(
        ["bash", str(SCRIPT)],
        env={**DRY, "DESTDIR": str(tmp_path), "CARMI_IRCAM_USB": "webcam", "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "CARMI_IRCAM_USB=webcam" in done.stderr


def test_the_cameras_group_is_the_one_their_units_join():
    units = systemd.render_units(systemd.load_topology())
    rule_groups = set()
    for path in (REPO / "deploy/udev").glob("99-carmi-*.rules*"):
        if "board" not in path.name:
            rule_groups |= set(re.findall(r'GROUP="([^"]+)"', path.read_text()))
    for name, device in (("ircam", "char-video4linux rw"), ("depthcam", "char-usb_device rw")):
        text = units[systemd.unit_name(name)]
        assert f"DeviceAllow={device}\n" in text and "DevicePolicy=closed\n" in text
        assert "SupplementaryGroups=video\n" in text
    assert rule_groups == {"video"}


@pytest.mark.skipif(not udevadm_verifies(), reason="no udevadm verify (systemd < 253)")
def test_udevadm_accepts_the_rules(tmp_path):
    rules = [*sorted((REPO / "deploy/udev").glob("*.rules"))]
    ircam = tmp_path / "99-carmi-ircam.rules"
    template = (REPO / "deploy/udev/99-carmi-ircam.rules.in").read_text()
    ircam.write_text(template.replace("@VENDOR@", "0c45").replace("@PRODUCT@", "6366"))
    done = subprocess.run(
        [UDEVADM, "verify", *map(str, rules), str(ircam)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stdout + done.stderr
