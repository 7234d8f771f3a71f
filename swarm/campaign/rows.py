"""formation-swarm campaign: one scenario flown over many seeds and conditions.

Row k of a campaign is the lockstep run ``formation-swarm run SCENARIO --lockstep --seed
k --set KEY=VALUE...`` (swarm.scenario.overrides): seed k derives every random process's seed,
each ``--vary KEY=LO:HI`` draws its value uniformly from k's VARY stream, each row takes
the grid cell ``k mod cells`` of the ``--grid`` keys (itertools.product, in the order
given), and the campaign's own ``--set`` and ``--scatter-m`` apply to every row. A row is
therefore the same wherever and whenever it is flown, and ``Plan.command(k)`` re-flies
it.

The runs go to warm worker processes (a ProcessPoolExecutor of the fork server's
children, swarm.children: the lockstep modules and their compiled kernels are loaded
once per worker, not per run), or to a Dask scheduler (``--cluster``). A worker flies
its run with the logs in memory (swarm.run.lockstep, out_dir None), reads them back as a
run folder's report does (swarm.report.logs.tracks_of) and judges them there
(swarm.report.run_report.judge): a row holds the very figures ``run`` prints for the same seed.
Each finished row is appended to campaign.csv at once, so an interrupted campaign
keeps every row it finished and ``--resume`` flies only the others.
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import multiprocessing
import os
import shlex
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from messages.config import ConfigError
from swarm.scenario.overrides import VARY, Overrides, derived_seed, parse_value

CSV_FILE = "campaign.csv"
PLAN_FILE = "campaign_plan.json"
# Each row's worst figure over the followers (the closest pair: the least), the ones
# the acceptance criteria bound (swarm.report.metrics.check).
FIGURES = ("min_separation_m", "slot_err_max_m", "slot_err_rms_m", "distance_err_max_m",
           "distance_err_rms_m", "azimuth_err_max_deg", "azimuth_err_rms_deg",
           "elevation_err_max_deg", "elevation_err_rms_deg", "diff_speed_max_mps",
           "settling_time_s", "recover_s")
KEEP = ("none", "worst", "all")


@dataclass(frozen=True)
class Plan:
    scenario: str                                   # as given (a file or a bundled name)
    path: str                                       # what it resolved to
    runs: int
    sets: tuple[tuple[str, Any], ...] = ()
    varies: tuple[tuple[str, float, float], ...] = ()
    grids: tuple[tuple[str, tuple], ...] = ()
    scatter_m: float = 0.0
    duration_s: float | None = None

    def cells(self) -> list[dict]:
        keys = [k for k, _ in self.grids]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in self.grids))]

    def drawn(self, k: int) -> dict:
        """Row k's values of the varied and grid keys."""
        rng = np.random.default_rng(derived_seed(k, VARY))
        values: dict = {key: float(rng.uniform(lo, hi)) for key, lo, hi in self.varies}
        cells = self.cells()
        values.update(cells[k % len(cells)])
        return values

    def overrides(self, k: int) -> Overrides:
        return Overrides(self.sets + tuple(self.drawn(k).items()), k, self.scatter_m)

    def command(self, k: int) -> str:
        """The ``run`` command that flies row k."""
        words = ["formation-swarm", "run", self.scenario, "--lockstep"]
        if self.duration_s is not None:
            words += ["--duration", repr(self.duration_s)]
        return shlex.join(words + self.overrides(k).args())

    def columns(self) -> list[str]:
        return (["run", "seed"] + [k for k, _, _ in self.varies] + [k for k, _ in self.grids]
                + list(FIGURES) + ["passed", "failures"])

    def as_dict(self) -> dict:
        return {"scenario": self.scenario, "path": self.path, "runs": self.runs,
                "set": [list(s) for s in self.sets], "vary": [list(v) for v in self.varies],
                "grid": [[k, list(v)] for k, v in self.grids], "scatter_m": self.scatter_m,
                "duration_s": self.duration_s}

    @classmethod
    def from_dict(cls, d: dict) -> "Plan":
        return cls(d["scenario"], d["path"], int(d["runs"]), tuple((k, v) for k, v in d["set"]),
                   tuple((k, float(lo), float(hi)) for k, lo, hi in d["vary"]),
                   tuple((k, tuple(v)) for k, v in d["grid"]), float(d["scatter_m"]),
                   d["duration_s"])


def parse_vary(item: str) -> tuple[str, float, float]:
    """``--vary KEY=LO:HI``."""
    key, _, rng = item.partition("=")
    lo_s, colon, hi_s = rng.partition(":")
    try:
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        lo = hi = math.nan
    if not key or not colon or not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ConfigError(f"--vary {item}: expected KEY=LO:HI with finite numbers LO < HI "
                          "(e.g. environment.wind_speed_mps=0:10)")
    return key.strip(), lo, hi


