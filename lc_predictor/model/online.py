"""
Per-vehicle feature histories for online prediction (what the predictor node holds).

Each cycle the node appends one feature row per target and re-runs the model on the last 30
rows of every target (see :mod:`lc_predictor.model.inference` for why windows are re-run rather
than streamed). A vehicle's history restarts when its frames are not consecutive: a stamp that
goes backwards (a bag that loops) or forwards by more than ``max_gap_frames``.

The rule is the training windows' rule too: :data:`HISTORY_MAX_GAP_FRAMES` (consecutive frames)
is what :func:`continues_history` applies here and in :mod:`lc_predictor.model.dataset`.
"""

from __future__ import annotations

import numpy as np

HISTORY_MAX_GAP_FRAMES = 1  # a history continues only to the next frame, as training windows do


def continues_history(previous_frame: np.ndarray, frame: np.ndarray,
                      max_gap_frames: int = HISTORY_MAX_GAP_FRAMES) -> np.ndarray:
    """Return whether a row at ``frame`` continues a history whose last row is at the other."""
    step = np.asarray(frame, dtype=np.int64) - np.asarray(previous_frame, dtype=np.int64)
    return (step > 0) & (step <= max_gap_frames)


class FeatureHistory:
    """
    The last ``steps`` feature rows of each vehicle, keyed by id.

    All vehicles' rows live in one (capacity, steps, F) array, a vehicle's in one slot, oldest
    row first and zeros before its first row, so that a cycle appends the rows of all targets
    and gathers their windows with a few array operations (the former per-vehicle buffers and
    per-vehicle continuity checks were Python loops over the targets every frame).
    """

    def __init__(self, n_features: int, steps: int = 30,
                 max_gap_frames: int = HISTORY_MAX_GAP_FRAMES) -> None:
        """
        Create empty histories.

        :param n_features: feature row width.
        :param steps: rows kept per vehicle (the model's window length).
        :param max_gap_frames: largest frame step that continues a history (1 = consecutive).
        """
        if steps < 1 or n_features < 0 or max_gap_frames < 1:
            raise ValueError('steps and max_gap_frames must be >= 1, n_features >= 0')
        self.steps = steps
        self.n_features = n_features
        self.max_gap_frames = max_gap_frames
        self._slot: dict[int, int] = {}  # vehicle id -> slot
        self._free: list[int] = []
        self._rows = np.zeros((0, steps, n_features), dtype=np.float32)
        self._length = np.zeros(0, dtype=np.int64)
        self._last_frame = np.zeros(0, dtype=np.int64)
        self.restarts = 0

    def __len__(self) -> int:
        """Return the number of vehicles with a history."""
        return len(self._slot)

    def _slots(self, vehicle_ids: list[int]) -> np.ndarray:
        """Return the slot of each vehicle, -1 for vehicles without a history."""
        get = self._slot.get
        return np.array([get(v, -1) for v in vehicle_ids], dtype=np.int64)

    def _new_slots(self, count: int) -> np.ndarray:
        """Take count free slots, growing the arrays when too few are left."""
        if len(self._free) < count:
            old = len(self._length)
            grow = max(count - len(self._free), old, 16)
            self._rows = np.concatenate(
                (self._rows, np.zeros((grow, self.steps, self.n_features), dtype=np.float32)))
            self._length = np.concatenate((self._length, np.zeros(grow, dtype=np.int64)))
            self._last_frame = np.concatenate((self._last_frame, np.zeros(grow, dtype=np.int64)))
            self._free.extend(range(old + grow - 1, old - 1, -1))
        return np.array([self._free.pop() for _ in range(count)], dtype=np.int64)

    def push(self, frame: int, vehicle_ids: np.ndarray, rows: np.ndarray) -> None:
        """
        Append one row per vehicle at ``frame``; restart histories that are not continuous.

        A vehicle already pushed at this frame keeps its first row (duplicate ids are ignored).
        """
        ids = np.asarray(vehicle_ids, dtype=np.int64).reshape(-1)
        rows = np.asarray(rows, dtype=np.float32).reshape(len(ids), self.n_features)
        _, first = np.unique(ids, return_index=True)
        first.sort()  # the first row of each id, in the message's order
        ids, rows = ids[first], rows[first]
        slots = self._slots(ids.tolist())
        known = slots >= 0
        pushed = ~known
        pushed[known] = self._last_frame[slots[known]] != frame
        ids, rows, slots, known = ids[pushed], rows[pushed], slots[pushed], known[pushed]
        restart = known.copy()
        restart[known] = ~continues_history(self._last_frame[slots[known]], frame,
                                            self.max_gap_frames)
        self.restarts += int(np.count_nonzero(restart))
        if not known.all():
            fresh = self._new_slots(int(np.count_nonzero(~known)))
            slots[~known] = fresh
            self._slot.update(zip(ids[~known].tolist(), fresh.tolist()))
        cleared = slots[restart | ~known]  # a slot freed by drop_stale keeps its old rows
        self._rows[cleared] = 0.0
        self._length[cleared] = 0
        if self.steps > 1:
            self._rows[slots, :-1] = self._rows[slots, 1:]
        self._rows[slots, -1] = rows
        self._length[slots] = np.minimum(self._length[slots] + 1, self.steps)
        self._last_frame[slots] = frame

    def history_length(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return how many real rows each vehicle has (0 for unknown vehicles)."""
        slots = self._slots(np.asarray(vehicle_ids, dtype=np.int64).reshape(-1).tolist())
        return np.where(slots >= 0, self._length[slots], 0) if len(self._length) else \
            np.zeros(len(slots), dtype=np.int64)

    def last_frames(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return the frame of each vehicle's newest row (-1 for unknown vehicles)."""
        slots = self._slots(np.asarray(vehicle_ids, dtype=np.int64).reshape(-1).tolist())
        return np.where(slots >= 0, self._last_frame[slots], -1) if len(self._length) else \
            np.full(len(slots), -1, dtype=np.int64)

    def windows(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return each vehicle's right-aligned, zero-padded window and its history length."""
        slots = self._slots(np.asarray(vehicle_ids, dtype=np.int64).reshape(-1).tolist())
        windows = np.zeros((len(slots), self.steps, self.n_features), dtype=np.float32)
        known = slots >= 0
        windows[known] = self._rows[slots[known]]
        length = np.zeros(len(slots), dtype=np.int64)
        length[known] = self._length[slots[known]]
        return windows, length

    def drop_stale(self, frame: int, max_age_frames: int) -> list[int]:
        """Forget vehicles not pushed within ``max_age_frames`` of ``frame`` (or in its future)."""
        if not self._slot:
            return []
        ids = np.fromiter(self._slot.keys(), dtype=np.int64, count=len(self._slot))
        slots = np.fromiter(self._slot.values(), dtype=np.int64, count=len(self._slot))
        last = self._last_frame[slots]
        stale = (frame - last > max_age_frames) | (last > frame + max_age_frames)
        for vid in ids[stale].tolist():
            self._free.append(self._slot.pop(vid))
        return ids[stale].tolist()
