"""Tests of the estimator's regime-change detection (``EstimatorConfig.regime_steps``)."""

from dataclasses import replace

from lc_predictor.estimation.estimator import (_NO_CHANGE, EstimatorConfig, OnlineIdmEstimator,
                                               regime_change)
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.identifiability import VALIDITY_OK, VALIDITY_TOO_SHORT
from lc_predictor.estimation.replay import replay
from lc_predictor.estimation.synthetic import (add_measurement_noise, simulate,
                                               square_wave_parameters)
import numpy as np
import pytest

SWITCH = 200  # step at which T jumps from 1.0 to 2.0 s
STEPS = 400
CUT = EstimatorConfig(seed=3)  # the default detects regime changes


def run_of(truth):
    """Replay a simulated run through a GA estimator of the given config (closure)."""
    def replayed(config, noise_seed=None, given_acceleration=False):
        run = simulate(truth, seed=5)
        if noise_seed is not None:
            run = add_measurement_noise(run, seed=noise_seed)
        return replay(OnlineIdmEstimator(config), run.v, run.a if given_acceleration else None,
                      run.gap, run.v_lead, np.ones_like(run.v, dtype=bool))
    return replayed


@pytest.fixture(scope='module')
def square_step():
    """Two noiseless IDM followers whose T steps up once, replayed with detection on and off."""
    truth = np.tile([1.0, 1.5, 4.0], (STEPS, 2, 1))
    truth[SWITCH:, :, 0] = 2.0
    replayed = run_of(truth)
    return replayed(CUT), replayed(replace(CUT, regime_steps=0))


def test_regime_change_places_the_change_at_the_first_outlying_step():
    """Two newest steps far outside the older residuals: change there; one is not enough."""
    residual = np.full((3, 12), 0.01)
    residual[0, -2:] = 1.0
    residual[1, -1:] = 1.0
    residual[2, -3:] = [1.0, 0.01, 1.0]
    mask = np.ones_like(residual, dtype=bool)
    mask[0, -1] = False  # an unusable newest step is skipped over
    residual[0, -3] = 1.0
    column = regime_change(residual, mask, 2, 4.0, 0.02)
    assert column.tolist() == [9, -1, -1]
    # the floor: residuals of 0.05 are not outlying against a near-exact fit at floor 0.02
    small = np.r_[np.full(10, 1e-5), 0.05, 0.05][None]
    assert regime_change(small, np.ones_like(small, dtype=bool), 2, 4.0, 0.02).tolist() == [-1]


def test_switch_is_detected_within_a_few_steps_and_the_fit_after_it_is_exact(square_step):
    """Noiseless step of T, default settings: cut within 4 steps, TOO_SHORT, then exact again."""
    cut, whole = square_step
    assert CUT.regime_steps == 3
    # the cycle-k window ends with step k - 1 (the newest has no acceleration yet)
    length = cut.window_length[SWITCH:SWITCH + 10]
    first_cut = SWITCH + int(np.argmax((length < 5).all(axis=1)))
    assert (length < 5).all(axis=1).any() and first_cut <= SWITCH + 4
    assert (cut.validity[first_cut] == VALIDITY_TOO_SHORT).all()
    assert not cut.valid[first_cut].any()
    assert (cut.window_length[SWITCH - 40:SWITCH] == 29).all()  # no cut before the switch
    after = slice(first_cut + 12, first_cut + 40)  # the valid fits on the new regime
    assert cut.valid[after].all()
    assert cut.fitting_error[after].max() < 1e-3
    np.testing.assert_allclose(cut.parameters[after][..., 0], 2.0, atol=0.02)
    # whole windows straddle the switch for 3 s: no single parameter set fits them
    assert whole.fitting_error[after].mean() > 10 * cut.fitting_error[after].mean()
    # the driver memory takes no cut window: it holds the old T through the OK fits of the
    # new regime's short windows, then restarts by its own rule on the whole ones
    short = slice(first_cut + 12, first_cut + 25)
    assert (cut.validity[short] == VALIDITY_OK).any()
    np.testing.assert_allclose(cut.driver[short][..., 0], 1.0, atol=0.05)
    np.testing.assert_allclose(cut.driver[first_cut + 80:first_cut + 100, :, 0], 2.0, atol=0.05)


