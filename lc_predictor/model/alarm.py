"""
Causal alarm decision: per-track smoothing and hysteresis on P(change) = 1 - P(LK).

The model's argmax flickers: P(change) that hovers around 0.5 starts a new alarm every few
frames, and each start is a false-alarm onset for the planner. The decision here is what the
nodes publish as ``maneuver`` and what the offline evaluation scores:

1. a causal exponential moving average of the three probabilities per track (time constant
   ``smoothing_s``; 0 = none), started at the track's first predicted frame;
2. hysteresis on the smoothed P(change): the alarm goes on once it has been ``>= on_threshold``
   for ``confirm_frames`` consecutive frames and stays on until it falls ``< off_threshold``;
3. while on, the direction is the larger of the smoothed P(LCL) and P(LCR) (LCL on a tie).

State is per track and restarts when a track's frames are not consecutive
(:func:`~lc_predictor.model.online.continues_history`, the feature history's rule). The same
function (:func:`advance`) moves the online state (:class:`AlarmTracker`, one frame of many
tracks) and the offline sequences (:func:`decide`, all rows of a table), so both give the same
decision. The probabilities themselves are never changed. Settings live in a small JSON beside
the model (:func:`alarm_settings_path`); a model without one keeps the argmax.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import json
import math
from pathlib import Path

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model.loaded import file_sha256
from lc_predictor.model.online import continues_history
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np

ALARM_SUFFIX = '.alarm.json'


class AlarmSettingsError(ValueError):
    """Alarm settings that no decision could use (the message says which)."""


@dataclass(frozen=True)
class AlarmSettings:
    """Thresholds on the smoothed P(change) and the smoothing time constant."""

    on_threshold: float = 0.5
    off_threshold: float = 0.5
    smoothing_s: float = 0.0
    confirm_frames: int = 1
    frame_period_s: float = FRAME_PERIOD_S

    def __post_init__(self) -> None:
        """Refuse thresholds outside (0, 1], off above on, or a negative time constant."""
        frames = self.confirm_frames
        if isinstance(frames, bool) or not isinstance(frames, (int, float)) \
                or not float(frames).is_integer() or not 1 <= frames <= 100:
            raise AlarmSettingsError(
                f'confirm_frames must be an integer in 1..100, got {self.confirm_frames!r}')
        object.__setattr__(self, 'confirm_frames', int(self.confirm_frames))
        for name in ('on_threshold', 'off_threshold', 'smoothing_s', 'frame_period_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise AlarmSettingsError(f'{name} must be a finite number, got {value!r}')
        if not 0.0 < self.off_threshold <= self.on_threshold <= 1.0:
            raise AlarmSettingsError(
                f'need 0 < off_threshold <= on_threshold <= 1, got {self.off_threshold} and '
                f'{self.on_threshold}')
        if self.smoothing_s < 0.0 or self.frame_period_s <= 0.0:
            raise AlarmSettingsError('smoothing_s must be >= 0 and frame_period_s > 0')

    @property
    def alpha(self) -> float:
        """Return the EMA weight of the newest frame (1 without smoothing)."""
        if self.smoothing_s == 0.0:
            return 1.0
        return 1.0 - math.exp(-self.frame_period_s / self.smoothing_s)

    def to_dict(self) -> dict:
        """Return the settings as JSON-ready numbers."""
        return {k: v if isinstance(v, int) else float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, values: dict) -> 'AlarmSettings':
        """
        Return settings from a dict (unknown keys refused, missing ones at their defaults).

        :raises AlarmSettingsError: for unknown keys or invalid values.
        """
        unknown = set(values) - set(cls.__dataclass_fields__)
        if unknown:
            raise AlarmSettingsError(f'unknown alarm settings {sorted(unknown)}')
        return cls(**values)


def alarm_settings_path(model_path: Path) -> Path:
    """Return where a model's alarm settings live: ``<model stem>.alarm.json`` beside it."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.stem + ALARM_SUFFIX)


