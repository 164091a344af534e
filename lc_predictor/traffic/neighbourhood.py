"""
Neighbourhoods: each target vehicle with the six surrounding vehicles of the method.

For every (target vehicle, frame) the paper's sensing vector holds seven vehicles: the target,
the preceding and following vehicle in its own (old) lane, in the lane to its left and in the
lane to its right. This module finds them for whole tables at once: all rows are sorted by an
exact integer key (frame, lane, rank of s) and each neighbour is one ``np.searchsorted`` over
that key, so there is no Python loop over vehicles or pairs.

Lane topology: lanes ``1..lane_count`` are mainline, 1 = leftmost. A lane number above
``lane_count`` (I-80's on-ramp lane 7) has lane ``lane_count`` to its left and none to its
right. ``left_lane_exists = lane > 1``, ``right_lane_exists = lane < lane_count``. Rows with an
unknown lane (``UNKNOWN_LANE``) are targets without neighbours and without adjacent lanes.
``lane_count`` is one number for the whole road unless a row brings its own (``lane_counts``:
the lanes side by side at that vehicle's position, which a lane map knows where lanes begin and
end, e.g. on-ramps and lane drops); rows without one (0) take the fixed number, so a table
without per-row counts gives exactly the neighbourhoods of a fixed count.

Preceding vehicle in a lane: the nearest vehicle with ``s`` greater than the target's ``s``.
Following vehicle: the nearest vehicle with ``s`` smaller than or equal to the target's ``s``,
never the target itself. Among vehicles tied at the same ``s`` the smallest id is chosen.
The bumper-to-bumper gap to a preceding vehicle p is ``s[p] - length[p] - s[target]``
(``s`` is the front bumper), see :func:`gap_to_preceding`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from lc_predictor.traffic.trajectories import LANE_WIDTH_M, Trajectories, UNKNOWN_LANE
import numpy as np

SLOTS = ('target', 'old_preceding', 'old_following', 'left_preceding', 'left_following',
         'right_preceding', 'right_following')
(TARGET, OLD_PRECEDING, OLD_FOLLOWING, LEFT_PRECEDING, LEFT_FOLLOWING, RIGHT_PRECEDING,
 RIGHT_FOLLOWING) = range(7)
NUM_SLOTS = len(SLOTS)

_PRECEDING_SLOTS = (OLD_PRECEDING, LEFT_PRECEDING, RIGHT_PRECEDING)


@dataclass
class Neighbourhoods:
    """One row per (target vehicle, frame); slot arrays are (N, 7) in SLOTS order."""

    frame: np.ndarray  # (N,) int64
    time_s: np.ndarray  # (N,) float64
    ids: np.ndarray  # (N, 7) int64, -1 where absent
    present: np.ndarray  # (N, 7) bool (target slot always True)
    s: np.ndarray  # (N, 7) float64 front-bumper position (m), 0 where absent
    v: np.ndarray  # (N, 7) float64 speed (m/s), 0 where absent
    a: np.ndarray  # (N, 7) float64 acceleration (m/s^2), 0 where absent
    lane: np.ndarray  # (N, 7) int64, 0 where absent
    length: np.ndarray  # (N, 7) float64 (m), 0 where absent
    lateral_offset: np.ndarray  # (N, 7) float64 offset from own lane centre, + right (m)
    vd: np.ndarray  # (N, 7) float64 lateral speed, + right (m/s)
    left_lane_exists: np.ndarray  # (N,) bool
    right_lane_exists: np.ndarray  # (N,) bool

    @property
    def target_id(self) -> np.ndarray:
        """Return the target vehicle ids, ``ids[:, TARGET]``."""
        return self.ids[:, TARGET]

    def select(self, index: np.ndarray) -> Neighbourhoods:
        """Return the rows picked by a boolean mask or an integer index array."""
        return Neighbourhoods(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def __len__(self) -> int:
        """Return the number of (target, frame) rows."""
        return int(self.frame.shape[0])


def gap_to_preceding(nbh: Neighbourhoods, slot: int) -> np.ndarray:
    """
    Return the bumper-to-bumper gap from the target to a preceding slot (NaN where absent).

    :param nbh: the neighbourhoods.
    :param slot: one of OLD_PRECEDING, LEFT_PRECEDING, RIGHT_PRECEDING.
    :return: (N,) gaps ``s[p] - length[p] - s[target]`` in metres.
    """
    if slot not in _PRECEDING_SLOTS:
        raise ValueError(f'slot {slot} is not a preceding slot')
    with np.errstate(invalid='ignore', over='ignore'):  # inf - inf of bad input: NaN, judged later
        gap = nbh.s[:, slot] - nbh.length[:, slot] - nbh.s[:, TARGET]
    return np.where(nbh.present[:, slot], gap, np.nan)


def adjacent_lanes(lane: np.ndarray, lane_count: int | np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the left and right lane numbers of each lane, 0 where that lane does not exist.

    :param lane: lane numbers (1 = leftmost, above ``lane_count`` = on-ramp, 0 = unknown).
    :param lane_count: number of mainline lanes, one for all or one per lane entry.
    :return: ``(left, right)`` int64 arrays.
    """
    lane = np.asarray(lane, dtype=np.int64)
    lane_count = np.asarray(lane_count, dtype=np.int64)
    known = lane != UNKNOWN_LANE
    left = np.where(lane > lane_count, lane_count, lane - 1)
    left = np.where(known & (lane > 1), left, 0)
    right = np.where(known & (lane < lane_count), lane + 1, 0)
    return left, right


