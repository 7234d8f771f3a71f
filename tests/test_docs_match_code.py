"""The reference pages hold what the code accepts and writes, and nothing else.

Each set on the code's side is read from the code (the parsers as the commands build
them, the keys the scenario readers read, swarm.scenario.faults.KINDS, messages.run_folder, the
SITL's PARAM tables), never typed out here, so a flag, key, fault kind, file or PARAM
added without its line in the docs fails one of these tests, and so does a doc line
naming something the code does not have.
"""
from __future__ import annotations

import argparse
import re
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest
from repo_support import REPO

DOCS = REPO / "docs"
OPTION = re.compile(r"--[a-z][a-z0-9-]*")


def _section(text: str, heading: str) -> str:
    """The text under a markdown heading (``## X``), up to the next heading of that level."""
    level = len(heading.split(" ", 1)[0])
    lines, fenced = [], False
    for line in text.split(f"\n{heading}\n", 1)[1].splitlines():
        fenced ^= line.startswith("```")
        if not fenced and re.match(rf"#{{1,{level}}} ", line):
            break
        lines.append(line)
    return "\n".join(lines)


def _table_rows(text: str) -> list[list[str]]:
    """The cells of every markdown table row in ``text`` (header and rule rows too)."""
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in text.splitlines() if line.startswith("|")]


# -- command-line options -------------------------------------------------------------

def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings
            if s.startswith("--") and s != "--help"}


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _synopses(section: str, prog: str) -> dict[str, set[str]]:
    """The options in each synopsis of ``section``'s indented usage block: ``prog WORD``
    lines and their continuation lines, keyed by WORD ('' for ``prog --x``)."""
    found: dict[str, set[str]] = defaultdict(set)
    current = None
    for line in section.splitlines():
        if not line.startswith("    "):
            current = None
            continue
        body = line.strip()
        if body.startswith(prog + " "):
            word = body.split()[1]
            current = "" if word.startswith("-") else word
            found[current]                      # a synopsis with no options is one too
        elif current is None:
            continue
        found[current] |= set(OPTION.findall(body))
    return found


def _option_column(section: str) -> set[str]:
    """Every option named in the first column of the section's option table."""
    return {o for row in _table_rows(section) if row and "`--" in row[0]
            for o in OPTION.findall(row[0])}


def test_every_formation_swarm_option_is_in_its_synopsis_in_cli_md_and_no_other():
    from swarm.cli import _parser
    parser = _parser()
    section = _section((DOCS / "cli.md").read_text(), "## formation-swarm")
    synopses = _synopses(section, "formation-swarm")
    commands = _subcommands(parser)
    assert set(synopses) - {""} == set(commands), "docs/cli.md's synopses vs the subcommands"
    assert synopses[""] == _options(parser)
    for name, sub in commands.items():
        assert synopses[name] == _options(sub), (
            f"formation-swarm {name}: options without a doc line: "
            f"{sorted(_options(sub) - synopses[name])}; documented but not accepted: "
            f"{sorted(synopses[name] - _options(sub))}")


@pytest.mark.parametrize("command", ["formation-sitl", "formation-companion"])
def test_every_option_is_in_cli_md_s_table_and_no_other(command):
    import companion.cli
    import sitl.cli
    parser = {"formation-sitl": sitl.cli, "formation-companion": companion.cli}[command]._parser()
    documented = _option_column(_section((DOCS / "cli.md").read_text(), f"## {command}"))
    accepted = _options(parser)
    assert documented == accepted, (
        f"{command}: options without a row in docs/cli.md: {sorted(accepted - documented)}; "
        f"rows for options it does not take: {sorted(documented - accepted)}")


# -- scenario keys ---------------------------------------------------------------------

def _bundled_scenarios() -> list[Path]:
    return sorted(p for p in (REPO / "configs").rglob("*.toml")
                  if "vehicles" in tomllib.loads(p.read_text()))


