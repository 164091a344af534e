"""
Bring tracker messages of any rate (5-30 Hz, jittered, some dropped) onto the 0.1 s grid.

The model steps at FRAME_PERIOD_S. A tracker's messages arrive at their own rate with their
own stamps; :class:`GridResampler` takes them one by one (road-frame objects, e.g. projected
map objects) and emits grid frame k as soon as a message stamped at or after ``k * period``
has arrived, so it never uses a sample from the future of the newest message. Per track:

- a sample before and one at/after the grid time, at most ``max_gap_s`` apart: linear
  interpolation of s, d, a and ad, the speed v on the cubic Hermite whose end slopes are the
  two samples' accelerations (when both have one; linear otherwise), the lateral speed vd on
  the one whose slopes are their rates of vd (``ad``, when both know it: a map-frame tracker
  with accelerations); the lane follows d when the two samples' lanes differ;
- only samples before it (the track is missing from the newest message): linear
  extrapolation from the last two samples, if the grid time is nearer to the track's last
  sample than to the next message (which lacks it);
- only a sample after it (a new track): that sample moved back with its own speeds, if the
  grid time is nearer to it than to the message before (which lacks it); in the stream's first
  message, within ``max_extrapolation_s``;
- otherwise the track has no value at that grid time (counted as ``not_reached``).

So a track exists at a grid time when the message nearest to it in time has it (at most
``max_gap_s / 2`` beyond its samples): its first and last grid frames do not depend on the
input rate's phase against the grid, and a dropped message next to a track's first or last
sample costs a grid frame only when the grid time is nearer to the message that lacks it.

Discrete columns (host flag, sizes) come from the latest sample used; the lane too, except that
between two samples in different lanes it follows d; the lanes side by side (``lane_count``,
a property of the place) from the sample nearer in time.

Stamps: a message stamped before the last emitted grid time cannot be used any more and is
dropped (``late``). A stamp more than ``max_jump_s`` away from the newest one is held back: if
the next message continues from it, the stream really jumped (the grid restarts, ``resets``);
otherwise it was a stray stamp and only that message is dropped (``stray stamp``). Everything
is counted in :class:`ResampleReport`, with the measured input rate and whether it lies in
the supported range.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace
import math

from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M, MAX_STAMP_JUMP_S
import numpy as np

_CONTINUOUS = ('s', 'd', 'v', 'vd', 'a', 'ad')
_V, _VD, _A, _AD, _HAS_A = 2, 3, 4, 5, 6  # columns of _Message.values
_EPS_S = 1e-9


@dataclass(frozen=True)
class ResamplerConfig:
    """Limits of the resampler (seconds unless named otherwise)."""

    period_s: float = FRAME_PERIOD_S
    max_gap_s: float = 0.5  # longest time between two samples that is interpolated across
    max_extrapolation_s: float = 0.05  # reach before the first message of the stream
    max_jump_s: float = MAX_STAMP_JUMP_S  # a stamp further from the newest waits for confirmation
    rate_window_s: float = 2.0  # the input rate is measured over this span of stamps
    min_rate_hz: float = 5.0
    max_rate_hz: float = 30.0
    rate_margin: float = 0.05  # relative slack on the rate limits (jitter, dropped messages)
    lane_width_m: float = LANE_WIDTH_M  # to re-derive the lane from an interpolated d

    def __post_init__(self) -> None:
        """Refuse limits that cannot work together."""
        if not 0.0 < self.period_s <= 1.0:
            raise ValueError(f'period_s must be in (0, 1] s, got {self.period_s}')
        if not 0.0 <= self.max_extrapolation_s < self.max_gap_s:
            raise ValueError('need 0 <= max_extrapolation_s < max_gap_s')
        if self.max_jump_s <= self.max_gap_s:
            raise ValueError('max_jump_s must exceed max_gap_s')


@dataclass
class ResampleReport:
    """What the resampler received, emitted, bridged and dropped (counts since start)."""

    messages: int = 0
    accepted: int = 0
    dropped: dict[str, int] = field(default_factory=dict)  # messages, by reason
    objects_ignored: int = 0  # non-finite s, d or v, or a repeated id in one message
    frames: int = 0  # grid frames emitted
    interpolated: int = 0  # track values interpolated between two samples
    extrapolated: int = 0  # track values extrapolated (before the first or after the last)
    not_reached: int = 0  # track-frames without a sample close enough (track gone or gap)
    resets: int = 0  # real jumps of the stamps (the grid restarted)
    rate_hz: float = float('nan')  # measured input rate
    rate_ok: bool = True  # False while rate_hz lies outside the supported range

    def drop(self, reason: str) -> None:
        """Count one dropped message."""
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def describe(self) -> str:
        """Return a one-line summary."""
        dropped = ', '.join(f'{k}: {v}' for k, v in sorted(self.dropped.items())) or 'none'
        return (f'{self.messages} messages at {self.rate_hz:.1f} Hz -> {self.frames} grid '
                f'frames; {self.interpolated} values interpolated, {self.extrapolated} '
                f'extrapolated, {self.not_reached} not reached; dropped messages: {dropped}; '
                f'{self.resets} resets')


@dataclass
class _Message:
    """One accepted message: stamp and its objects, ids sorted for look-ups."""

    stamp: float
    frame: ObjectFrame
    order: np.ndarray  # argsort of frame.ids
    values: np.ndarray  # (n, 7) s, d, v, vd, a, ad (NaN: unknown) and has_a (1.0 or 0.0)

    @classmethod
    def of(cls, stamp: float, frame: ObjectFrame) -> _Message:
        """Index a frame's objects."""
        return cls(stamp, frame, np.argsort(frame.ids, kind='stable'),
                   np.column_stack([getattr(frame, name) for name in _CONTINUOUS]
                                   + [np.asarray(frame.has_a, dtype=np.float64)]))

    def rows(self, ids: np.ndarray) -> np.ndarray:
        """Return the row of each id in this message, -1 where absent."""
        sorted_ids = self.frame.ids[self.order]
        pos = np.clip(np.searchsorted(sorted_ids, ids), 0, max(len(sorted_ids) - 1, 0))
        if not len(sorted_ids):
            return np.full(len(ids), -1)
        return np.where(sorted_ids[pos] == ids, self.order[pos], -1)


