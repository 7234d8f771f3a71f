"""The watch page's server and what feeds it: a swarm's bus, a lockstep run, a run's tlogs.

    formation-swarm watch [SCENARIO] [--swarm ID] [--zenoh-connect EP] [--bus-key FILE]
    formation-swarm run SCENARIO --watch ...
    formation-swarm view RUN_DIR

One page (swarm/watch/page/index.html, package data, nothing fetched from outside:
these aircraft fly where there is no internet) served on 127.0.0.1 unless told
otherwise. The server is the standard library's ThreadingHTTPServer: the page needs
one stream of frames from the server (server-sent events: plain HTTP, the browser's
EventSource reconnects by itself) and a few control requests back (replay: play,
pause, speed, seek), for one or a few viewers; nothing there needs an event loop or
a dependency. Frames are JSON of swarm.watch.model.Picture, made FRAME_HZ times a
second by one thread however many viewers there are.

Live (``BusView``): a Zenoh session, a client of the given endpoint, that subscribes to
the swarm's ``summary``, ``status`` and liveliness keys and publishes nothing. With the
swarm key it checks each state's signature and marks it verified; a state it cannot
check (no key, or the key refuses it) is still drawn, marked unverified
(messages.bus.peek_state). Anything that is not a state, status or token of the
contract is dropped and counted (``drops``), never raised.

Over 500 lines: its split, the HTTP server from the live and replay feeds, waits for the
package layout of issue 30 (part 4), so that code moves once."""
from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import numpy as np
import orjson

from messages.bus import (
    BAD_SIGNATURE,
    UNSIGNED,
    all_alive_selector,
    all_status_selector,
    all_summaries_selector,
    check_state,
    check_swarm_id,
    decode_state,
    decode_status,
    parse_key,
    peek_state,
)
from messages.signing import BusSigner
from swarm.watch.model import NO_BUS_S, Picture, Seen

FRAME_HZ = 10.0           # frames a second to the page: the summaries' rate (messages.bus
                          # SUMMARY_RATE_HZ), each vehicle's newest dead-reckoned to the newest
KEEPALIVE_S = 5.0         # an SSE comment this often when nothing changes (proxies, and
                          # a viewer that left is noticed by the failed write)
PAGE = "index.html"
POLLED_S = 5.0            # /frame.json asked for this recently: someone is looking


def page_bytes() -> bytes:
    return resources.files("swarm.watch").joinpath("page", PAGE).read_bytes()


# ----------------------------------------------------------------------- the server

class _Board:
    """The newest frame, the run's info and its final result, for every viewer."""

    def __init__(self, info: dict):
        self.cond = threading.Condition()
        self.version = 0
        self.frame: bytes | None = None
        self.info = json.dumps(info, allow_nan=False).encode()
        self.final: bytes | None = None
        self.closed = False
        self.viewers = 0
        self.final_sent = 0
        self.polled_s = -math.inf      # when /frame.json was last asked for

    def put(self, frame: dict | None = None, final: dict | None = None) -> None:
        with self.cond:
            if frame is not None:
                # orjson: a 31-vehicle frame (15 kB) in 37 us against the standard
                # library's 305 us, ten times a second. A frame has no NaN or Inf to
                # refuse (its numbers go through _rows and _r, which make them null).
                self.frame = orjson.dumps(frame, option=orjson.OPT_SERIALIZE_NUMPY)
            if final is not None:
                self.final = json.dumps(final, allow_nan=False).encode()
            self.version += 1
            self.cond.notify_all()