def _keys_read(paths: list[Path], monkeypatch) -> tuple[dict, dict]:
    """Every (table, key) the scenario loader reads or asks for, loading ``paths``:
    Section's getters and its ``key in table`` tests, recorded by table name; and the
    [[faults]] keys by fault kind."""
    from messages.config import Section
    from swarm.scenario import file as scenario_mod

    read: dict[str, set[str]] = defaultdict(set)
    where_of: dict[int, str] = {}

    class Recording(dict):
        def __contains__(self, key):
            read[where_of[id(self)]].add(key)
            return super().__contains__(key)

    init, raw = Section.__init__, Section._raw

    def recording_init(self, table, where):
        init(self, table, where)
        if isinstance(table, dict):
            self.table = Recording(table)
            where_of[id(self.table)] = where

    def recording_raw(self, key, default):
        read[self.where].add(key)
        return raw(self, key, default)

    monkeypatch.setattr(Section, "__init__", recording_init)
    monkeypatch.setattr(Section, "_raw", recording_raw)
    loaded = {str(p) for p in paths}
    for p in paths:
        scenario_mod.load(p)
    tables: dict[str, set[str]] = defaultdict(set)
    faults: dict[str, set[str]] = defaultdict(set)
    for where, keys in read.items():
        path, _, rest = where.partition(".toml")
        if not rest or path + ".toml" not in loaded:
            continue                            # the document itself, or another file
        m = re.fullmatch(r"(?:: |\.)(\w+)(?:\[(\d+)\])?(\.params)?", rest)
        if m is None or m.group(3):
            continue                            # PARAM names are the firmware's
        table, index = m.group(1), m.group(2)
        if table == "faults":
            kind = tomllib.loads(Path(path + ".toml").read_text())["faults"][int(index)]["kind"]
            faults[kind] |= keys
        else:
            tables[table] |= keys
    return tables, faults


def _documented_keys(text: str) -> dict[str, set[str]]:
    """The keys in the TOML blocks of docs/scenarios.md, by the table they sit under
    (``key =`` or ``# key =``), and each key-table row's keys by the table named in the
    backticked line above it (``[trajectory]``, ``[[vehicles]]``)."""
    keys: dict[str, set[str]] = defaultdict(set)
    table, key_table = None, False
    for line in text.splitlines():
        body = line.strip()
        if m := re.match(r"^`?\[\[?(\w+)\]\]?`?(?: |$)", body):
            table = m.group(1)
            continue
        if not body.startswith("|"):
            key_table = False
        elif not key_table:
            key_table = _table_rows(body)[0][0] == "key"
            continue
        if table is None:
            continue
        if key_table and (cell := _table_rows(body)[0][0]).startswith("`"):
            keys[table] |= set(re.findall(r"`(\w+)(?: =[^`]*)?`", cell))
        elif not body.startswith("|") and (m := re.match(r"^#? ?(\w+) *= ", body)):
            keys[table].add(m.group(1))
    return keys


def _example(tmp_path: Path) -> Path:
    """The "every table" example of docs/scenarios.md as a file, beside its key file."""
    text = _section((DOCS / "scenarios.md").read_text(), "## Tables and keys")
    path = tmp_path / "example.toml"
    path.write_text(text.split("```toml\n", 1)[1].split("```", 1)[0])
    (tmp_path / "swarm.key").write_bytes(bytes(range(32)))
    return path


def test_every_scenario_key_the_reader_takes_is_in_scenarios_md_and_no_other(
        monkeypatch, tmp_path):
    from swarm.scenario.file import _TOP_LEVEL, _VEHICLE_KEYS, Acceptance
    text = (DOCS / "scenarios.md").read_text()
    documented = _documented_keys(text)
    read, _ = _keys_read(_bundled_scenarios() + [_example(tmp_path)], monkeypatch)
    read["vehicles"] |= _VEHICLE_KEYS
    read["acceptance"] |= set(Acceptance.__dataclass_fields__)
    read.pop("faults", None)
    assert set(read) <= _TOP_LEVEL
    missing = {t: sorted(k - documented.get(t, set())) for t, k in read.items()
               if k - documented.get(t, set())}
    assert not missing, f"scenario keys the reader takes, not in docs/scenarios.md: {missing}"
    assert _TOP_LEVEL <= set(documented), (
        f"tables without keys in docs/scenarios.md: {sorted(_TOP_LEVEL - set(documented))}")
    extra = {t: sorted(k - read.get(t, set())) for t, k in documented.items()
             if t != "faults" and k - read.get(t, set())}
    assert not extra, f"keys in docs/scenarios.md that no reader takes: {extra}"


def test_the_documented_every_key_example_loads(tmp_path):
    """The "every table" example, its commented keys left commented, is a scenario."""
    from swarm.scenario import file as scenario_mod
    sc = scenario_mod.load(_example(tmp_path))
    assert sc.sysids == [1, 2]


