"""The committed units are the generator's output, and systemd itself accepts them."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from services.common.topology import parse_topology
from services.ops import systemd

REPO = Path(__file__).resolve().parents[1]
COMMITTED = REPO / "deploy" / "systemd"
ANALYZE = shutil.which("systemd-analyze") or "/usr/bin/systemd-analyze"


def settings(text: str) -> list[tuple[str, str]]:
    pairs = []
    for line in text.splitlines():
        if "=" in line and not line.startswith("#"):
            key, value = line.split("=", 1)
            pairs.append((key, value))
    return pairs


def test_regenerating_gives_the_committed_units(tmp_path):
    assert systemd.main([str(tmp_path)]) == 0
    fresh = sorted(p.name for p in tmp_path.iterdir())
    committed = sorted(p.name for p in COMMITTED.iterdir() if p.suffix in (".service", ".target"))
    assert fresh == committed
    for name in fresh:
        assert (tmp_path / name).read_text() == (COMMITTED / name).read_text(), name


def test_one_unit_per_robot_service_and_a_target():
    topology = systemd.load_topology()
    units = systemd.render_units(topology)
    expected = {
        f"carmi-{s}.service"
        for s, spec in topology["service"].items()
        if s != "referee" and not spec.get("only_with")
    }
    assert set(units) == expected | {"carmi-router.service", "carmi.target"}
    wants = dict(settings(units["carmi.target"]))["Wants"].split()
    assert sorted(wants) == sorted(expected | {"carmi-router.service"})


def test_every_service_is_notify_with_watchdog_restart_and_user():
    for name, text in systemd.render_units(systemd.load_topology()).items():
        if name.endswith(".target"):
            continue
        got = dict(settings(text))
        assert got["Type"] == "notify", name
        assert got["WatchdogSec"] == "5", name
        assert got["Restart"] == "on-failure", name
        assert (got["User"], got["DynamicUser"]) == ("carmi", "no"), name
        assert got["ProtectSystem"] == "strict" and got["NoNewPrivileges"] == "yes", name
        assert got["ExecStart"].startswith("/opt/carmi/venv/bin/python -m services."), name


def test_only_the_ultrasonic_unit_sees_the_serial_port():
    units = systemd.render_units(systemd.load_topology())
    sonar = settings(units["carmi-ultrasonic.service"])
    assert ("SupplementaryGroups", "dialout") in sonar
    assert ("DeviceAllow", "char-ttyACM rw") in sonar
    assert ("DevicePolicy", "closed") in sonar
    kinect = dict(settings(units["carmi-kinect.service"]))
    assert kinect["PrivateDevices"] == "yes" and "SupplementaryGroups" not in kinect
    assert kinect["ExecStart"] == (
        "/opt/carmi/venv/bin/python -m services.kinect --zenoh-config /etc/carmi/zenoh.json5"
        " --robot ${CARMI_ROBOT} --realtime --config /etc/carmi/kinect.toml"
    )
    assert "--port /dev/carmi-board" in dict(sonar)["ExecStart"]


def test_every_service_command_parses_with_the_service_parser():
    # The units must not pass an option the service shells refuse.
    from services.common.launch import service_parser

    for name in systemd.robot_services(systemd.load_topology()):
        argv = systemd.service_command(name, "python").split()[3:]
        args = service_parser(name).parse_args([a.replace("${CARMI_ROBOT}", "r") for a in argv])
        assert (args.zenoh_config, args.robot, args.realtime) == (
            "/etc/carmi/zenoh.json5",
            "r",
            True,
        )


def test_percent_is_escaped():
    assert systemd.escape("50% duty") == "50%% duty"


@pytest.mark.skipif(not os.access(ANALYZE, os.X_OK), reason="systemd-analyze not installed")
def test_systemd_analyze_verify_accepts_every_unit(tmp_path):
    # verify insists that ExecStart's binary exists: point it at an executable stub.
    stub = tmp_path / "venv" / "python"
    stub.parent.mkdir()
    stub.write_text("#!/bin/sh\nexit 0\n")
    stub.chmod(0o755)
    out = tmp_path / "units"
    systemd.write_units(out, systemd.render_units(systemd.load_topology(), python=str(stub)))
    paths = sorted(str(p) for p in out.iterdir())
    done = subprocess.run(
        [ANALYZE, "verify", "--man=no", *paths], capture_output=True, text=True, timeout=60
    )
    # verify exits 0 on unknown keys and bad values, but says so on stderr.
    assert (done.returncode, done.stderr) == (0, "")


@pytest.mark.skipif(not os.access(ANALYZE, os.X_OK), reason="systemd-analyze not installed")
def test_systemd_analyze_verify_catches_a_bad_unit(tmp_path):
    # The check above can fail: a typo in a key is reported.
    bad = tmp_path / "carmi-bad.service"
    bad.write_text("[Service]\nType=notify\nExecStart=/bin/true\nWatchdogSecs=5\n")
    done = subprocess.run([ANALYZE, "verify", "--man=no", str(bad)], capture_output=True, text=True)
    assert "WatchdogSecs" in done.stderr


@pytest.mark.skipif(not os.access(ANALYZE, os.X_OK), reason="systemd-analyze not installed")
def test_every_unit_is_well_hardened(tmp_path):
    # systemd's exposure score runs 0 (locked down) .. 10 (unprotected); 2.0 is "OK".
    stub = tmp_path / "python"
    stub.write_text("#!/bin/sh\n")
    stub.chmod(0o755)
    units = systemd.render_units(systemd.load_topology(), python=str(stub))
    paths = systemd.write_units(tmp_path / "units", units)
    for path in paths:
        if path.suffix != ".service":
            continue
        done = subprocess.run(
            [ANALYZE, "security", "--offline=yes", "--threshold=20", "--no-pager", str(path)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        score = done.stdout.strip().splitlines()[-1]
        assert done.returncode == 0, score


def unit_sched(units: dict, unit: str) -> tuple[str, int]:
    got = dict(settings(units[unit]))
    return got["CPUSchedulingPolicy"], int(got.get("CPUSchedulingPriority", 0))


def test_each_unit_runs_in_its_topology_tier_and_the_router_above_all():
    topology = systemd.load_topology()
    units = systemd.render_units(topology)
    tiers = {}
    for name in systemd.robot_services(topology):
        tiers[name] = unit_sched(units, systemd.unit_name(name))
        want = topology["service"][name].get("sched", "fifo:10")
        assert ":".join(str(x) for x in tiers[name]).removesuffix(":0") == want, name
        # what the unit sets the service cannot raise itself above
        assert dict(settings(units[systemd.unit_name(name)]))["RestrictRealtime"] == "yes", name
    reflex = ("ircam", "airmt", "locker", "statemachine", "ultrasonic")
    router = unit_sched(units, "carmi-router.service")
    assert router == ("fifo", 20)
    assert all(tiers[n] == ("fifo", 15) for n in reflex)
    assert tiers["kinect"] == tiers["decider"] == ("fifo", 10)
    assert tiers["mapper"] == ("fifo", 5) and tiers["preview"] == ("other", 0)


def test_a_bad_sched_in_the_topology_is_refused_naming_the_service():
    text = (REPO / "services" / "topology.toml").read_text()
    bad = text.replace('sched = "fifo:5"', 'sched = "fifo:500"', 1)
    with pytest.raises(ValueError, match="service mapper: .*priority 1-99"):
        parse_topology(bad)
