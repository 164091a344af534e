"""
Per-vehicle ring buffers of the last W car-following steps, keyed by vehicle id.

The estimator needs, for every vehicle and cycle, the last W steps of own speed, measured
acceleration, bumper gap and leader speed. :class:`VehicleHistory` keeps them in slot arrays
indexed by ``frame % W``, with the frame stored alongside: a step is part of a window only if
its stored frame is the one asked for, so dropped frames simply become invalid steps and no
gap filling is needed. Memory is bounded by the number of vehicles seen within ``max_age_s``
(call :meth:`VehicleHistory.drop_stale`) times W.

Acceleration may be given, or left to the history: with ``a=None`` the measured acceleration of
step k is the forward difference ``(v_{k+1} - v_k) / FRAME_PERIOD_S`` (the paper's definition),
filled in when step k+1 arrives; the newest step then has no acceleration yet (invalid).
"""

from __future__ import annotations

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np

_NO_FRAME = np.iinfo(np.int64).min


def frame_of(frame_or_time: float | int) -> int:
    """Return a frame index: integers are frames, floats are times in seconds."""
    if isinstance(frame_or_time, (float, np.floating)):
        return int(round(float(frame_or_time) / FRAME_PERIOD_S))
    return int(frame_or_time)


class VehicleHistory:
    """Ring buffers of the last ``window_steps`` steps for every vehicle."""

    _FLOAT_BUFFERS = ('_v', '_a', '_gap', '_v_lead')

    def __init__(self, window_steps: int = 30, capacity: int = 64) -> None:
        """
        Create an empty history.

        :param window_steps: W, steps per window.
        :param capacity: initial number of vehicle slots (grows as needed).
        """
        if window_steps < 2:
            raise ValueError(f'window_steps must be >= 2, got {window_steps}')
        self.window_steps = int(window_steps)
        self._slot_of: dict[int, int] = {}
        self._latest_frame = _NO_FRAME
        capacity = max(int(capacity), 1)
        self._allocate(capacity)
        self._free = list(range(capacity - 1, -1, -1))

    def _allocate(self, capacity: int) -> None:
        w = self.window_steps
        self._frames = np.full((capacity, w), _NO_FRAME, dtype=np.int64)
        self._valid = np.zeros((capacity, w), dtype=bool)
        self._a_known = np.zeros((capacity, w), dtype=bool)
        for name in self._FLOAT_BUFFERS:
            setattr(self, name, np.zeros((capacity, w)))
        self._last_seen = np.full(capacity, _NO_FRAME, dtype=np.int64)

    def _grow(self, needed: int) -> None:
        old_capacity = self._frames.shape[0]
        capacity = max(needed, 2 * old_capacity)
        old = {name: getattr(self, name) for name in
               ('_frames', '_valid', '_a_known', '_last_seen') + self._FLOAT_BUFFERS}
        self._allocate(capacity)
        for name, value in old.items():
            getattr(self, name)[:old_capacity] = value
        self._free.extend(range(capacity - 1, old_capacity - 1, -1))

    def __len__(self) -> int:
        """Return the number of vehicles held."""
        return len(self._slot_of)

    def __contains__(self, vehicle_id: int) -> bool:
        """Return whether the vehicle has a history."""
        return int(vehicle_id) in self._slot_of

    @property
    def latest_frame(self) -> int | None:
        """Return the newest frame pushed, or None."""
        return None if self._latest_frame == _NO_FRAME else int(self._latest_frame)

    def _slots(self, ids: np.ndarray, create: bool) -> np.ndarray:
        slots = np.empty(len(ids), dtype=np.int64)
        for i, vid in enumerate(ids.tolist()):
            slot = self._slot_of.get(vid)
            if slot is None:
                if not create:
                    slots[i] = -1
                    continue
                if not self._free:
                    self._grow(len(self._slot_of) + 1)
                slot = self._free.pop()
                self._slot_of[vid] = slot
                self._frames[slot] = _NO_FRAME
                self._valid[slot] = False
                self._a_known[slot] = False
            slots[i] = slot
        return slots

    def push(self, frame_or_time: float | int, ids: np.ndarray, v: np.ndarray,
             a: np.ndarray | None, gap: np.ndarray, v_lead: np.ndarray,
             valid: np.ndarray) -> None:
        """
        Append one step for each of the given vehicles (ids distinct).

        :param frame_or_time: frame index (int) or time in seconds (float).
        :param ids: (N,) vehicle ids.
        :param v: (N,) own speed (m/s).
        :param a: (N,) measured acceleration (m/s^2), or None to use the forward difference.
        :param gap: (N,) bumper-to-bumper gap to the leader (m).
        :param v_lead: (N,) leader speed (m/s).
        :param valid: (N,) False where there is no leader or the data are bad.
        """
        frame = frame_of(frame_or_time)
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        slots = self._slots(ids, create=True)
        w = self.window_steps
        col = frame % w
        v = np.asarray(v, dtype=np.float64)
        if a is None:
            prev_col = (frame - 1) % w
            has_prev = self._frames[slots, prev_col] == frame - 1
            prev_slots = slots[has_prev]
            self._a[prev_slots, prev_col] = (v[has_prev] - self._v[prev_slots, prev_col]) / (
                FRAME_PERIOD_S)
            self._a_known[prev_slots, prev_col] = np.isfinite(self._a[prev_slots, prev_col])
            self._a[slots, col] = 0.0
            self._a_known[slots, col] = False
        else:
            a = np.asarray(a, dtype=np.float64)
            self._a[slots, col] = a
            self._a_known[slots, col] = True
        self._frames[slots, col] = frame
        self._v[slots, col] = v
        self._gap[slots, col] = gap
        self._v_lead[slots, col] = v_lead
        self._valid[slots, col] = np.asarray(valid, dtype=bool)
        self._last_seen[slots] = frame
        self._latest_frame = max(self._latest_frame, frame)

    def windows(self, ids: np.ndarray, frame_or_time: float | int | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the (N, W) arrays v, a, gap, v_lead, valid ending at the given frame.

        Columns run oldest to newest. Steps that were never pushed, and steps whose
        acceleration is not known yet, are invalid (values 0). Unknown ids give all-invalid
        rows.

        :param ids: (N,) vehicle ids.
        :param frame_or_time: last frame of the window; default the newest frame pushed.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        w = self.window_steps
        n = ids.shape[0]
        if frame_or_time is None:
            frame = self._latest_frame
        else:
            frame = frame_of(frame_or_time)
        if frame == _NO_FRAME:
            zeros = np.zeros((n, w))
            return zeros, zeros.copy(), zeros.copy(), zeros.copy(), np.zeros((n, w), bool)
        slots = self._slots(ids, create=False)
        known = slots >= 0
        safe = np.where(known, slots, 0)
        frames = frame - w + 1 + np.arange(w)
        cols = frames % w
        ok = (self._frames[safe][:, cols] == frames[None, :]) & known[:, None]
        valid = ok & self._valid[safe][:, cols] & self._a_known[safe][:, cols]
        out = [np.where(ok, getattr(self, name)[safe][:, cols], 0.0)
               for name in self._FLOAT_BUFFERS]
        return out[0], out[1], out[2], out[3], valid

    def observed(self, ids: np.ndarray, frame_or_time: float | int | None = None
                 ) -> np.ndarray:
        """
        Return the (N, W) mask of samples pushed for the window ending at the given frame.

        Unlike the ``valid`` of :meth:`windows` it ignores leader and acceleration, so that a
        short track can be told from a missing leader.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        w = self.window_steps
        frame = self._latest_frame if frame_or_time is None else frame_of(frame_or_time)
        if frame == _NO_FRAME:
            return np.zeros((ids.shape[0], w), dtype=bool)
        slots = self._slots(ids, create=False)
        frames = frame - w + 1 + np.arange(w)
        return (self._frames[np.maximum(slots, 0)][:, frames % w] == frames[None, :]) & (
            slots >= 0)[:, None]

    def drop_stale(self, now: float | int, max_age_s: float) -> np.ndarray:
        """Forget vehicles not pushed within ``max_age_s`` before ``now``; return their ids."""
        limit = frame_of(now) - int(round(max_age_s / FRAME_PERIOD_S))
        dropped = [vid for vid, slot in self._slot_of.items()
                   if self._last_seen[slot] < limit]
        for vid in dropped:
            self._free.append(self._slot_of.pop(vid))
        return np.asarray(dropped, dtype=np.int64)

    def forget(self, ids: np.ndarray) -> None:
        """Drop the given vehicles (unknown ids are ignored)."""
        for vid in np.asarray(ids, dtype=np.int64).reshape(-1).tolist():
            slot = self._slot_of.pop(vid, None)
            if slot is not None:
                self._free.append(slot)