# -- faults ------------------------------------------------------------------------------

def _fault_rows() -> dict[str, str]:
    section = _section((DOCS / "scenarios.md").read_text(), "## Faults")
    return {m.group(1): row[1] for row in _table_rows(section)
            if row and (m := re.fullmatch(r"`(\w+)`", row[0]))}


def test_every_fault_kind_is_in_the_fault_table_and_no_other():
    from swarm.scenario.faults import KINDS
    assert set(_fault_rows()) == set(KINDS)


def test_every_fault_key_the_bundled_faults_use_is_in_its_kinds_row(monkeypatch):
    rows = _fault_rows()
    _, read = _keys_read(_bundled_scenarios(), monkeypatch)
    assert read, "no bundled scenario has a fault"
    for kind, keys in read.items():
        named = set(re.findall(r"`(\w+)`", rows[kind])) | {"kind"}
        assert keys <= named, f"fault {kind}: keys {sorted(keys - named)} not in its row"


# -- the run folder --------------------------------------------------------------------------

def test_every_file_a_run_writes_is_in_cli_md_s_run_folder_list_and_no_other():
    from messages.run_folder import FIGURES, FILES
    section = _section((DOCS / "cli.md").read_text(), "### What a run folder holds")
    named = {n for row in _table_rows(section) for n in re.findall(r"`([^`]+)`", row[0])}
    named = {n.replace("<sysid>", "{sysid}") for n in named}
    written = set(FILES) | set(FIGURES)
    assert written <= named, f"files a run writes, not in the list: {sorted(written - named)}"
    assert named <= written, f"files in the list no run writes: {sorted(named - written)}"


# -- PARAM names ---------------------------------------------------------------------------

PARAM = re.compile(r"\b[A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+\b")
FIRMWARE_ONLY = "firmware only"


def _sitl_params() -> dict[str, set[str]]:
    from messages.distribution import DEFAULT_AUTOPILOT
    from sitl.autopilot import load_autopilot
    from sitl.field import FieldParams
    from sitl.params import param_table_for
    autopilot = load_autopilot(DEFAULT_AUTOPILOT)
    extra = set(FieldParams.ids)
    return {fw: set(param_table_for(fw, autopilot).ids) | extra for fw in ("ardupilot", "px4")}


def _param_tables(text: str):
    """(firmware, SITL cell) of every row of a table headed ``| parameter | in the SITL |``:
    the firmware is the one named in the paragraph just above the table."""
    firmware, header = None, None
    for line in text.splitlines():
        if not line.startswith("|"):
            if line.strip():
                header = None
                if "ArduPlane" in line:
                    firmware = "ardupilot"
                elif "PX4" in line:
                    firmware = "px4"
            continue
        cells = _table_rows(line)[0]
        if header is None:
            header = cells
            continue
        if len(header) > 1 and header[0] == "parameter" and header[1] == "in the SITL" \
                and not set(cells[0]) <= set("-: "):
            yield firmware, cells[0], cells[1]


def test_every_param_the_deploying_page_sets_is_the_sitls_or_marked_firmware_only():
    accepted = _sitl_params()
    rows = list(_param_tables((DOCS / "deploying.md").read_text()))
    assert {fw for fw, _, _ in rows} == {"ardupilot", "px4"}
    for firmware, name, sitl_cell in rows:
        if FIRMWARE_ONLY in sitl_cell:
            continue
        names = set(PARAM.findall(sitl_cell))
        assert names, f"deploying.md {name}: expected the SITL's name(s) or '{FIRMWARE_ONLY}'"
        assert names <= accepted[firmware], (
            f"deploying.md {name}: the SITL's {firmware} personality has no "
            f"{sorted(names - accepted[firmware])}")


@pytest.mark.parametrize("page", ["README.md", "docs/scenarios.md", "docs/sitl.md",
                                  "docs/deploying.md"])
def test_every_param_a_page_sets_in_a_scenario_or_mavproxy_is_the_sitls(page):
    """``params = { NAME = v }`` in a scenario block and ``param set NAME`` /
    ``param show NAME`` for MAVProxy: names a user types into the SITL."""
    accepted = _sitl_params()
    everything = accepted["ardupilot"] | accepted["px4"]
    text = (REPO / page).read_text()
    typed = set()
    for m in re.finditer(r"params = \{([^}]*)\}", text):
        typed |= set(re.findall(r"(\w+) *=", m.group(1))) - {"NAME"}
    typed |= set(re.findall(r"param (?:set|show) (\w+)", text))
    assert typed <= everything, f"{page}: PARAMs the SITL does not take: {sorted(typed - everything)}"