def load_alarm_settings(model_path: Path) -> tuple[AlarmSettings | None, str]:
    """
    Return the alarm settings stored beside a model and what was decided, in words.

    ``None`` (the argmax) when there is no file or when it was tuned for another model (its
    ``model_sha256`` is not the model's): thresholds tuned for one model mean nothing for the
    next, so a retrained model keeps the argmax until it is tuned.

    :raises AlarmSettingsError: for a file that is not valid settings.
    """
    path = alarm_settings_path(model_path)
    if not path.exists():
        return None, f'argmax (no {path.name})'
    try:
        values = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise AlarmSettingsError(f'{path}: {err}') from err
    if not isinstance(values, dict) or not isinstance(values.get('settings'), dict):
        raise AlarmSettingsError(f'{path}: no "settings" object')
    try:
        settings = AlarmSettings.from_dict(values['settings'])
    except (AlarmSettingsError, TypeError) as err:
        raise AlarmSettingsError(f'{path}: {err}') from err
    tuned_for = values.get('model_sha256')
    if tuned_for is not None and Path(model_path).exists() \
            and tuned_for != file_sha256(model_path):
        return None, f'argmax ({path.name} was tuned for another model)'
    return settings, f'alarm {settings.to_dict()} from {path.name}'


def save_alarm_settings(model_path: Path, settings: AlarmSettings, about: dict | None = None
                        ) -> Path:
    """Write the settings, the model's SHA-256 and how they were chosen beside a model."""
    path = alarm_settings_path(model_path)
    path.write_text(json.dumps({'settings': settings.to_dict(),
                                'model_sha256': file_sha256(model_path), 'about': about or {}},
                               indent=1, default=float) + '\n')
    return path


def argmax_maneuver(probabilities: np.ndarray) -> np.ndarray:
    """Return the likeliest class of each row (the decision without alarm settings)."""
    return np.asarray(probabilities).reshape(-1, 3).argmax(axis=1)