class WatchServer:
    """The page on http://HOST:PORT/ (PORT 0: a free one): ``/`` the page, ``/events``
    the frames (SSE: events ``info``, ``frame``, ``final``), ``/frame.json`` the newest
    frame, ``POST /control`` a replay's commands (JSON: play, speed, seek_s)."""

    def __init__(self, info: dict, host: str = "127.0.0.1", port: int = 0,
                 control: Callable[[dict], None] | None = None):
        self.board = _Board(info)
        self.control = control
        self.page = page_bytes()
        board, server = self.board, self

        class Handler(_Handler):
            pass
        Handler.board, Handler.server_ref = board, server
        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="watch-http",
                                       kwargs={"poll_interval": 0.2}, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        name = host.decode() if isinstance(host, bytes) else str(host)
        return f"http://{name}:{port}/"

    def watched(self) -> bool:
        """Whether anyone looks (a viewer on /events, or /frame.json asked for in the
        last POLLED_S), or no frame was made yet (the first viewer gets one at once):
        frames are made only for someone."""
        b = self.board
        return b.viewers > 0 or b.frame is None or time.monotonic() - b.polled_s < POLLED_S

    def publish(self, frame: dict) -> None:
        self.board.put(frame=frame)

    def finish(self, final: dict, wait_s: float = 3.0) -> None:
        """Send the run's result, and give the viewers connected up to ``wait_s`` to
        have it written to them before the server goes."""
        self.board.put(final=final)
        deadline = time.monotonic() + wait_s
        with self.board.cond:
            while self.board.final_sent < self.board.viewers and time.monotonic() < deadline:
                self.board.cond.wait(0.05)

    def close(self) -> None:
        with self.board.cond:
            self.board.closed = True
            self.board.cond.notify_all()
        self.httpd.shutdown()
        self.httpd.server_close()


class _Handler(BaseHTTPRequestHandler):
    board: _Board
    server_ref: WatchServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):      # noqa: A002 - the base class's name
        pass                                     # a viewer's requests are not news

    def _send(self, body: bytes, ctype: str, status: int = 200) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):
        path = self.path.split("?")[0]
        if path in ("/", "/index.html"):
            self._send(self.server_ref.page, "text/html; charset=utf-8")
        elif path == "/frame.json":
            self.board.polled_s = time.monotonic()
            with self.board.cond:
                body = self.board.frame or b"null"
            self._send(body, "application/json")
        elif path == "/info.json":
            self._send(self.board.info, "application/json")
        elif path == "/events":
            self._events()
        else:
            self._send(b"not here\n", "text/plain", HTTPStatus.NOT_FOUND)

    def do_POST(self):
        if self.path != "/control" or self.server_ref.control is None:
            self._send(b"no such control\n", "text/plain", HTTPStatus.NOT_FOUND)
            return
        try:
            n = int(self.headers.get("Content-Length", "0"))
            if not 0 <= n <= 4096:
                raise ValueError("size")
            doc = json.loads(self.rfile.read(n) or b"{}")
            if not isinstance(doc, dict):
                raise ValueError("not an object")
            self.server_ref.control(doc)
        except (ValueError, TypeError) as e:
            self._send(f"bad control: {e}\n".encode(), "text/plain", HTTPStatus.BAD_REQUEST)
            return
        self._send(b"{}", "application/json")

    def _events(self) -> None:
        board = self.board
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        seen, sent_final = -1, False
        with board.cond:
            board.viewers += 1
        try:
            self.wfile.write(b"event: info\ndata: " + board.info + b"\n\n")
            while True:
                with board.cond:
                    if board.version == seen and not board.closed:
                        board.cond.wait(KEEPALIVE_S)
                    if board.closed:
                        return
                    changed = board.version != seen
                    seen, frame, final = board.version, board.frame, board.final
                out = b""
                if changed and frame is not None:
                    out += b"event: frame\ndata: " + frame + b"\n\n"
                if final is not None and not sent_final:
                    out += b"event: final\ndata: " + final + b"\n\n"
                self.wfile.write(out or b": still here\n\n")
                self.wfile.flush()
                if final is not None and not sent_final:
                    sent_final = True
                    with board.cond:
                        board.final_sent += 1
                        board.cond.notify_all()
        except (BrokenPipeError, ConnectionResetError, OSError):
            return
        finally:
            with board.cond:
                board.viewers -= 1
                if sent_final:
                    board.final_sent -= 1
                board.cond.notify_all()


