"""Hosts for a swarm spread over several machines, made of Linux network namespaces.

One router namespace and N host namespaces, each host joined to the router by a veth
pair on a /30 of its own (10.231.K.0/30: the router .1, host K .2). The addresses exist
only inside these namespaces; the router namespace does not forward IP, so a host
reaches the router and nothing else: traffic between hosts can only be routed by the
Zenoh router. Loopback is up in every namespace (a host's SITL and companions talk on
its own 127.0.0.1).

Names carry the test process's pid (``ffmh-<pid>-r``, ``fm<pid>h1``), so two runs never
collide, and a run that died without its teardown is recognised by its dead pid and
cleaned away by the next one. The fixture registers its finalizer before creating
anything, so the namespaces, their links and every process started in them go on every
exit path, a failed assertion included. Needs root (``ip netns``): without it the
tests fail and say so (CI runs as root).
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from repo_support import REPO

PREFIX = "ffmh"                  # namespaces: ffmh-<pid>-r, ffmh-<pid>-h<K>
LINK_PREFIX = "fm"               # veth ends: fm<pid>r<K> (router side), fm<pid>h<K>
SUBNET = "10.231"                # 10.231.K.0/30 for host K: exists only in our namespaces
ROUTER_PORT = 7447
STOP_GRACE_S = 5.0


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def require_netns() -> None:
    """Fail (never skip) with the reason when this machine cannot make namespaces."""
    if shutil.which("ip") is None:
        pytest.fail("the multi-host tests need iproute2's `ip` (apt-get install iproute2)")
    if os.geteuid() != 0:
        pytest.fail("the multi-host tests make Linux network namespaces (`ip netns add`): "
                    "run them as root (CI does)")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_leftovers() -> list[str]:
    """Namespaces and root-namespace links of earlier runs whose process is dead."""
    removed = []
    names = _ip("netns", "list", check=False).stdout.split()
    for name in names:
        m = re.fullmatch(rf"{PREFIX}-(\d+)-\w+", name)
        if m and not _pid_alive(int(m.group(1))):
            _ip("netns", "delete", name, check=False)
            removed.append(name)
    for line in _ip("-o", "link", "show", check=False).stdout.splitlines():
        m = re.search(rf"\d+: ({LINK_PREFIX}(\d+)[rh]\d+)[@:]", line)
        if m and not _pid_alive(int(m.group(2))):
            _ip("link", "delete", m.group(1), check=False)
            removed.append(m.group(1))
    return removed


@dataclass
class Host:
    k: int
    ns: str
    link: str                     # this host's end of its veth pair
    addr: str                     # its address
    router_addr: str              # the router's address on its link

    @property
    def router_endpoint(self) -> str:
        return f"tcp/{self.router_addr}:{ROUTER_PORT}"


@dataclass
class Namespaces:
    router_ns: str
    hosts: list[Host]
    procs: list[subprocess.Popen] = field(default_factory=list)
    files: list = field(default_factory=list)

    def spawn(self, ns: str, argv: list[str], log: Path) -> subprocess.Popen:
        """``argv`` inside namespace ``ns`` (``ip netns exec`` execs it: the pid is its
        own), in a process group of its own so teardown ends its children too."""
        f = open(log, "wb")
        self.files.append(f)
        p = subprocess.Popen(["ip", "netns", "exec", ns, *argv], stdout=f,
                             stderr=subprocess.STDOUT, cwd=REPO, start_new_session=True,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.procs.append(p)
        return p

    def python(self, ns: str, args: list[str], log: Path) -> subprocess.Popen:
        return self.spawn(ns, [sys.executable, *args], log)

    def set_link(self, host: Host, up: bool) -> None:
        _ip("-n", host.ns, "link", "set", host.link, "up" if up else "down")

    def link_is_up(self, host: Host) -> bool:
        """The link's administrative UP flag, as ``ip link`` shows it: <...,UP,...>."""
        out = _ip("-n", host.ns, "-o", "link", "show", host.link).stdout
        m = re.search(r"<([^>]*)>", out)
        return m is not None and "UP" in m.group(1).split(",")

    def stop_processes(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + STOP_GRACE_S
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:                      # the group: children a launcher left, if any
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            if p.poll() is None:
                p.wait()
        self.procs.clear()
        for f in self.files:
            f.close()
        self.files.clear()


def names_for(pid: int, n_hosts: int) -> tuple[str, list[str], list[tuple[str, str]]]:
    router = f"{PREFIX}-{pid}-r"
    hosts = [f"{PREFIX}-{pid}-h{k}" for k in range(1, n_hosts + 1)]
    links = [(f"{LINK_PREFIX}{pid}r{k}", f"{LINK_PREFIX}{pid}h{k}") for k in range(1, n_hosts + 1)]
    return router, hosts, links


def build(pid: int, n_hosts: int) -> Namespaces:
    """The namespaces and links (module doc). Each veth pair is made with both ends
    already in their namespaces: nothing of ours ever sits in the root namespace."""
    router, host_names, links = names_for(pid, n_hosts)
    for ns in (router, *host_names):
        _ip("netns", "add", ns)
        _ip("-n", ns, "link", "set", "lo", "up")
    hosts = []
    for k, (ns, (r_end, h_end)) in enumerate(zip(host_names, links), start=1):
        _ip("link", "add", r_end, "netns", router, "type", "veth", "peer", "name", h_end,
            "netns", ns)
        r_addr, h_addr = f"{SUBNET}.{k}.1", f"{SUBNET}.{k}.2"
        _ip("-n", router, "addr", "add", f"{r_addr}/30", "dev", r_end)
        _ip("-n", ns, "addr", "add", f"{h_addr}/30", "dev", h_end)
        _ip("-n", router, "link", "set", r_end, "up")
        _ip("-n", ns, "link", "set", h_end, "up")
        hosts.append(Host(k, ns, h_end, h_addr, r_addr))
    return Namespaces(router, hosts)


def remove(pid: int, n_hosts: int) -> list[str]:
    """Every namespace of this run (their veth ends go with them) and any link of ours
    left in the root namespace; what could not be removed."""
    router, host_names, links = names_for(pid, n_hosts)
    for ns in (router, *host_names):
        _ip("netns", "delete", ns, check=False)
    for r_end, h_end in links:
        _ip("link", "delete", r_end, check=False)   # only if one was left in the root
    left = set(_ip("netns", "list", check=False).stdout.split())
    return sorted({router, *host_names} & left)


@pytest.fixture(scope="module")
def three_hosts(request):
    """A router namespace and three host namespaces joined through it (module doc)."""
    require_netns()
    clean_leftovers()
    pid = os.getpid()
    holder: dict = {}

    def teardown() -> None:
        if "ns" in holder:
            holder["ns"].stop_processes()
        left = remove(pid, 3)
        assert not left, f"namespaces left behind: {left}"

    request.addfinalizer(teardown)     # before anything exists: a failed build is undone too
    try:
        holder["ns"] = build(pid, 3)
    except subprocess.CalledProcessError as e:
        pytest.fail(f"cannot build the test's network namespaces: {' '.join(e.cmd)}: "
                    f"{e.stderr.strip()}")
    yield holder["ns"]


PING_HZ = 25.0                   # a ping session's put rate: 40 ms between two pings


def ping_key(swarm_id: str, sysid: int | str) -> str:
    """Where ``ping`` puts: the test's own key, under the swarm's prefix ("*": all)."""
    return f"swarm/{swarm_id}/netns-test/ping/{sysid}"


def _watch(session, swarm_id: str, out: Path, stop_after_s: float) -> None:
    """Write every liveliness change of the swarm and every ping, one ``<wall UTC s>
    <PUT|DELETE|PING> <sysid>`` line each, flushed as it comes."""
    import zenoh

    from messages.bus import all_alive_selector, parse_key

    alive = session.liveliness().declare_subscriber(
        all_alive_selector(swarm_id), zenoh.handlers.FifoChannel(1024), history=True)
    pings = session.declare_subscriber(ping_key(swarm_id, "*"), zenoh.handlers.FifoChannel(4096))
    end = time.monotonic() + stop_after_s
    with open(out, "w") as f:
        print(f"{time.time():.3f} READY 0", file=f, flush=True)
        while time.monotonic() < end:
            got = False
            while (sample := alive.try_recv()) is not None:
                got = True
                key = parse_key(str(sample.key_expr))
                if key is not None:
                    kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
                    print(f"{time.time():.3f} {kind} {key.sysid}", file=f)
            while (sample := pings.try_recv()) is not None:
                got = True
                print(f"{time.time():.3f} PING {str(sample.key_expr).rsplit('/', 1)[1]}", file=f)
            f.flush()
            if not got:
                time.sleep(0.005)   # polling interval only: times are the samples'
    alive.undeclare()
    pings.undeclare()
    session.close()


def observe_liveliness(endpoint: str, swarm_id: str, out: Path, stop_after_s: float) -> None:
    """A Zenoh client of the router that writes what the bus itself saw of a host going
    away and coming back (``_watch``). Runs as a process inside the router's namespace
    (``python tests/netns_support.py observe ...``)."""
    import zenoh

    from companion.bus_node import ZenohOptions, zenoh_config

    _watch(zenoh.open(zenoh_config(ZenohOptions(connect=[endpoint], multicast=False,
                                                mode="client"), 1.0)),
           swarm_id, out, stop_after_s)


def peer_hub(listen: list[str], swarm_id: str, out: Path, stop_after_s: float,
             swarm_size: int) -> None:
    """A Zenoh peer listening on ``listen``, with the Zenoh runtimes a companion in a peer
    swarm of ``swarm_size`` runs (companion.bus_node), writing what it hears (``_watch``)."""
    import zenoh

    from companion.bus_node import ZenohOptions, use_companion_runtime, zenoh_config

    cfg = zenoh_config(ZenohOptions(listen=listen, multicast=False, mode="peer"), 1.0)
    use_companion_runtime(cfg, swarm_size)
    _watch(zenoh.open(cfg), swarm_id, out, stop_after_s)


def ping(endpoint: str, swarm_id: str, sysids: list[int]) -> None:
    """One Zenoh client session per sysid, each holding its liveliness token and putting
    on its ``ping_key`` at PING_HZ, until killed: the sessions of one host."""
    import zenoh

    from companion.bus_node import ZenohOptions, zenoh_config
    from messages.bus import alive_key

    sessions = [zenoh.open(zenoh_config(ZenohOptions(connect=[endpoint], multicast=False,
                                                     mode="client"), 1.0)) for _ in sysids]
    tokens = [s.liveliness().declare_token(alive_key(swarm_id, k)) for s, k in zip(sessions, sysids)]
    pubs = [s.declare_publisher(ping_key(swarm_id, k), express=True,
                                congestion_control=zenoh.CongestionControl.DROP)
            for s, k in zip(sessions, sysids)]
    print(f"pinging as {sysids}, {len(tokens)} tokens", flush=True)
    due = time.monotonic()
    while True:
        for pub in pubs:
            pub.put(b"ping")
        due += 1.0 / PING_HZ
        time.sleep(max(0.0, due - time.monotonic()))


def read_liveliness(path: Path) -> list[tuple[float, str, int]]:
    rows = []
    for line in path.read_text().splitlines():
        t, kind, sysid = line.split()
        rows.append((float(t), kind, int(sysid)))
    return rows


USAGE = """usage: netns_support.py observe ENDPOINT SWARM_ID OUT_FILE SECONDS
       netns_support.py hub ENDPOINT[,ENDPOINT...] SWARM_ID OUT_FILE SECONDS SWARM_SIZE
       netns_support.py ping ENDPOINT SWARM_ID SYSID..."""

if __name__ == "__main__":
    cmd, args = (sys.argv[1], sys.argv[2:]) if len(sys.argv) > 1 else ("", [])
    if cmd == "observe" and len(args) == 4:
        observe_liveliness(args[0], args[1], Path(args[2]), float(args[3]))
    elif cmd == "hub" and len(args) == 5:
        peer_hub(args[0].split(","), args[1], Path(args[2]), float(args[3]), int(args[4]))
    elif cmd == "ping" and len(args) >= 3:
        ping(args[0], args[1], [int(k) for k in args[2:]])
    else:
        sys.exit(USAGE)