class GridResampler:
    """Per-track, causal resampling of tracker messages onto the model's grid."""

    def __init__(self, config: ResamplerConfig = ResamplerConfig()) -> None:
        """Start with no messages; the first message starts the grid."""
        self.config = config
        self.report = ResampleReport()
        self._buffer: list[_Message] = []
        self._next_k: int | None = None  # the next grid frame to emit
        self._newest: float | None = None
        self._held: tuple[float, ObjectFrame] | None = None
        self._stamps: deque[float] = deque()

    def push(self, stamp_s: float, frame: ObjectFrame) -> list[tuple[int, ObjectFrame]]:
        """
        Take one message; return the grid frames it completes as (frame index, objects).

        :param stamp_s: the message's measurement time (s)
        :param frame: its road-frame objects (sanitised or not: non-finite ones are ignored)
        :return: grid frames in increasing order, the objects' values at ``k * period_s``
        """
        self.report.messages += 1
        if not math.isfinite(stamp_s):
            self.report.drop('non-finite stamp')
            return []
        out: list[tuple[int, ObjectFrame]] = []
        if self._held is not None:
            held_stamp, held_frame = self._held
            self._held = None
            if abs(stamp_s - held_stamp) <= self.config.max_jump_s:
                self.report.resets += 1
                self._restart()
                out += self._accept(held_stamp, held_frame)
            else:
                self.report.drop('stray stamp')
        if self._newest is not None and abs(stamp_s - self._newest) > self.config.max_jump_s:
            self._held = (stamp_s, frame)
            return out
        return out + self._accept(stamp_s, frame)

    def __call__(self, objects: ObjectFrame, time_s: float) -> list[tuple[ObjectFrame, float]]:
        """
        Resample one message as an ``AdapterStage`` resampler plug-in.

        :param objects: the message's (sanitised) objects
        :param time_s: its stamp (s)
        :return: the grid frames it completes as (objects, grid time in s)
        """
        return [(frame, k * self.config.period_s) for k, frame in self.push(time_s, objects)]

    def _restart(self) -> None:
        """Forget all samples and the grid position (the stamps jumped for real)."""
        self._buffer.clear()
        self._next_k = None
        self._newest = None
        self._stamps.clear()

    def _accept(self, stamp: float, frame: ObjectFrame) -> list[tuple[int, ObjectFrame]]:
        """Store a message with a plausible stamp and emit the grid frames it completes."""
        cfg = self.config
        if self._next_k is not None and stamp < (self._next_k - 1) * cfg.period_s - _EPS_S:
            self.report.drop('late')
            return []
        frame = self._clean(frame)
        message = _Message.of(stamp, frame)
        stamps = [m.stamp for m in self._buffer]
        at = int(np.searchsorted(stamps, stamp))
        if at < len(stamps) and stamps[at] == stamp:
            self.report.drop('repeated stamp (replaced)')
            self._buffer[at] = message
        else:
            self._buffer.insert(at, message)
        self.report.accepted += 1
        self._newest = stamp if self._newest is None else max(self._newest, stamp)
        self._measure_rate(stamp)
        if self._next_k is None:
            self._next_k = math.ceil((stamp - cfg.max_extrapolation_s) / cfg.period_s - _EPS_S)
        out = []
        while self._next_k * cfg.period_s <= self._newest + _EPS_S:
            out.append((self._next_k, self._emit(self._next_k * cfg.period_s)))
            self._next_k += 1
        keep_from = (self._next_k - 1) * cfg.period_s - cfg.max_gap_s
        while len(self._buffer) > 2 and self._buffer[1].stamp < keep_from:
            self._buffer.pop(0)
        return out

    def _clean(self, frame: ObjectFrame) -> ObjectFrame:
        """Drop objects with non-finite s, d, v or a repeated id; non-finite vd, a are unknown."""
        finite = np.isfinite(frame.s) & np.isfinite(frame.d) & np.isfinite(frame.v)
        _, first = np.unique(frame.ids, return_index=True)
        unique = np.zeros(len(frame), dtype=bool)
        unique[first] = True
        keep = finite & unique
        if not keep.all():
            self.report.objects_ignored += int(np.count_nonzero(~keep))
            frame = frame.select(keep)
        vd_ok, a_ok = np.isfinite(frame.vd), np.isfinite(frame.a)
        if not (vd_ok.all() and a_ok.all()):  # unknown, as sanitize_objects writes it
            frame = replace(frame, vd=np.where(vd_ok, frame.vd, 0.0), has_vd=frame.has_vd & vd_ok,
                            a=np.where(a_ok, frame.a, 0.0), has_a=frame.has_a & a_ok)
        return frame

    def _measure_rate(self, stamp: float) -> None:
        """Update the measured input rate from the accepted stamps of the last window."""
        cfg = self.config
        self._stamps.append(stamp)
        while self._stamps and self._stamps[0] < self._newest - cfg.rate_window_s:
            self._stamps.popleft()
        span = self._newest - self._stamps[0]
        if span >= 0.5 * cfg.rate_window_s:
            rate = (len(self._stamps) - 1) / span
            self.report.rate_hz = rate
            self.report.rate_ok = (cfg.min_rate_hz * (1.0 - cfg.rate_margin) <= rate
                                   <= cfg.max_rate_hz * (1.0 + cfg.rate_margin))

    def _reach(self, last: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return how far after a track's last sample and before its first one it still exists.

        A grid time takes a track's presence from the message nearest to it in time: a sample
        says nothing about a time nearer to another message that lacks the track. So a track
        missing from the next message after its last sample (it ended, or the tracker lost it)
        is carried forward half-way to that message, and a new one back half-way to the message
        before its first sample; at most ``max_gap_s / 2``. Before the stream's first message
        nothing is known: a track in it is carried back ``max_extrapolation_s``.

        :param last: stamp of each track's latest sample before the grid time (nan: none)
        :param first: stamp of each track's first sample at or after it (nan: none)
        :return: the reach after ``last`` and before ``first`` (s)
        """
        cfg = self.config
        cap = 0.5 * cfg.max_gap_s
        stamps = np.array([m.stamp for m in self._buffer])
        after = np.zeros(last.size)
        known = np.isfinite(last)
        nxt = np.searchsorted(stamps, last[known], side='right')
        has = nxt < stamps.size
        gap = np.where(has, stamps[np.minimum(nxt, stamps.size - 1)] - last[known], 0.0)
        after[known] = np.minimum(0.5 * gap, cap)
        before = np.zeros(first.size)
        known = np.isfinite(first)
        prev = np.searchsorted(stamps, first[known], side='left') - 1
        gap = first[known] - stamps[np.maximum(prev, 0)]
        before[known] = np.where(prev >= 0, np.minimum(0.5 * gap, cap), cfg.max_extrapolation_s)
        return after, before

    def _emit(self, tau: float) -> ObjectFrame:
        """Return every reachable track's values at grid time tau."""
        cfg = self.config
        self.report.frames += 1
        near = [m for m in self._buffer if abs(m.stamp - tau) <= cfg.max_gap_s + _EPS_S]
        if not near:
            return _empty()
        ids = np.unique(np.concatenate([m.frame.ids for m in near]))
        n = ids.size
        # (message index, row) of the latest sample before tau, the one before it, the first
        # at or after tau
        picks = {key: (np.full(n, -1), np.full(n, -1)) for key in ('b0', 'b1', 'a0')}
        for i in range(len(near) - 1, -1, -1):
            m = near[i]
            rows = m.rows(ids)
            has = rows >= 0
            if m.stamp < tau:
                for key in ('b0', 'b1'):
                    free = has & (picks[key][0] < 0)
                    if key == 'b1':
                        free &= picks['b0'][0] != i
                    picks[key][0][free], picks[key][1][free] = i, rows[free]
                    has = has & ~free
            else:  # iterating backwards: later assignments are earlier samples
                picks['a0'][0][has], picks['a0'][1][has] = i, rows[has]
        stamps = np.array([m.stamp for m in near])

        def gather(key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            msg, row = picks[key]
            ok = msg >= 0
            values = np.full((n, len(_CONTINUOUS) + 1), np.nan)
            t = np.full(n, np.nan)
            for i in np.unique(msg[ok]):
                sel = msg == i
                values[sel] = near[i].values[row[sel]]
                t[sel] = stamps[i]
            return ok, t, values

        ok0, t0, v0 = gather('b0')
        ok1, t1, v1 = gather('b1')
        oka, ta, va = gather('a0')
        accelerations = ok0 & oka & (v0[:, _HAS_A] > 0.0) & (va[:, _HAS_A] > 0.0)
        v0, v1, va = v0[:, :_HAS_A], v1[:, :_HAS_A], va[:, :_HAS_A]
        interp = ok0 & oka & (ta - t0 <= cfg.max_gap_s + _EPS_S)
        reach_after, reach_before = self._reach(t0, ta)
        forward = ~interp & ok0 & (tau - t0 <= reach_after + _EPS_S)
        backward = ~interp & ~forward & oka & (ta - tau <= reach_before + _EPS_S)
        values = np.full((n, len(_CONTINUOUS)), np.nan)
        w = ((tau - t0) / np.where(interp, ta - t0, 1.0))[:, None]
        values[interp] = (v0 + w * (va - v0))[interp]
        # the speed on the cubic Hermite with the tracker's accelerations as its slopes
        hermite = interp & accelerations
        values[hermite, _V] = _hermite(v0[:, _V], va[:, _V], v0[:, _A], va[:, _A], t0, ta,
                                       tau)[hermite]
        lateral = interp & np.isfinite(v0[:, _AD]) & np.isfinite(va[:, _AD])
        values[lateral, _VD] = _hermite(v0[:, _VD], va[:, _VD], v0[:, _AD], va[:, _AD], t0, ta,
                                        tau)[lateral]
        two = forward & ok1 & (t0 - t1 <= cfg.max_gap_s + _EPS_S) & (t0 > t1)
        slope = (v0 - v1) / np.where(two, t0 - t1, 1.0)[:, None]
        values[two] = (v0 + slope * (tau - t0)[:, None])[two]
        one = forward & ~two
        values[one] = _shift(v0[one], (tau - t0)[one])
        values[backward] = _shift(va[backward], (tau - ta)[backward])
        # a sample stamped at the grid time is the grid value: passed through bit for bit (the
        # interpolation v0 + 1.0 * (va - v0) is not), lane included, so on-grid input is unchanged
        exact = oka & (np.abs(ta - tau) <= _EPS_S)
        values[exact] = va[exact]
        emitted = interp | forward | backward
        self.report.interpolated += int(np.count_nonzero(interp))
        self.report.extrapolated += int(np.count_nonzero(forward | backward))
        self.report.not_reached += int(np.count_nonzero(~emitted))
        # discrete columns: from the latest sample used (the one after, when there is one)
        source = np.where(oka & (interp | backward), 'a0', 'b0')
        # the lanes side by side belong to a place: those of the sample nearer in time
        count_source = np.where(interp & ~exact & (tau - t0 < ta - tau), 'b0', source)
        lane = np.zeros(n, np.int64)
        lane_count = np.zeros(n, np.int64)
        columns = {name: np.zeros(n, kind) for name, kind in (
            ('is_host', bool), ('has_vd', bool), ('has_a', bool), ('length', np.float64),
            ('width', np.float64))}
        lane_before = np.zeros(n, np.int64)
        for key in ('a0', 'b0'):
            msg, row = picks[key]
            for i in np.unique(msg[msg >= 0]):
                sel = msg == i
                frame = near[i].frame
                if key == 'b0':
                    lane_before[sel] = frame.lane[row[sel]]
                pick = sel & (source == key)
                lane[pick] = frame.lane[row[pick]]
                for name, column in columns.items():
                    column[pick] = getattr(frame, name)[row[pick]]
                pick = sel & (count_source == key)
                lane_count[pick] = frame.lane_count[row[pick]]
        changed = interp & ~exact & (lane != lane_before)
        derived = np.floor(np.nan_to_num(values[:, 1]) / cfg.lane_width_m).astype(np.int64) + 1
        low, high = np.minimum(lane, lane_before), np.maximum(lane, lane_before)
        lane = np.where(changed, np.clip(np.where(changed, derived, 0), low, high), lane)
        out = ObjectFrame(ids=ids, lane=lane, lane_count=lane_count, **columns,
                          **{name: values[:, j] for j, name in enumerate(_CONTINUOUS)})
        return out.select(emitted)


def _hermite(f0: np.ndarray, f1: np.ndarray, slope0: np.ndarray, slope1: np.ndarray,
             t0: np.ndarray, t1: np.ndarray, tau: float) -> np.ndarray:
    """Return f(tau) on the cubic through (t0, f0) and (t1, f1) with the given end slopes."""
    h = np.where(t1 > t0, t1 - t0, 1.0)
    u = (tau - t0) / h
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * f0 + (u3 - 2 * u2 + u) * h * slope0
            + (-2 * u3 + 3 * u2) * f1 + (u3 - u2) * h * slope1)


def _shift(values: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Move single samples by dt with their own rates: s by v, d by vd; rates held."""
    out = values.copy()
    out[:, 0] += values[:, 2] * dt
    out[:, 1] += values[:, 3] * dt
    return out


def _empty() -> ObjectFrame:
    """Return a frame without objects."""
    none = np.zeros(0)
    return ObjectFrame(ids=none, is_host=none, s=none, d=none, v=none, vd=none, has_vd=none,
                       a=none, has_a=none, length=none, width=none, lane=none)
