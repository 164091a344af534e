"""Tests of the MOBIL incentives: a hand-computed case and the defined edge cases."""

from lc_predictor.estimation.idm import idm_acceleration, IdmFixedParameters
from lc_predictor.estimation.mobil import B_MAX_MPS2, mobil_incentives
import numpy as np
import pytest

FIXED = IdmFixedParameters()
THETA = np.array([1.0, 1.0, 4.0])
# slots: target, old_p, old_f, left_p, left_f, right_p, right_f
S = np.array([[100.0, 120.0, 80.0, 160.0, 70.0, 0.0, 0.0]])
V = np.array([[15.0, 10.0, 15.0, 20.0, 15.0, 0.0, 0.0]])
L = np.array([[5.0, 5.0, 5.0, 5.0, 5.0, 0.0, 0.0]])
PRESENT = np.array([[True, True, True, True, True, False, False]])


def acc(v, gap, v_lead):
    """Return the clipped IDM acceleration with the test parameters."""
    return max(idm_acceleration(v, gap, v_lead, *THETA, FIXED), -B_MAX_MPS2)


def run(**kw):
    """Run MOBIL on the hand-built neighbourhood with overrides."""
    args = {'s': S, 'v': V, 'length': L, 'present': PRESENT,
            'left_lane_exists': np.array([True]), 'right_lane_exists': np.array([False]),
            'params': np.tile(THETA, (1, 7, 1))}
    args.update(kw)
    return mobil_incentives(**args, fixed=FIXED)


def test_left_incentive_by_hand():
    """Match the left incentive assembled from hand-computed IDM terms."""
    a_t = acc(15, 120 - 5 - 100, 10)
    a_t_new = acc(15, 160 - 5 - 100, 20)
    a_n = acc(15, 160 - 5 - 70, 20)
    a_n_new = acc(15, 100 - 5 - 70, 15)
    a_o = acc(15, 100 - 5 - 80, 15)
    a_o_new = acc(15, 120 - 5 - 80, 10)
    expected = a_t_new - a_t + 0.35 * (a_n_new - a_n + a_o_new - a_o)
    m = run()
    assert m.left[0] == pytest.approx(expected)
    assert m.left_valid[0] and m.safe_left[0] == (a_n_new >= -4.0)
    # the target is stuck behind a slow car and the left lane is free-ish: a positive incentive
    assert m.left[0] > 0


def test_missing_lane_is_zero_and_invalid():
    """Give incentive 0, invalid and unsafe for a missing lane."""
    m = run()
    assert m.right[0] == 0.0 and not m.right_valid[0] and not m.safe_right[0]


def test_missing_follower_contributes_zero_and_missing_leader_is_free_road():
    """Drop absent followers and use free road without a leader."""
    present = PRESENT.copy()
    present[0, [2, 4]] = False  # no followers
    m = run(present=present)
    a_t = acc(15, 15, 10)
    assert m.left[0] == pytest.approx(acc(15, 55, 20) - a_t)
    assert m.safe_left[0]
    present[0, 3] = False  # nobody ahead on the left: free road
    m = run(present=present)
    assert m.left[0] == pytest.approx(acc(15, np.inf, 0.0) - a_t)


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
