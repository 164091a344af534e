"""Tests of the IDM acceleration and fitting cost against hand-computed values."""

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.idm import idm_acceleration, IdmFixedParameters, MIN_GAP_M
import numpy as np
import pytest

FIXED = IdmFixedParameters(v0_mps=30.0, s0_m=2.0, b_mps2=1.5)


def test_hand_computed_value():
    """Match a hand-computed IDM acceleration in dense traffic."""
    # v = 15, leader 10, gap 20; T = 1.5, a = 1, delta = 4
    # s* = 2 + 22.5 + 15 * 5 / (2 sqrt(1.5)) = 24.5 + 30.6186 = 55.1186
    # acc = 1 * (1 - 0.5^4 - (55.1186 / 20)^2) = 1 - 0.0625 - 7.5953 = -6.6578
    acc = idm_acceleration(15.0, 20.0, 10.0, 1.5, 1.0, 4.0, FIXED)
    assert acc == pytest.approx(-6.6578, abs=1e-3)


def test_free_road_and_equilibrium():
    """Give the free-road term without a leader and zero at the equilibrium gap."""
    assert idm_acceleration(15.0, np.inf, 0.0, 1.5, 2.0, 4.0, FIXED) == pytest.approx(
        2.0 * (1 - 0.5 ** 4))
    # equilibrium gap at equal speeds: s_e = (s0 + vT) / sqrt(1 - (v/v0)^delta)
    v, t = 10.0, 1.2
    s_e = (FIXED.s0_m + v * t) / np.sqrt(1 - (v / FIXED.v0_mps) ** 4)
    assert idm_acceleration(v, s_e, v, t, 1.3, 4.0, FIXED) == pytest.approx(0.0, abs=1e-12)


def test_desired_gap_never_below_s0():
    """Keep the desired gap at s0 when the leader pulls away."""
    # leader much faster: v dv term would make s* < s0; the max(0, .) keeps it at s0
    acc = idm_acceleration(5.0, 4.0, 30.0, 0.5, 1.0, 4.0, FIXED)
    assert acc == pytest.approx(1.0 - (5 / 30) ** 4 - (2.0 / 4.0) ** 2)


def test_bad_gaps_stay_finite():
    """Clip gaps <= 0 to the minimum gap so the result stays finite."""
    acc = idm_acceleration(10.0, np.array([0.0, -3.0]), 10.0, 1.0, 1.0, 4.0, FIXED)
    assert np.isfinite(acc).all()
    assert acc[0] == acc[1] == idm_acceleration(10.0, MIN_GAP_M, 10.0, 1.0, 1.0, 4.0, FIXED)


def test_fixed_parameters_validate():
    """Reject a non-positive comfortable deceleration."""
    with pytest.raises(ValueError, match='b_mps2'):
        IdmFixedParameters(b_mps2=0.0).validate()
    IdmFixedParameters().validate()


def test_window_errors_and_jacobian():
    """Score true parameters 0, shifted ones by hand, and check the Jacobian numerically."""
    rng = np.random.default_rng(1)
    n, w = 3, 30
    v = rng.uniform(5, 20, (n, w))
    v_lead = v + rng.uniform(-2, 2, (n, w))
    gap = rng.uniform(5, 40, (n, w))
    theta = np.array([[1.2, 1.5, 4.0], [0.8, 0.5, 3.9], [2.0, 3.0, 4.2]])
    a = idm_acceleration(v, gap, v_lead, theta[:, :1], theta[:, 1:2], theta[:, 2:], FIXED)
    mask = np.ones((n, w), dtype=bool)
    mask[0, :5] = False
    a[0, :5] = np.nan  # masked steps must not leak
    windows = IdmWindows(v, a, gap, v_lead, mask, FIXED)
    assert windows.errors(theta[:, None, :])[:, 0] == pytest.approx(0.0, abs=1e-12)
    shifted = theta + np.array([0.1, 0.0, 0.0])
    a_shift = idm_acceleration(v, gap, v_lead, shifted[:, :1], shifted[:, 1:2],
                               shifted[:, 2:], FIXED)
    expected = np.abs(a_shift - a)[1].mean()
    assert windows.errors(shifted[:, None, :])[1, 0] == pytest.approx(expected)
    # Jacobian against central differences
    residual, jac = windows.residuals(shifted)
    for j in range(3):
        h = np.zeros(3)
        h[j] = 1e-6
        plus, _ = windows.residuals(shifted + h)
        minus, _ = windows.residuals(shifted - h)
        np.testing.assert_allclose(jac[..., j], (plus - minus) / 2e-6, rtol=1e-4, atol=1e-6)
    assert (residual[0, :5] == 0).all()
