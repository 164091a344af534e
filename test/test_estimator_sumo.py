"""Recovery of SUMO drivers' T and a by the online estimator (node path, pool and memory)."""

from __future__ import annotations

from lc_predictor.estimation.characteristics import estimate_characteristics
from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.estimation.identifiability import PRIOR_SD, VALIDITY_OK
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, TARGET
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import simulate
import numpy as np
import pytest

MIN_WINDOWS = 5  # OK windows a driver needs to be scored


@pytest.fixture(scope='module')
def characteristics():
    """
    Return the neighbourhoods, ground truth and characteristics of one SUMO run.

    3 min of demand: 1.5 min leave about 20 drivers with a valid T, too few for the constant
    guess to be a fair baseline (their true T happened to span little).
    """
    sim = simulate(ScenarioConfig(minutes=3.0, seed=3))
    nbh = build_neighbourhoods(sim.trajectories, 6)
    return nbh, sim.ground_truth, estimate_characteristics(nbh)


def scored_drivers(nbh, ground_truth, ch, key: str, min_windows: int):
    """
    Yield (true ``key``, the driver's rows in frame order) of the drivers scored.

    Selected as ``tools/verify_estimator_sumo.py`` selects them: enough OK windows and a valid T
    (``idm_valid``) at some frame; each test names the row it scores.
    """
    ids = nbh.ids[:, TARGET]
    truth_of = dict(zip(ground_truth['vehicle_id'].tolist(), ground_truth[key].tolist()))
    order = np.argsort(nbh.frame, kind='stable')
    for vehicle in np.unique(ids):
        rows = order[ids[order] == vehicle]
        if (ch.validity[rows] == VALIDITY_OK).sum() >= min_windows and ch.idm_valid[rows].any():
            yield truth_of[int(vehicle)], rows


@pytest.fixture(scope='module')
def per_vehicle_t(characteristics):
    """Return (true T, last valid published driver estimate) of the drivers scored."""
    nbh, ground_truth, ch = characteristics
    truth, estimate = [], []
    for true_t, rows in scored_drivers(nbh, ground_truth, ch, 'T_s', MIN_WINDOWS):
        truth.append(true_t)
        estimate.append(ch.time_headway[rows[ch.idm_valid[rows]][-1]])
    return np.array(truth), np.array(estimate)


def test_driver_t_correlates_with_the_truth_and_beats_a_constant(per_vehicle_t):
    """Rank drivers by T and err less than the best constant (the median truth)."""
    truth, estimate = per_vehicle_t
    assert truth.size >= 12
    corr = np.corrcoef(truth, estimate)[0, 1]
    error = np.median(np.abs(estimate - truth))
    constant = np.median(np.abs(np.median(truth) - truth))
    print(f'drivers {truth.size}, median |dT| {error:.3f} s (constant {constant:.3f}), '
          f'r {corr:.2f}')
    assert corr > 0.6
    assert error < 0.9 * constant


@pytest.fixture(scope='module')
def congested_characteristics():
    """
    Return what :func:`characteristics` does for the congested lane-drop scenario.

    In free flow few pools span the speeds that tell a (``pool_min_speed_range_mps``): 1.5 min
    of it publish no a at all.
    """
    sim = simulate(ScenarioConfig(minutes=1.5, seed=3, exit_lanes=4))
    nbh = build_neighbourhoods(sim.trajectories, 6)
    return nbh, sim.ground_truth, estimate_characteristics(nbh)


def test_driver_a_beats_a_constant(congested_characteristics):
    """The published a (pooled fit) of drivers with a known a errs less than the median truth."""
    nbh, ground_truth, ch = congested_characteristics
    known = ch.max_acceleration_std < 0.999 * PRIOR_SD[1]
    truth, estimate = [], []
    for true_a, rows in scored_drivers(nbh, ground_truth, ch, 'a_mps2', 10):
        if known[rows[-1]]:
            truth.append(true_a)
            estimate.append(ch.max_acceleration[rows[-1]])
    truth, estimate = np.array(truth), np.array(estimate)
    error = np.median(np.abs(estimate - truth))
    constant = np.median(np.abs(np.median(truth) - truth))
    print(f'drivers {truth.size}, median |da| {error:.3f} m/s^2 (constant {constant:.3f})')
    assert truth.size >= 8
    assert error < 0.8 * constant


def test_pooled_t_beats_the_memory_of_window_fits_in_congested_traffic(
        congested_characteristics):
    """
    The pooled fit's T (it estimates each driver's v0, s0, b) errs less than the window fits'.

    The window fits hold v0, s0 and b fixed, and their T absorbs a driver's own s0 (1 m / v
    more or less); measured on this run at the drivers' last frames: median |dT| 0.043 s with
    the pool, 0.080 s without, r 0.87 / 0.86 over 65 drivers.
    """
    nbh, ground_truth, ch = congested_characteristics
    memory_only = estimate_characteristics(nbh, EstimatorConfig(pool_steps=0))
    truth, pooled, windows = [], [], []
    for true_t, rows in scored_drivers(nbh, ground_truth, ch, 'T_s', 10):
        truth.append(true_t)
        pooled.append(ch.time_headway[rows[-1]])
        windows.append(memory_only.time_headway[rows[-1]])
    truth, pooled, windows = np.array(truth), np.array(pooled), np.array(windows)
    assert truth.size >= 40
    assert np.median(np.abs(pooled - truth)) < 0.7 * np.median(np.abs(windows - truth))
    assert np.corrcoef(truth, pooled)[0, 1] > 0.8
