"""Tests of the Savitzky-Golay smoothing of trajectories."""

from lc_predictor.traffic.smoothing import savgol_matrices, smooth_kinematics
from lc_predictor.traffic.smoothing import window_samples
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest
from scipy.signal import savgol_filter


def table(vehicle, frame, s, d, v_raw=None):
    """Build a table from per-row arrays."""
    n = len(s)
    v = np.zeros(n) if v_raw is None else v_raw
    return Trajectories(
        vehicle_id=vehicle, frame=frame, time_s=np.asarray(frame) * 0.1, s=s, d=d, v=v,
        a=np.full(n, 0.5), length=np.full(n, 4.0), width=np.full(n, 1.8),
        lane=np.ones(n, dtype=int))


def test_window_samples_is_odd():
    """Round the window to samples and make it odd."""
    assert window_samples(1.5) == 15
    assert window_samples(1.0) == 11
    assert window_samples(0.05) == 3


@pytest.mark.parametrize('window, polyorder', [(15, 3), (11, 2), (4, 3), (2, 1), (5, 0)])
def test_weights_evaluate_the_least_squares_polynomial(window, polyorder):
    """Row j of the weights gives the fitted polynomial and its derivatives at sample j."""
    period = 0.1
    x = np.random.default_rng(window).normal(size=window)
    t = np.arange(window) * period
    fit = np.polynomial.Polynomial.fit(t, x, polyorder)
    value, deriv1, deriv2 = savgol_matrices(window, polyorder, period)
    np.testing.assert_allclose(value @ x, fit(t), atol=1e-9)
    np.testing.assert_allclose(deriv1 @ x, fit.deriv(1)(t), atol=1e-7)
    np.testing.assert_allclose(deriv2 @ x, fit.deriv(2)(t), atol=1e-5)


def test_cubic_motion_is_reproduced_exactly():
    """Keep a cubic s(t) and give its exact derivatives, also at the segment ends."""
    t = np.arange(40) * 0.1
    s = 3.0 + 20.0 * t + 0.4 * t ** 2 - 0.05 * t ** 3
    d = 1.0 + 0.2 * t
    out = smooth_kinematics(table(np.ones(40), np.arange(40), s, d), window_s=1.5, polyorder=3)
    np.testing.assert_allclose(out.s, s, atol=1e-9)
    np.testing.assert_allclose(out.v, 20.0 + 0.8 * t - 0.15 * t ** 2, atol=1e-8)
    np.testing.assert_allclose(out.a, 0.8 - 0.3 * t, atol=1e-7)
    np.testing.assert_allclose(out.vd, 0.2, atol=1e-9)
    np.testing.assert_allclose(out.a_raw, 0.5)


def test_matches_scipy_per_segment_in_any_row_order():
    """Agree with scipy's savgol_filter (mode='interp') on each segment, rows shuffled."""
    rng = np.random.default_rng(1)
    lengths = (30, 15, 22)
    vehicle = np.repeat([4, 9, 9], lengths)
    frame = np.concatenate([np.arange(30), np.arange(15), np.arange(20, 42)])  # gap in 9
    s = np.cumsum(rng.normal(1.0, 0.1, vehicle.size))
    d = rng.normal(0.0, 0.2, vehicle.size)
    traj = table(vehicle, frame, s, d)
    perm = rng.permutation(vehicle.size)
    out = smooth_kinematics(traj.select(perm), window_s=1.1, polyorder=2)
    back = np.empty_like(perm)
    back[perm] = np.arange(perm.size)
    start = 0
    for n in lengths:
        part = slice(start, start + n)
        rows = back[part]
        np.testing.assert_allclose(out.s[rows], savgol_filter(s[part], 11, 2), atol=1e-9)
        np.testing.assert_allclose(out.v[rows], savgol_filter(s[part], 11, 2, deriv=1,
                                                              delta=0.1), atol=1e-8)
        np.testing.assert_allclose(out.a[rows], savgol_filter(s[part], 11, 2, deriv=2,
                                                              delta=0.1), atol=1e-6)
        np.testing.assert_allclose(out.vd[rows], savgol_filter(d[part], 11, 2, deriv=1,
                                                               delta=0.1), atol=1e-8)
        start += n


def test_short_segments_fall_back_to_one_polynomial():
    """Fit short segments by one polynomial and keep single samples raw."""
    s = np.array([0.0, 1.0, 3.0, 10.0, 11.5])
    traj = table(np.array([1, 1, 1, 2, 2]), np.array([0, 1, 2, 5, 6]), s, np.zeros(5))
    single = table(np.array([3]), np.array([0]), np.array([7.0]), np.array([1.0]),
                   v_raw=np.array([12.0]))
    out = smooth_kinematics(Trajectories.concatenate([traj, single]), window_s=1.5)
    # Three samples with a cubic window: degree 2 through all points, a = 2 * 0.5 / 0.1^2.
    np.testing.assert_allclose(out.s[:3], s[:3], atol=1e-9)
    np.testing.assert_allclose(out.v[:3], [5.0, 15.0, 25.0], atol=1e-8)
    np.testing.assert_allclose(out.a[:3], 100.0, atol=1e-6)
    # Two samples: a line, no acceleration.
    np.testing.assert_allclose(out.v[3:5], 15.0, atol=1e-9)
    np.testing.assert_allclose(out.a[3:5], 0.0, atol=1e-9)
    assert out.s[5] == 7.0 and out.v[5] == 12.0 and out.a[5] == 0.5 and out.vd[5] == 0.0


def test_rejects_polyorder_not_below_window():
    """Refuse a polynomial degree that the window cannot fit."""
    traj = table(np.ones(5), np.arange(5), np.arange(5.0), np.zeros(5))
    with pytest.raises(ValueError, match='polyorder'):
        smooth_kinematics(traj, window_s=0.3, polyorder=3)