def final_of(metrics: dict) -> dict:
    """What the page's result table shows of a run's metrics.json."""
    keys = ("settling_time_s", "distance_err_max_m", "azimuth_err_max_deg",
            "elevation_err_max_deg", "diff_speed_max_mps", "slot_err_max_m", "slot_err_rms_m",
            "leader", "leader_at_end", "left_formation_s")
    return {"passed": metrics.get("passed"), "failures": metrics.get("failures", []),
            "min_separation_m": metrics.get("min_separation_m"),
            "min_separation_t_s": metrics.get("min_separation_t_s"),
            "followers": {n: {k: f.get(k) for k in keys} for n, f in metrics.get("followers", {}).items()}}


def scene_info(scenario, mode: str, duration_s: float | None = None) -> dict:
    """The page's fixed facts: names, the formation graph, the collision radius."""
    graph = scenario.companion.graph if scenario is not None else None
    return {"mode": mode, "scenario": None if scenario is None else scenario.name,
            "duration_s": duration_s,
            "d_n_m": None if scenario is None else scenario.companion.params.d_n_m,
            "vehicles": [] if graph is None else
            [{"sysid": n.sysid, "name": n.name, "leader": n.leader} for n in graph.nodes]}


def picture_for(scenario) -> Picture:
    if scenario is None:
        return Picture(None)
    p = scenario.companion.params
    return Picture(scenario.companion.graph, p.d_n_m, p.slot_frame)


class Ticker:
    """Calls ``step`` FRAME_HZ times a second on its own thread until closed."""

    def __init__(self, step: Callable[[], None], hz: float = FRAME_HZ):
        self.step, self.period = step, 1.0 / hz
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="watch-frames", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        nxt = time.monotonic()
        while not self.stop.is_set():
            try:
                self.step()
            except Exception as e:  # noqa: BLE001 - the page must not take the run down
                self.error = e
                return
            nxt = max(nxt + self.period, time.monotonic())
            self.stop.wait(max(0.0, nxt - time.monotonic()))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)


# ----------------------------------------------------------------------- live: the bus

@dataclass
class Drops:
    """What a BusView refused, by why."""
    bad_key: int = 0           # a key outside the layout, or another swarm's
    bad_state: int = 0         # not one frame of the state contract
    replayed: int = 0          # signed with the key, but a duplicate or left of the replay window
    bad_status: int = 0
    unverified: int = 0        # states drawn without a signature check (not drops)
    unverified_ignored: int = 0   # states of less standing than the ones coming (_STANDING)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


# How much a state is worth: checked by the key, signed but not checked, unsigned.
_STANDING = {True: 2, False: 1, None: 0}


