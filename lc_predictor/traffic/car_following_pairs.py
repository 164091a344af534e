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

import numpy as np

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S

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