def build_neighbourhoods(traj: Trajectories, lane_count: int, *,
                         lane_width_m: float = LANE_WIDTH_M,
                         target_ids: np.ndarray | None = None,
                         lane_counts: np.ndarray | None = None) -> Neighbourhoods:
    """
    Find the six neighbours of every target row, for all frames at once.

    :param traj: the vehicle states; every (vehicle, frame) must be unique.
    :param lane_count: number of mainline lanes (I-80: 6), for rows without their own.
    :param lane_width_m: lane width used for the lateral offset from the lane centre.
    :param target_ids: vehicles to use as targets (default: every vehicle). Neighbours are
        always searched among all vehicles.
    :param lane_counts: (rows of traj,) lanes side by side at each row's position, 0 where
        unknown (then ``lane_count``); None: ``lane_count`` for every row.
    :return: neighbourhoods sorted by (frame, target_id).
    :raises ValueError: for a lane count below 1, ``lane_counts`` of another length or with
        negative entries, or negative lane numbers.
    """
    if lane_count < 1:
        raise ValueError(f'lane_count must be at least 1, got {lane_count}')
    n = len(traj)
    if lane_counts is not None:
        lane_counts = np.asarray(lane_counts, dtype=np.int64).reshape(-1)
        if lane_counts.shape[0] != n:
            raise ValueError(f'lane_counts has {lane_counts.shape[0]} entries for {n} rows')
        if n and lane_counts.min() < 0:
            raise ValueError('lane_counts must not be negative')
    frame = traj.frame
    lane = traj.lane
    if n:
        if lane.min() < 0:
            raise ValueError('lane numbers must not be negative')
        # Exact integer key: (frame, lane) group, then dense rank of s within the whole table.
        s_values, s_rank = np.unique(traj.s, return_inverse=True)
        rank_count = np.int64(s_values.shape[0])
        lane_slots = np.int64(lane.max()) + 2
        group = (frame - frame.min()) * lane_slots + lane
        key = group * rank_count + s_rank
        order = np.lexsort((traj.vehicle_id, key))
        sorted_key = key[order]
    else:
        rank_count = np.int64(1)
        group = key = sorted_key = order = np.zeros(0, dtype=np.int64)

    if target_ids is None:
        rows = np.arange(n)
    else:
        rows = np.flatnonzero(np.isin(traj.vehicle_id, np.asarray(target_ids, dtype=np.int64)))
    rows = rows[np.lexsort((traj.vehicle_id[rows], frame[rows]))]
    # Position of each target row in the sorted order, to exclude the target itself.
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n)
    target_pos = position[rows]

    target_lane = lane[rows]
    known = target_lane != UNKNOWN_LANE
    if lane_counts is None:
        target_count = np.int64(lane_count)
    else:
        target_count = np.where(lane_counts[rows] > 0, lane_counts[rows], lane_count)
    left, right = adjacent_lanes(target_lane, target_count)
    own_group_base = group[rows] - target_lane  # group of lane 0 in the target's frame
    rank = key[rows] - group[rows] * rank_count

    m = rows.shape[0]
    index = np.full((m, NUM_SLOTS), -1, dtype=np.int64)
    index[:, TARGET] = rows
    for slot_p, slot_f, search_lane, exclude in (
            (OLD_PRECEDING, OLD_FOLLOWING, np.where(known, target_lane, 0), True),
            (LEFT_PRECEDING, LEFT_FOLLOWING, left, False),
            (RIGHT_PRECEDING, RIGHT_FOLLOWING, right, False)):
        has_lane = search_lane != 0
        lo = (own_group_base + search_lane) * rank_count  # first key of the searched group
        query = lo + rank
        preceding = _preceding(sorted_key, query, lo + rank_count)
        following = _following(sorted_key, query, lo, target_pos if exclude else None)
        for slot, found in ((slot_p, preceding), (slot_f, following)):
            hit = has_lane & (found >= 0)
            index[hit, slot] = order[found[hit]]

    present = index >= 0
    safe = np.maximum(index, 0)

    def gather(column: np.ndarray, dtype: type) -> np.ndarray:
        return np.where(present, column[safe], 0).astype(dtype)

    lane_of = gather(lane, np.int64)
    offset = gather(traj.d, np.float64) - (lane_of - 0.5) * lane_width_m
    offset = np.where(present & (lane_of != UNKNOWN_LANE), offset, 0.0)
    return Neighbourhoods(
        frame=frame[rows].astype(np.int64),
        time_s=traj.time_s[rows].astype(np.float64),
        ids=np.where(present, gather(traj.vehicle_id, np.int64), -1),
        present=present,
        s=gather(traj.s, np.float64),
        v=gather(traj.v, np.float64),
        a=gather(traj.a, np.float64),
        lane=lane_of,
        length=gather(traj.length, np.float64),
        lateral_offset=offset,
        vd=gather(traj.vd, np.float64),
        left_lane_exists=known & (target_lane > 1),
        right_lane_exists=known & (target_lane < target_count),
    )


