"""What the installed distribution carries: its version and its bundled configs.

The configs (airframe, autopilot, scenarios, Zenoh examples) are the repository's
configs/ folder, installed as the package ``formation_configs``; they are read through
importlib.resources, so a wheel installed anywhere runs from any working directory, and an
editable install reads the checkout's files.

A scenario argument is a path if that file exists, otherwise the name of a bundled
scenario (its path under configs/ without ``.toml``: ``paper_v5``, ``faults/paper_v5_lose_b2``).
"""
from __future__ import annotations

import atexit
import contextlib
import importlib.metadata
import importlib.resources
import tomllib
from dataclasses import dataclass
from importlib.resources.abc import Traversable
from pathlib import Path

from messages.config import ConfigError

DISTRIBUTION = "formation-flight"
CONFIGS_PACKAGE = "formation_configs"
AIRFRAME = "airframes/paper_mav.toml"
AUTOPILOT = "autopilot.toml"

# as_file() gives a real path for the life of its context; a path handed to argparse or a
# child process must outlive any one call, so the contexts close at exit.
_keep = contextlib.ExitStack()
atexit.register(_keep.close)


def version() -> str:
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def _root() -> Traversable:
    return importlib.resources.files(CONFIGS_PACKAGE)


def _walk(node: Traversable, prefix: str = ""):
    """(relative path, Traversable) of every bundled file, sorted, no Python files."""
    for child in sorted(node.iterdir(), key=lambda c: c.name):
        rel = f"{prefix}{child.name}"
        if child.is_dir():
            if child.name != "__pycache__":
                yield from _walk(child, rel + "/")
        elif not child.name.endswith((".py", ".pyc")):
            yield rel, child


def config_file(rel: str) -> Path:
    """A real filesystem path to the bundled file ``rel`` (e.g. ``autopilot.toml``)."""
    return _keep.enter_context(importlib.resources.as_file(_root().joinpath(*rel.split("/"))))


# The bundled airframe and autopilot: a checkout's or the wheel's.
DEFAULT_AIRFRAME = config_file(AIRFRAME)
DEFAULT_AUTOPILOT = config_file(AUTOPILOT)


@dataclass(frozen=True)
class BundledScenario:
    name: str
    vehicles: int
    duration_s: float | None
    summary: str          # the file's first comment line


def _describe(name: str, node: Traversable) -> BundledScenario | None:
    text = node.read_text(encoding="utf-8")
    doc = tomllib.loads(text)
    tables = doc.get("vehicles")
    if not isinstance(tables, list):
        return None                      # an airframe or the autopilot, not a scenario
    duration = doc.get("run", {}).get("duration_s")
    first = next((line.lstrip("#").strip() for line in text.splitlines()
                  if line.startswith("#")), "")
    return BundledScenario(name, len(tables), duration, first)


def bundled_scenarios() -> list[BundledScenario]:
    found = []
    for rel, node in _walk(_root()):
        if rel.endswith(".toml") and (s := _describe(rel.removesuffix(".toml"), node)):
            found.append(s)
    return sorted(found, key=lambda s: (s.name.count("/"), s.name))   # top level first


def resolve_scenario(arg: str | Path) -> Path:
    """The file ``arg`` names: an existing path, else a bundled scenario's name."""
    path = Path(arg)
    if path.is_file():
        return path
    name = str(arg).removesuffix(".toml")
    if name in {s.name for s in bundled_scenarios()}:
        return config_file(f"{name}.toml")
    raise ConfigError(f"{arg}: no such file, and no bundled scenario of that name "
                      "(`formation-swarm scenarios` lists them)")


def copy_configs(dest: Path, force: bool = False) -> list[Path]:
    """Write every bundled config under ``dest`` (made if missing); existing files are
    refused unless ``force``, so an edited copy is never overwritten by accident."""
    files = list(_walk(_root()))
    targets = [dest.joinpath(*rel.split("/")) for rel, _ in files]
    if not force:
        clash = next((t for t in targets if t.exists()), None)
        if clash is not None:
            raise ConfigError(f"{clash}: already exists; expected a new or empty folder "
                              "(--force overwrites)")
    try:
        for (_, node), target in zip(files, targets):
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(node.read_bytes())
    except OSError as e:
        raise ConfigError(f"{e.filename or dest}: cannot write: {e.strerror}") from None
    return targets
