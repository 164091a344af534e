"""Validity reasons of constructed windows and the per-driver memory of the estimator."""

from dataclasses import replace

from lc_predictor.estimation.driver_memory import DriverMemory, MemorySettings
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.identifiability import (row_nanmedian, VALIDITY_FREE_ROAD,
                                                     VALIDITY_NAMES,
                                                     VALIDITY_NO_LEADER,
                                                     VALIDITY_NOT_IDENTIFIABLE, VALIDITY_OK,
                                                     VALIDITY_STANDSTILL, VALIDITY_TOO_SHORT)
from lc_predictor.estimation.replay import replay
from lc_predictor.estimation.synthetic import simulate
import numpy as np
import pytest

W = 30


@pytest.fixture(scope='module')
def following_windows():
    """Return the windows of an IDM follower (T 1.4 s) behind an oscillating leader."""
    run = simulate(np.broadcast_to([1.4, 1.2, 4.0], (80, 1, 3)).copy(), seed=4)
    history = VehicleHistory(W)
    for k in range(60):
        history.push(k, np.array([0]), run.v[k], None, run.gap[k], run.v_lead[k],
                     np.ones(1, bool))
    return history.windows(np.array([0]))


def reasons_of(windows, observed=None, config=EstimatorConfig(seed=0)):
    """Return the validity code of one window and the estimate, from a new estimator."""
    est = OnlineIdmEstimator(config)
    v, a, gap, v_lead, valid = windows
    out = est.update(np.array([7]), v, a, gap, v_lead, valid, observed)
    return int(out.validity[0]), out


def test_identifiable_following_is_ok(following_windows):
    """
    A follower reacting to an oscillating leader tells T: OK, sd(T) small, T recovered.

    One window does not yet make the driver's T valid: the memory counts it as one of
    ``window_steps / refit_period`` overlapping windows, so its sd is the window's times
    the square root of that, above ``max_time_headway_sd_s``.
    """
    config = EstimatorConfig(seed=0)
    reason, out = reasons_of(following_windows, config=config)
    assert VALIDITY_NAMES[reason] == 'ok'
    assert out.window_sd[0, 0] < config.max_window_time_headway_sd_s
    assert out.driver[0, 0] == pytest.approx(1.4, abs=0.1)
    overlap = config.window_steps / config.refit_period
    assert out.driver_std[0, 0] == pytest.approx(out.window_sd[0, 0] * np.sqrt(overlap))
    assert out.driver_std[0, 0] > config.max_time_headway_sd_s and not out.driver_valid[0]
    looser = replace(config, max_time_headway_sd_s=out.driver_std[0, 0] + 1e-9)
    assert reasons_of(following_windows, config=looser)[1].driver_valid[0]


def test_a_driver_not_seen_in_an_ok_window_for_long_goes_stale(following_windows):
    """The memory's sd grows by its drift each cycle; past the limit the T is no longer valid."""
    config = EstimatorConfig(seed=0, max_time_headway_sd_s=0.4, memory_drift=(0.05, 0.004))
    est = OnlineIdmEstimator(config)
    v, a, gap, v_lead, valid = following_windows
    ids = np.array([7])
    assert est.update(ids, v, a, gap, v_lead, valid).driver_valid[0]
    cruise = np.full_like(v, 25.0)
    steady = (cruise, np.zeros_like(v), np.full_like(v, 75.0), cruise, valid)
    history = [est.update(ids, *steady) for _ in range(60)]
    assert all(out.validity[0] == VALIDITY_NOT_IDENTIFIABLE for out in history[1:])
    valid_t = np.array([out.driver_valid[0] for out in history])
    std = np.array([out.driver_std[0, 0] for out in history])
    assert valid_t[0] and not valid_t[-1]
    np.testing.assert_array_equal(valid_t, std <= config.max_time_headway_sd_s)