def parse_grid(item: str) -> tuple[str, tuple]:
    """``--grid KEY=A,B,C``."""
    key, eq, values = item.partition("=")
    words = [w.strip() for w in values.split(",") if w.strip()]
    if not key or not eq or not words:
        raise ConfigError(f"--grid {item}: expected KEY=A,B,C (e.g. guidance.d_n_m=3,5,7)")
    return key.strip(), tuple(parse_value(w) for w in words)


def check_plan(plan: Plan, load: Callable[[Overrides], Any]) -> Any:
    """The scenario as row 0 reads it, after every varied key at both ends of its range
    and every grid value was read too: a bad key or value is refused before a run."""
    sc = load(plan.overrides(0))
    for key, lo, hi in plan.varies:
        for v in (lo, hi):
            load(Overrides(plan.sets + ((key, v),)))
    for key, values in plan.grids:
        for v in values:
            load(Overrides(plan.sets + ((key, v),)))
    return sc


# --- one row, in a worker ---------------------------------------------------------

def worker_start(launcher_pid: int) -> None:
    """A worker's start: Ctrl-C is the launcher's to handle (a terminal sends it to the
    whole group), its runs make no child processes (it is one a core already), and it
    ends when the launcher is gone (killed, it cannot shut its pool down: the worker's
    parent is the fork server, which outlives it too)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from swarm import children
    children.in_process()
    threading.Thread(target=_orphan_watch, args=(launcher_pid,), daemon=True,
                     name="launcher watch").start()


ORPHAN_POLL_S = 1.0


def _orphan_watch(pid: int) -> None:
    while True:
        time.sleep(ORPHAN_POLL_S)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:     # alive, another user's (the pid reused): go on
            pass


def fly(task: dict) -> dict:
    """Row ``task["run"]`` of a plan (``Plan.as_dict()`` in ``task["plan"]``): flown,
    judged, its figures; ``task["keep"]``: a folder to write the run into as ``run``
    does (tlogs, metrics.json, figures), else nothing is written."""
    from swarm.scenario import file as scenario_mod
    plan = Plan.from_dict(task["plan"])
    k = int(task["run"])
    ov = plan.overrides(k)
    sc = scenario_mod.load(plan.path, overrides=ov)
    keep = task.get("keep")
    if keep:        # its log writer and painter here too (a Dask worker may be daemonic)
        from swarm import children
        children.in_process()
    t0 = time.perf_counter()
    m = fly_scenario(sc, ov, plan.duration_s, Path(keep) if keep else None)
    row = {"run": k, "seed": k, **plan.drawn(k), **figures_of(m), "passed": bool(m["passed"]),
           "failures": "; ".join(m["failures"])}
    row["_wall_s"] = time.perf_counter() - t0
    return row


def fly_scenario(sc, ov: Overrides, duration_s: float | None, folder: Path | None) -> dict:
    """One lockstep run's metrics: from its logs in memory, or (``folder``) as ``run
    --lockstep`` writes and reports it."""
    from swarm.report.logs import tracks_of
    from swarm.report.run_report import SCENARIO_COPY, judge, report
    from swarm.run.lockstep import run_lockstep
    if folder is None:
        result = run_lockstep(sc, None, duration_s)
        assert result.logs is not None
        return judge(sc, tracks_of(result.logs, sc.companion.origin), sc.name)[1]
    import shutil
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(sc.path, folder / SCENARIO_COPY)
    ov.write(folder)
    run_lockstep(sc, folder, duration_s)
    return report(folder, "lockstep")


def figures_of(m: dict) -> dict:
    """A run's metrics as a row's figures: each the worst over the followers (None
    where no follower has it, or, for settling and recovery, where one never did)."""
    out: dict[str, Any] = {"min_separation_m": m["min_separation_m"]}
    followers = [f for f in m["followers"].values() if "distance_err_max_m" in f]
    for key in FIGURES[1:]:
        if key == "settling_time_s":
            times = [f["settling_time_s"] for f in m["followers"].values()]
            out[key] = None if not times or None in times else max(times)
        elif key == "recover_s":
            rec = [r for f in followers for r in f.get("recover_s", [])]
            out[key] = None if not rec or None in rec else max(rec)
        else:
            vals = [f[key] for f in followers if key in f]
            out[key] = max(vals) if vals else None
    return out


# --- the campaign, in the launcher ------------------------------------------------

class RowFile:
    """campaign.csv, a row appended (and flushed) as each run finishes."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns
        if path.exists():       # a row torn by a kill: cut back to the last whole line
            data = path.read_bytes()
            if data and not data.endswith(b"\n"):
                with path.open("r+b") as f:
                    f.truncate(data.rfind(b"\n") + 1)
        fresh = not path.exists() or path.stat().st_size == 0
        self._f = path.open("a", newline="")
        self._w = csv.DictWriter(self._f, columns, extrasaction="ignore")
        if fresh:
            self._w.writeheader()
            self._f.flush()

    def add(self, row: dict) -> None:
        self._w.writerow({k: _cell(row.get(k)) for k in self.columns})
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "PASS" if v else "FAIL"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def read_rows(path: Path) -> list[dict]:
    """campaign.csv's complete rows, typed as ``fly`` returns them (a row torn by a
    kill is dropped: its run is flown again)."""
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as f:
        for raw in csv.DictReader(f):
            if raw.get("failures") is None or raw.get("passed") not in ("PASS", "FAIL"):
                continue
            row: dict[str, Any] = {}
            for k, v in raw.items():
                if k in ("run", "seed"):
                    row[k] = int(v)
                elif k == "passed":
                    row[k] = v == "PASS"
                elif k == "failures":
                    row[k] = v
                elif v == "":
                    row[k] = None
                else:
                    row[k] = parse_value(v)
            rows.append(row)
    return rows


