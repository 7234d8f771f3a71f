"""formation-swarm run --watch on a distributed paper_v5 run (real processes, a real
Zenoh bus, signed), its page in a real headless Chromium: from the page's DOM and from
its pixels, five aircraft and four slots drawn while it flies; when the run ends, the
page's result table says what metrics.json says, to the digits it prints."""
from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest
from browser_support import browser, stop, wait_js  # noqa: F401 - browser is a fixture

from swarm.watch.model import to_views, view_frame

# The page's colours (swarm/watch/page/index.html): aircraft in formation, slots.
FORMATION_RGB = (0x1A, 0x98, 0x50)
SLOT_RGB = (0xC5, 0x1B, 0x7D)
SPEEDUP = 4.0
DURATION_S = 48.0       # past paper_v5's acceptance.from_s = 40 s: a window of 8 s judged


def blobs(png: bytes, rgb: tuple[int, int, int], tol: int = 40, min_px: int = 12,
          join_px: int = 6) -> int:
    """How many separate patches of (about) this colour the picture holds; pieces within
    ``join_px`` of each other are one (a slot's square with an aircraft drawn across it)."""
    from PIL import Image
    from scipy import ndimage
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    mask = np.all(np.abs(img - np.array(rgb)) <= tol, axis=2)
    grown = ndimage.binary_dilation(mask, iterations=join_px)
    labels, n = ndimage.label(grown, structure=np.ones((3, 3)))
    labels[~mask] = 0
    sizes = np.bincount(labels.ravel())[1:]
    return int(np.sum(sizes >= min_px))


@pytest.mark.slow           # ~30 s: a distributed run of 48 s at x4, and its report
@pytest.mark.timeout(300)
def test_run_watch_draws_the_v_and_ends_on_metrics(tmp_path, browser):  # noqa: F811
    out = tmp_path / "run"
    log = open(tmp_path / "run.log", "w")
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", "paper_v5", "--watch",
                          "--speedup", str(SPEEDUP), "--duration", str(DURATION_S),
                          "--out", str(out), "--quiet"],
                         stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        line = p.stdout.readline()
        assert line.startswith("watch: http://127.0.0.1:"), line + (tmp_path / "run.log").read_text()
        browser.get(line.split()[1])
        wait_js(browser, "const c = document.getElementById('top');"
                         "return c.dataset.aircraft === '5' && c.dataset.slots === '4'"
                         " && Number(document.body.dataset.t) > 15", 120,
                "5 aircraft and 4 slots drawn, 15 s into the run")
        rows = browser.execute_script(
            "return [...document.querySelectorAll('#vehicles tbody tr')].map("
            "tr => [tr.querySelector('.name').textContent, tr.querySelector('.state').textContent])")
        # A signed run watched with its key: verified, flying the formation.
        assert sorted(rows) == [[f"B{k}", "formation"] for k in range(1, 6)], rows
        # The page turns the frame's north-east points into the main leader's frame
        # itself: as view_frame does for a velocity of the frame's heading, and so that
        # every follower of the V is drawn behind the main leader (forward < 0).
        h, main, pts = browser.execute_script(
            "const t = turner(last); return [last.heading_deg, last.main_leader,"
            " last.vehicles.map(v => [v.sysid, v.ne, t(v.ne)])]")
        ne, fr = np.array([p[1] for p in pts]), np.array([p[2] for p in pts])
        course = np.radians(h)
        _, want = to_views(np.column_stack([ne, np.zeros(len(ne))]), [0.0, 0.0, 0.0],
                           view_frame([np.cos(course), np.sin(course), 0.0]))
        assert fr == pytest.approx(want, abs=1e-9)
        assert all(f[0] < 0.0 for (s, _, _), f in zip(pts, fr) if s != main), pts
        png = browser.find_element("id", "top").screenshot_as_png
        (tmp_path / "watch.png").write_bytes(png)
        assert blobs(png, FORMATION_RGB) == 5, tmp_path / "watch.png"
        assert blobs(png, SLOT_RGB) == 4, tmp_path / "watch.png"
        wait_js(browser, "return document.body.dataset.final === '1'", 120, "the run's result on the page")
        rest = p.stdout.read()
        assert p.wait(timeout=60) in (0, 1), rest        # 1: a criterion failed (a loaded machine)
    finally:
        stop(p, grace_s=15.0)
        log.close()
    m = json.loads((out / "metrics.json").read_text())
    shown = browser.execute_script("""
        return Object.fromEntries([...document.querySelectorAll('#final-rows tr')].map(tr => [
            tr.dataset.name, Object.fromEntries([...tr.querySelectorAll('td')].map(
                td => [td.className.replace('l ', ''), td.textContent]))]));""")
    assert sorted(shown) == sorted(m["followers"])
    for name, f in m["followers"].items():
        # summary()'s digits: settling to 0.1 s, the errors to 3 decimals.
        assert shown[name]["settle"] == ("-" if f["settling_time_s"] is None
                                         else f"{f['settling_time_s']:.1f}"), name
        for key in ("distance_err_max_m", "azimuth_err_max_deg", "elevation_err_max_deg",
                    "diff_speed_max_mps", "slot_err_max_m"):
            assert shown[name][key] == f"{f[key]:.3f}", (name, key)
    sep = browser.execute_script("return document.getElementById('final-sep').textContent")
    assert sep == f"{m['min_separation_m']:.2f} m at {m['min_separation_t_s']:.1f} s"
    verdict = browser.execute_script("return document.getElementById('verdict').textContent")
    assert verdict == ("PASS" if m["passed"] else "FAIL")
