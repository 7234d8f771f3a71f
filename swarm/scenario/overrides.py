"""A scenario's keys set on the command line, and one seed for every random process.

``formation-swarm run SCENARIO --set KEY=VALUE --seed K --scatter-m X`` and a campaign's
row K (swarm.campaign.rows) change the scenario the same way, here, before it is read:

- ``--set guidance.d_n_m=4`` sets one key of the file's document. KEY is dotted; a
  number indexes an array of tables (``vehicles.0.gps``, 0-based). VALUE is read as a
  TOML value (``4``, ``4.5``, ``true``, ``[1.0, 2.0, 3.0]``, ``"light"``), and as a bare
  string when it is not one (``turbulence=light``). The scenario's own readers then check
  the document as they check a file (swarm.scenario.file.load): a bad key or value is a
  ConfigError naming the ``--set`` that brought it.
- ``--seed K`` derives every random process's seed from K: navigation errors and
  turbulence (``[navigation] seed``, sitl.field), the radio (``[radio] seed``) and each
  seeded fault's (``[[faults]] seed``), and the start scatter. Each is the first 63 bits
  of numpy's SeedSequence(K, spawn_key=(stream, ...)): independent streams of one
  seed, the same on every machine and numpy release (SeedSequence hashes with a fixed
  algorithm, NEP 19). A ``--set`` of one of those seeds wins over the derived one.
- ``--scatter-m X`` moves each vehicle's start (``pos_ned_m``) by a draw of N(0, X^2) per
  axis from K's scatter stream.

A run folder keeps the scenario as the file says (``scenario.toml``) and, when any of
these was given, ``overrides.json``: ``report DIR`` reads the scenario through them.
"""
from __future__ import annotations

import copy
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from messages import run_folder
from messages.config import ConfigError
from swarm.scenario.faults import BusDrop, BusLatency, PositionNoise

OVERRIDES_FILE = run_folder.OVERRIDES
SEED_MAX = 2 ** 63 - 1
# SeedSequence spawn keys of the derived streams; a fault's is (FAULTS, its index).
NAVIGATION, RADIO, SCATTER, FAULTS, VARY = 0, 1, 2, 3, 4    # VARY: a campaign's draws
SEEDED_FAULTS = tuple(cls.kind for cls in (BusDrop, BusLatency, PositionNoise))
_SEGMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*|[0-9]+")


def derived_seed(seed: int, *stream: int) -> int:
    """Stream ``stream`` of ``seed``: 0..2^63-1, as every seed key of a scenario takes."""
    state = np.random.SeedSequence(seed, spawn_key=stream).generate_state(1, np.uint64)
    return int(state[0]) >> 1


def parse_value(text: str) -> Any:
    """A TOML value, or the text itself where it is not one (a bare word)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_set(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--set``: (dotted key, value)."""
    key, eq, text = item.partition("=")
    key = key.strip()
    if not eq or not key or not all(_SEGMENT.fullmatch(s) for s in key.split(".")):
        raise ConfigError(f"--set {item}: expected KEY=VALUE with a dotted scenario key "
                          "(e.g. guidance.d_n_m=4 or vehicles.0.gps=rtk)")
    return key, parse_value(text.strip())


