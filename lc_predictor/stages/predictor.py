"""
PredictorStage: neighbourhoods + characteristics of one frame -> P(LCL), P(LCR), P(LK) per target.

Advances the LSTM windows of every target by the target's feature row of the frame
(:class:`~lc_predictor.model.streaming.WindowStreams`: the model's window rule, 30 to 39 rows,
carried forward one step per frame; consecutive frames only, as the training windows), forgets
vehicles unseen for ``forget_after_s`` and predicts every target with at least
``min_history_steps`` rows of history, in one batch. Each output also says how far ahead the
model looks (its label horizon), the current and target lane of every target and, when the
model has a time-to-lane-change head, the expected time to the change and its spread. The
manoeuvre is the causal alarm decision (:mod:`lc_predictor.model.alarm`, per track, dropped
with the track) when ``PredictorSettings.alarm`` is set, else the argmax; the probabilities
stay the model's.

Fused (:meth:`PredictorStage.step`): both inputs of a frame arrive together. Separate nodes
(:meth:`receive_neighbourhoods`, :meth:`receive_characteristics`): the two halves of a frame are
paired by stamp; a frame whose characteristics have not come when a newer frame is complete (or
after ``max_pending_frames`` newer frames) is counted as not predicted, or predicted with
``characteristics_valid`` false when ``predict_without_characteristics`` is set. Pairs then
pass the time gate like any input.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, TYPE_CHECKING

from lc_predictor.estimation.characteristics import Characteristics
from lc_predictor.maneuvers import target_lanes
from lc_predictor.model.alarm import AlarmSettings, AlarmTracker, argmax_maneuver
from lc_predictor.model.features import CHARACTERISTICS, row_features
from lc_predictor.model.streaming import WindowStreams
from lc_predictor.stages.characteristics import align_characteristics, as_arrays
from lc_predictor.stages.defaults import (FRAME_PERIOD_S, MAX_PENDING_FRAMES, MIN_HISTORY_STEPS,
                                          PREDICTOR_FORGET_S)
from lc_predictor.stages.time_gate import Admitted, Events, StageResult, TimeGate
from lc_predictor.traffic.neighbourhood import Neighbourhoods
import numpy as np

if TYPE_CHECKING:
    from lc_predictor.model.inference import Predictor

NO_CHARACTERISTICS = 'frame without characteristics (not predicted)'
ORPHAN_CHARACTERISTICS = 'characteristics without neighbourhoods'
WITHOUT_CHARACTERISTICS = 'frame predicted without characteristics'
SAME_FRAME_ROWS = 'rows in a frame already in the history (not added)'


@dataclass(frozen=True)
class PredictorSettings:
    """When a target is predicted, and how the separate-node case pairs its inputs."""

    min_history_steps: int = MIN_HISTORY_STEPS
    forget_after_s: float = PREDICTOR_FORGET_S
    max_pending_frames: int = MAX_PENDING_FRAMES
    predict_without_characteristics: bool = False
    alarm: AlarmSettings | None = None  # the published manoeuvre's decision; None: argmax

    def __post_init__(self) -> None:
        """Refuse settings no frame could satisfy."""
        if self.alarm is not None and not isinstance(self.alarm, AlarmSettings):
            raise ValueError(f'alarm must be AlarmSettings or None, got {self.alarm!r}')
        if self.min_history_steps < 1 or self.max_pending_frames < 1:
            raise ValueError('min_history_steps and max_pending_frames must be >= 1')
        if not self.forget_after_s > 0.0:
            raise ValueError(f'forget_after_s must be > 0, got {self.forget_after_s}')


@dataclass
class PredictorOutput:
    """The predictions of one admitted frame; ``ready`` marks the predicted rows of the input."""

    time_s: float
    frame: int
    tag: Any
    neighbourhoods: Neighbourhoods
    ready: np.ndarray  # (N,) bool over the neighbourhood rows
    vehicle_ids: np.ndarray  # (M,) the predicted targets
    probabilities: np.ndarray  # (M, 3) [LCL, LCR, LK]
    history_length: np.ndarray  # (M,)
    characteristics_valid: np.ndarray  # (M,) bool
    horizon_s: float = 0.0  # the model's label horizon: how far ahead the probabilities look
    ttlc_s: np.ndarray | None = None  # (M,) expected time to lane change (s); None: no TTLC head
    ttlc_spread_s: np.ndarray | None = None  # (M,) its standard deviation (s)
    maneuver: np.ndarray | None = None  # (M,) the decided manoeuvre; None: the argmax

    @property
    def decided(self) -> np.ndarray:
        """Return each target's manoeuvre: the alarm decision, or the argmax without one."""
        if self.maneuver is not None:
            return np.asarray(self.maneuver, dtype=np.int64)
        return argmax_maneuver(self.probabilities)

    @property
    def current_lane(self) -> np.ndarray:
        """Return the lane (1 = leftmost) of each predicted target at this frame."""
        return np.asarray(self.neighbourhoods.lane, dtype=np.int64)[self.ready, 0]

    @property
    def target_lane(self) -> np.ndarray:
        """Return the lane of each target's decided manoeuvre (``maneuvers.target_lanes``)."""
        return target_lanes(self.current_lane, self.decided,
                            self.neighbourhoods.left_lane_exists[self.ready],
                            self.neighbourhoods.right_lane_exists[self.ready])


