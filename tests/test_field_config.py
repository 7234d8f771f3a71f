"""[navigation] and [environment] read and refused as docs/scenarios.md says, and two
lockstep runs of one scenario and seed byte-identical (field conditions on)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from messages.config import ConfigError
from sitl.field import SEED_FILE, Field, load_field, parse_wind
from tests.repo_support import REPO

pytestmark = pytest.mark.timeout(120)


def test_keys_are_read_with_their_defaults():
    doc = {"navigation": {"gps": "rtk", "seed": 7},
           "environment": {"wind_speed_mps": 5.0, "wind_from_deg": 90.0, "turbulence": "light"}}
    spec = load_field(doc, "s.toml", [{"sysid": 1}, {"sysid": 2, "gps": "ideal"}])
    assert (spec.gps_of(1), spec.gps_of(2), spec.seed) == ("rtk", "ideal", 7)
    assert load_field({}, "s.toml", [{"sysid": 1}]).gps_of(1) == "standard"
    # 5 m/s from the east blows towards the west: NED (0, -5, 0).
    field = Field(spec, [1, 2])
    assert field.wind.steady[0].tolist() == pytest.approx([0.0, -5.0, 0.0])


@pytest.mark.parametrize("doc, words", [
    ({"navigation": {"gps": "cheap"}}, "navigation.gps = 'cheap': expected one of ideal, rtk, standard"),
    ({"navigation": {"common_fraction": 1.5}}, "common_fraction = 1.5"),
    ({"navigation": {"sigma": 1.0}}, "sigma"),
    ({"environment": {"wind_speed_mps": 50.0}}, "wind_speed_mps = 50.0"),
    ({"environment": {"turbulence": "storm"}}, "turbulence = 'storm'"),
])
def test_bad_values_name_the_key(doc, words):
    with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)")):
        load_field(doc, "s.toml", [])


def test_wind_option():
    assert parse_wind("5@90") == (5.0, 90.0)
    with pytest.raises(ConfigError, match="SPEED@FROM"):
        parse_wind("5")


def test_cli_refuses_a_bad_wind_in_one_line():
    r = subprocess.run([sys.executable, "-m", "sitl.cli", "--sysid", "1", "--wind", "fast"],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--wind fast" in r.stderr


def test_two_lockstep_runs_with_one_seed_are_byte_identical(tmp_path):
    from swarm.run.lockstep import run_lockstep
    from swarm.scenario import file as scenario_mod
    sc = scenario_mod.load(REPO / "configs" / "paper_v5_field.toml")
    for name in ("a", "b"):
        run_lockstep(sc, tmp_path / name, 4.0)
    for s in sc.sysids:
        assert (tmp_path / "a" / f"vehicle_{s}.tlog").read_bytes() == \
            (tmp_path / "b" / f"vehicle_{s}.tlog").read_bytes()
    saved = json.loads((tmp_path / "a" / SEED_FILE).read_text())
    assert saved["seed"] == 0 and saved["gps"]["1"] == "standard" and saved["turbulence"] == "light"