def format_value(value: Any) -> str:
    """``value`` as a ``--set`` VALUE that reads back as the same value (repr of a float
    round-trips exactly, and is TOML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return value if _SEGMENT.fullmatch(value) else json.dumps(value)
    return json.dumps(value)


@dataclass(frozen=True)
class Overrides:
    sets: tuple[tuple[str, Any], ...] = ()
    seed: int | None = None
    scatter_m: float = 0.0

    def __bool__(self) -> bool:
        return bool(self.sets) or self.seed is not None or self.scatter_m > 0.0

    @classmethod
    def of(cls, sets: list[str] | None, seed: int | None, scatter_m: float | None) -> "Overrides":
        """From the command line's ``--set`` items, ``--seed`` and ``--scatter-m``."""
        if seed is not None and not 0 <= seed <= SEED_MAX:
            raise ConfigError(f"--seed {seed}: expected an integer in [0, 2^63-1]")
        if scatter_m is not None and not 0.0 <= scatter_m <= 1000.0:
            raise ConfigError(f"--scatter-m {scatter_m}: expected 0..1000 m")
        return cls(tuple(parse_set(s) for s in sets or ()), seed, scatter_m or 0.0)

    def with_sets(self, more: dict[str, Any]) -> "Overrides":
        return Overrides(self.sets + tuple(more.items()), self.seed, self.scatter_m)

    def apply(self, doc: dict) -> dict:
        """The document with the seeds derived, the starts scattered, the keys set (in
        that order: a --set wins); ``doc`` itself is left alone."""
        doc = copy.deepcopy(doc)
        if self.seed is not None:
            self._seed(doc, self.seed)
        if self.scatter_m > 0.0:
            self._scatter(doc, 0 if self.seed is None else self.seed)
        for key, value in self.sets:
            set_key(doc, key, value)
        return doc

    @staticmethod
    def _seed(doc: dict, seed: int) -> None:
        doc.setdefault("navigation", {})
        if isinstance(doc["navigation"], dict):
            doc["navigation"]["seed"] = derived_seed(seed, NAVIGATION)
        if isinstance(doc.get("radio"), dict):
            doc["radio"]["seed"] = derived_seed(seed, RADIO)
        faults = doc.get("faults")
        if isinstance(faults, list):
            for i, f in enumerate(faults):
                if isinstance(f, dict) and f.get("kind") in SEEDED_FAULTS:
                    f["seed"] = derived_seed(seed, FAULTS, i)

    def _scatter(self, doc: dict, seed: int) -> None:
        rng = np.random.default_rng(derived_seed(seed, SCATTER))
        for v in doc.get("vehicles", []):
            if isinstance(v, dict) and isinstance(v.get("pos_ned_m"), list) \
                    and len(v["pos_ned_m"]) == 3:
                shift = rng.normal(0.0, self.scatter_m, 3)
                v["pos_ned_m"] = [float(p) + float(d) for p, d in zip(v["pos_ned_m"], shift)]

    def args(self) -> list[str]:
        """The command-line words that give these overrides to ``run``."""
        words: list[str] = []
        if self.seed is not None:
            words += ["--seed", str(self.seed)]
        if self.scatter_m > 0.0:
            words += ["--scatter-m", repr(self.scatter_m)]
        for key, value in self.sets:
            words += ["--set", f"{key}={format_value(value)}"]
        return words

    def as_dict(self) -> dict:
        return {"seed": self.seed, "scatter_m": self.scatter_m,
                "set": [[k, v] for k, v in self.sets],
                "derived_seeds": None if self.seed is None else {
                    "navigation": derived_seed(self.seed, NAVIGATION),
                    "radio": derived_seed(self.seed, RADIO),
                    "scatter": derived_seed(self.seed, SCATTER)}}

    def write(self, folder: Path) -> None:
        """overrides.json in the run folder; none there without overrides (a reused
        folder's old one removed, or its report would read the scenario through it)."""
        path = Path(folder) / OVERRIDES_FILE
        if self:
            path.write_text(json.dumps(self.as_dict(), indent=1) + "\n")
        else:
            path.unlink(missing_ok=True)

    @classmethod
    def read(cls, folder: Path) -> "Overrides":
        path = Path(folder) / OVERRIDES_FILE
        if not path.exists():
            return cls()
        d = json.loads(path.read_text())
        return cls(tuple((k, v) for k, v in d.get("set", [])), d.get("seed"),
                   float(d.get("scatter_m") or 0.0))


def set_key(doc: dict, key: str, value: Any) -> None:
    """``doc[a][b]... = value`` for ``key`` "a.b...", tables made where missing (the
    readers then refuse a table or key they do not know)."""
    parts = key.split(".")
    node: Any = doc
    for depth, part in enumerate(parts[:-1]):
        here = ".".join(parts[:depth + 1])
        if isinstance(node, list):
            node = _item(node, part, key, here)
        elif isinstance(node, dict):
            node = node.setdefault(part, {})
        else:
            raise ConfigError(f"{'.'.join(parts[:depth])} is a value, not a table")
        if not isinstance(node, (dict, list)):
            raise ConfigError(f"{here} = {node!r} is a value, not a table")
    last = parts[-1]
    if isinstance(node, list):
        index = _index(node, last, key, key)
        node[index] = value
    else:
        node[last] = value


def _index(items: list, part: str, key: str, here: str) -> int:
    if not part.isdigit() or int(part) >= len(items):
        raise ConfigError(f"{here}: expected an index 0..{len(items) - 1} of "
                          f"the {len(items)} tables there")
    return int(part)


def _item(items: list, part: str, key: str, here: str) -> Any:
    return items[_index(items, part, key, here)]