class BusView:
    """The swarm as its bus shows it: the newest summary, status and liveliness of each
    vehicle (``seen``), fed by ``take_*`` (which a Zenoh session's subscribers call
    through ``poll``; a test may call them with any bytes)."""

    def __init__(self, swarm_id: str, bus_key: bytes | None = None, clock=time.monotonic):
        self.swarm_id = check_swarm_id(swarm_id)
        self.signer = BusSigner(bus_key) if bus_key is not None else None
        self.clock = clock
        self.seen: dict[int, Seen] = {}
        self.statuses: dict = {}
        self.alive: dict[int, bool] = {}
        self.drops = Drops()
        self.lock = threading.Lock()
        self._session: Any = None
        self._subs: list = []

    # The decoders: what one sample of each key does to the view.
    def take_summary(self, key: str, data: bytes) -> None:
        k = self._key(key, "summary")
        if k is None:
            return
        verified: bool | None
        if self.signer is not None:
            st, why = check_state(data, self.swarm_id, k.sysid, self.signer)
            verified = True
            if st is None and why in (UNSIGNED, BAD_SIGNATURE):
                st, verified = peek_state(data, self.swarm_id), False
            elif st is None and why != "invalid":
                self.drops.replayed += 1
                return
        else:
            st, verified = decode_state(data, self.swarm_id, k.sysid), None
            if st is None:
                st, verified = peek_state(data, self.swarm_id), False
        if st is None or st.sysid != k.sysid:
            self.drops.bad_state += 1
            return
        if verified is False:
            self.drops.unverified += 1
        now = self.clock()
        with self.lock:
            old = self.seen.get(k.sysid)
            if old is not None and _STANDING[verified] < _STANDING[old.verified] \
                    and now - old.wall_s <= NO_BUS_S:
                # A vehicle the key vouches for is not moved by states it does not, nor
                # one whose states come signed by unsigned ones (a signed swarm sends none).
                self.drops.unverified_ignored += 1
                return
            # The codec's tuples as they are: the frame makes one array of them all.
            self.seen[k.sysid] = Seen(k.sysid, st.time_utc_s, st.pos_ned_m, st.vel_ned_mps,
                                      now, st.valid, verified, self.statuses.get(k.sysid),
                                      alive=self.alive.get(k.sysid, True))

    def _key(self, key: str, kind: str):
        """The parsed key if it is one of this swarm's of this kind, else None (counted)."""
        k = parse_key(key)
        if k is None or k.swarm_id != self.swarm_id or k.kind != kind:
            self.drops.bad_key += 1
            return None
        return k

    def take_status(self, key: str, data: bytes) -> None:
        k = self._key(key, "status")
        if k is None:
            return
        st = decode_status(data, self.swarm_id, k.sysid)
        if st is None:
            self.drops.bad_status += 1
            return
        with self.lock:
            self.statuses[k.sysid] = st
            if k.sysid in self.seen:
                self.seen[k.sysid].status = st

    def take_alive(self, key: str, present: bool) -> None:
        k = self._key(key, "alive")
        if k is None:
            return
        with self.lock:
            self.alive[k.sysid] = present
            if k.sysid in self.seen:
                self.seen[k.sysid].alive = present

    def snapshot(self) -> dict[int, Seen]:
        with self.lock:
            return {s: Seen(**v.__dict__) for s, v in self.seen.items()}

    # The session.
    def open(self, connect: list[str], lease_s: float = 1.0,
             config_file: str | None = None) -> "BusView":
        """A client of ``connect``; ``config_file``: a Zenoh config (TLS, user/password)
        under the endpoints, as a companion's --zenoh-config."""
        import zenoh

        from companion.bus_node import ZenohOptions, zenoh_config
        opts = ZenohOptions(config_file=config_file, connect=list(connect), multicast=False,
                            mode="client")
        try:
            self._session = zenoh.open(zenoh_config(opts, lease_s))
        except zenoh.ZError as e:
            raise RuntimeError(f"cannot join the bus at {', '.join(connect)}: {e} (is the "
                               "swarm's router or a companion listening there?)") from None
        ring = zenoh.handlers.RingChannel
        self._subs = [
            ("summary", self._session.declare_subscriber(all_summaries_selector(self.swarm_id),
                                                         handler=ring(2048))),
            ("status", self._session.declare_subscriber(all_status_selector(self.swarm_id),
                                                        handler=ring(512))),
            ("alive", self._session.liveliness().declare_subscriber(
                all_alive_selector(self.swarm_id), handler=ring(512), history=True)),
        ]
        return self

    def poll(self) -> None:
        import zenoh
        for kind, sub in self._subs:
            while (s := sub.try_recv()) is not None:
                key = str(s.key_expr)
                if kind == "alive":
                    self.take_alive(key, s.kind == zenoh.SampleKind.PUT)
                else:
                    data = s.payload.to_bytes()
                    (self.take_summary if kind == "summary" else self.take_status)(key, data)

    def close(self) -> None:
        for _, sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - closing on any path
                pass
        self._subs = []
        if self._session is not None:
            self._session.close()
            self._session = None


