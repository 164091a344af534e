"""
EstimatorStage: neighbourhoods of one frame -> IDM and MOBIL driving characteristics.

Wraps :class:`~lc_predictor.estimation.characteristics.CharacteristicsTracker` with the rules
around it: a repeated target in one message keeps its first row (the others are dropped and
counted); time going back (confirmed by the gate: a bag that loops) or a confirmed gap longer
than ``reset_after_gap_s`` restarts all state. A second message in the same 0.1 s frame replaces
that frame's step (the tracker's history does that), so jitter costs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any

from lc_predictor.estimation.characteristics import Characteristics, CharacteristicsTracker
from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.stages.characteristics import as_arrays, to_message_values
from lc_predictor.stages.defaults import (B_SAFE_MPS2, ESTIMATOR_FORGET_S, POLITENESS,
                                          RESET_AFTER_GAP_S)
from lc_predictor.stages.time_gate import Admitted, Events, StageResult, TimeGate
from lc_predictor.traffic.neighbourhood import Neighbourhoods
import numpy as np

DUPLICATE_TARGET = 'duplicate target id'
RESET = 'estimator state reset (time went back or jumped)'


@dataclass(frozen=True)
class EstimatorSettings:
    """The estimator's settings (GA config, MOBIL, forgetting, time rules)."""

    config: EstimatorConfig = field(default_factory=EstimatorConfig)
    politeness: float = POLITENESS
    b_safe_mps2: float = B_SAFE_MPS2
    forget_after_s: float = ESTIMATOR_FORGET_S
    reset_after_gap_s: float = RESET_AFTER_GAP_S

    def __post_init__(self) -> None:
        """Validate the GA config (ValueError)."""
        self.config.validate()


@dataclass
class EstimatorOutput:
    """The characteristics of one admitted frame, aligned with ``neighbourhoods`` rows."""

    time_s: float
    frame: int
    tag: Any
    neighbourhoods: Neighbourhoods  # the input rows, duplicate targets removed
    characteristics: Characteristics
    reset: bool  # state was restarted before this frame

    @property
    def vehicle_ids(self) -> np.ndarray:
        """Return the target id of each row."""
        return self.neighbourhoods.target_id

    def message_values(self) -> dict[str, np.ndarray]:
        """Return every characteristic keyed by its message field name."""
        return to_message_values(self.characteristics)


def first_of_each_target(nbh: Neighbourhoods, events: Events) -> Neighbourhoods:
    """Return the rows with the first copy of each target id; count the dropped copies."""
    _, first = np.unique(nbh.target_id, return_index=True)
    if first.size == len(nbh):
        return nbh
    events.drop(DUPLICATE_TARGET, len(nbh) - first.size)
    return nbh.select(np.sort(first))


class EstimatorStage:
    """Neighbourhoods -> characteristics, one :meth:`step` per frame; owns the tracker state."""

    def __init__(self, settings: EstimatorSettings = EstimatorSettings(),
                 gate: TimeGate | None = None) -> None:
        """
        Create empty state.

        :param settings: estimator settings.
        :param gate: time rules in front of the stage (a new :class:`TimeGate` by default).
        """
        self.settings = settings
        self.gate = TimeGate() if gate is None else gate
        self.resets = 0
        self._tracker = self._new_tracker()

    def __len__(self) -> int:
        """Return the number of vehicles with estimator state."""
        return len(self._tracker)

    def _new_tracker(self) -> CharacteristicsTracker:
        s = self.settings
        return CharacteristicsTracker(s.config, politeness=s.politeness, b_safe=s.b_safe_mps2,
                                      stale_after_s=s.forget_after_s)

    def step(self, nbh: Neighbourhoods, time_s: float, tag: Any = None) -> StageResult:
        """Gate one message by its stamp and estimate what the gate admits."""
        admitted, events = self.gate.admit(time_s, nbh, tag)
        result = StageResult(events=events)
        result.outputs = [self.process(message, events) for message in admitted]
        return result

    def finish(self) -> None:
        """Run the pending fit of the last frame (after its output is published; optional)."""
        self._tracker.fit_pending()

    def process(self, message: Admitted[Neighbourhoods], events: Events) -> EstimatorOutput:
        """Run one estimation cycle for an admitted frame."""
        s = self.settings
        gap_s = message.gap_s
        reset = message.restart or (math.isfinite(gap_s) and gap_s > s.reset_after_gap_s)
        if reset:
            self._tracker = self._new_tracker()
            self.resets += 1
            events.note(RESET)
        nbh = first_of_each_target(message.payload, events)
        chars = self._tracker.step(nbh)
        return EstimatorOutput(message.time_s, message.frame, message.tag, nbh, chars, reset)


def estimate_table(nbh: Neighbourhoods, settings: EstimatorSettings = EstimatorSettings()
                   ) -> Characteristics:
    """
    Replay a table frame by frame through an :class:`EstimatorStage`, as the node runs it.

    What training data is built from: the same stage, time gate and rules as serving. A frame
    the gate drops keeps zero, invalid characteristics; a jump held at the end is admitted.

    :param nbh: neighbourhood rows (one row per target and frame, any order).
    :param settings: estimator settings (the node's defaults).
    :return: characteristics aligned with the rows of ``nbh``.
    """
    stage = EstimatorStage(settings)
    n = len(nbh)
    columns: dict[str, np.ndarray] = {}
    frames = np.asarray(nbh.frame)
    order = np.argsort(frames, kind='stable')
    splits = np.split(order, np.flatnonzero(np.diff(frames[order])) + 1) if n else []

    def store(out: EstimatorOutput) -> None:
        rows = out.tag
        if len(rows) != len(out.neighbourhoods):
            raise ValueError('a table repeats a (vehicle, frame) row')
        for name, value in as_arrays(out.characteristics).items():
            if name not in columns:
                columns[name] = np.zeros(n, dtype=value.dtype)
            columns[name][rows] = value

    for rows in splits:
        for out in stage.step(nbh.select(rows), float(nbh.time_s[rows[0]]), rows).outputs:
            store(out)
    for message in stage.gate.flush():
        store(stage.process(message, Events()))
    if not columns:
        return stage._tracker.step(nbh.select(np.zeros(0, dtype=np.int64)))
    return Characteristics(**columns)
