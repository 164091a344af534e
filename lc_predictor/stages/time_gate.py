"""
Time rules of the per-frame core: which input stamps a stage processes, drops or holds.

One :class:`TimeGate` sits in front of each stage (one in front of the whole pipeline when the
stages run fused). Rules, relative to the last admitted stamp ``last``:

- ``last < t <= last + jump_tolerance_s``: admitted (the normal stream, any rate above 1 Hz).
- ``t == last``: a duplicate, dropped and counted.
- ``last - loop_back_s < t < last``: a late message, dropped and counted (not a reset: one stray
  stamp costs only its own message).
- anything else (a jump forward beyond the tolerance, or far back as when a bag loops): held.
  The next message decides: if it is nearer the held stamp than ``last`` and after it, the held
  timeline is real and the held message is admitted first (flagged ``restart`` when time went
  back); otherwise the held message was a stray and is dropped and counted.

Nothing is lost silently: every dropped message is counted in the returned :class:`Events`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import math
from typing import Any, Generic, TypeVar

from lc_predictor.stages.defaults import FRAME_PERIOD_S, JUMP_TOLERANCE_S, LOOP_BACK_S

T = TypeVar('T')

LATE = 'late stamp'
DUPLICATE = 'duplicate stamp'
STRAY = 'stray stamp'
INVALID = 'non-finite stamp'
HELD = 'stamp jump held for confirmation'
CONFIRMED = 'stamp jump confirmed'
SAME_FRAME = 'same 0.1 s frame as the previous message'


def frame_of(time_s: float) -> int:
    """Return the FRAME_PERIOD_S frame index of a time (as the core numbers frames)."""
    return int(round(time_s / FRAME_PERIOD_S))


@dataclass
class Events:
    """What one step dropped (lost data) and noted (no data lost), counted by reason."""

    dropped: Counter = field(default_factory=Counter)
    noted: Counter = field(default_factory=Counter)

    def drop(self, reason: str, count: int = 1) -> None:
        """Count ``count`` items lost for one reason."""
        if count:
            self.dropped[reason] += int(count)

    def note(self, reason: str, count: int = 1) -> None:
        """Count an event that lost nothing (a reset, a held message)."""
        if count:
            self.noted[reason] += int(count)

    def merge(self, other: Events) -> Events:
        """Add another step's counts to these; return self."""
        self.dropped.update(other.dropped)
        self.noted.update(other.noted)
        return self

    def __bool__(self) -> bool:
        """Return whether anything was dropped or noted."""
        return bool(self.dropped or self.noted)

    def describe(self) -> str:
        """Return a one-line summary, e.g. 'dropped late stamp: 1; noted ...'."""
        parts = []
        if self.dropped:
            parts.append('dropped ' + ', '.join(
                f'{k}: {v}' for k, v in sorted(self.dropped.items())))
        if self.noted:
            parts.append('noted ' + ', '.join(f'{k}: {v}' for k, v in sorted(self.noted.items())))
        return '; '.join(parts) if parts else 'nothing dropped'


@dataclass
class Admitted(Generic[T]):
    """One message the gate lets through, in time order."""

    time_s: float
    payload: T
    tag: Any = None  # opaque, returned with the stage's output (a shell passes the header)
    restart: bool = False  # time went back (a looping bag): per-vehicle state starts over
    gap_s: float = math.inf  # step from the previously admitted stamp (inf for the first)

    @property
    def frame(self) -> int:
        """Return the frame index of the stamp."""
        return frame_of(self.time_s)


@dataclass
class StageResult:
    """Outputs of one step (0, 1 or 2, in time order) and what it dropped or noted."""

    outputs: list = field(default_factory=list)
    events: Events = field(default_factory=Events)


class TimeGate(Generic[T]):
    """Admit messages in time order; drop late copies, hold jumps until the next message."""

    def __init__(self, loop_back_s: float = LOOP_BACK_S,
                 jump_tolerance_s: float = JUMP_TOLERANCE_S, note_same_frame: bool = True) -> None:
        """
        Create a gate that has seen nothing.

        :param loop_back_s: a stamp this far (or further) behind the last is a candidate restart.
        :param jump_tolerance_s: the largest step forward admitted without confirmation.
        :param note_same_frame: note two messages in one 0.1 s frame (off behind a resampler,
            where that is the normal case at 20 Hz).
        :raises ValueError: for non-positive settings.
        """
        if not (loop_back_s > 0.0 and jump_tolerance_s > 0.0):
            raise ValueError('loop_back_s and jump_tolerance_s must be > 0')
        self.loop_back_s = float(loop_back_s)
        self.jump_tolerance_s = float(jump_tolerance_s)
        self.note_same_frame = note_same_frame
        self._last: float | None = None
        self._held: Admitted[T] | None = None

    @property
    def last_time_s(self) -> float | None:
        """Return the last admitted stamp (None before the first)."""
        return self._last

    @property
    def holding(self) -> bool:
        """Return whether a jump waits for confirmation."""
        return self._held is not None

    def reset(self) -> None:
        """Forget the timeline (the next message is admitted as a first one)."""
        self._last, self._held = None, None

    def admit(self, time_s: float, payload: T, tag: Any = None
              ) -> tuple[list[Admitted[T]], Events]:
        """
        Offer one message; return the messages to process now (0, 1 or 2) and the events.

        :param time_s: the message's stamp (s).
        :param payload: what the stage will process.
        :param tag: opaque value passed through with the message.
        """
        events = Events()
        out: list[Admitted[T]] = []
        time_s = float(time_s)
        if not math.isfinite(time_s):
            events.drop(INVALID)
            return out, events
        held, self._held = self._held, None
        if held is not None:
            if time_s == held.time_s:
                events.drop(DUPLICATE)
                self._held = held
                return out, events
            nearer_held = abs(time_s - held.time_s) < abs(time_s - self._last)
            if nearer_held and time_s > held.time_s:
                events.note(CONFIRMED)
                out.append(self._take(held))
            else:
                events.drop(STRAY)
        message = Admitted(time_s, payload, tag)
        if self._last is None:
            out.append(self._take(message))
            return out, events
        delta = time_s - self._last
        if 0.0 < delta <= self.jump_tolerance_s:
            if self.note_same_frame and frame_of(time_s) == frame_of(self._last):
                events.note(SAME_FRAME)
            out.append(self._take(message))
        elif delta == 0.0:
            events.drop(DUPLICATE)
        elif -self.loop_back_s < delta < 0.0:
            events.drop(LATE)
        else:
            events.note(HELD)
            self._held = message
        return out, events

    def flush(self) -> list[Admitted[T]]:
        """Admit a held message at the end of the input (nothing will contradict it)."""
        held, self._held = self._held, None
        return [] if held is None else [self._take(held)]

    def _take(self, message: Admitted[T]) -> Admitted[T]:
        """Mark a message admitted: its restart flag and gap follow from the last stamp."""
        if self._last is not None:
            message.gap_s = message.time_s - self._last
            message.restart = message.gap_s < 0.0
        self._last = message.time_s
        return message
