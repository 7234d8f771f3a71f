"""Every relative link and #anchor in README.md and docs/*.md resolves, as GitHub renders
them: a moved section must not leave a dead link behind."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
from repo_support import REPO

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^\s*(```|~~~)")
CODE_SPAN = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def prose_lines(text: str) -> list[str]:
    """The page's lines outside fenced code blocks (a link in code is not a link)."""
    out, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append(line)
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading's text: markup dropped, lower case, every character
    that is not a letter, digit, '-', '_' or space removed, spaces to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)     # a link's text only
    text = text.replace("`", "").replace("*", "")
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """Every anchor a page has; a repeated heading gets -1, -2, ... as on GitHub."""
    seen: dict[str, int] = {}
    out = set()
    for line in prose_lines(page.read_text()):
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def links(page: Path) -> list[str]:
    targets = []
    for line in prose_lines(page.read_text()):
        targets += LINK.findall(CODE_SPAN.sub("", line))
    return targets


def test_the_slug_rule_as_github_computes_it():
    assert slug("The bus: who hears whom") == "the-bus-who-hears-whom"
    assert slug("Scenario files (TOML)") == "scenario-files-toml"
    assert slug("Formations that turn, and big formations") == "formations-that-turn-and-big-formations"
    assert slug("`formation-sitl`: the simulated vehicle") == "formation-sitl-the-simulated-vehicle"
    assert slug("fix_rows and --only K,K...") == "fix_rows-and---only-kk"
    assert slug("Costs measured on a 2-core machine (±30 %)") == "costs-measured-on-a-2-core-machine-30-"


def test_the_link_parser_skips_code_and_reads_images():
    page = "[a](x.md#y) `[no](code.md)` ![pic](img/p.png)\n```\n[no](fenced.md)\n```\n"
    assert [t for line in prose_lines(page) for t in LINK.findall(CODE_SPAN.sub("", line))] \
        == ["x.md#y", "img/p.png"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_and_anchor_resolves(page: Path):
    broken = []
    for target in links(page):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):      # https:, mailto: and the like
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no file {dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading with anchor #{anchor} in {dest.name}")
    assert not broken, f"{page.name}: " + "; ".join(broken)


def test_the_readme_is_a_front_page_with_a_picture():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    pictures = [t for t in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", text)]
    assert pictures, "the README shows no picture"
    for pic in pictures:
        assert (REPO / pic).stat().st_size < 250_000, f"{pic} is over 250 kB"


@pytest.mark.parametrize("name", ["README.md", "docs/performance.md"])
def test_no_commit_hash_or_long_bare_number(name: str):
    # A row of figures must say what a user can reproduce, not which commit it came from.
    words = re.findall(r"\b[0-9a-f]{7,40}\b", (REPO / name).read_text())
    assert not words, f"{name}: hex words or 7+ digit numbers {words}"
