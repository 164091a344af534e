"""
Lane-change events and the per-row LCL / LCR / LK labels of the prediction target.

Events. A vehicle's track is cut into segments (consecutive frames of one id) and each segment
into runs of constant lane. A run is *held* when it lasts at least ``min_dwell_s``
(``round(min_dwell_s / FRAME_PERIOD_S)`` frames or more) and its lane is known. Runs that are
not held are flicker and are dropped, wherever they are (also at a track's ends, where the dwell
cannot be confirmed); adjacent held runs of the same lane are then joined. Each change of lane
between consecutive held runs is one event, at the first frame of the new held run. Kinds:
``LEFT`` when the lane number decreases, ``RIGHT`` when it increases, and ``MERGE`` for a
change from an on-ramp lane (above ``lane_count``) to a lower lane; a merge is not a
discretionary lane change.

Labels (horizon ``H``). A row at time t is LCL/LCR when its vehicle's next event after t is a
left/right change at a time in (t, t + H]; ``time_to_change_s`` is then the time to it, else
-1. The row is LK when the vehicle's segment is observed until at least t + H with no event in
(t, t + H]. Everything else is UNDEFINED: the end of a track, and the H before a merge (a
merge is neither LCL/LCR nor a kept lane, so those windows get UNDEFINED rather than LK).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import os

from lc_predictor import maneuvers
from lc_predictor.traffic.ngsim import FEET_TO_M, I80_LANE_COUNT
from lc_predictor.traffic.smoothing import segment_starts
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories, UNKNOWN_LANE
import numpy as np

LEFT = maneuvers.LANE_CHANGE_LEFT
RIGHT = maneuvers.LANE_CHANGE_RIGHT
MERGE = 3
KIND_NAMES = {LEFT: 'LEFT', RIGHT: 'RIGHT', MERGE: 'MERGE'}


@dataclass
class LaneChangeEvents:
    """One row per lane change; ``s`` is the position along the road at the event (m)."""

    vehicle_id: np.ndarray  # int64
    frame: np.ndarray  # int64, first frame in the new lane
    time_s: np.ndarray  # float64
    from_lane: np.ndarray  # int64
    to_lane: np.ndarray  # int64
    kind: np.ndarray  # uint8, LEFT / RIGHT / MERGE
    s: np.ndarray  # float64, m

    def __len__(self) -> int:
        """Return the number of events."""
        return int(self.vehicle_id.shape[0])

    def select(self, index: np.ndarray) -> LaneChangeEvents:
        """Return the events picked by a boolean mask or an integer index array."""
        return LaneChangeEvents(**{f.name: getattr(self, f.name)[index] for f in fields(self)})


@dataclass
class RowLabels:
    """Labels aligned with the rows of a Trajectories table."""

    label: np.ndarray  # uint8, maneuvers.LANE_CHANGE_LEFT / _RIGHT / LANE_KEEP / UNDEFINED
    time_to_change_s: np.ndarray  # float64, -1.0 where no LCL/LCR follows within the horizon


@dataclass
class EventSummary:
    """Counts of events and their rates per vehicle-km and per vehicle-hour (NaN if unknown)."""

    left: int
    right: int
    merge: int
    vehicle_km: float
    vehicle_hours: float

    @property
    def lane_changes(self) -> int:
        """Return the number of discretionary lane changes (left + right)."""
        return self.left + self.right

    @property
    def per_vehicle_km(self) -> float:
        """Return the lane changes (left + right) per vehicle-km."""
        return self.lane_changes / self.vehicle_km if self.vehicle_km > 0 else float('nan')

    @property
    def per_vehicle_hour(self) -> float:
        """Return the lane changes (left + right) per vehicle-hour."""
        return self.lane_changes / self.vehicle_hours if self.vehicle_hours > 0 else float('nan')

    @property
    def left_share(self) -> float:
        """Return the fraction of lane changes that go left."""
        return self.left / self.lane_changes if self.lane_changes else float('nan')


def event_kind(from_lane: np.ndarray, to_lane: np.ndarray, lane_count: int) -> np.ndarray:
    """Return LEFT / RIGHT / MERGE for lane transitions (lanes above lane_count are ramps)."""
    from_lane = np.asarray(from_lane, dtype=np.int64)
    to_lane = np.asarray(to_lane, dtype=np.int64)
    kind = np.where(to_lane < from_lane, LEFT, RIGHT).astype(np.uint8)
    kind[(from_lane > lane_count) & (to_lane < from_lane)] = MERGE
    return kind


def lane_change_events(traj: Trajectories, *, lane_count: int,
                       min_dwell_s: float = 1.0) -> LaneChangeEvents:
    """
    Find the lane changes of all vehicles, ignoring lanes held less than ``min_dwell_s``.

    :param traj: the trajectories (any row order).
    :param lane_count: number of mainline lanes (I-80: 6).
    :param min_dwell_s: a lane must be held this long to count (see the module docstring).
    :return: events sorted by (vehicle_id, frame).
    """
    srt = traj.sorted_by_vehicle()
    n = len(srt)
    min_frames = max(1, int(round(min_dwell_s / FRAME_PERIOD_S)))
    seg_start = segment_starts(srt)
    run_start = seg_start.copy()
    run_start[1:] |= np.diff(srt.lane) != 0
    starts = np.flatnonzero(run_start)
    lengths = np.diff(np.append(starts, n))
    run_lane = srt.lane[starts]
    run_segment = np.cumsum(seg_start)[starts] - 1
    held = (lengths >= min_frames) & (run_lane != UNKNOWN_LANE)
    starts, run_lane, run_segment = starts[held], run_lane[held], run_segment[held]
    change = (np.diff(run_segment) == 0) & (np.diff(run_lane) != 0)
    rows = starts[1:][change]
    from_lane = run_lane[:-1][change]
    to_lane = run_lane[1:][change]
    return LaneChangeEvents(
        vehicle_id=srt.vehicle_id[rows],
        frame=srt.frame[rows],
        time_s=srt.time_s[rows],
        from_lane=from_lane.astype(np.int64),
        to_lane=to_lane.astype(np.int64),
        kind=event_kind(from_lane, to_lane, lane_count),
        s=srt.s[rows],
    )


def label_rows(traj: Trajectories, events: LaneChangeEvents, *,
               horizon_s: float = 3.0) -> RowLabels:
    """
    Label every row LCL, LCR, LK or UNDEFINED from the vehicle's next event.

    :param traj: the trajectories the events were found in (any row order).
    :param events: their lane-change events.
    :param horizon_s: the prediction horizon H.
    :return: labels aligned with ``traj``'s rows.
    """
    n = len(traj)
    horizon_frames = int(round(horizon_s / FRAME_PERIOD_S))
    label = np.full(n, maneuvers.UNDEFINED, dtype=np.uint8)
    time_to_change = np.full(n, -1.0)
    if n == 0:
        return RowLabels(label=label, time_to_change_s=time_to_change)
    order = np.lexsort((traj.frame, traj.vehicle_id))
    srt = traj.select(order)
    # Last frame of each row's contiguous segment.
    seg_start = segment_starts(srt)
    seg_index = np.cumsum(seg_start) - 1
    seg_last = np.append(np.flatnonzero(seg_start)[1:] - 1, n - 1)
    observed_until = srt.frame[seg_last[seg_index]]
    # Next event of the same vehicle strictly after the row's frame, via one searchsorted on
    # (vehicle rank, frame) keys.
    ids = np.unique(np.concatenate((srt.vehicle_id, events.vehicle_id)))
    offset = min(int(srt.frame.min()), int(events.frame.min(initial=srt.frame.min())))
    top = max(int(srt.frame.max()), int(events.frame.max(initial=srt.frame.max())))
    span = np.int64(top - offset + 2)
    row_key = np.searchsorted(ids, srt.vehicle_id) * span + (srt.frame - offset)
    event_key = np.searchsorted(ids, events.vehicle_id) * span + (events.frame - offset)
    event_order = np.argsort(event_key, kind='stable')
    event_key = event_key[event_order]
    nxt = np.searchsorted(event_key, row_key, side='right')
    has_next = nxt < event_key.shape[0]
    nxt_safe = np.minimum(nxt, max(event_key.shape[0] - 1, 0))
    if event_key.shape[0]:
        same_vehicle = has_next & (event_key[nxt_safe] // span == row_key // span)
        ev = event_order[nxt_safe]
        dt_frames = events.frame[ev] - srt.frame
        within = same_vehicle & (dt_frames <= horizon_frames)
        kind = events.kind[ev]
    else:
        within = np.zeros(n, dtype=bool)
        kind = np.zeros(n, dtype=np.uint8)
        dt_frames = np.zeros(n, dtype=np.int64)
        ev = np.zeros(n, dtype=np.int64)
    srt_label = np.full(n, maneuvers.UNDEFINED, dtype=np.uint8)
    srt_time = np.full(n, -1.0)
    keep = ~within & (observed_until - srt.frame >= horizon_frames)
    srt_label[keep] = maneuvers.LANE_KEEP
    for event_kind_value, row_label in ((LEFT, maneuvers.LANE_CHANGE_LEFT),
                                        (RIGHT, maneuvers.LANE_CHANGE_RIGHT)):
        hit = within & (kind == event_kind_value)
        srt_label[hit] = row_label
        if event_key.shape[0]:
            srt_time[hit] = events.time_s[ev[hit]] - srt.time_s[hit]
    label[order] = srt_label
    time_to_change[order] = srt_time
    return RowLabels(label=label, time_to_change_s=time_to_change)


def exposure(traj: Trajectories) -> tuple[float, float]:
    """Return the vehicle-km and vehicle-hours driven in a table (per contiguous segment)."""
    srt = traj.sorted_by_vehicle()
    if len(srt) == 0:
        return 0.0, 0.0
    seg_start = segment_starts(srt)
    first = np.flatnonzero(seg_start)
    last = np.append(first[1:] - 1, len(srt) - 1)
    km = float(np.sum(np.abs(srt.s[last] - srt.s[first]))) / 1000.0
    hours = float(np.sum(srt.time_s[last] - srt.time_s[first])) / 3600.0
    return km, hours


def summarise_events(events: LaneChangeEvents, *, vehicle_km: float = float('nan'),
                     vehicle_hours: float = float('nan')) -> EventSummary:
    """
    Count LEFT / RIGHT / MERGE events; rates use the given exposure (see :func:`exposure`).

    :param events: the events.
    :param vehicle_km: distance driven by all vehicles of the data, in km.
    :param vehicle_hours: time driven by all vehicles of the data, in hours.
    :return: the summary.
    """
    return EventSummary(
        left=int(np.count_nonzero(events.kind == LEFT)),
        right=int(np.count_nonzero(events.kind == RIGHT)),
        merge=int(np.count_nonzero(events.kind == MERGE)),
        vehicle_km=float(vehicle_km),
        vehicle_hours=float(vehicle_hours),
    )


def read_lane_change_events_csv(path: str | os.PathLike, *,
                                lane_count: int = I80_LANE_COUNT) -> LaneChangeEvents:
    """
    Read the I-80 event list (ID, Frame, Local_Y, Previous_Lane, New_Lane, ...; feet).

    :param path: the CSV file with a header.
    :param lane_count: mainline lanes, to tell merges (7 -> 6 on I-80) from lane changes.
    :return: the events in SI units, sorted by (vehicle_id, frame).
    """
    data = np.genfromtxt(path, delimiter=',', names=True, dtype=np.float64, encoding='utf-8-sig')
    data = np.atleast_1d(data)
    for column in ('ID', 'Frame', 'Local_Y', 'Previous_Lane', 'New_Lane'):
        if column not in (data.dtype.names or ()):
            raise ValueError(f'{path}: missing column {column!r}')
    if np.isnan(data['ID']).any() or np.isnan(data['Frame']).any():
        raise ValueError(f'{path}: non-numeric ID or Frame')
    order = np.lexsort((data['Frame'], data['ID']))
    data = data[order]
    frame = data['Frame'].astype(np.int64)
    from_lane = data['Previous_Lane'].astype(np.int64)
    to_lane = data['New_Lane'].astype(np.int64)
    return LaneChangeEvents(
        vehicle_id=data['ID'].astype(np.int64),
        frame=frame,
        time_s=frame * FRAME_PERIOD_S,
        from_lane=from_lane,
        to_lane=to_lane,
        kind=event_kind(from_lane, to_lane, lane_count),
        s=data['Local_Y'] * FEET_TO_M,
    )
