"""Tests of the estimator's refit period: who is fitted when, what held vehicles report."""

from dataclasses import replace

from lc_predictor.estimation.driver_memory import MemorySettings
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator, refit_due
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.idm import DEFAULT_PARAMETERS
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.synthetic import (add_measurement_noise, simulate,
                                               square_wave_parameters)
import numpy as np
import pytest

STEPS, VEHICLES = 150, 6
IDS = np.arange(VEHICLES) * 3 + 5  # ids of one residue mod 3: the phase must still spread
HELD_FIELDS = ('time_headway', 'max_acceleration', 'exponent', 'fitting_error', 'valid',
               'validity', 'window_sd', 'cluster_index')


@pytest.fixture(scope='module')
def noisy_run():
    """Six noisy IDM followers whose parameters follow square waves."""
    truth = square_wave_parameters(STEPS, VEHICLES, seed=7)
    return add_measurement_noise(simulate(truth, seed=7), seed=7)


def run_outputs(run, config: EstimatorConfig, frame_given: bool = True,
                on_cycle=None) -> list:
    """Return every cycle's IdmEstimate of the run (vehicle j has id IDS[j])."""
    est = OnlineIdmEstimator(config)
    history = VehicleHistory(config.window_steps)
    ones = np.ones(VEHICLES, dtype=bool)
    out = []
    for k in range(STEPS):
        if on_cycle is not None:
            on_cycle(k)
        history.push(k, IDS, run.v[k], None, run.gap[k], run.v_lead[k], ones)
        out.append(est.update(IDS, *history.windows(IDS, k), history.observed(IDS, k),
                              frame=k if frame_given else None))
    return out


def test_period_one_gives_the_results_of_the_estimator_before_the_refit_period(noisy_run):
    """
    Sums of every output over the run, as the estimator gave them before ``refit_period``.

    Recorded from the commit before it (0b2faad); a deliberate change of the estimator's
    results must record them anew. The pooled a's speed-range rule came later: it is off here
    (``pool_min_speed_range_mps`` 0), and with it on only the driver's a differs on this run
    (every pool that tells T spans more than 3 m/s; the rule holds for the pooled T too). The
    driver's T from the pooled fit came later still: the driver columns' sums are recorded
    anew there (the a column differs from before it only by the pool's restarts at the square
    waves' switches, which forget the old pooled a). The window's looser sd(T) limit came after: it
    is set to the one limit of before here (``max_window_time_headway_sd_s`` 0.12), and then
    only ``driver_valid`` differs (recorded anew: valid where the driver's sd(T) is at most
    ``max_time_headway_sd_s``, not wherever the memory has a T). The pooled a's residual rule
    came last: it is off here too (``pool_max_residual_mps2`` inf; the run is noisy, and with
    it on no pooled a is told).
    """
    out = run_outputs(noisy_run, EstimatorConfig(seed=2, refit_period=1,
                                                 pool_min_speed_range_mps=0.0,
                                                 max_window_time_headway_sd_s=0.12,
                                                 pool_max_residual_mps2=np.inf))
    floats = {'time_headway': 1297.3727096189466, 'max_acceleration': 1458.0384527290166,
              'exponent': 3599.3952565254035, 'fitting_error': 264.46557391026914,
              'window_sd': 1179.0611643882055}
    ints = {'validity': 4030, 'valid': 840, 'cluster_index': 113, 'driver_valid': 266}
    for name, total in floats.items():
        assert sum(np.sum(getattr(e, name)) for e in out) == pytest.approx(total, rel=1e-12)
    for name, total in ints.items():
        assert int(sum(np.sum(getattr(e, name)) for e in out)) == total, name
    driver = {'driver': [1477.6309057548526, 1292.8272026855539],
              'driver_std': [476.53805933052246, 1879.9522834729578]}
    for name, totals in driver.items():
        sums = np.sum([np.sum(getattr(e, name), axis=0) for e in out], axis=0)
        assert sums == pytest.approx(totals, rel=1e-12), name
    assert sum(int((e.validity == 0).sum()) for e in out) == 279  # the memory is exercised
    ruled = run_outputs(noisy_run, EstimatorConfig(seed=2, refit_period=1,
                                                   max_window_time_headway_sd_s=0.12,
                                                   pool_max_residual_mps2=np.inf))
    for before, after in zip(out, ruled):
        assert np.array_equal(before.time_headway, after.time_headway)
        assert np.array_equal(before.driver[:, 0], after.driver[:, 0])
    assert any(not np.array_equal(e.driver[:, 1], r.driver[:, 1]) for e, r in zip(out, ruled))


def test_phase_spreads_any_ids_evenly():
    for ids in (np.arange(3000), np.arange(3000) * 3, np.arange(3000) * 10 + 7):
        for period in (2, 3, 4):
            per_cycle = [refit_due(ids, np.full(ids.size, c), period).sum()
                         for c in range(period)]
            assert sum(per_cycle) == ids.size  # each vehicle once per period
            assert max(per_cycle) < 1.15 * ids.size / period
    assert refit_due(np.arange(5), np.arange(5), 1).all()


