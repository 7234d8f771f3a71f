"""What feeds the watch page's server: a swarm's bus, a lockstep run, a run's tlogs.

    formation-swarm watch [SCENARIO] [--swarm ID] [--zenoh-connect EP] [--bus-key FILE]
    formation-swarm run SCENARIO --watch ...
    formation-swarm view RUN_DIR

Each feed draws a swarm.watch.model.Picture and serves it on a
swarm.watch.server.WatchServer, FRAME_HZ frames a second.

Live (``BusView``): a Zenoh session, a client of the given endpoint, that subscribes to
the swarm's ``summary``, ``status`` and liveliness keys and publishes nothing. With the
swarm key it checks each state's signature and marks it verified; a state it cannot
check (no key, or the key refuses it) is still drawn, marked unverified
(messages.bus.peek_state). Anything that is not a state, status or token of the
contract is dropped and counted (``drops``), never raised.

Over 400 lines: three feeds (a bus, a lockstep run, a run's tlogs) behind the one
interface the server takes, sharing its ticker and drop counters.
"""
from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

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
from swarm.watch.server import FRAME_HZ, WatchServer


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
