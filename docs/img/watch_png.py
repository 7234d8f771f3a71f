"""Makes docs/img/watch.png, the live watch page's picture (docs/watch.md).

    python docs/img/watch_png.py [--at 30] [--out docs/img/watch.png]

Flies paper_v5 distributed at x2 with --watch into a temporary folder, loads the page
in Debian's headless chromium (selenium, the test extra: pip install -e '.[test]'),
waits for the run's time --at, and saves the window. Needs chromium and
chromium-driver (apt-get install chromium chromium-driver).
"""
from __future__ import annotations

import argparse
import io
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests"))


def main() -> int:
    from browser_support import BROWSER_PATHS, CHROMIUM_FLAGS, DRIVER_PATHS, _first
    from PIL import Image
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--at", type=float, default=30.0, help="the run's time of the picture, s")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "img" / "watch.png")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        run = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", "paper_v5", "--watch",
                                "--speedup", "2", "--duration", str(args.at + 10), "--out", d,
                                "--quiet"], stdout=subprocess.PIPE, text=True, cwd=REPO)
        opts = webdriver.ChromeOptions()
        opts.binary_location = _first(BROWSER_PATHS)
        for f in CHROMIUM_FLAGS:
            if not f.startswith("--window-size"):
                opts.add_argument(f)
        opts.add_argument("--window-size=1400,880")
        opts.add_argument(f"--user-data-dir={d}/chromium")
        drv = webdriver.Chrome(service=Service(_first(DRIVER_PATHS)), options=opts)
        try:
            assert run.stdout is not None
            url = run.stdout.readline().split()[1]
            drv.get(url)
            deadline = time.monotonic() + 120 + args.at
            while float(drv.execute_script("return document.body.dataset.t || -1")) < args.at:
                if time.monotonic() > deadline:
                    raise SystemExit(f"the page never reached t = {args.at} s")
                time.sleep(0.1)
            png = drv.get_screenshot_as_png()
        finally:
            drv.quit()
            run.terminate()
            run.wait(timeout=30)
    img = Image.open(io.BytesIO(png)).convert("RGB")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    img.save(args.out, optimize=True)
    print(f"{args.out}: {args.out.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
