"""Which Zenoh runtimes a process asks for (companion.bus_node, swarm.run.router): one rx
worker more than the links that can go silent at once (tests/test_silent_host.py flies
the reason)."""
from __future__ import annotations

import pytest

from companion.bus_node import (
    ZenohOptions,
    rx_workers_for,
    use_companion_runtime,
    use_zenoh_runtime,
    zenoh_config,
    zenoh_runtime,
)
from swarm.cli import main


def _cfg(mode):
    return zenoh_config(ZenohOptions(mode=mode, multicast=False), 1.0)


def test_a_client_has_one_link_a_peer_one_per_other_member():
    assert rx_workers_for(_cfg("client"), 31) == 1          # the router's link alone
    assert rx_workers_for(_cfg("peer"), 31) == 31           # 30 others + 1
    assert rx_workers_for(_cfg(None), 5) == 5               # no mode given: a peer
    assert rx_workers_for(_cfg("peer"), 1) == 2             # alone: never fewer than 2
    # A config file that names no mode is a peer too (Zenoh's default).
    assert rx_workers_for(zenoh_config(ZenohOptions(config_file="configs/zenoh/usrpwd.json5"),
                                       1.0), 7) == 7


def test_runtime_strings():
    assert zenoh_runtime(3) == ("(app: (worker_threads: 1), acc: (handover: app), "
                                "tx: (handover: app), net: (handover: app), "
                                "rx: (worker_threads: 3))")
    assert zenoh_runtime(1) == ("(app: (worker_threads: 1), acc: (handover: app), "
                                "tx: (handover: app), net: (handover: app), "
                                "rx: (handover: app))")
    assert zenoh_runtime(32, one_worker=False) == "(rx: (worker_threads: 32))"
    with pytest.raises(ValueError, match="rx_workers 0"):
        zenoh_runtime(0)


def test_the_users_zenoh_runtime_wins():
    env: dict[str, str] = {}
    assert use_companion_runtime(_cfg("client"), 9, env) == zenoh_runtime(1)
    assert env == {"ZENOH_RUNTIME": zenoh_runtime(1)}
    mine = {"ZENOH_RUNTIME": "()"}
    assert use_zenoh_runtime(zenoh_runtime(5), mine) == "()"
    assert mine == {"ZENOH_RUNTIME": "()"}


@pytest.mark.parametrize("n", ["1", "1025"])
def test_router_refuses_rx_workers_out_of_range(n, capsys, monkeypatch):
    monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    assert main(["router", "--listen", "tcp/127.0.0.1:0", "--rx-workers", n]) == 2
    err = capsys.readouterr().err
    assert f"--rx-workers {n}: expected 2..1024" in err and "Traceback" not in err