def advance(smoothed: np.ndarray, on: np.ndarray, count: np.ndarray, probabilities: np.ndarray,
            fresh: np.ndarray, settings: AlarmSettings
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Move the state of M tracks by one frame.

    :param smoothed: (M, 3) previous smoothed probabilities (ignored where ``fresh``).
    :param on: (M,) previous alarm state (ignored where ``fresh``).
    :param count: (M,) previous run of frames at or above the on threshold (ignored where
        ``fresh``).
    :param probabilities: (M, 3) this frame's model output [LCL, LCR, LK].
    :param fresh: (M,) tracks whose state starts at this frame.
    :param settings: the decision's settings.
    :return: the new smoothed probabilities, alarm states, runs and manoeuvres (M,).
    """
    p = np.asarray(probabilities, dtype=np.float64).reshape(-1, 3)
    fresh = np.asarray(fresh, dtype=bool)
    alpha = settings.alpha
    new = np.where(fresh[:, None], p, alpha * p + (1.0 - alpha) * smoothed)
    change = 1.0 - new[:, LANE_KEEP]
    was_on = np.asarray(on, dtype=bool) & ~fresh
    above = change >= settings.on_threshold
    run = np.where(above, np.where(fresh, 0, np.asarray(count, dtype=np.int64)) + 1, 0)
    now_on = np.where(was_on, change >= settings.off_threshold,
                      run >= settings.confirm_frames)
    side = np.where(new[:, LANE_CHANGE_RIGHT] > new[:, LANE_CHANGE_LEFT], LANE_CHANGE_RIGHT,
                    LANE_CHANGE_LEFT)
    return new, now_on, run, np.where(now_on, side, LANE_KEEP).astype(np.int64)


class AlarmTracker:
    """The online decision: state per track id, dropped with the track."""

    def __init__(self, settings: AlarmSettings) -> None:
        """Start with no tracks."""
        self.settings = settings
        self._state: dict[int, tuple[int, np.ndarray, bool, int]] = {}

    def __len__(self) -> int:
        """Return the number of tracks with state."""
        return len(self._state)

    def update(self, frame: int, vehicle_ids: np.ndarray, probabilities: np.ndarray
               ) -> np.ndarray:
        """
        Return the manoeuvre of each track at ``frame`` and keep the new state.

        A track not seen at the previous frame (new, or after a gap) starts afresh.
        """
        ids = np.asarray(vehicle_ids, dtype=np.int64).reshape(-1)
        n = len(ids)
        smoothed = np.zeros((n, 3))
        on = np.zeros(n, dtype=bool)
        count = np.zeros(n, dtype=np.int64)
        last = np.full(n, np.iinfo(np.int64).min // 2, dtype=np.int64)
        for k, vid in enumerate(ids.tolist()):
            state = self._state.get(vid)
            if state is not None:
                last[k], smoothed[k], on[k], count[k] = state
        fresh = ~continues_history(last, np.full(n, frame, dtype=np.int64))
        smoothed, on, count, maneuver = advance(smoothed, on, count, probabilities, fresh,
                                                self.settings)
        for k, vid in enumerate(ids.tolist()):
            self._state[vid] = (int(frame), smoothed[k], bool(on[k]), int(count[k]))
        return maneuver

    def drop_stale(self, frame: int, forget_frames: int) -> None:
        """Forget tracks whose last decision is more than ``forget_frames`` before ``frame``."""
        stale = [vid for vid, (last, *_) in self._state.items()
                 if frame - last > forget_frames or last > frame]
        for vid in stale:
            del self._state[vid]


def decide(vehicle_id: np.ndarray, frame: np.ndarray, probabilities: np.ndarray,
           settings: AlarmSettings | None) -> np.ndarray:
    """
    Return the causal decision of every row of a table (the offline twin of the tracker).

    Each vehicle's rows are taken in frame order; a row that does not continue the vehicle's
    previous row (a gap) starts afresh, as in :class:`AlarmTracker`. ``None`` settings: argmax.

    :param vehicle_id: (N,) track of each row.
    :param frame: (N,) frame of each row (one row per vehicle and frame).
    :param probabilities: (N, 3) model output [LCL, LCR, LK].
    :return: (N,) manoeuvres in the rows' order.
    """
    p = np.asarray(probabilities, dtype=np.float64).reshape(-1, 3)
    if settings is None:
        return argmax_maneuver(p)
    vid = np.asarray(vehicle_id, dtype=np.int64)
    fr = np.asarray(frame, dtype=np.int64)
    n = len(vid)
    out = np.full(n, LANE_KEEP, dtype=np.int64)
    if n == 0:
        return out
    order = np.lexsort((fr, vid))
    vid, fr, p = vid[order], fr[order], p[order]
    fresh = np.ones(n, dtype=bool)
    fresh[1:] = (vid[1:] != vid[:-1]) | ~continues_history(fr[:-1], fr[1:])
    start = np.flatnonzero(fresh)
    rank = np.arange(n) - start[np.cumsum(fresh) - 1]
    smoothed = np.zeros((n, 3))
    on = np.zeros(n, dtype=bool)
    count = np.zeros(n, dtype=np.int64)
    decided = np.zeros(n, dtype=np.int64)
    by_rank = np.argsort(rank, kind='stable')
    bounds = np.searchsorted(rank[by_rank], np.arange(rank.max() + 2))
    for k in range(rank.max() + 1):
        cur = by_rank[bounds[k]:bounds[k + 1]]
        prev = np.maximum(cur - 1, 0)
        smoothed[cur], on[cur], count[cur], decided[cur] = advance(
            smoothed[prev], on[prev], count[prev], p[cur], fresh[cur], settings)
    out[order] = decided
    return out
