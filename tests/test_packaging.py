"""The built wheel alone: installed into a fresh venv and run from an empty directory
with the checkout out of reach, it must fly a bundled scenario, host a vehicle and load
the pytest plugin.

Building and installing every dependency again would cost minutes, so the fresh venv
gets the wheel with --no-deps and a .pth line to a folder of links to this environment's
installed packages, minus formation-flight itself (its editable finder, its dist-info and
its packages), so only the wheel can supply the project.
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

# xdist: one worker builds the wheel and its venv (session fixtures) once
pytestmark = pytest.mark.xdist_group("packaging")

REPO = Path(__file__).resolve().parents[1]
PROJECT_TOPS = {"sitl", "companion", "messages", "swarm", "formation_testing", "formation_configs"}


def _repo_configs() -> dict[str, bytes]:
    root = REPO / "configs"
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*")
            if p.is_file() and p.suffix in (".toml", ".json5", ".plan", ".waypoints")}


def _run(cmd, cwd, env, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, **kw)


@pytest.fixture(scope="session")
def dist(tmp_path_factory) -> dict[str, Path]:
    """sdist and wheel, built the way a release is (python -m build: sdist, then the
    wheel from the sdist)."""
    out = tmp_path_factory.mktemp("dist")
    # From a copy: a build writes its egg-info into the source tree.
    src = out / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "build", "*.egg-info", "__pycache__", ".*_cache", ".hypothesis"))
    r = _run([sys.executable, "-m", "build", "--outdir", str(out), str(src)], src,
             dict(os.environ), timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return {"wheel": next(out.glob("*.whl")), "sdist": next(out.glob("*.tar.gz"))}


@pytest.fixture(scope="session")
def fresh(dist, tmp_path_factory) -> dict:
    """A venv holding the wheel, its dependencies linked from here; the env to run it in
    and an empty working directory."""
    base = tmp_path_factory.mktemp("fresh")
    venv = base / "venv"
    r = _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], base, dict(os.environ))
    assert r.returncode == 0, r.stderr
    py = venv / "bin" / "python"
    r = _run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
              "--no-index", str(dist["wheel"])], base, dict(os.environ), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    deps = base / "deps"
    deps.mkdir()
    ours = PROJECT_TOPS | {"formation_flight", "__editable__"}
    for site in {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}:
        for entry in Path(site).iterdir():
            if entry.name.split("-")[0].split(".")[0] in ours or entry.name.startswith("__editable_"):
                continue
            if not (deps / entry.name).exists():
                (deps / entry.name).symlink_to(entry)
    site_packages = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                              base, dict(os.environ)).stdout.strip())
    (site_packages / "_formation_test_deps.pth").write_text(f"{deps}\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    # A numba cache of its own: the kernels' paths are the temporary venv's, so their
    # cache entries would only pile up in ~/.cache.
    env["NUMBA_CACHE_DIR"] = str(base / "numba-cache")
    empty = base / "empty"
    empty.mkdir()
    return {"venv": venv, "py": py, "env": env, "cwd": empty, "site": site_packages}


@pytest.mark.timeout(300)      # builds the sdist and the wheel
def test_wheel_and_sdist_carry_every_config_and_no_tests(dist):
    configs = _repo_configs()
    assert {"paper_v5.toml", "airframes/paper_mav.toml", "autopilot.toml"} <= set(configs)
    with zipfile.ZipFile(dist["wheel"]) as whl:
        names = whl.namelist()
        shipped = {n.removeprefix("formation_configs/"): whl.read(n) for n in names
                   if n.startswith("formation_configs/") and not n.endswith(".py")}
    assert shipped == configs
    assert "swarm/watch/page/index.html" in names          # the watch page (package data)
    assert not [n for n in names if n.split("/")[0] in ("tests", "bench", "examples", "configs")]
    with tarfile.open(dist["sdist"]) as sdist:
        members = [m.split("/", 1)[1] for m in sdist.getnames() if "/" in m]
    assert {f"configs/{c}" for c in configs} <= set(members)
    assert not [m for m in members if m.split("/")[0] in ("tests", "bench", "examples")]


def test_the_checkout_is_out_of_reach_of_the_fresh_venv(fresh):
    r = _run([str(fresh["py"]), "-c", "import sitl, formation_configs, formation_testing, pytest\n"
              "print(sitl.__file__); print(formation_configs.__file__); print(pytest.__file__)"],
             fresh["cwd"], fresh["env"])
    assert r.returncode == 0, r.stderr
    sitl_file, configs_file, pytest_file = r.stdout.split()
    assert sitl_file.startswith(str(fresh["site"])) and configs_file.startswith(str(fresh["site"]))
    assert not pytest_file.startswith(str(REPO))         # a dependency, from the link folder


def test_installed_watch_page_is_the_checkouts(fresh):
    r = subprocess.run([str(fresh["py"]), "-c", "import sys; from swarm.watch.server import page_bytes\n"
                        "sys.stdout.buffer.write(page_bytes())"],
                       cwd=fresh["cwd"], env=fresh["env"], capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == (REPO / "swarm" / "watch" / "page" / "index.html").read_bytes()


@pytest.mark.timeout(300)      # the first user of the session's build and venv
def test_installed_cli_runs_a_bundled_scenario_from_an_empty_directory(fresh):
    env, cwd, bin_ = fresh["env"], fresh["cwd"], fresh["venv"] / "bin"
    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    for cli in ("formation-swarm", "formation-sitl", "formation-companion"):
        r = _run([str(bin_ / cli), "--version"], cwd, env)
        assert r.returncode == 0 and r.stdout.strip() == f"{cli} {version}", r.stdout + r.stderr
    r = _run([str(bin_ / "formation-swarm"), "scenarios"], cwd, env)
    listed = {line.split()[0] for line in r.stdout.splitlines()[:-1]}
    scenarios = {name.removesuffix(".toml") for name, text in _repo_configs().items()
                 if b"[[vehicles]]" in text}
    assert r.returncode == 0 and listed == scenarios, r.stdout + r.stderr
    run = cwd / "run"
    r = _run([str(bin_ / "formation-swarm"), "run", "paper_v5", "--lockstep", "--quiet",
              "--out", str(run)], cwd, env, timeout=240)
    assert r.returncode == 0 and "acceptance: PASS" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
    assert {f"vehicle_{k}.tlog" for k in range(1, 6)} | {"metrics.json"} <= {
        p.name for p in run.iterdir()}
    r = _run([str(bin_ / "formation-swarm"), "init", "mine"], cwd, env)
    assert r.returncode == 0, r.stderr
    copied = {p.relative_to(cwd / "mine").as_posix(): p.read_bytes()
              for p in (cwd / "mine").rglob("*") if p.is_file()}
    assert copied == _repo_configs()
    r = _run([str(bin_ / "formation-swarm"), "init", "mine"], cwd, env)
    assert r.returncode == 2 and "already exists" in r.stderr and "Traceback" not in r.stderr


def test_installed_sitl_hosts_one_vehicle(fresh):
    comp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    comp.bind(("127.0.0.1", 0))
    gcs.bind(("127.0.0.1", 0))
    comp.settimeout(60.0)
    p = subprocess.Popen([str(fresh["venv"] / "bin" / "formation-sitl"), "--sysid", "1",
                          "--companion-port", str(comp.getsockname()[1]),
                          "--gcs-port", str(gcs.getsockname()[1]), "--speedup", "4",
                          "--duration", "8"],
                         cwd=fresh["cwd"], env=fresh["env"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        beat = None
        while beat is None:
            for m in parser.parse_buffer(comp.recv(65536)) or []:
                if m.get_type() == "HEARTBEAT":
                    beat = m
        assert beat.get_srcSystem() == 1 and beat.type == mav.MAV_TYPE_FIXED_WING
        out, err = p.communicate(timeout=60)     # 8 s simulated at x4: it ends by itself
        assert p.returncode == 0 and "Traceback" not in err, out + err
    finally:
        comp.close()
        gcs.close()
        if p.poll() is None:
            p.kill()
            p.wait(10)


@pytest.mark.timeout(300)
def test_the_example_tests_pass_through_the_installed_plugin(fresh, tmp_path):
    """examples/sitl_tests, copied away from the checkout, run by the fresh venv's
    pytest: the fixtures can only come from the wheel's pytest11 entry point."""
    folder = tmp_path / "user_suite"
    shutil.copytree(REPO / "examples" / "sitl_tests", folder)
    r = _run([str(fresh["py"]), "-m", "pytest", "-q", "-p", "no:cacheprovider", str(folder)],
             folder, fresh["env"], timeout=280)
    assert r.returncode == 0 and " passed" in r.stdout and "failed" not in r.stdout, \
        r.stdout[-4000:] + r.stderr[-2000:]
