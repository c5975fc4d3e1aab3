"""router-tls.json5: the same users and ACL as router.json5, over TLS with our own certificates."""

import shutil
import subprocess
import time

import pytest
import zenoh

from services.common.bus import build_config
from services.ops.acl_probe import (
    MONITOR,
    ROUTER_CONFIG,
    ROUTER_TLS_CONFIG,
    SERVICES,
    client,
    free_port,
    start_router,
    stop,
    write_dictionary,
)

OPENSSL = shutil.which("openssl")
EC = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]


def openssl(*args, cwd):
    subprocess.run([OPENSSL, *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_certificates(directory):
    """A throw-away CA and a router certificate for 127.0.0.1 signed by it."""
    openssl("req", "-x509", *EC, "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=carmi test CA", "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign", cwd=directory)  # fmt: skip
    openssl("req", *EC, "-keyout", "router-key.pem", "-out", "router.csr",
            "-subj", "/CN=carmi-router", cwd=directory)  # fmt: skip
    (directory / "ext.cnf").write_text(
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
        "extendedKeyUsage=serverAuth\n"
    )
    openssl("x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
            "-CAcreateserial", "-out", "router-cert.pem", "-days", "2", "-extfile", "ext.cnf",
            cwd=directory)  # fmt: skip
    return directory


@pytest.fixture(scope="module")
def tls_router(tmp_path_factory):
    if OPENSSL is None:
        pytest.skip("openssl CLI not installed (deploy/apt.txt lists it)")
    certs = make_certificates(tmp_path_factory.mktemp("tls"))
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    cfg = [
        f'transport/link/tls/listen_private_key:"{certs / "router-key.pem"}"',
        f'transport/link/tls/listen_certificate:"{certs / "router-cert.pem"}"',
    ]
    proc = start_router(ROUTER_TLS_CONFIG, endpoint, write_dictionary(certs), cfg)
    trust = [f'transport/link/tls/root_ca_certificate:"{certs / "ca.pem"}"']
    yield endpoint, port, trust
    assert stop(proc) == 0


def test_tls_config_has_the_same_users_and_rules_as_the_tcp_one():
    tcp, tls = build_config(ROUTER_CONFIG), build_config(ROUTER_TLS_CONFIG)
    for key in ("access_control", "transport/auth", "scouting", "mode"):
        assert tcp.get_json(key) == tls.get_json(key), key
    assert tls.get_json("listen/endpoints") == '["tls/127.0.0.1:7448"]'


def test_services_reach_a_monitor_over_tls_and_not_back(tls_router):
    endpoint, _, trust = tls_router
    at_monitor, at_services = [], []
    with (
        client(endpoint, *MONITOR, cfg=trust) as mon,
        client(endpoint, *SERVICES, cfg=trust) as svc,
    ):
        mon.declare_subscriber("carmi/**", lambda s: at_monitor.append(s.payload.to_bytes()))
        svc.declare_subscriber("carmi/**", lambda s: at_services.append(s.payload.to_bytes()))
        time.sleep(0.5)
        svc.put("carmi/carmi/statemachine/state", b"tls")
        mon.put("carmi/carmi/cmd/drive", b"from the monitor")  # dropped by the router's ACL
        time.sleep(0.5)
    # each session also hears its own puts locally, without the router
    assert sorted(at_monitor) == [b"from the monitor", b"tls"]
    assert at_services == [b"tls"]


def test_a_client_that_does_not_trust_the_ca_is_refused(tls_router):
    endpoint, _, _ = tls_router
    with pytest.raises(zenoh.ZError):
        client(endpoint, *MONITOR).close()


def test_plain_tcp_to_the_tls_port_is_refused(tls_router):
    _, port, trust = tls_router
    with pytest.raises(zenoh.ZError):
        client(f"tcp/127.0.0.1:{port}", *MONITOR, cfg=trust).close()
