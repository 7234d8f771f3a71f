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
from tls_support import deployed, make_ca_and_node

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


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_mutual_tls_between_two_peers_and_strangers_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # the example's relative certificate paths
    make_ca_and_node(tmp_path)
    make_ca_and_node(tmp_path, prefix="rogue_")            # another CA, another node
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


AIRCRAFT = REPO / "configs" / "zenoh" / "aircraft.json5"
GROUND_ROUTER = REPO / "configs" / "zenoh" / "ground_router.json5"


def _line(log, word: bytes, proc, what: str) -> None:
    wait_for(lambda: proc.poll() is not None or word in log.read_bytes(), 30.0, what)
    assert proc.poll() is None, log.read_text()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
@pytest.mark.timeout(60)
def test_router_and_watch_take_the_deployment_zenoh_configs_over_tls(tmp_path):
    """formation-swarm router --zenoh-config ground_router.json5 on a TLS endpoint; two
    sessions built from aircraft.json5 as a companion builds them meet through it; one
    without the swarm's certificate is refused; formation-swarm watch --zenoh-config
    joins, and without it cannot."""
    import sys
    make_ca_and_node(tmp_path)
    ep = f"tls/127.0.0.1:{free_port()}"
    router_cfg = deployed(GROUND_ROUTER, tmp_path)
    aircraft = deployed(AIRCRAFT, tmp_path, ep)
    log = tmp_path / "router.log"
    procs = []
    try:
        with log.open("wb") as out:
            procs.append(subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--listen",
                                           ep, "--zenoh-config", str(router_cfg)],
                                          stdout=out, stderr=subprocess.STDOUT, cwd=REPO))
        _line(log, b"listening on", procs[0], "the TLS router")
        _delivers(_config(aircraft), _config(aircraft))            # through the router
        no_cert = zenoh.Config()
        no_cert.insert_json5("mode", '"client"')
        no_cert.insert_json5("connect/endpoints", json.dumps([ep]))
        no_cert.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(tmp_path / "ca.pem")))
        _refused(no_cert)
        watch = [sys.executable, "-m", "swarm.cli", "watch", "--swarm", swarm_id(),
                 "--zenoh-connect", ep, "--port", "0"]
        wlog = tmp_path / "watch.log"
        with wlog.open("wb") as out:
            procs.append(subprocess.Popen(watch + ["--zenoh-config", str(aircraft)], stdout=out,
                                          stderr=subprocess.STDOUT, cwd=REPO))
        _line(wlog, b"watch: http://", procs[1], "the watcher on the TLS bus")
        plain = subprocess.run(watch, capture_output=True, text=True, timeout=30, cwd=REPO)
        assert plain.returncode == 1 and "cannot join the bus" in plain.stderr, plain.stderr
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)
    assert procs[0].returncode == 0, log.read_text()       # SIGTERM ends the router cleanly


def test_a_zenoh_config_is_for_a_run_over_several_hosts_and_must_be_a_zenoh_file(tmp_path, capsys):
    from swarm.cli import main
    scenario = str(REPO / "configs" / "paper_v5.toml")
    assert main(["run", scenario, "--zenoh-config", str(AIRCRAFT), "--out", str(tmp_path / "a")]) == 2
    assert "--zenoh-config: a run over several hosts needs --zenoh-connect" in capsys.readouterr().err
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    assert main(["router", "--listen", "tcp/127.0.0.1:0", "--zenoh-config", str(bad)]) == 2
    assert f"--zenoh-config {bad}" in capsys.readouterr().err
    assert main(["router", "--listen", "tcp/127.0.0.1:0", "--zenoh-config",
                 str(tmp_path / "none.json5")]) == 2
    assert "no such file" in capsys.readouterr().err
