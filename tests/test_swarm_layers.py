"""swarm's sub-packages import downwards only, and nothing below swarm imports it.

The allowed direction, lowest first (an import may only point at a lower rank, or
inside its own sub-package):

    0  swarm.children, swarm.warm_children   the fork server every part starts its helpers from
    1  swarm.scenario, swarm.kernels         what a run flies; the lockstep's compiled paths
    2  swarm.run, swarm.report               flying it; what a run leaves, read back
    3  swarm.watch                           the live view (reads runs as the report does)
    4  swarm.campaign                        many runs flown and summed up
    5  swarm.commands                        what each command does
    6  swarm.cli                             the command line: its parser and entry point

and messages, companion and sitl (the layers swarm launches) import no swarm at all.
Imports are read from the source with ast, those inside functions included, so a lazy
import cannot hide a cycle.
"""
from __future__ import annotations

import ast
import graphlib

from repo_support import REPO

RANK = {"children": 0, "warm_children": 0, "scenario": 1, "kernels": 1, "run": 2, "report": 2,
        "watch": 3, "campaign": 4, "commands": 5, "cli": 6}
LOWER = ("messages", "companion", "sitl")


def _imports(path) -> set[str]:
    """The dotted names a module imports (``from a.b import c`` gives a.b and a.b.c)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def _part(dotted: str) -> str | None:
    """The swarm part (sub-package or top-level module) a dotted name is in."""
    parts = dotted.split(".")
    return parts[1] if parts[0] == "swarm" and len(parts) > 1 else None


def _edges() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in sorted((REPO / "swarm").rglob("*.py")):
        rel = path.relative_to(REPO / "swarm").with_suffix("").parts
        here = rel[0]
        if here == "__init__":
            continue
        graph.setdefault(here, set())
        graph[here] |= {p for p in map(_part, _imports(path)) if p is not None and p != here}
    return graph


def test_every_part_of_swarm_has_a_rank():
    assert set(_edges()) == set(RANK)


def test_swarms_parts_import_each_other_without_a_cycle():
    graphlib.TopologicalSorter(_edges()).prepare()     # raises CycleError on a cycle


def test_swarms_parts_import_only_downwards():
    upward = sorted(f"swarm.{a} imports swarm.{b}" for a, bs in _edges().items() for b in bs
                    if RANK[b] >= RANK[a])
    assert upward == []


def test_no_lower_layer_imports_swarm():
    found = sorted(f"{path.relative_to(REPO)} imports {name}"
                   for pkg in LOWER for path in (REPO / pkg).rglob("*.py")
                   for name in _imports(path) if name == "swarm" or name.startswith("swarm."))
    assert found == []
