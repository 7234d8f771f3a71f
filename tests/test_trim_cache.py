"""sitl.trim.trim_level_cached: the solver's own Trim, float for float, from disk the
second time; a cache file that cannot be read is solved again and rewritten."""
from __future__ import annotations

from messages.distribution import DEFAULT_AIRFRAME
from sitl.airframe import load_airframe
from sitl.trim import trim_level, trim_level_cached


def test_a_cached_trim_is_the_solved_one_exactly(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    af = load_airframe(DEFAULT_AIRFRAME)
    solved = trim_level(af, 15.0, alt_amsl_m=90.0)
    first = trim_level_cached(af, 15.0, alt_amsl_m=90.0)
    files = list(tmp_path.rglob("*.json"))
    assert len(files) == 1 and first == solved           # dataclass ==: every float equal
    files[0].write_text("{not json")
    again = trim_level_cached(af, 15.0, alt_amsl_m=90.0)
    assert again == solved and files[0].read_text().startswith("{\"alpha_rad\"")
    assert trim_level_cached(af, 15.0, alt_amsl_m=90.0) == solved   # from the file
    other = trim_level_cached(af, 16.0, alt_amsl_m=90.0)           # another condition, another file
    assert other == trim_level(af, 16.0, alt_amsl_m=90.0) and len(list(tmp_path.rglob("*.json"))) == 2
