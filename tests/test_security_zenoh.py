"""The bus's transport security from the zenoh pip package alone (no router): the
example configs in configs/zenoh/ work as ``--zenoh-config`` files between two sessions
on loopback, built exactly as a companion builds its config (file, then overrides), and
a session with a wrong password, no credentials, or no certificate from the swarm's CA
is refused. Refusals are shown with client-mode sessions, which fail at once instead
of retrying in the background as peers do, so nothing here waits for a non-event."""
from __future__ import annotations

import json
import shutil
import subprocess

import pytest
import zenoh
from companion_support import REPO, free_port, swarm_id, wait_for

from companion.bus_node import ZenohOptions, zenoh_config

USRPWD = REPO / "configs" / "zenoh" / "usrpwd.json5"
MTLS = REPO / "configs" / "zenoh" / "mtls.json5"


def _config(file, listen=(), connect=()):
    """What formation-companion --zenoh-config FILE --zenoh-listen/--zenoh-connect builds."""
    return zenoh_config(ZenohOptions(config_file=str(file), listen=list(listen),
                                     connect=list(connect), multicast=False), 1.0)


def _client(file, endpoint, **overrides):
    cfg = zenoh.Config.from_file(str(file))
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    for key, value in overrides.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def _delivers(listen_cfg, connect_cfg) -> None:
    """A put from the connecting session reaches the listening one."""
    key = f"swarm/{swarm_id()}/vehicle/1/state"
    with zenoh.open(listen_cfg) as a, zenoh.open(connect_cfg) as b:
        sub = a.declare_subscriber(key, zenoh.handlers.RingChannel(16))
        try:
            def got():
                b.put(key, b"hello")          # repeated until the route is up
                s = sub.try_recv()
                return s is not None and s.payload.to_bytes() == b"hello"
            wait_for(got, 5.0, "a sample across the authenticated link")
        finally:
            sub.undeclare()


def _refused(cfg) -> str:
    with pytest.raises(zenoh.ZError) as e:
        zenoh.open(cfg).close()
    return str(e.value)


def test_user_password_between_two_peers_and_wrong_password_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # the example's relative dictionary_file
    (tmp_path / "swarm_users.txt").write_text("swarm:change-me\n")
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(_config(USRPWD, listen=[ep])) as listener:
        with zenoh.open(_client(USRPWD, ep)) as good:                 # the right password
            assert listener.info.zid() in good.info.peers_zid()
        assert "Unable to connect" in _refused(
            _client(USRPWD, ep, **{"transport/auth/usrpwd/password": "wrong"}))
        assert "Unable to connect" in _refused(
            _client(USRPWD, ep, **{"transport/auth/usrpwd/user": "mallory"}))
        plain = zenoh.Config()                                        # no credentials
        plain.insert_json5("mode", '"client"')
        plain.insert_json5("connect/endpoints", json.dumps([ep]))
        assert "Unable to connect" in _refused(plain)
    # Two peers, as companions run: a state goes across.
    ep2 = f"tcp/127.0.0.1:{free_port()}"
    _delivers(_config(USRPWD, listen=[ep2]), _config(USRPWD, connect=[ep2]))


def _openssl(*args, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def _make_ca_and_node(d, prefix: str = "") -> None:
    """A CA and one node certificate it signs (for 127.0.0.1), as docs/security.md shows."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl("req", "-x509", *ec, "-keyout", f"{prefix}ca_key.pem", "-out", f"{prefix}ca.pem",
             "-days", "1", "-subj", "/CN=swarm-ca", cwd=d)
    _openssl("req", *ec, "-keyout", f"{prefix}node_key.pem", "-out", f"{prefix}node.csr",
             "-subj", "/CN=swarm-node", cwd=d)
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n"
                               "basicConstraints=CA:FALSE\n"
                               "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", f"{prefix}node.csr", "-CA", f"{prefix}ca.pem", "-CAkey",
             f"{prefix}ca_key.pem", "-CAcreateserial", "-out", f"{prefix}node_cert.pem",
             "-days", "1", "-extfile", "ext.cnf", cwd=d)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_mutual_tls_between_two_peers_and_strangers_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # the example's relative certificate paths
    _make_ca_and_node(tmp_path)
    _make_ca_and_node(tmp_path, prefix="rogue_")            # another CA, another node
    ep = f"tls/127.0.0.1:{free_port()}"
    listen_cfg = _config(MTLS, listen=[ep])
    with zenoh.open(listen_cfg) as listener:
        with zenoh.open(_client(MTLS, ep)) as good:
            assert listener.info.zid() in good.info.peers_zid()
        tls = "transport/link/tls/"
        # A certificate the swarm's CA did not sign.
        _refused(_client(MTLS, ep, **{tls + "connect_private_key": "rogue_node_key.pem",
                                      tls + "connect_certificate": "rogue_node_cert.pem"}))
        # No client certificate at all (TLS without mTLS).
        no_cert = zenoh.Config()
        no_cert.insert_json5("mode", '"client"')
        no_cert.insert_json5("connect/endpoints", json.dumps([ep]))
        no_cert.insert_json5(tls + "root_ca_certificate", '"ca.pem"')
        _refused(no_cert)
        # Plain TCP to the TLS port.
        plain = zenoh.Config()
        plain.insert_json5("mode", '"client"')
        plain.insert_json5("connect/endpoints", json.dumps([ep.replace("tls/", "tcp/")]))
        _refused(plain)
    ep2 = f"tls/127.0.0.1:{free_port()}"
    _delivers(_config(MTLS, listen=[ep2]), _config(MTLS, connect=[ep2]))
