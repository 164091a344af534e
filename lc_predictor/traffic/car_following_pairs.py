"""
Reader of the real I-80 leader-follower pairs CSV (``i80_0400_0415_car_following_pairs.csv``).

The file (see ``../shared/ngsim/README.md``) is a published, smoothed reconstruction of NGSIM
I-80 car-following and is **already metric** (m, m/s, m/s^2), so no unit conversion happens
here. Per row it gives the follower and its leader; the bumper-to-bumper gap is
``preceding_local_y - preceding_length - local_y`` (``local_y`` is the front bumper). The measured
acceleration used for IDM fitting is the forward difference of the follower's speed within a
pair, ``(v_{k+1} - v_k) / FRAME_PERIOD_S``; the last step of each pair has none (invalid).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from os import PathLike

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np

_COLUMNS = ('time', 'frame_id', 'vehicle_id', 'preceding', 'local_y', 'v_vel', 'v_acc',
            'preceding_local_y', 'preceding_length', 'preceding_vel')


@dataclass
class CarFollowingPairs:
    """Rows of all pairs, sorted by (pair, time); SI units."""

    pair_names: tuple[str, ...]  # 'follower-leader' of each pair index
    pair: np.ndarray  # (R,) int64 pair index
    time_s: np.ndarray  # (R,) s since the pair started
    frame: np.ndarray  # (R,) int64 NGSIM frame
    follower_id: np.ndarray  # (R,) int64
    leader_id: np.ndarray  # (R,) int64
    v: np.ndarray  # (R,) follower speed, m/s
    a: np.ndarray  # (R,) forward difference of v, m/s^2 (0 on the last row of a pair)
    a_reported: np.ndarray  # (R,) the file's v_acc, m/s^2
    gap: np.ndarray  # (R,) bumper-to-bumper gap, m
    v_lead: np.ndarray  # (R,) leader speed, m/s
    valid: np.ndarray  # (R,) bool: finite, gap > 0, acceleration defined

    def __len__(self) -> int:
        """Return the number of rows."""
        return int(self.pair.shape[0])

    @property
    def pair_count(self) -> int:
        """Return the number of pairs."""
        return len(self.pair_names)

    def step_of_row(self) -> np.ndarray:
        """Return each row's step index within its pair (0 = first row)."""
        starts = np.flatnonzero(np.r_[True, self.pair[1:] != self.pair[:-1]])
        lengths = np.diff(np.r_[starts, len(self)])
        return np.arange(len(self)) - np.repeat(starts, lengths)


def read_car_following_pairs(path: str | PathLike) -> CarFollowingPairs:
    """Read the pairs CSV; raise ValueError if a required column is missing."""
    with open(path, newline='', encoding='utf-8-sig') as stream:
        reader = csv.DictReader(stream)
        missing = [c for c in _COLUMNS + ('pair_id',) if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f'{path}: missing columns {missing}')
        names: list[str] = []
        values: list[list[float]] = []
        for row in reader:
            names.append(row['pair_id'])
            values.append([float(row[c]) if row[c] != '' else np.nan for c in _COLUMNS])
    table = np.asarray(values, dtype=np.float64).reshape(-1, len(_COLUMNS))
    pair_names, pair = np.unique(np.asarray(names, dtype=str), return_inverse=True)
    order = np.lexsort((table[:, 0], pair))
    table, pair = table[order], pair[order].astype(np.int64)
    col = {name: table[:, i] for i, name in enumerate(_COLUMNS)}
    v = col['v_vel']
    same_pair_next = np.r_[pair[1:] == pair[:-1], False]
    a = np.zeros_like(v)
    a[:-1] = (v[1:] - v[:-1]) / FRAME_PERIOD_S
    consecutive = np.r_[np.isclose(np.diff(col['time']), FRAME_PERIOD_S), False]
    has_a = same_pair_next & consecutive
    a = np.where(has_a, a, 0.0)
    gap = col['preceding_local_y'] - col['preceding_length'] - col['local_y']
    finite = np.isfinite(table).all(axis=1)
    return CarFollowingPairs(
        pair_names=tuple(str(n) for n in pair_names), pair=pair, time_s=col['time'],
        frame=col['frame_id'].astype(np.int64), follower_id=col['vehicle_id'].astype(np.int64),
        leader_id=col['preceding'].astype(np.int64), v=v, a=a, a_reported=col['v_acc'],
        gap=gap, v_lead=col['preceding_vel'], valid=finite & has_a & (gap > 0.0))


def pairs_as_traffic(path: str | PathLike, *, pairs: int | None = None,
                     pause_s: float = 2.0) -> Trajectories:
    """
    Return the pairs as traffic: each pair's follower and leader, one pair after another.

    Pair k starts ``pause_s`` after pair k-1 ended (so no state carries over between them);
    vehicle ids are ``2 * k + 1`` (follower) and ``2 * k + 2`` (leader), since one NGSIM vehicle
    can appear in several pairs. Positions, speeds and accelerations are the file's (metric,
    smoothed); both vehicles keep the follower's lane and lateral position.

    :param path: the pairs CSV.
    :param pairs: how many pairs (from the first), or all.
    :param pause_s: gap between consecutive pairs.
    """
    columns: dict[str, list[str]] = {}
    with open(path, newline='', encoding='utf-8') as handle:
        reader = csv.DictReader(handle)
        for row in reader:
            for name, value in row.items():
                columns.setdefault(name, []).append(value)
    names = columns['pair_id']
    order = list(dict.fromkeys(names))[:pairs]
    index = {name: k for k, name in enumerate(order)}
    keep = np.array([name in index for name in names])
    pair = np.array([index.get(name, -1) for name in names])[keep]

    def col(name: str) -> np.ndarray:
        return np.asarray(columns[name], dtype=np.float64)[keep]

    time_s = col('time')
    duration = np.array([time_s[pair == k].max() for k in range(len(order))])
    start = np.concatenate([[0.0], np.cumsum(duration + pause_s)[:-1]])
    t = np.round((start[pair] + time_s) / FRAME_PERIOD_S) * FRAME_PERIOD_S
    frame = np.round(t / FRAME_PERIOD_S).astype(np.int64)
    lane = col('lane_id').astype(np.int64)
    d = col('local_x')
    both = {
        'vehicle_id': np.concatenate([2 * pair + 1, 2 * pair + 2]),
        'frame': np.concatenate([frame, frame]), 'time_s': np.concatenate([t, t]),
        's': np.concatenate([col('local_y'), col('preceding_local_y')]),
        'd': np.concatenate([d, d]),
        'v': np.concatenate([col('v_vel'), col('preceding_vel')]),
        'a': np.concatenate([col('v_acc'), col('preceding_acc')]),
        'length': np.concatenate([col('v_length'), col('preceding_length')]),
        'width': np.concatenate([col('v_width'), col('preceding_width')]),
        'lane': np.concatenate([lane, lane]),
    }
    return Trajectories(**both).sorted_by_vehicle()
