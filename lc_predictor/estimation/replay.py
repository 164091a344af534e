"""
Replay time-major car-following arrays through history and an online estimator.

Used by the verification and benchmark tools (and meant for the SUMO recovery check): step k
pushes the k-th sample of every present vehicle into a
:class:`~lc_predictor.estimation.history.VehicleHistory` and runs one estimator cycle for them,
exactly as the estimator node does every 0.1 s. The result holds every cycle's estimates and
the wall time of each cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Protocol

from lc_predictor.estimation.estimator import IdmEstimate
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.identifiability import VALIDITY_NO_DATA
import numpy as np


class OnlineEstimator(Protocol):
    """What the replay needs of an estimator."""

    config: object

    def update(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
               v_lead: np.ndarray, valid: np.ndarray,
               observed: np.ndarray | None = None,
               frame: int | np.ndarray | None = None) -> IdmEstimate:
        """Run one cycle (``frame``: the cycle's frame index, the estimator's clock)."""


@dataclass
class ReplayResult:
    """(K, N) arrays of every cycle; entries of absent vehicles are 0 / False / NO_DATA."""

    parameters: np.ndarray  # (K, N, 3) [T, a, delta]
    fitting_error: np.ndarray  # (K, N) m/s^2
    valid: np.ndarray  # (K, N) bool
    validity: np.ndarray  # (K, N) int64 window reason code (NO_DATA where absent)
    window_sd: np.ndarray  # (K, N, 2) sd of the window fit's [T, a]
    driver: np.ndarray  # (K, N, 2) per-driver [T, a]
    driver_std: np.ndarray  # (K, N, 2) its sd
    driver_valid: np.ndarray  # (K, N) bool
    window_length: np.ndarray  # (K, N) int64
    cluster_count: np.ndarray  # (K, N) int64
    cycle_time_s: np.ndarray  # (K,) wall time of history + estimator per cycle


def replay(estimator: OnlineEstimator, v: np.ndarray, a: np.ndarray | None, gap: np.ndarray,
           v_lead: np.ndarray, valid: np.ndarray, present: np.ndarray | None = None,
           window_steps: int = 30) -> ReplayResult:
    """
    Replay (K, N) arrays; vehicle j has id j.

    :param estimator: an online estimator (GA or least squares).
    :param v: (K, N) speeds (m/s).
    :param a: (K, N) measured accelerations (m/s^2), or None for the history's forward
        difference.
    :param gap: (K, N) bumper gaps (m).
    :param v_lead: (K, N) leader speeds (m/s).
    :param valid: (K, N) bool step validity.
    :param present: (K, N) bool, vehicle exists at step k (default all).
    :param window_steps: W of the history (must match the estimator's).
    :return: every cycle's estimates and timings.
    """
    steps, n = v.shape
    present = np.ones((steps, n), dtype=bool) if present is None else present
    history = VehicleHistory(window_steps, capacity=n)
    out = ReplayResult(parameters=np.zeros((steps, n, 3)), fitting_error=np.zeros((steps, n)),
                       valid=np.zeros((steps, n), dtype=bool),
                       validity=np.full((steps, n), VALIDITY_NO_DATA, dtype=np.int64),
                       window_sd=np.zeros((steps, n, 2)),
                       driver=np.zeros((steps, n, 2)), driver_std=np.zeros((steps, n, 2)),
                       driver_valid=np.zeros((steps, n), dtype=bool),
                       window_length=np.zeros((steps, n), dtype=np.int64),
                       cluster_count=np.zeros((steps, n), dtype=np.int64),
                       cycle_time_s=np.zeros(steps))
    all_ids = np.arange(n, dtype=np.int64)
    for k in range(steps):
        ids = all_ids[present[k]]
        if ids.size == 0:
            continue
        start = time.perf_counter()
        history.push(k, ids, v[k, ids], None if a is None else a[k, ids], gap[k, ids],
                     v_lead[k, ids], valid[k, ids])
        estimate = estimator.update(ids, *history.windows(ids, k), history.observed(ids, k),
                                    frame=k)
        out.cycle_time_s[k] = time.perf_counter() - start
        out.parameters[k, ids] = estimate.parameters()
        out.fitting_error[k, ids] = estimate.fitting_error
        out.valid[k, ids] = estimate.valid
        out.validity[k, ids] = estimate.validity
        out.window_sd[k, ids] = estimate.window_sd
        out.driver[k, ids] = estimate.driver
        out.driver_std[k, ids] = estimate.driver_std
        out.driver_valid[k, ids] = estimate.driver_valid
        out.window_length[k, ids] = estimate.window_length
        out.cluster_count[k, ids] = estimate.cluster_count
    return out
