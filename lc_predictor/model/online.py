"""
Per-vehicle feature histories and the window rule of online prediction.

The window rule (:func:`window_length`): a vehicle with ``h`` consecutive frames of history is
predicted from its last ``h`` rows while ``h`` < ``steps`` (30, the paper's 3 s), and from its last
``steps + (h - steps) % restart_steps`` rows after that: a window that grows from 30 to
``30 + restart_steps - 1`` rows and then starts again at 30. With ``restart_steps = 1`` it is the
sliding 30-step window of the paper. Why: the LSTM runs from a zero state at each window's first
row, so a sliding window re-runs all 30 steps for every vehicle every cycle, whereas windows that
start every ``restart_steps`` frames can be carried forward one step per cycle (at most
``ceil((steps + restart_steps - 1) / restart_steps)`` states per vehicle,
:mod:`lc_predictor.model.streaming`): 4 LSTM steps per vehicle and cycle instead of 30 for
``restart_steps = 10``. Training windows (:mod:`lc_predictor.model.dataset`) follow the same rule,
so the model is trained on what the node runs.

A vehicle's history restarts when its frames are not consecutive: a stamp that goes backwards (a
bag that loops) or forwards by more than ``max_gap_frames``. :data:`HISTORY_MAX_GAP_FRAMES`
(consecutive frames) is what :func:`continues_history` applies here and in
:mod:`lc_predictor.model.dataset`.
"""

from __future__ import annotations

import numpy as np

HISTORY_MAX_GAP_FRAMES = 1  # a history continues only to the next frame, as training windows do


def window_length(run_length: np.ndarray, steps: int, restart_steps: int = 1) -> np.ndarray:
    """
    Return the rows the model sees after ``run_length`` consecutive frames (the window rule).

    :param run_length: consecutive frames of history ending at the predicted frame (>= 0).
    :param steps: the shortest full window (the model's 30 steps).
    :param restart_steps: frames between window starts once the history is full (1: sliding).
    :return: int64 lengths, ``run_length`` below ``steps``, else within
        ``steps .. steps + restart_steps - 1``.
    """
    run = np.asarray(run_length, dtype=np.int64)
    if steps < 1 or restart_steps < 1:
        raise ValueError(f'steps and restart_steps must be >= 1, got {steps}, {restart_steps}')
    return np.where(run < steps, run, steps + (run - steps) % restart_steps)


def window_capacity(steps: int, restart_steps: int = 1) -> int:
    """Return the longest window of the rule (the rows a history must keep)."""
    return int(steps) + int(restart_steps) - 1


def continues_history(previous_frame: np.ndarray, frame: np.ndarray,
                      max_gap_frames: int = HISTORY_MAX_GAP_FRAMES) -> np.ndarray:
    """Return whether a row at ``frame`` continues a history whose last row is at the other."""
    step = np.asarray(frame, dtype=np.int64) - np.asarray(previous_frame, dtype=np.int64)
    return (step > 0) & (step <= max_gap_frames)


class FeatureHistory:
    """
    The last feature rows of each vehicle, keyed by id, and its window (the window rule).

    All vehicles' rows live in one (slots, capacity, F) array, a vehicle's in one slot, oldest
    row first and zeros before its first row, so that a cycle appends the rows of all targets
    and gathers their windows with a few array operations (the former per-vehicle buffers and
    per-vehicle continuity checks were Python loops over the targets every frame). Each slot
    also counts its run of consecutive frames, which decides the window (:func:`window_length`).
    """

    def __init__(self, n_features: int, steps: int = 30,
                 max_gap_frames: int = HISTORY_MAX_GAP_FRAMES, restart_steps: int = 1) -> None:
        """
        Create empty histories.

        :param n_features: feature row width.
        :param steps: the model's shortest full window (:func:`window_length`).
        :param max_gap_frames: largest frame step that continues a history (1 = consecutive).
        :param restart_steps: the window rule's restart period (1: sliding windows).
        """
        if steps < 1 or n_features < 0 or max_gap_frames < 1 or restart_steps < 1:
            raise ValueError('steps, max_gap_frames and restart_steps must be >= 1, '
                             'n_features >= 0')
        self.steps = steps
        self.restart_steps = restart_steps
        self.capacity = window_capacity(steps, restart_steps)
        self.n_features = n_features
        self.max_gap_frames = max_gap_frames
        self._slot: dict[int, int] = {}  # vehicle id -> slot
        self._free: list[int] = []
        self._rows = np.zeros((0, self.capacity, n_features), dtype=np.float32)
        self._run = np.zeros(0, dtype=np.int64)  # consecutive frames up to the newest row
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
            old = len(self._run)
            grow = max(count - len(self._free), old, 16)
            self._rows = np.concatenate(
                (self._rows, np.zeros((grow, self.capacity, self.n_features), dtype=np.float32)))
            self._run = np.concatenate((self._run, np.zeros(grow, dtype=np.int64)))
            self._last_frame = np.concatenate((self._last_frame, np.zeros(grow, dtype=np.int64)))
            self._free.extend(range(old + grow - 1, old - 1, -1))
        return np.array([self._free.pop() for _ in range(count)], dtype=np.int64)

    def push(self, frame: int, vehicle_ids: np.ndarray, rows: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """
        Append one row per vehicle at ``frame``; restart histories that are not continuous.

        A vehicle already pushed at this frame keeps its first row (duplicate ids are ignored).

        :return: the slots that took a row and which of them started a new history (a new
            vehicle, or a restart), for per-slot state kept beside (:mod:`.streaming`).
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
        started = restart | ~known
        cleared = slots[started]  # a slot freed by drop_stale keeps its old rows
        self._rows[cleared] = 0.0
        self._run[cleared] = 0
        if self.capacity > 1:
            self._rows[slots, :-1] = self._rows[slots, 1:]
        self._rows[slots, -1] = rows
        self._run[slots] += 1
        self._last_frame[slots] = frame
        return slots, started

    def history_length(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return each vehicle's window length (:func:`window_length`; 0 for unknown ones)."""
        return window_length(self.slot_runs(self.lookup(vehicle_ids)), self.steps,
                             self.restart_steps)

    def slot_runs(self, slots: np.ndarray) -> np.ndarray:
        """Return the consecutive frames of history of slots (0 for -1)."""
        slots = np.asarray(slots, dtype=np.int64)
        return np.where(slots >= 0, self._run[slots], 0) if len(self._run) else \
            np.zeros(len(slots), dtype=np.int64)

    def newest_rows(self, slots: np.ndarray) -> np.ndarray:
        """Return the newest row (F,) of each of the given slots, as (N, F)."""
        return self._rows[np.asarray(slots, dtype=np.int64), -1]

    def lookup(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return the slot of each vehicle, -1 for vehicles without a history."""
        return self._slots(np.asarray(vehicle_ids, dtype=np.int64).reshape(-1).tolist())

    def last_frames(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return the frame of each vehicle's newest row (-1 for unknown vehicles)."""
        slots = self.lookup(vehicle_ids)
        return np.where(slots >= 0, self._last_frame[slots], -1) if len(self._run) else \
            np.full(len(slots), -1, dtype=np.int64)

    def windows(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return each vehicle's right-aligned, zero-padded rows and its window length."""
        slots = self.lookup(vehicle_ids)
        windows = np.zeros((len(slots), self.capacity, self.n_features), dtype=np.float32)
        known = slots >= 0
        windows[known] = self._rows[slots[known]]
        return windows, window_length(self.slot_runs(slots), self.steps, self.restart_steps)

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
