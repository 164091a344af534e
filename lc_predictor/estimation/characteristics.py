"""
Offline driving characteristics for a Neighbourhoods table, replayed as the node does it.

Frames are processed in order. Per frame, every target's car-following step (own speed, gap
``s[p] - length[p] - s[target]`` and speed of the old-lane preceding vehicle ``p``) is pushed into
a :class:`~lc_predictor.estimation.history.VehicleHistory`; the measured acceleration is the
forward difference of the target's speed (the history derives it, so the newest step of a window
has none yet). Then :class:`~lc_predictor.estimation.estimator.OnlineIdmEstimator` runs one cycle
for all targets of the frame and :func:`~lc_predictor.estimation.mobil.mobil_incentives` uses each
slot vehicle's current estimate (defaults for vehicles that are not targets or have none yet).
This is exactly one node cycle per frame, so dataset features match what the node publishes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.mobil import mobil_incentives
from lc_predictor.traffic.neighbourhood import (gap_to_preceding, Neighbourhoods, OLD_PRECEDING,
                                                TARGET)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S


@dataclass
class Characteristics:
    """Per-row driving characteristics aligned with the Neighbourhoods rows; all finite."""

    time_headway: np.ndarray
    max_acceleration: np.ndarray
    exponent: np.ndarray
    fitting_error: np.ndarray
    window_length: np.ndarray
    idm_valid: np.ndarray
    cluster_index: np.ndarray
    cluster_count: np.ndarray
    incentive_left: np.ndarray
    incentive_right: np.ndarray
    left_valid: np.ndarray
    right_valid: np.ndarray
    safe_left: np.ndarray
    safe_right: np.ndarray


def car_following_step(nbh: Neighbourhoods) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (gap, v_lead, valid) of each row's target behind its old-lane preceding vehicle."""
    has = nbh.present[:, OLD_PRECEDING]
    gap = np.nan_to_num(gap_to_preceding(nbh, OLD_PRECEDING), nan=0.0)
    v_lead = np.where(has, nbh.v[:, OLD_PRECEDING], 0.0)
    return gap, v_lead, has & (gap > 0.0)


def estimate_characteristics(nbh: Neighbourhoods, config: EstimatorConfig = EstimatorConfig(),
                             politeness: float = 0.35, b_safe: float = 4.0,
                             stale_after_s: float = 1.0) -> Characteristics:
    """
    Replay the table frame by frame through history, estimator and MOBIL.

    :param nbh: neighbourhood rows sorted by (frame, target id).
    :param config: estimator settings.
    :param politeness: MOBIL politeness factor p.
    :param b_safe: MOBIL safe deceleration (m/s^2).
    :param stale_after_s: vehicles unseen this long are forgotten (their track ended).
    :return: characteristics aligned with the rows of ``nbh``.
    """
    n = len(nbh)
    history = VehicleHistory(config.window_steps)
    estimator = OnlineIdmEstimator(config)
    out = {name: np.zeros(n) for name in ('time_headway', 'max_acceleration', 'exponent',
                                          'fitting_error', 'incentive_left', 'incentive_right')}
    ints = {name: np.zeros(n, dtype=np.int64) for name in
            ('window_length', 'cluster_index', 'cluster_count')}
    flags = {name: np.zeros(n, dtype=bool) for name in
             ('idm_valid', 'left_valid', 'right_valid', 'safe_left', 'safe_right')}
    gap, v_lead, step_valid = car_following_step(nbh)
    frames = np.asarray(nbh.frame)
    order = np.argsort(frames, kind='stable')
    bounds = np.flatnonzero(np.diff(frames[order])) + 1
    stale_check = max(1, int(round(stale_after_s / FRAME_PERIOD_S)))
    for k, rows in enumerate(np.split(order, bounds)):
        if rows.size == 0:
            continue
        frame = int(frames[rows[0]])
        ids = nbh.ids[rows, TARGET]
        history.push(frame, ids, nbh.v[rows, TARGET], None, gap[rows], v_lead[rows],
                     step_valid[rows])
        estimate = estimator.update(ids, *history.windows(ids, frame))
        out['time_headway'][rows] = estimate.time_headway
        out['max_acceleration'][rows] = estimate.max_acceleration
        out['exponent'][rows] = estimate.exponent
        out['fitting_error'][rows] = estimate.fitting_error
        ints['window_length'][rows] = estimate.window_length
        ints['cluster_index'][rows] = estimate.cluster_index
        ints['cluster_count'][rows] = estimate.cluster_count
        flags['idm_valid'][rows] = estimate.valid
        params, _ = estimator.parameters(nbh.ids[rows])
        mobil = mobil_incentives(nbh.s[rows], nbh.v[rows], nbh.length[rows], nbh.present[rows],
                                 nbh.left_lane_exists[rows], nbh.right_lane_exists[rows],
                                 params, politeness=politeness, b_safe=b_safe,
                                 fixed=config.fixed)
        out['incentive_left'][rows] = mobil.left
        out['incentive_right'][rows] = mobil.right
        for name in ('left_valid', 'right_valid', 'safe_left', 'safe_right'):
            flags[name][rows] = getattr(mobil, name)
        if k % stale_check == 0:
            estimator.forget(history.drop_stale(frame, stale_after_s))
    return Characteristics(**out, **ints, **flags)