def test_every_param_in_sitl_md_s_params_paragraphs_is_the_sitls():
    """docs/sitl.md's paragraphs that list PARAMs to set at run time (the field
    conditions' SIM_*): each backticked name is one both personalities take."""
    accepted = _sitl_params()
    both = accepted["ardupilot"] & accepted["px4"]
    paragraphs = [p for p in (DOCS / "sitl.md").read_text().split("\n\n") if "PARAMs" in p]
    named = {n for p in paragraphs for n in re.findall(r"`([A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+)`", p)}
    assert named, "docs/sitl.md names no PARAMs"
    assert named <= both, f"docs/sitl.md PARAMs the SITL does not take: {sorted(named - both)}"


def test_the_readme_stays_short():
    assert len((REPO / "README.md").read_text().splitlines()) <= 250


def test_every_equation_of_the_paper_is_in_design_md_s_table_and_its_functions_exist():
    """docs/design.md, "The paper's equations in the code": (1)-(34) each in a row, and
    every `module.function` (or `module.Class`) a row names importable; files it names
    exist."""
    import importlib
    text = (DOCS / "design.md").read_text()
    table = text.split("### The paper's equations in the code", 1)[1].split("\n### ", 1)[0]
    rows = [r for r in table.splitlines() if r.startswith("| (")]
    covered = set()
    for row in rows:
        eqs = row.split("|")[1]
        for a, b in re.findall(r"\((\d+)\)(?:[–-]\((\d+)\))?", eqs):
            covered.update(range(int(a), int(b or a) + 1))
        for name in re.findall(r"`([\w./]+)`", row.split("|")[3]):
            if "/" in name:
                assert (REPO / name).is_file(), f"design.md's equation table: no file {name}"
                continue
            module, attr = name.rsplit(".", 1)
            assert hasattr(importlib.import_module(module), attr), \
                f"design.md's equation table: {name} does not exist"
    assert covered == set(range(1, 35)), f"equations without a row: {sorted(set(range(1, 35)) - covered)}"


# -- fast copies ----------------------------------------------------------------------

def _fast_copy_rows() -> list[list[str]]:
    """design.md's table of fast copies: (the copy, where the product runs it, the plain
    function, the tests), header and rule rows dropped."""
    rows = _table_rows((DOCS / "design.md").read_text())
    start = next(k for k, r in enumerate(rows) if r[0] == "fast copy")
    table = []
    for r in rows[start + 2:]:
        if len(r) != 4:
            break
        table.append(r)
    return table


def _resolve(names: list[str]) -> list[tuple[str, str]]:
    """(module, attribute) of each dotted name; a bare name is in the module before it."""
    import importlib
    out, module = [], None
    for name in names:
        if "." in name:
            module, name = name.rsplit(".", 1)
        assert module is not None, name
        assert hasattr(importlib.import_module(module), name), f"{module}.{name}"
        out.append((module, name))
    return out


def test_every_fast_copy_in_design_md_is_run_by_the_product_and_tested_against_its_plain_function():
    """A fast copy only the tests call, or one without its test, fails here."""
    table = _fast_copy_rows()
    assert table
    product = {p: p.read_text() for d in ("companion", "sitl", "swarm", "messages")
               for p in (REPO / d).rglob("*.py")}
    for copy, _, plain, tests in table:
        copies = _resolve(re.findall(r"`([^`]+)`", copy))
        _resolve(re.findall(r"`([^`]+)`", plain))
        files = [REPO / t for t in re.findall(r"tests/\w+\.py", tests)]
        assert files and all(f.exists() for f in files), tests
        for module, name in copies:
            home = REPO / (module.replace(".", "/") + ".py")
            m, last = re.escape(module), module.rsplit(".", 1)[1]
            call = re.compile(rf"\b{last}\.{name}\b|from {m} import (?:\([^)]*|[^\n]*)\b{name}\b")
            callers = [p for p, text in product.items() if p != home and call.search(text)]
            assert callers, f"{module}.{name}: no product module calls it"
            assert any(re.search(rf"\b{name}\b", f.read_text()) for f in files), \
                f"{module}.{name}: not in {tests}"
