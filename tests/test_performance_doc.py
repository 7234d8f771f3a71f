"""docs/performance.md: one row a figure, each with a command a fresh clone can run, and
its quick table the one `python -m bench.all` prints."""
from __future__ import annotations

import functools
import re
import shlex
import subprocess
import sys

import pytest
from repo_support import REPO

PAGE = REPO / "docs" / "performance.md"


def rows() -> list[list[str]]:
    out = []
    for line in PAGE.read_text().splitlines():
        if line.startswith("| ") and not line.startswith(("| figure", "|---")):
            out.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
    return out


def commands() -> list[str]:
    """Every command named in a row's last cell (a cell may hold `a && b` or a loop)."""
    out = []
    for cells in rows():
        out += re.findall(r"`([^`]+)`", cells[3])
    return out


def test_every_row_has_figure_value_meaning_and_a_command():
    assert len(rows()) >= 10
    for cells in rows():
        assert len(cells) == 4, cells
        assert all(cells), cells
        assert re.search(r"`[^`]+`", cells[3]), f"no command in {cells[0]!r}"


@functools.lru_cache(maxsize=None)
def _help(argv: tuple[str, ...]) -> str:
    """A program's --help, asked once: the page names 12 programs in 33 commands, and
    each start imports the package (1-2 CPU-s)."""
    r = subprocess.run([sys.executable, *argv, "--help"], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, f"{' '.join(argv)} --help: exit {r.returncode}\n{r.stderr}"
    return r.stdout


@pytest.mark.timeout(240)
def test_every_command_names_a_program_and_options_that_exist():
    for cmd in commands():
        for part in re.split(r"\s*(?:&&|;|\bdo\b|\bdone\b)\s*", cmd):
            words = shlex.split(part)
            if not words or words[0] in {"for"} or "pip" in words[0]:
                continue
            if words[0] == ".venv/bin/formation-swarm":
                argv, rest = ["-m", "swarm.cli", words[1]], words[2:]
            elif words[:2] == [".venv/bin/python", "-m"] and words[2] == "pytest":
                files = [w for w in words if w.startswith("tests/")]   # none: the suite
                for test_file in files:
                    text = (REPO / test_file).read_text()
                    key = words[words.index("-k") + 1] if "-k" in words else ""
                    assert re.search(rf"def test_\w*{key}", text), f"{cmd}: no such test"
                continue
            else:
                assert words[:2] == [".venv/bin/python", "-m"], f"not a command of the clone: {cmd}"
                argv, rest = ["-m", words[2]], words[3:]
            text = _help(tuple(argv))
            for flag in (w for w in rest if w.startswith("--")):
                assert flag in text, f"{cmd}: {flag} is not an option of {' '.join(argv)}"


def test_the_quick_table_is_the_one_bench_all_prints():
    from bench.all import ROWS
    quick = PAGE.read_text().split("## The quick set", 1)[1].split("\n## ", 1)[0]
    documented = [(c[0], c[2], c[3]) for c in
                  ([x.strip() for x in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
                   for line in quick.splitlines() if line.startswith("| ")
                   and not line.startswith(("| figure", "|---")))]
    assert documented == [(r.figure, r.meaning, r.command) for r in ROWS]


@pytest.mark.timeout(120)
def test_bench_all_prints_the_machine_line_and_the_table_form():
    from bench.all import ROWS
    r = subprocess.run([sys.executable, "-m", "bench.all", "--only", "signing"], cwd=REPO,
                       capture_output=True, text=True, timeout=100)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert re.match(r"Measured on \d{4}-\d\d-\d\d, \d+ cores", lines[0])
    assert lines[2:4] == ["| figure | value | what it means for you | command |", "|---|---|---|---|"]
    assert re.match(r"\| bus state signing .* \| encode [\d.]+ → [\d.]+ µs, check [\d.]+ → [\d.]+ µs \|",
                    lines[4])
    assert len(lines) == 5
    # The quick set's other rows still show older values: said so, on stderr.
    stale = r.stderr.split("Not re-measured by this run", 1)[1].splitlines()[1:]
    assert stale == [f"- {row.figure}" for row in ROWS if row.key != "signing"]


def test_bench_all_refuses_an_unknown_row_in_one_line():
    r = subprocess.run([sys.executable, "-m", "bench.all", "--only", "kernle"], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "kernle" in r.stderr and "kernel" in r.stderr
