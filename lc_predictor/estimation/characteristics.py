"""
Driving characteristics per frame (the node's cycle) and for a whole Neighbourhoods table.

:class:`CharacteristicsTracker` runs one cycle per frame; :func:`estimate_characteristics`
replays a table frame by frame through it, so dataset features are exactly what the node
publishes. Per frame, every target's car-following step (own speed, gap
``s[p] - length[p] - s[target]`` and speed of the old-lane preceding vehicle ``p``) is pushed into
a :class:`~lc_predictor.estimation.history.VehicleHistory`; the measured acceleration is the
forward difference of the target's speed (the history derives it, so the newest step of a window
has none yet). :func:`~lc_predictor.estimation.mobil.mobil_incentives` uses each slot vehicle's
current estimate (defaults for vehicles that are not targets or have none yet), and
:class:`~lc_predictor.estimation.estimator.OnlineIdmEstimator` runs one cycle for all targets of
the frame. Vehicles unseen for ``stale_after_s`` are forgotten, which bounds memory.

The fit comes after the output (issue 14). The IDM fit of a frame's windows is what costs (GA,
polish, memory: 6 of the fused node's 11 ms per frame at 100 vehicles), and a planner waits for
the frame's predictions, not for its fit. So :meth:`CharacteristicsTracker.step` returns the
frame's characteristics from the estimator as it stands, T, a and their validity from the
windows up to the previous frame, the MOBIL incentives from this frame's neighbourhood, and
leaves this frame's fit pending; :meth:`CharacteristicsTracker.fit_pending` runs it (the nodes
call it after publishing), and the next :meth:`~CharacteristicsTracker.step` runs it first if
nobody did, so the results are the same either way (training data never calls it). The
published T and a are therefore 0.1 s older than the frame, next to a window of 3 s (and a fit
every ``refit_period`` frames).
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.estimation.estimator import EstimatorConfig, IdmEstimate, OnlineIdmEstimator
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.identifiability import PRIOR_SD, VALIDITY_NO_DATA
from lc_predictor.estimation.mobil import mobil_incentives
from lc_predictor.traffic.neighbourhood import (gap_to_preceding, Neighbourhoods, OLD_PRECEDING,
                                                TARGET)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np


@dataclass
class Characteristics:
    """
    Per-row driving characteristics aligned with the Neighbourhoods rows; all finite.

    ``time_headway`` and ``max_acceleration`` are the driver's combined estimate over its
    identifiable windows (T: the pooled joint fit's where it has told T, :mod:`lc_predictor.
    estimation.driver_pool`, else the memory of the window fits, :mod:`lc_predictor.
    estimation.driver_memory`; a: the pooled fit's where it has told a) with standard
    deviations
    ``time_headway_std`` and ``max_acceleration_std``; ``idm_valid`` says the driver's T is
    valid: it has one and its sd is at most ``max_time_headway_sd_s`` (without one the values
    are the last window fit or defaults, the std the prior's). ``validity`` is
    the reason code of this frame's window (:data:`~lc_predictor.estimation.identifiability.
    VALIDITY_NAMES`); ``exponent`` and ``fitting_error`` belong to the last window fit.
    """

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
    time_headway_std: np.ndarray
    max_acceleration_std: np.ndarray
    validity: np.ndarray


def car_following_step(nbh: Neighbourhoods) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (gap, v_lead, valid) of each row's target behind its old-lane preceding vehicle."""
    has = nbh.present[:, OLD_PRECEDING]
    gap = np.nan_to_num(gap_to_preceding(nbh, OLD_PRECEDING), nan=0.0)
    v_lead = np.where(has, nbh.v[:, OLD_PRECEDING], 0.0)
    return gap, v_lead, has & (gap > 0.0)


class CharacteristicsTracker:
    """Online driving characteristics: one :meth:`step` per frame, the estimator node's core."""

    def __init__(self, config: EstimatorConfig = EstimatorConfig(), politeness: float = 0.35,
                 b_safe: float = 4.0, stale_after_s: float = 1.0) -> None:
        """
        Create empty history and estimator state.

        :param config: estimator settings (validated, ValueError).
        :param politeness: MOBIL politeness factor p.
        :param b_safe: MOBIL safe deceleration (m/s^2).
        :param stale_after_s: vehicles unseen this long are forgotten (their track ended).
        """
        self.config = config
        self.politeness = politeness
        self.b_safe = b_safe
        self.stale_after_s = stale_after_s
        self._history = VehicleHistory(config.window_steps)
        self._estimator = OnlineIdmEstimator(config)
        self._stale_check = max(1, int(round(stale_after_s / FRAME_PERIOD_S)))
        self._cycles = 0
        self._pending: tuple | None = None  # the last frame's fit, not run yet
        self._last: IdmEstimate | None = None  # the newest fit's estimates

    def __len__(self) -> int:
        """Return the number of vehicles with estimator state."""
        return len(self._estimator)

    def fit_pending(self) -> None:
        """Run the fit of the last frame's windows if it has not run (cheap when it has)."""
        if self._pending is not None:
            ids, frame = self._pending
            self._pending = None
            self._last = self._estimator.update(
                ids, *self._history.windows(ids, frame), self._history.observed(ids, frame),
                frame=frame)

    def step(self, nbh: Neighbourhoods) -> Characteristics:
        """
        Run one cycle for the rows of one frame (distinct targets); its fit stays pending.

        :param nbh: the neighbourhoods of one frame.
        :return: characteristics aligned with the rows (T and a of the fits so far).
        :raises ValueError: if the rows span several frames or repeat a target.
        """
        frames = np.unique(np.asarray(nbh.frame))
        if frames.size > 1:
            raise ValueError(f'step() takes one frame, got {frames.size}')
        n = len(nbh)
        if n == 0:
            return _empty(0)
        self.fit_pending()
        frame = int(frames[0])
        gap, v_lead, step_valid = car_following_step(nbh)
        ids = nbh.ids[:, TARGET]
        self._history.push(frame, ids, nbh.v[:, TARGET], None, gap, v_lead, step_valid)
        params, _ = self._estimator.parameters(nbh.ids)
        estimate = self._current(ids, params[:, TARGET])
        self._pending = (ids.copy(), frame)  # its windows are read when it runs
        mobil = mobil_incentives(nbh.s, nbh.v, nbh.length, nbh.present, nbh.left_lane_exists,
                                 nbh.right_lane_exists, params, politeness=self.politeness,
                                 b_safe=self.b_safe, fixed=self.config.fixed)
        if self._cycles % self._stale_check == 0:
            self._estimator.forget(self._history.drop_stale(frame, self.stale_after_s))
        self._cycles += 1
        return Characteristics(
            time_headway=estimate.driver[:, 0], max_acceleration=estimate.driver[:, 1],
            exponent=estimate.exponent, fitting_error=estimate.fitting_error,
            window_length=estimate.window_length, idm_valid=estimate.driver_valid,
            cluster_index=estimate.cluster_index, cluster_count=estimate.cluster_count,
            incentive_left=mobil.left, incentive_right=mobil.right,
            left_valid=mobil.left_valid, right_valid=mobil.right_valid,
            safe_left=mobil.safe_left, safe_right=mobil.safe_right,
            time_headway_std=estimate.driver_std[:, 0],
            max_acceleration_std=estimate.driver_std[:, 1], validity=estimate.validity)

    def _current(self, ids: np.ndarray, params: np.ndarray) -> IdmEstimate:
        """
        Return the newest fit's estimates of the given vehicles.

        A vehicle the newest fit did not cover (its first frame, or back after a gap) gets its
        current parameters ``params`` (N, 3) with validity ``no data`` and the prior's sd.
        """
        n = ids.shape[0]
        out = IdmEstimate(
            vehicle_id=ids.copy(), time_headway=params[:, 0].copy(),
            max_acceleration=params[:, 1].copy(), exponent=params[:, 2].copy(),
            fitting_error=np.zeros(n), window_length=np.zeros(n, dtype=np.int64),
            valid=np.zeros(n, dtype=bool), cluster_index=np.full(n, -1, dtype=np.int64),
            cluster_count=np.zeros(n, dtype=np.int64),
            validity=np.full(n, VALIDITY_NO_DATA, dtype=np.int64),
            window_sd=np.tile(PRIOR_SD[:2], (n, 1)), driver=params[:, :2].copy(),
            driver_std=np.tile(PRIOR_SD[:2], (n, 1)), driver_valid=np.zeros(n, dtype=bool))
        last = self._last
        if last is None or last.vehicle_id.size == 0:
            return out
        order = np.argsort(last.vehicle_id, kind='stable')
        pos = np.minimum(np.searchsorted(last.vehicle_id, ids, sorter=order), order.size - 1)
        found = last.vehicle_id[order[pos]] == ids
        rows = order[pos[found]]
        for name in IdmEstimate.__dataclass_fields__:
            getattr(out, name)[found] = getattr(last, name)[rows]
        return out


def _empty(n: int) -> Characteristics:
    floats = ('time_headway', 'max_acceleration', 'exponent', 'fitting_error',
              'incentive_left', 'incentive_right', 'time_headway_std', 'max_acceleration_std')
    ints = ('window_length', 'cluster_index', 'cluster_count', 'validity')
    values = {name: np.zeros(n) for name in floats}
    values.update({name: np.zeros(n, dtype=np.int64) for name in ints})
    values.update({name: np.zeros(n, dtype=bool) for name in
                   ('idm_valid', 'left_valid', 'right_valid', 'safe_left', 'safe_right')})
    return Characteristics(**values)


def estimate_characteristics(nbh: Neighbourhoods, config: EstimatorConfig = EstimatorConfig(),
                             politeness: float = 0.35, b_safe: float = 4.0,
                             stale_after_s: float = 1.0) -> Characteristics:
    """
    Replay the table frame by frame through :class:`CharacteristicsTracker`.

    :param nbh: neighbourhood rows (one row per target and frame).
    :param config: estimator settings.
    :param politeness: MOBIL politeness factor p.
    :param b_safe: MOBIL safe deceleration (m/s^2).
    :param stale_after_s: vehicles unseen this long are forgotten (their track ended).
    :return: characteristics aligned with the rows of ``nbh``.
    """
    tracker = CharacteristicsTracker(config, politeness, b_safe, stale_after_s)
    out = _empty(len(nbh))
    frames = np.asarray(nbh.frame)
    order = np.argsort(frames, kind='stable')
    for rows in np.split(order, np.flatnonzero(np.diff(frames[order])) + 1):
        if rows.size == 0:
            continue
        step = tracker.step(nbh.select(rows))
        for name in out.__dataclass_fields__:
            getattr(out, name)[rows] = getattr(step, name)
    return out
