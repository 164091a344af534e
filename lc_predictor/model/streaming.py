"""
The window rule run as a stream: each vehicle's windows as LSTM states, one step per frame.

The model sees, for a vehicle with ``h`` consecutive frames, its last
:func:`~lc_predictor.model.online.window_length` rows from a zero state: every window starts
at a history row ``1 + k * restart_steps``. Carrying every window that can still be read forward
by one LSTM step per frame gives exactly the batch form's hidden state (float rounding aside)
at ``K = ceil(capacity / restart_steps)`` steps per vehicle and frame (4 for 30 steps and a
restart every 10, where re-running the window costs 30 steps; ``capacity`` is the longest
window). State ``k mod K`` of a vehicle holds the window started at row ``1 + k *
restart_steps``; it is zeroed when that row arrives and is read while the window is the rule's.
All states of all vehicles advance in two matrix products per frame
(:meth:`~lc_predictor.model.numpy_lstm.NumpyLSTM.advance`), so the cost per frame is flat in
the history and in time. :meth:`WindowStreams.push` advances only the state each vehicle's
prediction reads; the other ``K - 1`` (younger windows, read in later frames) wait for
:meth:`WindowStreams.finish`, which a node calls after publishing (three quarters of the LSTM's
work off the latency path), and which the next push does first when nobody did.

Slots, continuity (consecutive frames, as training windows), duplicate rows of a frame and
forgetting come from a :class:`~lc_predictor.model.online.FeatureHistory` of one row per
vehicle, so the stream restarts exactly where the batch form's history does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from lc_predictor.model.online import (FeatureHistory, HISTORY_MAX_GAP_FRAMES, window_capacity,
                                       window_length)
import numpy as np

if TYPE_CHECKING:
    from lc_predictor.model.inference import Predictor


class WindowStreams:
    """LSTM states of every vehicle's readable windows, advanced together once per frame."""

    def __init__(self, predictor: Predictor,
                 max_gap_frames: int = HISTORY_MAX_GAP_FRAMES) -> None:
        """
        Start with no vehicles.

        :param predictor: the loaded model (its window rule and weights; torch ones converted).
        :param max_gap_frames: largest frame step that continues a history (1 = consecutive).
        """
        self.predictor = predictor
        self.model = predictor.numpy_model()
        self.steps = predictor.steps
        self.restart_steps = predictor.restart_steps
        self.states = math.ceil(window_capacity(self.steps, self.restart_steps)
                                / self.restart_steps)
        self.history = FeatureHistory(len(predictor.feature_names), 1, max_gap_frames)
        shape = (0, self.states, self.model.hidden_size)
        self._h = np.zeros(shape, dtype=np.float32)
        self._c = np.zeros(shape, dtype=np.float32)
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        """Return the number of vehicles with a history."""
        return len(self.history)

    def push(self, frame: int, vehicle_ids: np.ndarray, normalised_rows: np.ndarray) -> None:
        """
        Advance each vehicle's windows by its row of ``frame`` (first row of an id only).

        The state the vehicle's prediction reads is advanced at once, the others are left to
        :meth:`finish` (done first here if nobody called it).

        :param frame: the frame of the rows.
        :param vehicle_ids: (N,) ids; a vehicle already pushed at this frame is left as it is.
        :param normalised_rows: (N, F) rows through :meth:`Predictor.normalise`.
        """
        self.finish()
        slots, started = self.history.push(frame, vehicle_ids, normalised_rows)
        if slots.size == 0:
            return
        self._grow(int(slots.max()) + 1)
        run = self.history.slot_runs(slots)
        begins = np.flatnonzero((run - 1) % self.restart_steps == 0)
        begun = ((run[begins] - 1) // self.restart_steps) % self.states
        fresh, restarting = slots[started], slots[begins]
        for states in (self._h, self._c):  # slots are distinct: paired indices touch each once
            states[fresh] = 0.0
            states[restarting, begun] = 0.0
        read = self._read_state(run, window_length(run, self.steps, self.restart_steps))
        rows = self.history.newest_rows(slots)
        self._advance(slots, read, rows)
        if self.states > 1:
            self._pending = (slots, rows, read)

    def finish(self) -> None:
        """Advance the states the last push left (the windows its predictions do not read)."""
        if self._pending is None:
            return
        slots, rows, read = self._pending
        self._pending = None
        others = np.ones((slots.size, self.states), dtype=bool)
        others[np.arange(slots.size), read] = False
        vehicle, state = np.nonzero(others)  # vehicle-major, as the push's rows
        self._advance(slots[vehicle], state, rows[vehicle])

    def _advance(self, slots: np.ndarray, state: np.ndarray, rows: np.ndarray) -> None:
        """Advance the states (slot, state) by one LSTM step each, one matrix product."""
        h, c = self._h[slots, state], self._c[slots, state]
        self.model.advance(rows, h, c)
        self._h[slots, state] = h
        self._c[slots, state] = c

    def _read_state(self, run: np.ndarray, length: np.ndarray) -> np.ndarray:
        """Return the state holding the window of ``length`` rows read after ``run`` rows."""
        return ((run - length) // self.restart_steps) % self.states

    def _grow(self, slots: int) -> None:
        """Make room for state slots up to ``slots``."""
        if slots <= self._h.shape[0]:
            return
        extra = max(slots - self._h.shape[0], self._h.shape[0], 16)
        pad = np.zeros((extra,) + self._h.shape[1:], dtype=np.float32)
        self._h = np.concatenate([self._h, pad])
        self._c = np.concatenate([self._c, pad])

    def hidden(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return each vehicle's hidden state after its window (N, H) and the window's length.

        Vehicles without a history get zeros and length 0.
        """
        slots = self.history.lookup(vehicle_ids)
        run = self.history.slot_runs(slots)
        length = window_length(run, self.steps, self.restart_steps)
        state = self._read_state(run, length)
        known = slots >= 0
        hidden = np.zeros((slots.size, self.model.hidden_size), dtype=np.float32)
        hidden[known] = self._h[slots[known], state[known]]
        return hidden, length

    def predict(self, vehicle_ids: np.ndarray, min_steps: int = 1
                ) -> tuple[np.ndarray, np.ndarray, tuple]:
        """
        Return which vehicles have ``min_steps`` rows, every window length, and their outputs.

        :return: ready (N,) bool, length (N,), and :meth:`Predictor.outputs` (probabilities,
            expected time to change, its spread) of the ready vehicles.
        """
        hidden, length = self.hidden(vehicle_ids)
        ready = length >= min_steps
        return ready, length, self.predictor.outputs(*self.model.heads(hidden[ready]))

    def last_frames(self, vehicle_ids: np.ndarray) -> np.ndarray:
        """Return the frame of each vehicle's newest row (-1 for unknown vehicles)."""
        return self.history.last_frames(vehicle_ids)

    def drop_stale(self, frame: int, max_age_frames: int) -> list[int]:
        """
        Forget vehicles not pushed within ``max_age_frames`` of ``frame`` (their states too).

        A pending :meth:`finish` may still write a forgotten slot's states: harmless, a slot's
        next vehicle starts from zeros.
        """
        return self.history.drop_stale(frame, max_age_frames)
