"""The bus as a radio: what a vehicle's radio does to the bus frames it sends and hears.

A scenario's ``[radio]`` table (read by every companion from the scenario it flies;
docs/scenarios.md, "[radio]") names a class and, optionally, overrides:

    [radio]
    class = "wifi_mesh"          # "ideal" (no model: today's bus), "wifi_mesh", "sik_57k6"
    drop = 0.2                   # fraction of states lost on each link, 0..1 (< 1)
    latency_ms = 150.0           # each heard state arrives this late, +- jitter_ms (uniform)
    jitter_ms = 5.0              # <= latency_ms
    bandwidth_Bps = 2000.0       # the vehicle's transmit budget, bytes/s (default: its
                                 # share of the class's channel, below)
    queue_max_s = 0.25           # a state finding more than this much of the budget queued
                                 # ahead of it is lost
    seed = 0                     # the link from vehicle J to vehicle K draws from
                                 # default_rng([seed, K, J])

Where each effect is applied (the companion's own bus session, companion.bus_node):

- Sending: every state the companion puts pays its size plus the class's per-frame
  overhead into a token bucket of ``bandwidth_Bps`` (``Shaper``). A state that finds
  too few tokens waits in the radio's queue, and is lost if what waits ahead of it
  would take longer than ``queue_max_s`` to send; queued states go out when their time
  comes.
- Hearing: each state from a peer is lost with probability ``drop`` and otherwise held
  ``latency_ms + jitter_ms * U(-1, 1)`` before the companion's checks see it, each link
  (sender, receiver) drawing on its own generator, so what one link does depends on
  neither the order states of several peers arrive in nor how many peers there are.
- Time: the vehicle's clock (its fixes' UTC, on which the states are stamped), so a run
  at x2 sees the same radio, in simulated seconds, as one at x1; frames are released
  on the companion's next turn after their time (a fix every 20 ms at 50 Hz).
- Not modelled: liveliness tokens and Zenoh's own keep-alives (its control plane), and
  what goes to the ground (the summary and the status: the launcher and ground tools
  are not behind a vehicle's radio here; in the air they ride the telemetry link).

What the run saw (``LossMeter``): per peer, states missing by sequence number (lost on
the air, in the sender's queue, refused as replays after a reordering) and the age of
each state the checks took, by the receiver's clock; in the companion's status
(``radio_*`` counters) and the launcher's radio.json and metrics.json.

Classes (sources in docs/references.md, "Radios"): the channel is the air the swarm
shares, so a vehicle's default budget is ``channel_Bps / swarm size`` (capped by
``port_Bps``, the serial port into the radio, if it has one).
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from messages import run_folder
from messages.config import ConfigError, Section

IDEAL = "ideal"
RADIO_FILE = run_folder.RADIO  # a distributed run folder's: the radio, its seed, what was seen
QUEUE_MAX_S = 0.25     # half the controller's max_state_age_s default: a state queued
                       # longer is of little use to anyone
BURST_S = 0.1          # the bucket's depth, as time of the budget: one TDM window of SiK
MAX_GAP_STATES = 50    # a longer run of missing states is a peer out of hearing (outside
                       # our interest), not loss: 0.2 ** 50 never happens by chance


@dataclass(frozen=True)
class RadioClass:
    name: str
    channel_Bps: float         # payload bytes/s the whole swarm shares on the air
    port_Bps: float | None     # the vehicle's own port into its radio, if slower
    overhead_B: int            # per frame, below our payload (radio, IP, Zenoh headers)
    drop: float
    latency_ms: float
    jitter_ms: float
    source: str                # where the numbers come from (docs/references.md)


CLASSES = {
    # 802.11 OFDM's lowest mandatory rate, 6 Mbit/s (what a mesh falls back to at range),
    # of which about half carries payload once contention, preambles and ACKs are paid;
    # 90 B a frame: 802.11 MAC 24 + mesh control 6 + LLC/SNAP 8 + FCS 4 + IPv4 20 + TCP 20
    # + Zenoh ~8. One hop at the lowest rate: ~10 ms with retries, +-5 ms.
    "wifi_mesh": RadioClass("wifi_mesh", 6e6 / 8 * 0.5, None, 90, 0.01, 10.0, 5.0,
                            "802.11s mesh at the 6 Mbit/s OFDM rate"),
    # SiK firmware defaults (ArduPilot/SiK parameters.c): AIR_SPEED 64 (kbit/s, the air
    # all radios of one NETID share by TDM), SERIAL_SPEED 57 (57 600 baud, 8N1: 5 760
    # B/s into the radio), ECC 0, MAX_WINDOW 131 ms (the longest a radio holds the air).
    # 20 B a frame: SiK's packet header and Zenoh's serial framing. A frame waits for
    # the others' windows: 130 +- 65 ms.
    "sik_57k6": RadioClass("sik_57k6", 64e3 / 8, 57600 / 10, 20, 0.02, 130.0, 65.0,
                           "SiK telemetry radio, firmware defaults"),
}
CLASS_NAMES = (IDEAL, *CLASSES)


@dataclass(frozen=True)
class Radio:
    """A class resolved for one swarm: what each companion applies."""
    kind: str
    drop: float
    latency_s: float
    jitter_s: float
    bandwidth_Bps: float
    overhead_B: int
    queue_max_s: float
    seed: int

    def as_dict(self) -> dict:
        return {"class": self.kind, "drop": self.drop, "latency_ms": 1e3 * self.latency_s,
                "jitter_ms": 1e3 * self.jitter_s, "bandwidth_Bps": self.bandwidth_Bps,
                "overhead_B": self.overhead_B, "queue_max_s": self.queue_max_s,
                "seed": self.seed}


def share_Bps(cls: RadioClass, swarm_size: int) -> float:
    """A vehicle's default budget: its share of the channel, capped by its port."""
    share = cls.channel_Bps / max(1, swarm_size)
    return share if cls.port_Bps is None else min(share, cls.port_Bps)


