"""
Tests of the MOBIL incentives against values computed by hand from the IDM and MOBIL formulas.

The reference accelerations below are written out from Treiber & Kesting (2013) eqs.
(11.2)-(11.3) in plain Python, independent of :mod:`lc_predictor.estimation.idm`; the incentive
is Kesting et al. (2007) eq. (1). Each vehicle has its own IDM parameters, so a mix-up of whose
parameters drive which acceleration shows.
"""

import math

from lc_predictor.estimation.idm import IdmFixedParameters
from lc_predictor.estimation.mobil import mobil_incentives
import numpy as np
import pytest

V0, S0, B = 120.0 / 3.6, 2.0, 1.5  # IdmFixedParameters() defaults (checked below)
B_MAX = 9.0  # deceleration limit of Kesting et al. (2007)
# slots: target, old_p, old_f, left_p, left_f, right_p, right_f
S = np.array([[100.0, 130.0, 80.0, 160.0, 70.0, 0.0, 0.0]])
V = np.array([[15.0, 10.0, 15.0, 20.0, 15.0, 0.0, 0.0]])
L = np.array([[5.0, 5.0, 5.0, 5.0, 5.0, 0.0, 0.0]])
PRESENT = np.array([[True, True, True, True, True, False, False]])
# [T, a, delta] of each slot's vehicle; only the followers' and the target's are used
THETA = {'target': (1.2, 1.5, 4.0), 'old_f': (0.8, 2.0, 4.0), 'left_f': (1.5, 0.8, 4.0)}
PARAMS = np.tile([1.0, 1.0, 4.0], (1, 7, 1))
PARAMS[0, 0], PARAMS[0, 2], PARAMS[0, 4] = THETA['target'], THETA['old_f'], THETA['left_f']


def idm(v: float, gap: float, v_lead: float, theta: tuple) -> float:
    """Return the IDM acceleration, limited below by B_MAX, from the textbook formula."""
    time_headway, a_max, delta = theta
    free = 1.0 - (v / V0) ** delta
    if math.isinf(gap):
        return a_max * free
    s_star = S0 + max(0.0, v * time_headway + v * (v - v_lead) / (2.0 * math.sqrt(a_max * B)))
    return max(a_max * (free - (s_star / gap) ** 2), -B_MAX)


def run(politeness: float = 0.5, b_safe: float = 3.0, **kw):
    """Run MOBIL on the hand-built neighbourhood with overrides."""
    args = {'s': S, 'v': V, 'length': L, 'present': PRESENT,
            'left_lane_exists': np.array([True]), 'right_lane_exists': np.array([False]),
            'params': PARAMS}
    args.update(kw)
    return mobil_incentives(**args, politeness=politeness, b_safe=b_safe,
                            fixed=IdmFixedParameters())


def test_reference_uses_the_fixed_idm_defaults():
    fixed = IdmFixedParameters()
    assert (fixed.v0_mps, fixed.s0_m, fixed.b_mps2) == (V0, S0, B)


def test_left_incentive_by_hand():
    """Match I = (a~_T - a_T) + p ((a~_N - a_N) + (a~_O - a_O)) with each vehicle's IDM."""
    a_t = idm(15, 130 - 5 - 100, 10, THETA['target'])      # behind the old leader
    a_t_new = idm(15, 160 - 5 - 100, 20, THETA['target'])  # behind the left leader
    a_n = idm(15, 160 - 5 - 70, 20, THETA['left_f'])       # left follower, now
    a_n_new = idm(15, 100 - 5 - 70, 15, THETA['left_f'])   # left follower behind the target
    a_o = idm(15, 100 - 5 - 80, 15, THETA['old_f'])        # old follower behind the target
    a_o_new = idm(15, 130 - 5 - 80, 10, THETA['old_f'])    # old follower behind the old leader
    assert min(a_t, a_t_new, a_n, a_n_new, a_o, a_o_new) > -B_MAX  # no limit active here
    m = run(politeness=0.5)
    assert m.left[0] == pytest.approx(a_t_new - a_t + 0.5 * (a_n_new - a_n + a_o_new - a_o))
    assert m.left_valid[0] and m.safe_left[0] and a_n_new > -3.0
    # politeness weighs only the followers' bracket
    selfish = run(politeness=0.0)
    assert selfish.left[0] == pytest.approx(a_t_new - a_t)


def test_new_follower_braking_harder_than_b_safe_is_unsafe():
    """Flag the change unsafe when the new follower would brake harder than b_safe."""
    s = S.copy()
    s[0, 4] = 86.0  # left follower 9 m behind the target's rear
    a_n_new = idm(15, 100 - 5 - 86, 15, THETA['left_f'])
    assert -B_MAX < a_n_new < -3.0
    assert not run(s=s, b_safe=3.0).safe_left[0]
    assert run(s=s, b_safe=-a_n_new + 0.1).safe_left[0]


def test_acceleration_is_limited_at_b_max():
    """Limit a tiny gap's acceleration to -B_MAX: the incentive stays finite and exact."""
    s = S.copy()
    s[0, 1] = 106.0  # old leader 1 m ahead of the target
    a_t = idm(15, 1.0, 10, THETA['target'])
    assert a_t == -B_MAX
    a_o_new = idm(15, 106 - 5 - 80, 10, THETA['old_f'])
    expected = (idm(15, 55, 20, THETA['target']) - a_t
                + 0.5 * (idm(15, 25, 15, THETA['left_f']) - idm(15, 85, 20, THETA['left_f'])
                         + a_o_new - idm(15, 15, 15, THETA['old_f'])))
    assert run(s=s).left[0] == pytest.approx(expected)


def test_missing_lane_is_zero_and_invalid():
    """Give incentive 0, invalid and unsafe for a missing lane."""
    m = run()
    assert m.right[0] == 0.0 and not m.right_valid[0] and not m.safe_right[0]


def test_missing_follower_contributes_zero_and_missing_leader_is_free_road():
    """Drop absent followers and use free road without a leader."""
    present = PRESENT.copy()
    present[0, [2, 4]] = False  # no followers
    m = run(present=present)
    a_t = idm(15, 25, 10, THETA['target'])
    assert m.left[0] == pytest.approx(idm(15, 55, 20, THETA['target']) - a_t)
    assert m.safe_left[0]
    present[0, 3] = False  # nobody ahead on the left: free road
    m = run(present=present)
    assert m.left[0] == pytest.approx(idm(15, math.inf, 0.0, THETA['target']) - a_t)


def test_overlap_is_unsafe_and_finite():
    """Flag an overlapping new follower unsafe, with a finite incentive."""
    s = S.copy()
    s[0, 4] = 97.0  # left follower overlaps the target
    m = run(s=s)
    assert not m.safe_left[0]
    assert np.isfinite(m.left).all()


def test_nan_inputs_give_finite_values():
    """Treat a slot with NaN state as absent."""
    v = V.copy()
    v[0, 3] = np.nan  # a broken left leader counts as absent
    m = run(v=v)
    assert np.isfinite([m.left[0], m.right[0]]).all()
    present = PRESENT.copy()
    present[0, 3] = False
    assert m.left[0] == pytest.approx(run(present=present).left[0])