@dataclass
class _Pending:
    nbh: Neighbourhoods | None = None
    tag: Any = None
    chars: dict | None = None
    time_s: float = 0.0


def _stamp_key(time_s: float) -> int:
    """Return the integer nanoseconds a stamp pairs by."""
    return int(round(float(time_s) * 1e9))


class PredictorStage:
    """Feature histories and the LSTM, one prediction per admitted frame."""

    def __init__(self, predictor: Predictor, settings: PredictorSettings = PredictorSettings(),
                 gate: TimeGate | None = None) -> None:
        """
        Create empty histories.

        :param predictor: the loaded model.
        :param settings: prediction and pairing settings.
        :param gate: time rules in front of the stage (a new :class:`TimeGate` by default).
        """
        self.predictor = predictor
        self.settings = settings
        self.gate = TimeGate() if gate is None else gate
        names = predictor.feature_names
        self.needs_characteristics = any(n in CHARACTERISTICS for n in names)
        self.streams = WindowStreams(predictor)
        self._forget_frames = int(round(settings.forget_after_s / FRAME_PERIOD_S))
        self._pending: OrderedDict[int, _Pending] = OrderedDict()
        self.alarm = None if settings.alarm is None else AlarmTracker(settings.alarm)

    def step(self, nbh: Neighbourhoods, characteristics: Characteristics | dict | None,
             time_s: float, tag: Any = None) -> StageResult:
        """
        Gate one frame with both inputs and predict what the gate admits.

        :param nbh: the frame's neighbourhoods.
        :param characteristics: aligned with the rows (a ``Characteristics`` or arrays keyed by
            its field names, with ``found``), or ``None`` when there are none.
        :param time_s: the frame's stamp.
        :param tag: passed through to the output.
        """
        admitted, events = self.gate.admit(time_s, (nbh, characteristics), tag)
        result = StageResult(events=events)
        result.outputs = [self.process(message, events) for message in admitted]
        return result

    def finish(self) -> None:
        """
        Do the frame's work its predictions do not wait for: the younger windows' LSTM steps.

        A node calls it after publishing; skipped, the next frame does it first (same results).
        """
        self.streams.finish()

    def receive_neighbourhoods(self, nbh: Neighbourhoods, time_s: float,
                               tag: Any = None) -> StageResult:
        """Store a frame's neighbourhoods; predict it if it is complete (separate nodes)."""
        entry = self._entry(time_s)
        entry.nbh, entry.tag = nbh, tag
        return self._settle(_stamp_key(time_s))

    def receive_characteristics(self, vehicle_ids: np.ndarray, values: dict[str, np.ndarray],
                                time_s: float) -> StageResult:
        """
        Store a frame's characteristics; predict the frame if it is complete (separate nodes).

        :param vehicle_ids: the vehicles the arrays describe.
        :param values: per-vehicle arrays keyed by Characteristics field names.
        :param time_s: the frame's stamp.
        """
        if not self.needs_characteristics:
            return StageResult()
        entry = self._entry(time_s)
        entry.chars = {'ids': np.asarray(vehicle_ids, dtype=np.int64), 'values': values}
        return self._settle(_stamp_key(time_s))

    def _entry(self, time_s: float) -> _Pending:
        key = _stamp_key(time_s)
        if key not in self._pending:
            self._pending[key] = _Pending(time_s=float(time_s))
        return self._pending[key]

    def _settle(self, key: int) -> StageResult:
        """
        Predict the entry if both halves are in; give up on older and surplus entries.

        Each topic arrives in order, so when a frame is complete no older incomplete frame can
        still be completed: those are given up first (in time order), as are the oldest ones
        beyond ``max_pending_frames`` (the estimator is not running).
        """
        result = StageResult()
        entry = self._pending.get(key)
        complete = entry is not None and entry.nbh is not None and (
            entry.chars is not None or not self.needs_characteristics)
        while self._pending and (len(self._pending) > self.settings.max_pending_frames or (
                complete and next(iter(self._pending)) < key)):
            _, old = self._pending.popitem(last=False)
            self._give_up(old, result)
        if complete:
            del self._pending[key]
            chars = None
            if entry.chars is not None:
                chars = align_characteristics(entry.nbh.target_id, entry.chars['ids'],
                                              entry.chars['values'])
            self._admit(entry.nbh, chars, entry.time_s, entry.tag, result)
        return result

    def _give_up(self, old: _Pending, result: StageResult) -> None:
        """Count (or, if so configured, predict without characteristics) an incomplete frame."""
        if old.nbh is None:
            result.events.drop(ORPHAN_CHARACTERISTICS)
        elif self.settings.predict_without_characteristics:
            result.events.note(WITHOUT_CHARACTERISTICS)
            self._admit(old.nbh, None, old.time_s, old.tag, result)
        else:
            result.events.drop(NO_CHARACTERISTICS)

    def _admit(self, nbh: Neighbourhoods, chars: dict | None, time_s: float, tag: Any,
               result: StageResult) -> None:
        step = self.step(nbh, chars, time_s, tag)
        result.outputs += step.outputs
        result.events.merge(step.events)

    def process(self, message: Admitted, events: Events) -> PredictorOutput:
        """Push the admitted frame's feature rows and predict every target with enough history."""
        nbh, chars = message.payload
        if isinstance(chars, Characteristics):
            chars = dict(as_arrays(chars), found=np.ones(len(nbh), dtype=bool))
        frame = message.frame
        ids = nbh.target_id
        rows = row_features(nbh, chars, self.predictor.feature_names)
        had = self.streams.last_frames(ids)
        events.note(SAME_FRAME_ROWS, int(np.count_nonzero(had == frame)))
        self.streams.push(frame, ids, self.predictor.normalise(rows))
        self.streams.drop_stale(frame, self._forget_frames)
        ready, length, (probabilities, ttlc, spread) = self.streams.predict(
            ids, self.settings.min_history_steps)
        valid = np.zeros(len(ids), dtype=bool) if chars is None else \
            np.asarray(chars['found'], dtype=bool)
        maneuver = None
        if self.alarm is not None:
            self.alarm.drop_stale(frame, self._forget_frames)
            maneuver = self.alarm.update(frame, ids[ready], probabilities)
        return PredictorOutput(message.time_s, frame, message.tag, nbh, ready, ids[ready],
                               probabilities, length[ready], valid[ready],
                               self.predictor.loaded.horizon_s, ttlc, spread, maneuver)
