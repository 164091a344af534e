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
    """Ring buffers of the last ``steps`` feature rows of each vehicle, keyed by id."""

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
        self._rows: dict[int, np.ndarray] = {}
        self._length: dict[int, int] = {}
        self._last_frame: dict[int, int] = {}
        self.restarts = 0

    def __len__(self) -> int:
        """Return the number of vehicles with a history."""
        return len(self._rows)

    def push(self, frame: int, vehicle_ids: np.ndarray, rows: np.ndarray) -> None:
        """
        Append one row per vehicle at ``frame``; restart histories that are not continuous.

        A vehicle already pushed at this frame keeps its first row (duplicate ids are ignored).
        """
        rows = np.asarray(rows, dtype=np.float32).reshape(len(vehicle_ids), self.n_features)
        for vid, row in zip(np.asarray(vehicle_ids, dtype=np.int64).tolist(), rows):
            last = self._last_frame.get(vid)
            if last == frame:
                continue
            if last is None or not continues_history(last, frame, self.max_gap_frames):
                if last is not None:
                    self.restarts += 1
                self._rows[vid] = np.zeros((self.steps, self.n_features), dtype=np.float32)
                self._length[vid] = 0
            buffer = self._rows[vid]
            buffer[:-1] = buffer[1:]
            buffer[-1] = row
            self._length[vid] = min(self._length[vid] + 1, self.steps)
            self._last_frame[vid] = frame

    def history_length(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return how many real rows each vehicle has (0 for unknown vehicles)."""
        return np.array([self._length.get(int(v), 0) for v in vehicle_ids], dtype=np.int64)

    def last_frames(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return the frame of each vehicle's newest row (-1 for unknown vehicles)."""
        return np.array([self._last_frame.get(int(v), -1) for v in vehicle_ids], dtype=np.int64)

    def windows(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return each vehicle's right-aligned, zero-padded window and its history length."""
        ids = np.asarray(vehicle_ids, dtype=np.int64).tolist()
        empty = np.zeros((self.steps, self.n_features), dtype=np.float32)
        windows = np.stack([self._rows.get(v, empty) for v in ids]) if ids else \
            np.zeros((0, self.steps, self.n_features), dtype=np.float32)
        return windows, self.history_length(ids)

    def drop_stale(self, frame: int, max_age_frames: int) -> list[int]:
        """Forget vehicles not pushed within ``max_age_frames`` of ``frame`` (or in its future)."""
        stale = [v for v, last in self._last_frame.items()
                 if frame - last > max_age_frames or last > frame + max_age_frames]
        for vid in stale:
            del self._rows[vid], self._length[vid], self._last_frame[vid]
        return stale
