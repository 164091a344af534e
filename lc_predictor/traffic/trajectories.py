"""
Column table of vehicle states that every data source is converted into.

One row per vehicle and frame, SI units throughout (metres, seconds). NGSIM feet and
CommonRoad global coordinates are converted by their readers, never here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

FRAME_PERIOD_S = 0.1  # NGSIM, SUMO export and the method all step at 10 Hz
# a stamp this far from a tracker stream's newest is a jump (a bag looped or a new stream), not
# jitter: the resampler holds it for confirmation and replay's pacing starts over
MAX_STAMP_JUMP_S = 1.0

UNKNOWN_LANE = 0  # lane 1 is the leftmost lane; 0 means unknown

LANE_WIDTH_M = 3.66  # 12 ft, the I-80/US-101 lane width; lane k's centre: d = (k - 0.5) * width


@dataclass
class Trajectories:
    """
    Vehicle states on a road-aligned frame, one row per (vehicle, frame).

    ``s`` is the longitudinal position of the vehicle's front bumper along the road, ``d`` the
    lateral position of its centre measured from the left road edge, positive to the right.
    Lanes are numbered from the left, 1 = leftmost. ``v``/``a`` are the (smoothed) longitudinal
    speed and acceleration, ``vd`` the lateral speed; ``v_raw``/``a_raw`` keep what the source
    reported.
    """

    vehicle_id: np.ndarray  # int64
    frame: np.ndarray  # int64, frame index at FRAME_PERIOD_S
    time_s: np.ndarray  # float64, seconds
    s: np.ndarray  # float64, m
    d: np.ndarray  # float64, m
    v: np.ndarray  # float64, m/s
    a: np.ndarray  # float64, m/s^2
    length: np.ndarray  # float64, m
    width: np.ndarray  # float64, m
    lane: np.ndarray  # int64, 1 = leftmost, 0 = unknown
    vd: np.ndarray = field(default=None)  # float64, m/s, lateral speed (rate of d); 0 if unknown
    v_raw: np.ndarray = field(default=None)  # float64, m/s, as reported by the source
    a_raw: np.ndarray = field(default=None)  # float64, m/s^2, as reported by the source

    _INT_COLUMNS = ('vehicle_id', 'frame', 'lane')

    def __post_init__(self) -> None:
        """Coerce dtypes, fill optional raw columns and check that all columns align."""
        if self.vd is None:
            self.vd = np.zeros_like(np.asarray(self.s, dtype=np.float64))
        if self.v_raw is None:
            self.v_raw = np.array(self.v, dtype=np.float64, copy=True)
        if self.a_raw is None:
            self.a_raw = np.array(self.a, dtype=np.float64, copy=True)
        n = None
        for f in fields(self):
            dtype = np.int64 if f.name in self._INT_COLUMNS else np.float64
            column = np.asarray(getattr(self, f.name), dtype=dtype).reshape(-1)
            setattr(self, f.name, column)
            if n is None:
                n = column.shape[0]
            elif column.shape[0] != n:
                raise ValueError(
                    f'column {f.name!r} has {column.shape[0]} rows, expected {n}')

    def __len__(self) -> int:
        """Return the number of rows."""
        return int(self.vehicle_id.shape[0])

    @classmethod
    def column_names(cls) -> tuple[str, ...]:
        """Return the names of all columns, in declaration order."""
        return tuple(f.name for f in fields(cls))

    def select(self, index: np.ndarray) -> Trajectories:
        """Return the rows picked by a boolean mask or an integer index array."""
        return Trajectories(**{name: getattr(self, name)[index] for name in self.column_names()})

    def sorted_by_vehicle(self) -> Trajectories:
        """Return the rows sorted by (vehicle_id, frame)."""
        return self.select(np.lexsort((self.frame, self.vehicle_id)))

    def sorted_by_frame(self) -> Trajectories:
        """Return the rows sorted by (frame, lane, s)."""
        return self.select(np.lexsort((self.s, self.lane, self.frame)))

    @staticmethod
    def concatenate(parts: list[Trajectories]) -> Trajectories:
        """Stack several tables (vehicle ids must already be distinct)."""
        if not parts:
            raise ValueError('cannot concatenate an empty list of Trajectories')
        return Trajectories(**{
            name: np.concatenate([getattr(p, name) for p in parts])
            for name in Trajectories.column_names()})