def _preceding(sorted_key: np.ndarray, query: np.ndarray, group_end: np.ndarray) -> np.ndarray:
    """Return sorted positions of the first key above ``query`` inside its group, else -1."""
    pos = np.searchsorted(sorted_key, query, side='right')
    inside = pos < sorted_key.shape[0]
    inside[inside] = sorted_key[pos[inside]] < group_end[inside]
    return np.where(inside, pos, -1)


def _following(sorted_key: np.ndarray, query: np.ndarray, group_start: np.ndarray,
               exclude: np.ndarray | None) -> np.ndarray:
    """
    Return sorted positions of the nearest key at or below ``query`` in its group, else -1.

    Among equal keys the first (smallest id) is taken; ``exclude`` holds the target's own
    sorted position, which is skipped.
    """
    last = np.searchsorted(sorted_key, query, side='right') - 1
    valid = last >= 0
    valid[valid] = sorted_key[last[valid]] >= group_start[valid]
    safe_last = np.maximum(last, 0)
    run_start = np.searchsorted(sorted_key, sorted_key[safe_last], side='left')
    candidate = run_start
    if exclude is not None:
        is_self = valid & (candidate == exclude)
        candidate = np.where(is_self, candidate + 1, candidate)
        alone = is_self & (candidate > last)  # the target is the only vehicle at that s
        before = run_start - 1
        has_before = alone & (before >= 0)
        safe_before = np.maximum(before, 0)
        has_before[has_before] = sorted_key[safe_before[has_before]] >= group_start[has_before]
        before_start = np.searchsorted(sorted_key, sorted_key[safe_before], side='left')
        candidate = np.where(alone, before_start, candidate)
        valid &= ~alone | has_before
    return np.where(valid, candidate, -1)