def load_radio(sec: Section, swarm_size: int) -> Radio | None:
    """The ``[radio]`` table (an empty Section when absent); None for no model."""
    if not sec.table:
        return None
    kind = sec.string("class", choices=CLASS_NAMES)
    if kind == IDEAL:
        sec.check_no_unknown()       # "ideal" with a loss or a budget means two things
        return None
    cls = CLASSES[kind]
    drop = sec.number("drop", cls.drop, lo=0.0)
    if drop >= 1.0:
        raise ConfigError(f"{sec.where}.drop = {drop!r}: expected a fraction in [0, 1) "
                          "(1 is no radio at all)")
    latency = sec.number("latency_ms", cls.latency_ms, lo=0.0, hi=10_000.0)
    jitter = sec.number("jitter_ms", min(cls.jitter_ms, latency), lo=0.0)
    if jitter > latency:
        raise ConfigError(f"{sec.where}.jitter_ms = {jitter!r}: expected <= latency_ms = "
                          f"{latency!r} (a state cannot arrive before it is sent)")
    bandwidth = sec.number("bandwidth_Bps", share_Bps(cls, swarm_size), lo=100.0, hi=1e9)
    queue_max = sec.number("queue_max_s", QUEUE_MAX_S, lo=0.0, hi=10.0)
    seed = sec.integer("seed", 0, lo=0, hi=2 ** 63 - 1)
    sec.check_no_unknown()
    return Radio(kind, drop, latency / 1e3, jitter / 1e3, bandwidth, cls.overhead_B,
                 queue_max, seed)


class Shaper:
    """A token bucket of ``rate_Bps`` holding at most ``burst_B``, with a queue: a frame
    that finds fewer tokens than its size waits until they have accrued (the tokens go
    into debt by its size), unless more than ``queue_B`` bytes already wait ahead of it
    (a debt beyond ``queue_B``): then it is lost. ``offer`` returns the wait in seconds,
    its own air time included, or None."""

    def __init__(self, rate_Bps: float, burst_B: float, queue_B: float):
        if not rate_Bps > 0:
            raise ValueError(f"rate_Bps {rate_Bps}: expected > 0")
        self.rate_Bps, self.burst_B, self.queue_B = rate_Bps, burst_B, queue_B
        self.tokens_B = burst_B
        self._t_s: float | None = None

    def offer(self, t_s: float, size_B: float) -> float | None:
        if self._t_s is None or t_s > self._t_s:     # a clock that steps back accrues nothing
            if self._t_s is not None:
                self.tokens_B = min(self.burst_B,
                                    self.tokens_B + (t_s - self._t_s) * self.rate_Bps)
            self._t_s = t_s
        if self.tokens_B >= size_B - 1e-9:      # float sums of the accrual: a nanobyte is none
            self.tokens_B -= size_B
            return 0.0
        if -self.tokens_B > self.queue_B + 1e-9:   # the bytes queued ahead of it
            return None
        wait_s = (size_B - self.tokens_B) / self.rate_Bps   # until its last byte is paid
        self.tokens_B -= size_B
        return wait_s


def link_fate(rng: np.random.Generator, drop: float, latency_s: float,
              jitter_s: float) -> float | None:
    """One heard frame on one link: None if lost, else its delay (s). Two draws always,
    in this order, so one link's sequence of draws does not depend on its outcomes."""
    lost = rng.random() < drop
    delay = latency_s + jitter_s * (2.0 * rng.random() - 1.0)
    return None if lost else max(0.0, delay)


class HoldQueue:
    """Frames held until their arrival time, released oldest arrival first."""

    def __init__(self) -> None:
        self._heap: list = []
        self._n = 0

    def push(self, arrival_s: float, item) -> None:
        self._n += 1
        heapq.heappush(self._heap, (arrival_s, self._n, item))

    def due(self, now_s: float) -> list:
        out = []
        while self._heap and self._heap[0][0] <= now_s + 1e-9:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def __len__(self) -> int:
        return len(self._heap)


