"""An independent reading of a standard-GNSS lockstep run's tlogs (pymavlink's own
reader, none of swarm.report.logs): each vehicle's GLOBAL_POSITION_INT minus its SIM_STATE has
the documented sigma and correlation time, the pairwise error the documented common
fraction, and GPS_RAW_INT's h_acc matches the raw fixes' error (docs/sitl.md,
"Navigation errors"). 600 s of the paper's V in lockstep: marked slow."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from messages.frames import geodetic_to_ned
from sitl.nav_errors import CLASSES, EKF_TAU_S
from tests.repo_support import REPO

# xdist: the module-scoped run is made once, on one worker
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.xdist_group("field_tlogs")]

STD = CLASSES["standard"]
DURATION_S = 600.0
LAT0, LON0 = 47.397742, 8.545594


def _read(path):
    """{time_us: (lat, lon, alt)} of GLOBAL_POSITION_INT and SIM_STATE, and GPS_RAW_INT rows."""
    m = mavutil.mavlink_connection(str(path), dialect="common")
    gpi, sim, raw = {}, {}, []
    while (msg := m.recv_match(type=["GLOBAL_POSITION_INT", "SIM_STATE", "GPS_RAW_INT"])) is not None:
        t = int(round(msg._timestamp * 1e6))
        if msg.get_type() == "GLOBAL_POSITION_INT":
            gpi[t] = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        elif msg.get_type() == "SIM_STATE":
            sim[t] = (msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt))
        else:
            raw.append((t, msg.time_usec, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.h_acc))
    return gpi, sim, raw


def _ned(rows):
    a = np.asarray(rows, float)
    return np.array([geodetic_to_ned(lat, lon, alt, LAT0, LON0, 0.0) for lat, lon, alt in a])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from swarm.run.lockstep import run_lockstep
    from swarm.scenario import file as scenario_mod
    text = (REPO / "configs" / "paper_v5.toml").read_text().replace('gps = "ideal"', 'gps = "standard"')
    path = tmp_path_factory.mktemp("std") / "v5_standard.toml"
    path.write_text(text)
    out = path.parent / "run"
    run_lockstep(scenario_mod.load(path), out, DURATION_S)
    errs, raws = {}, {}
    for s in range(1, 6):
        gpi, sim, raw = _read(out / f"vehicle_{s}.tlog")
        common = sorted(set(gpi) & set(sim))
        errs[s] = _ned([gpi[t] for t in common]) - _ned([sim[t] for t in common])
        times = np.array(common) / 1e6
        raws[s] = (raw, sim)
    return times - times[0], errs, raws


def test_ekf_error_has_the_documented_sigma(run):
    _, errs, _ = run
    phi = math.exp(-1.0 / (STD.rate_hz * EKF_TAU_S))
    sigma = math.sqrt(STD.bias_h_m ** 2 + STD.noise_h_m ** 2 * (1 - phi) / (1 + phi))
    horiz = np.concatenate([e[:, :2] for e in errs.values()])
    assert np.std(horiz) == pytest.approx(sigma, rel=0.30)


def test_ekf_error_has_the_documented_correlation_time(run):
    # The model's mean is zero and its autocorrelation exp(-lag / tau) at every lag: tau
    # from the autocorrelation at a 10 s lag, where 600 s of data pin it down best (the
    # lag where it crosses e^-1 scatters from 27 to 73 s over seeds 0..5: a 600 s run
    # holds ten correlation times, and most of the error is one shared process).
    t, errs, _ = run
    dt = float(np.median(np.diff(t)))
    lag = int(round(10.0 / dt))
    num = den = 0.0
    for e in errs.values():
        for k in range(2):
            x = e[:, k]
            num += float(np.dot(x[:-lag], x[lag:])) / (len(x) - lag)
            den += float(np.dot(x, x)) / len(x)
    tau = -lag * dt / math.log(num / den)
    assert STD.tau_h_s / 2 <= tau <= STD.tau_h_s * 2


def test_pairwise_error_matches_the_common_fraction(run):
    _, errs, _ = run
    diffs = [errs[i][:, :2] - errs[j][:, :2] for i in errs for j in errs if i < j]
    assert np.std(np.concatenate(diffs)) == pytest.approx(STD.relative_sigma_m, rel=0.30)


def test_gps_raw_int_h_acc_matches_the_raw_fixes_error(run):
    _, _, raws = run
    radial, h_acc = [], set()
    for raw, sim in raws.values():
        sim_t = np.array(sorted(sim))
        for _, epoch_us, la, lo, al, acc in raw:
            if acc == 0:               # before the first fix arrived: no fix
                continue
            # The truth at the fix's epoch: the SIM_STATE logged at that instant.
            k = np.searchsorted(sim_t, epoch_us)
            if k < len(sim_t) and sim_t[k] == epoch_us:
                d = _ned([(la, lo, al)]) - _ned([sim[int(sim_t[k])]])
                radial.append(math.hypot(d[0, 0], d[0, 1]))
                h_acc.add(acc)
    assert h_acc == {round(STD.h_acc_m * 1000)}
    assert len(radial) > 500
    assert math.sqrt(np.mean(np.square(radial))) == pytest.approx(STD.h_acc_m, rel=0.30)
