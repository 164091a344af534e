"""
AdapterStage: the objects of one tracker message -> the neighbourhoods of its targets.

Validates the objects (:func:`~lc_predictor.traffic.tracked_objects.sanitize_objects`), selects
the targets (every non-host object, or with ``host_range`` those within ``target_range_m`` of the
host along the road) and builds their seven-vehicle neighbourhoods (whether a lane exists to
the left or right from the objects' own lane counts where the input has them, a projected
map-frame message, else from ``geometry.lane_count``). The host counts as traffic for its
neighbours but is never a target. Objects without lateral speed (acceleration) get the
causal estimate of their track (:func:`~lc_predictor.traffic.tracked_objects.fill_causal_rates`,
per-track state dropped with the track and when time goes back), as training's tracker mode
computes it (``causal_rates``; off: 0, as before).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from lc_predictor.stages.defaults import TARGET_RANGE_M
from lc_predictor.stages.time_gate import Admitted, Events, frame_of, StageResult, TimeGate
from lc_predictor.traffic.causal_kinematics import CausalKinematics
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, Neighbourhoods
from lc_predictor.traffic.tracked_objects import (fill_causal_rates, LaneGeometry, ObjectFrame,
                                                  sanitize_objects, SanitizeReport,
                                                  to_trajectories)
import numpy as np

TARGET_SELECTIONS = ('all', 'host_range')
NO_HOST = 'targets: host_range but no host object'
INVALID_MESSAGE = 'invalid tracker message'

ObjectFilter = Callable[[ObjectFrame, float], ObjectFrame]
Resampler = Callable[[ObjectFrame, float], list[tuple[ObjectFrame, float]]]


@dataclass(frozen=True)
class AdapterSettings:
    """What the adapter needs besides its input: lane layout and target selection."""

    geometry: LaneGeometry = field(default_factory=LaneGeometry)
    target_selection: str = 'all'  # one of TARGET_SELECTIONS
    target_range_m: float = TARGET_RANGE_M
    causal_rates: bool = True  # estimate missing lateral speed / acceleration per track

    def __post_init__(self) -> None:
        """Refuse an unknown selection or a non-positive range."""
        if self.target_selection not in TARGET_SELECTIONS:
            raise ValueError(f'target_selection {self.target_selection!r} is not one of '
                             f'{", ".join(TARGET_SELECTIONS)}')
        if not self.target_range_m > 0.0:
            raise ValueError(f'target_range_m must be > 0, got {self.target_range_m}')


@dataclass
class AdapterOutput:
    """The neighbourhoods of one admitted message."""

    time_s: float
    frame: int
    tag: Any
    objects: ObjectFrame  # the sanitised objects (host included)
    neighbourhoods: Neighbourhoods
    report: SanitizeReport


def select_targets(objects: ObjectFrame, settings: AdapterSettings, events: Events
                   ) -> np.ndarray:
    """
    Return the ids of the objects that get a neighbourhood.

    :param objects: sanitised objects of one frame.
    :param settings: the selection rule.
    :param events: counts a host_range frame without host (no targets then).
    """
    not_host = ~objects.is_host
    if settings.target_selection == 'all':
        return objects.ids[not_host]
    host = np.flatnonzero(objects.is_host)
    if host.size == 0:
        events.drop(NO_HOST)
        return objects.ids[:0]
    near = np.abs(objects.s - objects.s[host[0]]) <= settings.target_range_m
    return objects.ids[near & not_host]


class AdapterStage:
    """
    Tracker objects -> neighbourhoods, one :meth:`step` per message.

    Applied in :meth:`process` to every admitted message, in this order: sanitising, the causal
    rates of ``kinematics`` (``settings.causal_rates``), the plug-ins ``filters`` (each
    ``(objects, time_s) -> objects``, owning any per-track state), then ``resampler``
    (``(objects, time_s) -> [(objects, grid_time_s), ...]``: brings any input rate to the
    FRAME_PERIOD_S grid, 0, 1 or more frames per message). Without them a message is one frame
    at its own stamp.
    """

    def __init__(self, settings: AdapterSettings = AdapterSettings(),
                 gate: TimeGate | None = None, *, filters: Sequence[ObjectFilter] = (),
                 resampler: Resampler | None = None) -> None:
        """
        Create the stage.

        :param settings: lane layout and target selection.
        :param gate: time rules in front of the stage (a new :class:`TimeGate` by default).
        :param filters: per-message object filters (after sanitising).
        :param resampler: maps a message to frames on the 0.1 s grid.
        """
        self.settings = settings
        self.gate = TimeGate() if gate is None else gate
        self.kinematics = CausalKinematics()
        self.filters = tuple(filters)
        self.resampler = resampler

    @property
    def resampler(self) -> Resampler | None:
        """Return the resampler, or None for one frame per message."""
        return self._resampler

    @resampler.setter
    def resampler(self, resampler: Resampler | None) -> None:
        """Set the resampler; behind one, two messages in a frame are normal (no gate note)."""
        self._resampler = resampler
        self.gate.note_same_frame = resampler is None

    def step(self, objects: ObjectFrame, time_s: float, tag: Any = None) -> StageResult:
        """Gate one message by its stamp and process what the gate admits."""
        admitted, events = self.gate.admit(time_s, objects, tag)
        result = StageResult(events=events)
        for message in admitted:
            result.outputs += self.process(message, events)
        return result

    def process(self, message: Admitted[ObjectFrame], events: Events) -> list[AdapterOutput]:
        """Sanitise, fill causal rates, filter, resample, select targets, build neighbourhoods."""
        geometry = self.settings.geometry
        try:
            objects, report = sanitize_objects(message.payload, geometry)
        except ValueError:
            events.drop(INVALID_MESSAGE)
            return []
        for reason, count in report.dropped.items():
            events.drop(f'objects: {reason}', count)
        if message.restart:
            self.kinematics.reset()
        if self.settings.causal_rates:
            objects = fill_causal_rates(objects, message.time_s, self.kinematics)
        for object_filter in self.filters:
            objects = object_filter(objects, message.time_s)
        frames = [(objects, message.time_s)] if self.resampler is None else \
            self.resampler(objects, message.time_s)
        out = []
        for frame_objects, time_s in frames:
            targets = select_targets(frame_objects, self.settings, events)
            nbh = build_neighbourhoods(to_trajectories(frame_objects, time_s),
                                       geometry.lane_count, lane_width_m=geometry.lane_width_m,
                                       target_ids=targets, lane_counts=frame_objects.lane_count)
            out.append(AdapterOutput(time_s, frame_of(time_s), message.tag, frame_objects, nbh,
                                     report))
        return out