class LiveWatch:
    """A BusView drawn on a WatchServer: ``formation-swarm watch``, and a distributed
    ``run --watch`` (which calls ``attach`` once its bus is up)."""

    def __init__(self, scenario, swarm_id: str, bus_key: bytes | None, host: str, port: int,
                 lease_s: float = 1.0):
        self.view = BusView(swarm_id, bus_key)
        self.picture = picture_for(scenario)
        self.server = WatchServer(scene_info(scenario, "live"), host, port)
        self.lease_s = lease_s
        self.utc_start_s: float | None = None
        self.ticker: Ticker | None = None

    def attach(self, connect: list[str], utc_start_s: float | None = None,
               config_file: str | None = None) -> None:
        self.utc_start_s = utc_start_s
        self.view.open(connect, self.lease_s, config_file)
        self.ticker = Ticker(self.step)

    def step(self) -> None:
        self.view.poll()
        if not self.server.watched():
            return                    # nobody looks: no frame to make
        seen = self.view.snapshot()
        frame = self.picture.frame(seen, time.monotonic())
        if seen and frame["utc_s"] is not None:
            if self.utc_start_s is None:      # a swarm joined in flight: time since first seen
                self.utc_start_s = frame["utc_s"]
            frame["t_s"] = round(frame["utc_s"] - self.utc_start_s, 3)
        frame["drops"] = self.view.drops.as_dict()
        self.server.publish(frame)

    def close(self) -> None:
        if self.ticker is not None:
            self.ticker.close()
        self.view.close()
        self.server.close()


# ----------------------------------------------------------------------- lockstep

class LockstepWatch:
    """A lockstep run drawn as it flies, fed in-process each tick (``observe``), a frame
    every 1/FRAME_HZ simulated seconds; paced to ``speedup`` x the wall clock if given
    (else as fast as the machine goes)."""

    def __init__(self, scenario, host: str, port: int, speedup: float | None = None,
                 clock=time.monotonic):
        from swarm.report.metrics import formation_segments
        self.scenario = scenario
        self.picture = picture_for(scenario)
        self.server = WatchServer(scene_info(scenario, "lockstep", scenario.duration_s), host, port)
        self.segments = formation_segments(scenario)
        self.lost = {f.sysid: f.at_s for f in scenario.fault_plan.departures}
        self.speedup, self.clock = speedup, clock
        self.next_t = 0.0
        self.wall0: float | None = None

    def observe(self, t_s: float, fleet, modes) -> None:
        if t_s + 1e-9 < self.next_t:
            return
        self.next_t = t_s + 1.0 / FRAME_HZ
        now = self.clock()
        if self.wall0 is None:
            self.wall0 = now
        if self.speedup:
            ahead = self.wall0 + t_s / self.speedup - now
            if ahead > 0:
                time.sleep(ahead)
                now = self.clock()
        from sitl.modes import Mode
        graph = next(g for t0, g in reversed(self.segments) if t0 <= t_s + 1e-9)
        seen = {}
        for i, s in enumerate(self.scenario.sysids):
            gone = s in self.lost and t_s >= self.lost[s]
            leader = graph.node(s).leader if s in graph.sysids else None
            seen[s] = Seen(s, t_s, np.array(fleet.pos_ned_m[i]), np.array(fleet.vel_ned_mps[i]),
                           now - (1e9 if gone else 0.0), mode=Mode(int(modes[i])).name.lower(),
                           leader=leader)
        self.server.publish(self.picture.frame(seen, now, t_s))

    def close(self) -> None:
        self.server.close()


# ----------------------------------------------------------------------- replay

class ReplayClock:
    """Playback time: t advances at ``speed`` x the wall clock while playing, within
    [0, end]. Pure: every method takes the wall time."""

    def __init__(self, end_s: float, now_s: float, speed: float = 1.0, playing: bool = True):
        self.end_s = end_s
        self.speed = speed
        self.playing = playing
        self._t0, self._wall0 = 0.0, now_s

    def t(self, now_s: float) -> float:
        t = self._t0 + (self.speed * (now_s - self._wall0) if self.playing else 0.0)
        return min(max(t, 0.0), self.end_s)

    def _anchor(self, now_s: float) -> None:
        self._t0, self._wall0 = self.t(now_s), now_s

    def play(self, now_s: float) -> None:
        self._anchor(now_s)
        if self._t0 >= self.end_s:
            self._t0 = 0.0
        self.playing = True

    def pause(self, now_s: float) -> None:
        self._anchor(now_s)
        self.playing = False

    def set_speed(self, speed: float, now_s: float) -> None:
        if not (math.isfinite(speed) and 0.0 < speed <= 1000.0):
            raise ValueError(f"speed {speed!r}: expected a number in (0, 1000]")
        self._anchor(now_s)
        self.speed = speed

    def seek(self, t_s: float, now_s: float) -> None:
        if not math.isfinite(t_s):
            raise ValueError(f"seek_s {t_s!r}: expected a time in s")
        self._t0, self._wall0 = min(max(t_s, 0.0), self.end_s), now_s