@pytest.mark.parametrize('given_acceleration, most', [(False, 1), (True, 10)])
def test_noisy_steady_run_rarely_cuts(given_acceleration, most):
    """
    NGSIM-like noise, constant parameters, 3 followers x 2 runs x 114 s: few cuts.

    Forward-difference acceleration of the noisy speeds (nearly white): measured 0 cuts here.
    The AR(1) acceleration noise itself (sd 0.15 m/s^2, 1 s correlation) given as the
    measurement: measured 6 here, about 35 per vehicle-hour over 5 followers x 3 noise seeds
    (valid 0.99 of the cycles).
    """
    truth = np.broadcast_to(np.array([[1.4, 1.2, 4.0], [0.8, 2.0, 3.9], [2.2, 0.7, 4.1]]),
                            (1200, 3, 3)).copy()
    replayed = run_of(truth)
    cuts = 0
    for noise_seed in range(2):
        result = replayed(CUT, noise_seed, given_acceleration)
        length = result.window_length[60:]
        cuts += int(((length[1:] < length[:-1]) & (length[:-1] >= 20)).sum())
        assert result.valid[60:].mean() > 0.97
    assert cuts <= most


def test_off_is_the_whole_window_whatever_the_detection_settings(square_step):
    """regime_steps 0 ignores sigma and floor; detection that never fires changes nothing."""
    _, whole = square_step
    truth = np.tile([1.0, 1.5, 4.0], (STEPS, 2, 1))
    truth[SWITCH:, :, 0] = 2.0
    replayed = run_of(truth)
    off = replayed(replace(CUT, regime_steps=0, regime_sigma=1.0, regime_floor_mps2=1e-6))
    never = replayed(replace(CUT, regime_sigma=1e9))
    for other in (off, never):
        for name in ('parameters', 'fitting_error', 'valid', 'validity', 'driver',
                     'driver_std', 'window_length'):
            np.testing.assert_array_equal(getattr(other, name), getattr(whole, name))


@pytest.mark.parametrize('bad', [{'regime_steps': -1}, {'regime_steps': 20},
                                 {'regime_sigma': 0.0}, {'regime_floor_mps2': 0.0}])
def test_config_rejects_bad_regime_settings(bad):
    """Out-of-range detection settings raise ValueError naming them."""
    with pytest.raises(ValueError, match='regime'):
        replace(EstimatorConfig(), **bad).validate()


def test_change_point_stays_at_its_frame_when_the_vehicle_misses_frames():
    """The window after a gap keeps exactly the steps since the change point (frame clock)."""
    cfg = EstimatorConfig(regime_steps=3, seed=3)
    truth = square_wave_parameters(600, 4, seed=0)
    run = simulate(truth, cfg.fixed, seed=0)
    estimator = OnlineIdmEstimator(cfg)
    history = VehicleHistory(cfg.window_steps, capacity=4)
    ids = np.arange(4)
    change, checked = None, 0
    for k in range(run.v.shape[0]):
        if change is not None and change < k <= change + 8:
            continue  # absent for a while right after its change point
        history.push(k, ids, run.v[k], None, run.gap[k], run.v_lead[k], np.ones(4, bool))
        windows = history.windows(ids, k)
        estimate = estimator.update(ids, *windows, history.observed(ids, k), frame=k)
        if change is None and estimator._regime_start[0] != _NO_CHANGE:
            change = int(estimator._regime_start[0])
            assert change <= k  # a frame of the past
        elif change is not None and k > change + 8 and checked < 12:
            frames = k - cfg.window_steps + 1 + np.arange(cfg.window_steps)
            since = int(((frames >= change) & windows[4][0]).sum())
            assert estimate.window_length[0] == since
            checked += 1
    assert checked == 12