class LossMeter:
    """What a receiver saw: states missing by sequence number, and the ages of those it
    took. A state older than the newest seen from its sender arrived late: it was
    counted missing and is not."""

    def __init__(self) -> None:
        self.newest: dict[int, int] = {}
        self.lost = 0
        self.heard = 0
        self.age_ms_sum = 0

    def took(self, sysid: int, seq: int, age_s: float) -> None:
        self.heard += 1
        if math.isfinite(age_s) and 0.0 < age_s < 60.0:
            self.age_ms_sum += int(round(1e3 * age_s))
        last = self.newest.get(sysid)
        if last is None:
            self.newest[sysid] = seq
        elif seq > last:
            if seq - last - 1 <= MAX_GAP_STATES:
                self.lost += seq - last - 1
            self.newest[sysid] = seq
        elif seq < last and self.lost > 0:
            self.lost -= 1

    @property
    def loss(self) -> float | None:
        n = self.lost + self.heard
        return self.lost / n if n else None

    @property
    def age_mean_ms(self) -> float | None:
        return self.age_ms_sum / self.heard if self.heard else None


class RadioPort:
    """One companion's radio: its shaper, its links' draws, its held frames, its meter.
    No sockets: companion.bus_node feeds it frames and the vehicle's clock."""

    def __init__(self, radio: Radio, sysid: int):
        self.radio, self.sysid = radio, sysid
        self._links: dict[int, np.random.Generator] = {}
        self.shaper = Shaper(radio.bandwidth_Bps, BURST_S * radio.bandwidth_Bps,
                             radio.queue_max_s * radio.bandwidth_Bps)
        self.tx_waiting = HoldQueue()
        self.rx_held = HoldQueue()
        self.meter = LossMeter()
        self.tx_dropped = 0
        self.link_lost = 0

    def send(self, t_s: float, frame_B: int) -> float | None:
        """The wait before a state of ``frame_B`` payload bytes is on the air, or None."""
        wait = self.shaper.offer(t_s, frame_B + self.radio.overhead_B)
        if wait is None:
            self.tx_dropped += 1
        return wait

    def link_rng(self, sender: int) -> np.random.Generator:
        """The draws of the link from ``sender`` to us: default_rng([seed, us, sender])."""
        rng = self._links.get(sender)
        if rng is None:
            rng = self._links[sender] = np.random.default_rng(
                [self.radio.seed, self.sysid, sender])
        return rng

    def hear(self, now_s: float, sender: int, item) -> None:
        r = self.radio
        delay = link_fate(self.link_rng(sender), r.drop, r.latency_s, r.jitter_s)
        if delay is None:
            self.link_lost += 1
        else:
            self.rx_held.push(now_s + delay, item)

    def counters(self) -> dict[str, int]:
        return {"radio_lost": self.meter.lost, "radio_heard": self.meter.heard,
                "radio_age_ms_sum": self.meter.age_ms_sum, "radio_tx_dropped": self.tx_dropped,
                "radio_link_lost": self.link_lost}


def seen(counters: dict[int, dict]) -> dict:
    """What the run's companions saw, from each one's last status counters: per vehicle
    and over the swarm, the fraction of peers' states missing and their mean age. The
    missing split by where they went: ``link_loss`` the radio's draws (link_fate),
    ``bus_loss`` the rest, lost before the radio (a sender that did not publish, a
    receiver behind its ring channels); ``loss`` is their sum."""
    per: dict[str, dict] = {}
    lost = heard = age_ms = dropped = link_lost = 0
    for sysid, c in sorted(counters.items()):
        meter = LossMeter()
        meter.lost, meter.heard, meter.age_ms_sum = (int(c.get("radio_lost", 0)),
                                                     int(c.get("radio_heard", 0)),
                                                     int(c.get("radio_age_ms_sum", 0)))
        per[str(sysid)] = {"lost": meter.lost, "heard": meter.heard, "loss": meter.loss,
                           "age_mean_ms": meter.age_mean_ms,
                           "tx_dropped": int(c.get("radio_tx_dropped", 0)),
                           "link_lost": int(c.get("radio_link_lost", 0))}
        lost, heard = lost + meter.lost, heard + meter.heard
        age_ms, dropped = age_ms + meter.age_ms_sum, dropped + per[str(sysid)]["tx_dropped"]
        link_lost += per[str(sysid)]["link_lost"]
    n = lost + heard
    return {"loss": lost / n if n else None, "age_mean_ms": age_ms / heard if heard else None,
            "link_loss": link_lost / n if n else None,
            "bus_loss": (lost - link_lost) / n if n else None,
            "lost": lost, "heard": heard, "link_lost": link_lost, "tx_dropped": dropped,
            "vehicles": per}


def merge_seen(hosts: list[dict]) -> dict:
    """The ``seen`` of several hosts' runs (each its own vehicles') as one swarm's."""
    counters = {int(s): {"radio_lost": v["lost"], "radio_heard": v["heard"],
                         "radio_age_ms_sum": round((v["age_mean_ms"] or 0.0) * v["heard"]),
                         "radio_tx_dropped": v["tx_dropped"],
                         "radio_link_lost": v.get("link_lost", 0)}
                for h in hosts for s, v in h["vehicles"].items()}
    return seen(counters)