def write_rows(path: Path, columns: list[str], rows: Iterable[dict]) -> None:
    """campaign.csv rewritten whole, in row order (once the campaign is complete)."""
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, columns, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: _cell(row.get(k)) for k in columns})
    os.replace(tmp, path)


class ProgressLine:
    """Runs done, the pass rate so far and the time left, on stderr, at most once a
    second (and at the end)."""

    def __init__(self, total: int, done: int, passed: int, stream):
        self.total, self.done, self.passed, self.stream = total, done, passed, stream
        self._t0, self._first, self._last = time.monotonic(), done, 0.0
        self._tty = hasattr(stream, "isatty") and stream.isatty()

    def add(self, row: dict) -> None:
        self.done += 1
        self.passed += bool(row["passed"])
        now = time.monotonic()
        if now - self._last >= 1.0 or self.done == self.total:
            self._last = now
            rate = (now - self._t0) / max(1, self.done - self._first)
            left = rate * (self.total - self.done)
            line = (f"campaign: {self.done}/{self.total} runs, {self.passed} passed "
                    f"({100.0 * self.passed / self.done:.1f} %), {left:.0f} s left")
            end = "\n" if not self._tty or self.done == self.total else ""
            self.stream.write(("\r" if self._tty else "") + line + end)
            self.stream.flush()


def fly_rows(plan: Plan, pending: list[int], on_row: Callable[[dict], None], jobs: int,
             cluster: str | None = None, keep_dir: Path | None = None) -> None:
    """Every row of ``pending`` flown, ``on_row`` called as each finishes (in the order
    they finish). Ctrl-C: the rows not started are cancelled, KeyboardInterrupt raised."""
    tasks = [{"plan": plan.as_dict(), "run": k,
              "keep": str(keep_dir / f"run_{k}") if keep_dir is not None else None}
             for k in pending]
    if not tasks:
        return
    if cluster is not None:
        from swarm.campaign.cluster import fly_on_cluster
        fly_on_cluster(cluster, tasks, on_row)
        return
    from swarm import children
    ctx = children.context() or multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=ctx,
                             initializer=worker_start, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(fly, t) for t in tasks]
        try:
            for fut in as_completed(futures):
                on_row(fut.result())
        except BaseException:
            for fut in futures:
                fut.cancel()     # the runs in flight end (a second or so) and are dropped
            raise


def default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def campaign_dir(out: str | None, name: str) -> Path:
    if out:
        return Path(out)
    base = Path("runs") / f"{name}-campaign-{time.strftime('%Y%m%d-%H%M%S')}"
    path, k = base, 1
    while path.exists():
        path, k = Path(f"{base}-{k}"), k + 1
    return path


def start_or_resume(plan: Plan, out: Path, resume: bool) -> list[dict]:
    """The campaign's folder made (a new campaign) or checked (``resume``: the plan
    there must be this one, its number of runs aside); the rows already flown."""
    plan_file = out / PLAN_FILE
    if resume:
        if not plan_file.is_file():
            raise ConfigError(f"--resume {out}: no {PLAN_FILE} there: expected a campaign's folder")
        old = json.loads(plan_file.read_text())
        new = plan.as_dict()
        differ = sorted(k for k in new if k not in ("runs", "path") and old.get(k) != new[k])
        if differ:
            raise ConfigError(f"--resume {out}: its campaign differs in {', '.join(differ)} "
                              f"({', '.join(f'{k} = {old.get(k)!r}' for k in differ)}): "
                              "expected the same scenario and options")
    elif (out / CSV_FILE).exists():
        raise ConfigError(f"--out {out}: holds a campaign already: expected a new folder "
                          "(or --resume it)")
    out.mkdir(parents=True, exist_ok=True)
    plan_file.write_text(json.dumps(plan.as_dict(), indent=1) + "\n")
    rows = [r for r in read_rows(out / CSV_FILE) if r["run"] < plan.runs]
    by_run = {r["run"]: r for r in rows}          # a row twice (resumed mid-write): once
    return [by_run[k] for k in sorted(by_run)]
