"""
Causal (past-and-present-only) estimates of rates per track, and the model's input modes.

A tracker that reports positions without lateral speed (or without acceleration) leaves the
method blind to the lateral motion that announces a lane change. :class:`TrackRateFilter` is a
constant-velocity Kalman filter per track: each update predicts every known track to the new
stamp and corrects it with the new measurement, so its estimate at a stamp depends only on that
stamp's and earlier samples, as the car would have them. A track's state is dropped when it has
not been updated for ``forget_after_s``, when its stamp goes backwards, or when it comes back
after more than ``max_gap_s``. :class:`CausalKinematics` holds one filter on ``d`` (lateral speed)
and one on ``v`` (longitudinal acceleration).

The same object serves both paths: the tracker adapter calls :meth:`CausalKinematics.update` per
message, and :func:`causal_kinematics` replays a whole ``Trajectories`` table frame by frame
through it, so the training rows of a table are exactly what the adapter computes online.

Input modes of loaders and datasets (:func:`apply_input_mode`):

- ``'tracker'``: raw positions (``s``, ``d`` as recorded), speed and acceleration as the data
  reports them (``v_raw``, ``a_raw``), lateral speed from the causal filter on ``d``. Nothing
  depends on later samples.
- ``'as-recorded'``: the centred Savitzky-Golay smoothing of ``smoothing.smooth_kinematics``
  (sees 0.75 s ahead: for comparison with earlier figures only).

Lateral noise defaults: ``d`` measurement sd 0.05 m and white lateral acceleration sd 5 m/s^2,
chosen on the CommonRoad US-101 dev set (never acceptance) as the lowest RMSE against the centred
smoothed lateral speed over a grid (``tools/causal_filter_grid.py``): 0.145 m/s over all rows,
0.246 m/s within 3 s of a change (0.262 / 0.498 with 0.25 m and 1 m/s^2). Only the ratio matters
much: about q dt^2 / r = 1.3 is best. The longitudinal filter (acceleration from ``v``, used only
when a tracker gives none) is not tuned.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.traffic.trajectories import Trajectories
import numpy as np

INPUT_MODES = ('tracker', 'as-recorded')
DEFAULT_INPUT_MODE = 'tracker'


@dataclass(frozen=True)
class RateFilterSettings:
    """Noise model and track bookkeeping of one :class:`TrackRateFilter`."""

    measurement_sd: float  # sd of the measured quantity (its unit)
    rate_change_sd: float  # sd of the white rate derivative (unit / s^2)
    initial_rate_sd: float  # prior sd of the rate of a new track (unit / s)
    max_gap_s: float = 0.35  # a track silent longer restarts (three lost frames at 10 Hz)
    forget_after_s: float = 1.0  # state of tracks silent this long is dropped
    max_abs_rate: float = 1e3  # reported rates are clipped to this (a jump of a track's value)

    def __post_init__(self) -> None:
        """Refuse settings that make the filter meaningless."""
        for name in ('measurement_sd', 'rate_change_sd', 'initial_rate_sd', 'max_gap_s',
                     'forget_after_s', 'max_abs_rate'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be positive and finite, got {value}')


# rates clipped to what sanitize_objects accepts from a tracker (10 m/s lateral, 15 m/s^2)
LATERAL_SETTINGS = RateFilterSettings(measurement_sd=0.05, rate_change_sd=5.0,
                                      initial_rate_sd=0.5, max_abs_rate=10.0)
LONGITUDINAL_SETTINGS = RateFilterSettings(measurement_sd=0.3, rate_change_sd=3.0,
                                           initial_rate_sd=1.0, max_abs_rate=15.0)

_SAME_STAMP_S = 1e-6


class TrackRateFilter:
    """
    Constant-velocity Kalman filters of one quantity, one per track id, updated together.

    State per track: the quantity, its rate, their covariance and the last stamp. An update at a
    stamp equal to a track's last stamp leaves that track unchanged (a repeated message).
    """

    def __init__(self, settings: RateFilterSettings) -> None:
        """Create an empty filter bank."""
        self.settings = settings
        self._ids = np.zeros(0, dtype=np.int64)  # sorted
        self._x = np.zeros((0, 2))  # value, rate
        self._p = np.zeros((0, 3))  # P00, P01, P11
        self._t = np.zeros(0)

    def __len__(self) -> int:
        """Return the number of tracks with state."""
        return int(self._ids.shape[0])

    def reset(self) -> None:
        """Forget every track."""
        self.__init__(self.settings)

    def update(self, ids: np.ndarray, time_s: float, z: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """
        Correct the tracks ``ids`` with measurements ``z`` at ``time_s``; return value and rate.

        :param ids: (n,) distinct track ids of this message.
        :param time_s: the message stamp (s).
        :param z: (n,) measurements; a non-finite one leaves its track unchanged.
        :return: filtered values and rates (n,); a new track's rate is 0, its value ``z``;
            rates are clipped to ``max_abs_rate`` (the state is not).
        :raises ValueError: on repeated ids.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        if np.unique(ids).size != ids.size:
            raise ValueError('TrackRateFilter.update takes distinct ids')
        time_s = float(time_s)
        self._forget(time_s, keep=ids)
        cfg = self.settings
        pos = np.searchsorted(self._ids, ids)
        known = pos < len(self._ids)
        known[known] = self._ids[pos[known]] == ids[known]
        dt = np.zeros(ids.size)
        if len(self._ids):
            dt = np.where(known, time_s - self._t[np.minimum(pos, len(self._ids) - 1)], 0.0)
        finite = np.isfinite(z)
        restart = known & ((dt < -_SAME_STAMP_S) | (dt > cfg.max_gap_s))
        same = known & ~restart & (np.abs(dt) <= _SAME_STAMP_S)
        step = known & ~restart & ~same & finite
        new = (~known | restart) & finite

        x = np.zeros((ids.size, 2))
        p = np.zeros((ids.size, 3))
        if known.any():
            x[known] = self._x[pos[known]]
            p[known] = self._p[pos[known]]
        if step.any():
            x[step], p[step] = _kalman_step(x[step], p[step], dt[step], z[step], cfg)
        x[new] = np.column_stack((z[new], np.zeros(np.count_nonzero(new))))
        p[new] = [cfg.measurement_sd ** 2, 0.0, cfg.initial_rate_sd ** 2]

        write = step | new
        self._store(ids, x, p, time_s, pos, write & known, write & ~known)
        value = np.where(known | new, x[:, 0], z)
        rate = np.clip(np.where(known | new, x[:, 1], 0.0), -cfg.max_abs_rate, cfg.max_abs_rate)
        return value, rate

    def _store(self, ids: np.ndarray, x: np.ndarray, p: np.ndarray, time_s: float,
               pos: np.ndarray, in_place: np.ndarray, insert: np.ndarray) -> None:
        """Write the states of known tracks in place and insert new ones, keeping ids sorted."""
        at = pos[in_place]
        self._x[at], self._p[at], self._t[at] = x[in_place], p[in_place], time_s
        if insert.any():
            all_ids = np.concatenate((self._ids, ids[insert]))
            order = np.argsort(all_ids, kind='stable')
            self._ids = all_ids[order]
            self._x = np.concatenate((self._x, x[insert]))[order]
            self._p = np.concatenate((self._p, p[insert]))[order]
            self._t = np.concatenate((self._t, np.full(np.count_nonzero(insert), time_s)))[order]

    def _forget(self, time_s: float, keep: np.ndarray) -> None:
        """Drop tracks not updated within ``forget_after_s`` of now (this update's excepted)."""
        if not len(self._ids):
            return
        age = np.abs(time_s - self._t)  # a stamp far in a track's past counts as silence too
        stale = (age > self.settings.forget_after_s) & ~np.isin(self._ids, keep)
        if stale.any():
            live = ~stale
            self._ids, self._x = self._ids[live], self._x[live]
            self._p, self._t = self._p[live], self._t[live]