def test_reasons_of_uninformative_windows(following_windows):
    """Far leader, no leader, standstill, short track and steady cruising are not OK."""
    v, a, gap, v_lead, valid = (x.copy() for x in following_windows)
    assert reasons_of((v, a, gap + 150.0, v_lead, valid))[0] == VALIDITY_FREE_ROAD
    assert reasons_of((v, a, gap, v_lead, np.zeros_like(valid)))[0] == VALIDITY_NO_LEADER
    stopped = np.zeros_like(v)
    assert reasons_of((stopped, stopped, gap, stopped, valid))[0] == VALIDITY_STANDSTILL
    observed = np.zeros_like(valid)
    observed[:, -5:] = True
    assert reasons_of(following_windows, observed)[0] == VALIDITY_TOO_SHORT
    # steady cruising at 25 m/s, 3 s behind a leader at the same speed: T trades off against
    # the unknown v0, s0, delta
    cruise = np.full_like(v, 25.0)
    reason, out = reasons_of((cruise, np.zeros_like(v), np.full_like(v, 75.0), cruise, valid))
    assert reason == VALIDITY_NOT_IDENTIFIABLE and not out.driver_valid[0]


def test_uncertainty_shrinks_and_a_regime_change_is_followed():
    """
    sd(T) falls as consistent windows come in; after T 1.0 -> 2.0 s the estimate follows.

    Once the driver's pooled fit tells T (a ring of its last ``pool_steps`` steps), its sd
    stays at that ring's level instead of falling further with every window.
    """
    steps = 600
    truth = np.tile([1.0, 1.5, 4.0], (steps, 2, 1))
    truth[300:, 1, 0] = 2.0
    run = simulate(truth, seed=3)
    result = replay(OnlineIdmEstimator(EstimatorConfig(seed=1)), run.v, None, run.gap,
                    run.v_lead, np.ones_like(run.v, bool))
    std = result.driver_std[..., 0]
    assert result.driver_valid[60:300].all()
    # the restarted memory of the changed driver is not valid until enough windows came in
    assert (~result.driver_valid[300:400, 1]).sum() >= 10 and result.driver_valid[450:].all()
    assert std[290:, 0].max() < 0.5 * std[60, 0]
    assert result.driver[290, :, 0] == pytest.approx([1.0, 1.0], abs=0.05)
    assert result.driver[-1, :, 0] == pytest.approx([1.0, 2.0], abs=0.1)
    assert (result.validity[60:] == VALIDITY_OK).mean() > 0.8


def test_memory_gates_outliers_and_restarts_on_a_persistent_change():
    """One outlier leaves the Kalman estimate alone; change_steps in a row restart it."""
    memory = DriverMemory(1, MemorySettings(change_steps=3, window_steps=30))
    slot, sd, ok = np.array([0]), np.array([[0.05, 0.1]]), np.ones((1, 2), bool)
    for _ in range(20):
        memory.update(slot, np.array([[1.0, 1.0]]), sd, ok)
    memory.update(slot, np.array([[3.0, 1.0]]), sd, ok)
    assert memory.mean[0, 0] == pytest.approx(1.0, abs=1e-3)
    for _ in range(2):
        memory.update(slot, np.array([[3.0, 1.0]]), sd, ok)
    assert memory.mean[0, 0] == pytest.approx(3.0)
    memory.update(slot, np.array([[9.0, 9.0]]), sd, np.zeros((1, 2), bool))
    assert memory.mean[0].tolist() == pytest.approx([3.0, 1.0])  # not OK: no update


def test_message_carries_the_reasons_and_uncertainties():
    """The message constants equal the core's codes and the new fields exist."""
    msg_module = pytest.importorskip('lc_predictor_msgs.msg')
    msg = msg_module.DrivingCharacteristics()
    for code, name in VALIDITY_NAMES.items():
        assert getattr(msg, 'VALIDITY_' + name.upper().replace(' ', '_')) == code
    for field in ('validity', 'time_headway_std', 'max_acceleration_std', 'idm_valid'):
        assert hasattr(msg, field)


def test_row_nanmedian_equals_numpy():
    """The fast row median equals np.nanmedian bit for bit, with NaN and inf."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        x = rng.exponential(2.0, (int(rng.integers(1, 50)), 30))
        x[rng.random(x.shape) < rng.random()] = np.nan
        x[rng.random(x.shape) < 0.02] = np.inf
        x[np.isnan(x).all(axis=1), 0] = 1.0
        assert np.array_equal(row_nanmedian(x), np.nanmedian(x, axis=1))
