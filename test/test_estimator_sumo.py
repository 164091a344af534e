"""Recovery of SUMO drivers' time headway T by the online estimator (node path, driver memory)."""

from __future__ import annotations

from lc_predictor.estimation.characteristics import estimate_characteristics
from lc_predictor.estimation.identifiability import VALIDITY_OK
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, TARGET
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import simulate
import numpy as np
import pytest

MIN_WINDOWS = 5  # OK windows a driver needs to be scored


@pytest.fixture(scope='module')
def per_vehicle_t():
    """Return (true T, last published driver estimate) of drivers with enough OK windows."""
    sim = simulate(ScenarioConfig(minutes=1.5, seed=3))
    nbh = build_neighbourhoods(sim.trajectories, 6)
    ch = estimate_characteristics(nbh)
    ids = nbh.ids[:, TARGET]
    truth_of = dict(zip(sim.ground_truth['vehicle_id'].tolist(),
                        sim.ground_truth['T_s'].tolist()))
    truth, estimate = [], []
    order = np.argsort(nbh.frame, kind='stable')
    for vehicle in np.unique(ids):
        rows = order[ids[order] == vehicle]
        if (ch.validity[rows] == VALIDITY_OK).sum() >= MIN_WINDOWS:
            truth.append(truth_of[int(vehicle)])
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