class Replay:
    """A finished run from its tlogs alone (swarm.report.logs), played on a WatchServer."""

    def __init__(self, run_dir: Path, host: str, port: int, speed: float = 1.0,
                 clock=time.monotonic):
        from swarm.report.logs import first_stamp_us, read_run
        from swarm.report.metrics import formation_segments
        from swarm.report.run_report import SCENARIO_COPY
        from swarm.scenario import file as scenario_mod
        from swarm.scenario.overrides import Overrides
        self.run_dir = Path(run_dir)
        sc = scenario_mod.load(self.run_dir / SCENARIO_COPY,
                               overrides=Overrides.read(self.run_dir))   # run --set/--seed
        old = {}
        if (self.run_dir / "metrics.json").is_file():
            old = json.loads((self.run_dir / "metrics.json").read_text())
        sysids = old.get("vehicles") or sc.sysids
        missing = [s for s in sysids if not (self.run_dir / f"vehicle_{s}.tlog").is_file()]
        if missing:
            raise RuntimeError(f"{self.run_dir}: no vehicle_<sysid>.tlog for sysid(s) "
                               f"{', '.join(map(str, missing))}")
        self.tracks = read_run(self.run_dir, sysids, sc.companion.origin)
        empty = [s for s, tr in self.tracks.items() if len(tr.t_s) < 2]
        if empty:
            raise RuntimeError(f"{self.run_dir}: no position telemetry logged for sysid(s) "
                               f"{', '.join(map(str, empty))}")
        starts = [u for s in sysids if (u := first_stamp_us(self.run_dir / f"vehicle_{s}.tlog"))]
        self.utc_start_s = min(starts) / 1e6
        self.end_s = float(min(tr.t_s[-1] for tr in self.tracks.values()))
        self.scenario = sc
        self.segments = formation_segments(sc)
        self.lost = {f.sysid: f.at_s for f in sc.fault_plan.departures}
        self.clock = clock
        self.play = ReplayClock(self.end_s, clock(), speed)
        self.lock = threading.Lock()
        self.picture = picture_for(sc)
        info = scene_info(sc, "replay", self.end_s)
        info["run_dir"] = self.run_dir.name
        self.server = WatchServer(info, host, port, control=self.command)
        if old:
            self.server.board.put(final=final_of(old))
        self.ticker = Ticker(self.step)

    def command(self, doc: dict) -> None:
        now = self.clock()
        with self.lock:
            if "speed" in doc:
                self.play.set_speed(float(doc["speed"]), now)
            if "seek_s" in doc:
                self.play.seek(float(doc["seek_s"]), now)
            if doc.get("play") is True:
                self.play.play(now)
            elif doc.get("play") is False:
                self.play.pause(now)

    def seen_at(self, t_s: float, now_wall_s: float) -> dict[int, Seen]:
        """Every vehicle as its tlog has it at run time t_s (linear between records)."""
        graph = next(g for t0, g in reversed(self.segments) if t0 <= t_s + 1e-9)
        out = {}
        for s, tr in self.tracks.items():
            pos, vel = tr.at(np.array([t_s]))
            gone = s in self.lost and t_s >= self.lost[s]
            leader = graph.node(s).leader if s in graph.sysids else None
            out[s] = Seen(s, self.utc_start_s + t_s, pos[0], vel[0],
                          now_wall_s - (1e9 if gone else 0.0), leader=leader)
        return out

    def step(self) -> None:
        now = self.clock()
        with self.lock:
            t = self.play.t(now)
            playing, speed = self.play.playing, self.play.speed
        frame = self.picture.frame(self.seen_at(t, now), now, t)
        frame["replay"] = {"playing": playing and t < self.end_s, "speed": speed, "end_s": self.end_s}
        self.server.publish(frame)

    def close(self) -> None:
        self.ticker.close()
        self.server.close()
