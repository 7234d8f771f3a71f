"""Reading TOML configs with errors a user can act on.

A bad config names the file, the key, the value and what was expected (docs/design.md,
"What users expect"); the CLIs print ``ConfigError`` without a traceback.
"""
from __future__ import annotations

import copy
import math
import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


class ConfigError(ValueError):
    """A config the program can't use; the message is meant for the user."""


# Documents read in place of a file's own text (``overlaid``), by resolved path.
_OVERLAYS: dict[Path, dict[str, Any]] = {}


@contextmanager
def overlaid(path: str | Path, doc: dict[str, Any]) -> Iterator[None]:
    """While the block runs, ``load_toml(path)`` returns a copy of ``doc`` instead of the
    file's text: a scenario with keys set on the command line (swarm.scenario.overrides) is read
    by every reader of the file, each checking its own keys, and its relative names
    (airframe, key_file, mission_file) still resolve beside the file."""
    key = Path(path).resolve()
    _OVERLAYS[key] = doc
    try:
        yield
    finally:
        del _OVERLAYS[key]


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if _OVERLAYS:
        doc = _OVERLAYS.get(path.resolve())
        if doc is not None:
            return copy.deepcopy(doc)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


class Section:
    """One table of a config, with typed getters that name the key on error."""

    def __init__(self, table: dict[str, Any], where: str):
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: expected a table, got {table!r}")
        self.table = table
        self.where = where
        self._used: set[str] = set()

    def _raw(self, key: str, default: Any):
        self._used.add(key)
        if key in self.table:
            return self.table[key]
        if default is _REQUIRED:
            raise ConfigError(f"{self.where}.{key}: missing (required)")
        return default

    def number(self, key: str, default: Any = None, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False) -> float:
        value = self._raw(key, _REQUIRED if default is None else default)
        if not is_finite_number(value):
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected a finite number")
        if positive and value <= 0:
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected a number > 0")
        if lo is not None and value < lo:
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected a number >= {lo}")
        if hi is not None and value > hi:
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected a number <= {hi}")
        return float(value)

    def integer(self, key: str, default: Any = None, *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self._raw(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected an integer")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected an integer in [{lo}, {hi}]")
        return value

    def string(self, key: str, default: Any = None, *, choices: tuple[str, ...] | None = None) -> str:
        value = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected a string")
        if choices is not None and value not in choices:
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected one of {', '.join(choices)}")
        return value

    def boolean(self, key: str, default: Any = None) -> bool:
        value = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected true or false")
        return value

    def vector(self, key: str, length: int, default: Any = None) -> list[float]:
        value = self._raw(key, _REQUIRED if default is None else default)
        if (not isinstance(value, list) or len(value) != length
                or not all(is_finite_number(v) for v in value)):
            raise ConfigError(f"{self.where}.{key} = {value!r}: expected a list of {length} finite numbers")
        return [float(v) for v in value]

    def sub(self, key: str, required: bool = True) -> "Section":
        value = self._raw(key, _REQUIRED if required else {})
        return Section(value, f"{self.where}.{key}")

    def check_no_unknown(self) -> None:
        """Refuse keys nobody read: a typo must not silently fall back to a default."""
        unknown = sorted(set(self.table) - self._used)
        if unknown:
            raise ConfigError(f"{self.where}: unknown key(s) {', '.join(unknown)}")


_REQUIRED = object()


def is_finite_number(value: Any) -> bool:
    """An int or float that is a finite float. TOML says integers are 64-bit, but
    tomllib reads any length, and math.isfinite raises OverflowError past 1e308."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def parse_sysids(text: str, sysids: list[int], flag: str) -> list[int]:
    """A comma-separated list of vehicles, each one of ``sysids`` (a scenario's), no
    repeats: e.g. ``--only 1,2`` for the vehicles one host of a swarm flies."""
    expected = f"expected sysids of the scenario ({', '.join(map(str, sysids))}), comma-separated"
    picked: list[int] = []
    for word in text.split(","):
        word = word.strip()
        if not word.isdigit() or int(word) not in sysids:
            raise ConfigError(f"{flag} {text}: {word!r} is not a vehicle: {expected}")
        if int(word) in picked:
            raise ConfigError(f"{flag} {text}: {word} named twice: {expected}")
        picked.append(int(word))
    return picked