@pytest.mark.parametrize('period, frame_given', [(3, True), (2, False), (4, True)])
def test_each_vehicle_is_fitted_once_per_period_and_held_values_repeat(
        noisy_run, monkeypatch, period, frame_given):
    fitted = []  # rows fitted per cycle, as the polish sees them
    polish = OnlineIdmEstimator._polish

    def spy(self, windows, result):
        fitted[-1] += windows.count.shape[0]
        polish(self, windows, result)

    monkeypatch.setattr(OnlineIdmEstimator, '_polish', spy)
    # without regime-change detection, whose new change points are due off their phase
    config = EstimatorConfig(seed=2, refit_period=period, regime_steps=0)
    out = run_outputs(noisy_run, config, frame_given, lambda k: fitted.append(0))
    start = next(k for k, e in enumerate(out) if e.valid.all())  # every vehicle has a fit
    # every vehicle is present from step 0: its own cycle count is the frame
    due = np.array([refit_due(IDS, np.full(VEHICLES, k), period) for k in range(STEPS)])
    first = next(k for k, e in enumerate(out) if e.valid.any())
    assert fitted[first] == VEHICLES == out[first].valid.sum()  # no fit yet: due, any phase
    for k in range(start + 1, STEPS):
        previous, now = out[k - 1], out[k]
        assert fitted[k] == (due[k] & now.valid).sum()
        held = ~due[k]
        for name in HELD_FIELDS:
            np.testing.assert_array_equal(getattr(now, name)[held], getattr(previous, name)[held],
                                          err_msg=name)
        np.testing.assert_array_equal(now.driver[held], previous.driver[held])
        assert (now.driver_std[held] >= previous.driver_std[held]).all()  # drift per cycle
        moved = due[k] & now.valid  # a fit of a new noisy window changes its error
        assert (now.fitting_error[moved] != previous.fitting_error[moved]).all()
    later = due[start + 1:]
    assert (later.sum(axis=1) < VEHICLES).all()  # no cycle where all refit after start-up
    assert (np.abs(later.sum(axis=0) - later.shape[0] / period) <= 1).all()
    assert sum(fitted[start + 1:]) < 0.6 * VEHICLES * later.shape[0]


def test_a_new_vehicle_is_fitted_in_its_first_cycle(noisy_run):
    period, w = 4, 30
    est = OnlineIdmEstimator(EstimatorConfig(seed=2, refit_period=period))
    run = noisy_run
    window = [x[w:2 * w, :1].T for x in (run.v, run.a, run.gap, run.v_lead)]
    ones = np.ones((1, w), dtype=bool)
    vid = np.array([IDS[0]])

    def due(f: int) -> bool:
        return bool(refit_due(vid, np.array([f]), period)[0])

    frame = next(f for f in range(100, 110) if not due(f) and not due(f + 1))
    first = est.update(vid, *window, ones, ones, frame=frame)
    assert first.valid[0] and not np.array_equal(first.parameters()[0], DEFAULT_PARAMETERS)
    again = est.update(vid, *[x + 0.01 for x in window], ones, ones, frame=frame + 1)
    for name in HELD_FIELDS:
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))


def test_memory_counts_the_overlap_of_fits_k_apart():
    base = MemorySettings(window_steps=30, change_steps=10, ewma_rate=0.03)
    assert base.overlap() == 30.0 and base.change_fits() == 10 and base.fit_rate() == 0.03
    three = replace(base, refit_period=3)
    assert three.overlap() == 10.0 and three.change_fits() == 4
    assert three.fit_rate() == pytest.approx(1 - 0.97 ** 3)
    config = EstimatorConfig(refit_period=3)
    assert OnlineIdmEstimator(config)._memory.settings.refit_period == 3
    assert LeastSquaresIdmEstimator(config)._memory.settings.refit_period == 1  # every cycle


@pytest.mark.parametrize('period', [0, 30])
def test_config_refuses_a_period_outside_one_to_window_minus_one(period):
    with pytest.raises(ValueError, match='refit_period'):
        EstimatorConfig(refit_period=period).validate()


@pytest.mark.ros
def test_node_parameter_is_declared_with_its_range_and_validated():
    from lc_predictor.nodes.estimator import Estimator
    import rclpy
    from rclpy.context import Context
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter
    from ros_helpers import BASE_DOMAIN

    context = Context()
    rclpy.init(context=context, domain_id=BASE_DOMAIN + 23)
    try:
        node = Estimator(context=context, parameter_overrides=[Parameter('refit_period', value=2)])
        try:
            assert node.stage.settings.config.refit_period == 2
            assert '[1, 10]' in node.describe_parameter('refit_period').description
        finally:
            node.destroy_node()
        assert Estimator(context=context).stage.settings.config.refit_period == \
            EstimatorConfig.refit_period
        with pytest.raises(InvalidParameterValueException):
            Estimator(context=context, parameter_overrides=[Parameter('refit_period', value=0)])
        with pytest.raises(ValueError, match='refit_period'):
            Estimator(context=context, parameter_overrides=[
                Parameter('window_steps', value=10), Parameter('refit_period', value=10)])
    finally:
        rclpy.try_shutdown(context=context)