def _kalman_step(x: np.ndarray, p: np.ndarray, dt: np.ndarray, z: np.ndarray,
                 cfg: RateFilterSettings) -> tuple[np.ndarray, np.ndarray]:
    """Predict (constant rate, white rate derivative) over dt and correct with z."""
    q = cfg.rate_change_sd ** 2
    p00, p01, p11 = p[:, 0], p[:, 1], p[:, 2]
    x0 = x[:, 0] + dt * x[:, 1]
    x1 = x[:, 1]
    m00 = p00 + 2.0 * dt * p01 + dt * dt * p11 + q * dt ** 4 / 4.0
    m01 = p01 + dt * p11 + q * dt ** 3 / 2.0
    m11 = p11 + q * dt ** 2
    s = m00 + cfg.measurement_sd ** 2
    k0, k1 = m00 / s, m01 / s
    innovation = z - x0
    out_x = np.column_stack((x0 + k0 * innovation, x1 + k1 * innovation))
    out_p = np.column_stack(((1.0 - k0) * m00, (1.0 - k0) * m01, m11 - k1 * m01))
    return out_x, out_p


class CausalKinematics:
    """
    Per-track causal lateral speed (filter on ``d``) and acceleration (filter on ``v``).

    What the tracker adapter holds: one :meth:`update` per message, for every object of it.
    """

    def __init__(self, lateral: RateFilterSettings = LATERAL_SETTINGS,
                 longitudinal: RateFilterSettings = LONGITUDINAL_SETTINGS) -> None:
        """Create empty per-track state."""
        self.lateral = TrackRateFilter(lateral)
        self.longitudinal = TrackRateFilter(longitudinal)

    def __len__(self) -> int:
        """Return the number of tracks with lateral state."""
        return len(self.lateral)

    def reset(self) -> None:
        """Forget every track (time jumped)."""
        self.lateral.reset()
        self.longitudinal.reset()

    def update(self, ids: np.ndarray, time_s: float, d: np.ndarray,
               v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the causal lateral speed and longitudinal acceleration of one message's objects.

        :param ids: (n,) distinct object ids.
        :param time_s: message stamp (s).
        :param d: (n,) lateral positions (m).
        :param v: (n,) speeds (m/s).
        :return: lateral speed (m/s) and acceleration (m/s^2), (n,) each; 0 for new tracks.
        """
        _, vd = self.lateral.update(ids, time_s, d)
        _, a = self.longitudinal.update(ids, time_s, v)
        return vd, a


def causal_kinematics(traj: Trajectories, kinematics: CausalKinematics | None = None
                      ) -> Trajectories:
    """
    Return the table in tracker mode: raw s, d, v, a and the causal lateral speed.

    The rows are replayed in time order, one :meth:`CausalKinematics.update` per frame with all
    the frame's vehicles, exactly as the tracker adapter updates per message.

    :param traj: the table (any row order, (vehicle, frame) unique).
    :param kinematics: the filter state to use (a new one by default).
    :return: a new table in the input's row order with ``s``, ``d`` unchanged, ``v = v_raw``,
        ``a = a_raw`` and ``vd`` from the causal filter.
    """
    kinematics = CausalKinematics() if kinematics is None else kinematics
    vd = np.zeros(len(traj))
    order = np.lexsort((traj.vehicle_id, traj.frame))
    frames = traj.frame[order]
    bounds = np.flatnonzero(np.diff(frames)) + 1
    for rows in np.split(order, bounds):
        if rows.size:
            vd[rows], _ = kinematics.update(traj.vehicle_id[rows], float(traj.time_s[rows[0]]),
                                            traj.d[rows], traj.v_raw[rows])
    columns = {name: getattr(traj, name) for name in Trajectories.column_names()}
    columns.update(v=traj.v_raw.copy(), a=traj.a_raw.copy(), vd=vd)
    return Trajectories(**columns)


def apply_input_mode(traj: Trajectories, input_mode: str) -> Trajectories:
    """
    Return a raw (unsmoothed) table as the model sees it in ``input_mode``.

    :param traj: a table as read, unsmoothed (``v_raw``/``a_raw`` as the source reported).
    :param input_mode: ``'tracker'`` (causal) or ``'as-recorded'`` (centred smoothing).
    :return: the new table.
    :raises ValueError: on an unknown mode.
    """
    check_input_mode(input_mode)
    if input_mode == 'tracker':
        return causal_kinematics(traj)
    from lc_predictor.traffic.smoothing import smooth_kinematics
    return smooth_kinematics(traj)


def check_input_mode(input_mode: str) -> str:
    """Return the mode if known, else raise ValueError naming the known ones."""
    if input_mode not in INPUT_MODES:
        raise ValueError(f'unknown input mode {input_mode!r}, known: {list(INPUT_MODES)}')
    return input_mode
