"""Recovery of SUMO drivers' time headway T by the online GA estimator (node path)."""

from __future__ import annotations

from lc_predictor.estimation.characteristics import car_following_step, estimate_characteristics
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, TARGET
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import simulate
import numpy as np
import pytest

MAX_GAP_M = 50.0  # free-road windows carry no information on T
MIN_WINDOWS = 10


@pytest.fixture(scope='module')
def per_vehicle_t():
    """Return (true T, per-vehicle median GA + eTS estimate) over following windows."""
    sim = simulate(ScenarioConfig(minutes=1.0, seed=3))
    nbh = build_neighbourhoods(sim.trajectories, 6)
    ch = estimate_characteristics(nbh)
    gap, _, has_leader = car_following_step(nbh)
    scored = ch.idm_valid & has_leader & (gap < MAX_GAP_M)
    ids = nbh.ids[:, TARGET]
    truth_of = dict(zip(sim.ground_truth['vehicle_id'].tolist(),
                        sim.ground_truth['T_s'].tolist()))
    truth, estimate = [], []
    for vehicle in np.unique(ids[scored]):
        rows = scored & (ids == vehicle)
        if rows.sum() >= MIN_WINDOWS:
            truth.append(truth_of[int(vehicle)])
            estimate.append(np.median(ch.time_headway[rows]))
    return np.array(truth), np.array(estimate)


def test_median_t_correlates_with_the_truth_and_beats_a_constant(per_vehicle_t):
    """Rank drivers by T and err less than the best constant (the median truth)."""
    truth, estimate = per_vehicle_t
    assert truth.size >= 30
    corr = np.corrcoef(truth, estimate)[0, 1]
    error = np.median(np.abs(estimate - truth))
    constant = np.median(np.abs(np.median(truth) - truth))
    assert corr > 0.2
    assert error < constant
