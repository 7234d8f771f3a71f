"""swarm.decide_rows: the compiled batch decides as companion.batch does, bit for bit
where numpy's float64 functions are the C library's (as on this project's machines:
x86-64 without AVX-512), and within a few units in the last place elsewhere; a pair at
exactly d_N is left to companion.batch.

companion.batch is itself checked against every per-vehicle FormationController
(tests/test_batch.py), and they against the paper's equations by hand."""
from __future__ import annotations

import ctypes
import ctypes.util
import math
from dataclasses import replace

import numpy as np
import pytest
from batch_support import DOC, LEADER_DOC, random_flight
from batch_support import controllers as make_controllers
from numpy.testing import assert_allclose, assert_array_equal

from companion.batch import FormationBatch
from companion.guidance import PAPER, GuidanceParams
from swarm.decide_rows import CompiledBatch


def _numpy_is_libm() -> bool:
    """numpy's arctan2, sin, cos and hypot are the C library's on a sample."""
    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    libm.hypot.restype, libm.hypot.argtypes = ctypes.c_double, [ctypes.c_double] * 2
    x = np.random.default_rng(0).normal(0.0, 20.0, (2, 2000))
    return (np.array_equal(np.arctan2(x[0], x[1]), [math.atan2(a, b) for a, b in x.T])
            and np.array_equal(np.sin(x[0]), [math.sin(a) for a in x[0]])
            and np.array_equal(np.cos(x[0]), [math.cos(a) for a in x[0]])
            and np.array_equal(np.hypot(x[0], x[1]), [libm.hypot(a, b) for a, b in x.T]))


EXACT = _numpy_is_libm()


def _same(got, want, what: str) -> None:
    if EXACT:
        assert_array_equal(got.view(np.int64), want.view(np.int64), err_msg=what)
    else:
        assert_allclose(got, want, rtol=0, atol=1e-13, err_msg=what)


@pytest.mark.parametrize("params, doc", [(replace(PAPER, structure_ref_m=10.0), DOC),
                                         (PAPER, DOC), (GuidanceParams(), LEADER_DOC)],
                         ids=["front mode, scaled gains", "front mode, the paper",
                              "leader mode, the defaults"])
def test_the_compiled_batch_decides_as_companion_batch_on_every_path(params, doc):
    """The random flight's missing fixes, late vehicle, walk up the chain, hold and
    close pairs, tick by tick."""
    ref = FormationBatch(make_controllers(params, doc))
    fast = CompiledBatch(make_controllers(params, doc))
    for k, (has, times, pos, vel) in enumerate(random_flight(300, seed=7)):
        want = ref.decide(has, times, pos, vel)
        got = fast.decide(has, times, pos, vel)
        _same(got, want, f"tick {k}")
        assert_array_equal(fast.holding, ref.holding)
        assert_array_equal(fast.hold_vel, ref.hold_vel)
    assert fast.fallbacks == 0


def test_a_follower_three_metres_behind_its_slot_gets_f1_times_three_along_the_slot():
    # B1 north at 15 m/s at the origin; B2's slot 10 m behind at Az_c = 20 deg: B2 on
    # that bearing 13 m back, at B1's velocity. (1): f1 (13 - 10) = 0.16 * 3 = 0.48
    # m/s^2 along s_LF = (cos 20, sin 20, 0); (3) and (13)-(18): no error; (19): no
    # neighbour within d_N = 5 m.
    batch = CompiledBatch(make_controllers(PAPER))
    n = len(DOC["vehicles"])
    has = np.zeros(n, bool)
    has[:2] = True
    az = math.radians(20.0)
    pos = np.zeros((n, 3))
    pos[:, 2] = -100.0
    pos[1, :2] = -13.0 * math.cos(az), -13.0 * math.sin(az)
    vel = np.tile([15.0, 0.0, 0.0], (n, 1))
    a = batch.decide(has, np.full(n, 100.0), pos, vel)
    assert_allclose(a[1], [0.48 * math.cos(az), 0.48 * math.sin(az), 0.0], atol=1e-12)
    assert_array_equal(a[2:], 0.0)                    # no fix: no decision


def test_a_pair_exactly_at_d_n_is_decided_by_companion_batch():
    # B2 and B3 exactly d_N = 5 m apart at one instant: math.dist says 5.0, not a
    # neighbour; the kernel's own distance could round either way, so it hands the
    # tick back.
    ref, fast = (cls(make_controllers(PAPER)) for cls in (FormationBatch, CompiledBatch))
    n = len(DOC["vehicles"])
    has = np.ones(n, bool)
    pos = np.array([[0.0, 0.0, -100.0], [-9.4, -2.5, -100.0], [-9.4, 2.5, -100.0],
                    [-18.8, -7.0, -100.0], [-18.8, 7.0, -100.0], [-28.2, -10.3, -100.0]])
    vel = np.tile([15.0, 0.0, 0.0], (n, 1))
    times = np.full(n, 100.0)
    _same(fast.decide(has, times, pos, vel), ref.decide(has, times, pos, vel), "at d_N")
    assert fast.fallbacks == 1
