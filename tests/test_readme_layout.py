"""The README's layout table names what the tree holds, and only that."""
from __future__ import annotations

import re

from repo_support import REPO

PACKAGES = ("messages", "sitl", "companion", "swarm", "formation_testing", "bench")


def layout_rows() -> dict[str, str]:
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `([^`]+)` \| (.*) \|$", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def test_every_path_in_the_table_exists_and_every_folder_is_in_it():
    rows = layout_rows()
    for path in rows:
        assert (REPO / path).exists(), f"README layout names {path}, which the tree lacks"
    # Tool caches and build output are not the repository's: hidden folders other
    # than .ci/, venvs, run folders, egg-info.
    folders = {p.name + "/" for p in REPO.iterdir()
               if p.is_dir() and (p.name == ".ci" or not p.name.startswith("."))
               and p.name not in {"runs", "build", "dist", "__pycache__"}
               and not p.name.endswith(".egg-info")}
    assert folders <= set(rows), f"folders missing from the README layout: {folders - set(rows)}"


def _packages():
    """Every package folder and sub-package folder (one with an __init__.py), as a row's path."""
    for pkg in PACKAGES:
        yield pkg + "/"
        for init in sorted((REPO / pkg).rglob("__init__.py")):
            sub = init.parent.relative_to(REPO).as_posix() + "/"
            if sub != pkg + "/":
                yield sub


def test_every_module_is_named_in_its_folders_row():
    rows = layout_rows()
    for folder in _packages():
        assert folder in rows, f"{folder}: a package missing from the README layout"
        named = set(re.findall(r"`([\w.]+\.py)`", rows[folder]))
        modules = {p.name for p in (REPO / folder).glob("*.py") if p.name != "__init__.py"}
        assert modules - named == set(), f"{folder}: modules missing from the README layout"
        assert named - modules == set(), f"{folder}: the README layout names modules that are gone"
