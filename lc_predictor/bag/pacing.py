"""
Flow control of a replay "as fast as the nodes keep up", for any pattern of input stamps.

The nodes answer on the model's grid: with ``resample_input`` (the default) a message stamped t
completes the grid frames up to ``floor(t / period)`` that were not complete yet, and each
answer is stamped with its grid time; without it every message is answered at its own stamp.
So after an input message stamped t the answer to wait for is the one of grid frame
``g = floor(t / period) * period``: once an answer stamped g or later has arrived, the node has
taken that message. A message needs no wait when such an answer arrived already (a 20 Hz
message between two grid times; a message stamped before the newest answer, which the node
drops as late or stray). This holds for 10 Hz on the grid (g = t, as before), 20 Hz, jitter
and dropped messages alike.

Some messages complete no frame at all: the first of a stream stamped more than the
resampler's 0.05 s reach after a grid time, one held back by a jump of its stamp (3 s ahead of
its neighbours). Their answers never come; rather than time out on them, the replay keeps up to
``window`` messages unanswered: an answer to a later message shows that the node has taken all
earlier ones (it handles messages in order), so an unanswerable message costs no time as long
as the next one is answered. Only when the oldest of ``window`` outstanding messages stays
unanswered for the whole timeout is it counted as missed. A stream that goes back for good (two
messages in a row more than ``restart_ns`` before the newest answer) starts the bookkeeping
afresh, as the resampler restarts its grid.

:func:`header_stamp_ns` reads the stamp of a serialised message whose first field is a
``std_msgs/Header`` straight from its CDR bytes (no decoding of the objects).
"""

from __future__ import annotations

from collections import deque
import struct

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, MAX_STAMP_JUMP_S

GRID_PERIOD_NS = round(FRAME_PERIOD_S * 1e9)  # the model's 0.1 s grid
STAMP_TOLERANCE_NS = 1_000  # an answer this much before a grid time counts as its answer
RESTART_NS = round(MAX_STAMP_JUMP_S * 1e9)  # further back is a new stream
# representation identifiers whose body starts with the first field: CDR and XCDR2 of a final
# type (ROS 2 messages), big and little endian (the low bit)
_PLAIN_CDR = (0x0000, 0x0001, 0x0006, 0x0007)


def header_stamp_ns(raw: bytes) -> int | None:
    """
    Return the header stamp (ns) of a CDR message that starts with a std_msgs/Header.

    The serialised form is a 4-byte encapsulation header, then ``int32 sec`` and ``uint32
    nanosec`` of the header's stamp. Returns None for a buffer too short to hold them or
    another representation (parameter lists), which the caller then decodes in full.
    """
    kind = (raw[0] << 8) | raw[1] if len(raw) >= 2 else None
    if len(raw) < 12 or kind not in _PLAIN_CDR:
        return None
    sec, nanosec = struct.unpack('<iI' if kind & 1 else '>iI', raw[4:12])
    return sec * 1_000_000_000 + nanosec


class AnswerPacer:
    """
    Which answers a replay still waits for (see the module docstring); no ROS, no clock.

    Call :meth:`published` after each input message, :meth:`answered` for each answer,
    :meth:`must_wait` to know whether to wait before publishing the next message, and
    :meth:`give_up` when the oldest outstanding message got no answer within the timeout.
    """

    def __init__(self, period_ns: int = GRID_PERIOD_NS, window: int = 2, *,
                 tolerance_ns: int = STAMP_TOLERANCE_NS, restart_ns: int = RESTART_NS) -> None:
        """
        Start with no messages and no answers.

        :param period_ns: the grid period of the answers (ns); 1: answers at the input stamps
        :param window: input messages that may be outstanding (unanswered) at once, >= 1
        :param tolerance_ns: slack when comparing stamps (ns)
        :param restart_ns: a stamp further before the newest answer is late, or a new stream
        :raises ValueError: for a period or window below 1
        """
        if period_ns < 1 or window < 1:
            raise ValueError(f'need period_ns >= 1 and window >= 1, got {period_ns}, {window}')
        self.period_ns = int(period_ns)
        self.window = int(window)
        self.tolerance_ns = int(tolerance_ns)
        self.restart_ns = int(restart_ns)
        self.newest_answer: int | None = None
        self.outstanding: deque[int] = deque()  # grid stamps awaited, in publishing order
        self.missed = 0  # outstanding messages given up on
        self.restarts = 0
        self._behind = 0  # messages in a row stamped far before the newest answer

    def grid_stamp(self, stamp_ns: int) -> int:
        """Return the grid time at or before a stamp (ns): the frame its message completes."""
        return int(stamp_ns) // self.period_ns * self.period_ns

    def published(self, stamp_ns: int) -> int | None:
        """
        Record an input message; return the answer stamp it waits for (None: no wait).

        :param stamp_ns: the message's header stamp (ns)
        """
        grid = self.grid_stamp(stamp_ns)
        if self.newest_answer is not None and stamp_ns < self.newest_answer - self.restart_ns:
            self._behind += 1
            if self._behind < 2:
                return None  # one stray stamp: dropped by the node, nothing to wait for
            self.restarts += 1  # the stream went back for good: forget the old answers
            self.newest_answer = None
            self.outstanding.clear()
        self._behind = 0
        if self.newest_answer is not None and self.newest_answer >= grid - self.tolerance_ns:
            return None
        self.outstanding.append(grid)
        return grid

    def answered(self, stamp_ns: int) -> None:
        """Record an answer; resolve every outstanding message up to the last one it covers."""
        stamp_ns = int(stamp_ns)
        self.newest_answer = stamp_ns if self.newest_answer is None else max(
            self.newest_answer, stamp_ns)
        covered = [i for i, grid in enumerate(self.outstanding)
                   if grid <= self.newest_answer + self.tolerance_ns]
        for _ in range(covered[-1] + 1 if covered else 0):
            self.outstanding.popleft()

    def must_wait(self, final: bool = False) -> bool:
        """Return whether to wait for answers before the next message (``final``: for all)."""
        return len(self.outstanding) >= (1 if final else self.window)

    def give_up(self) -> int:
        """Count the oldest outstanding message as missed and drop it; return its grid stamp."""
        self.missed += 1
        return self.outstanding.popleft()
