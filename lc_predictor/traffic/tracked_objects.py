"""
Tracked objects of one time step, validated and turned into a one-frame Trajectories table.

This is the tracker adapter's core (no ROS): a perception stack reports objects in a road-aligned
frame (s along the road, d from the left road edge, SI units). Objects with non-finite or
impossible states, duplicate ids or a lane that cannot be resolved are dropped here and counted,
so that the node can log one throttled warning that says what was dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar

from lc_predictor.traffic.causal_kinematics import CausalKinematics
from lc_predictor.traffic.columns import ColumnTable
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M, Trajectories
import numpy as np

MAX_SPEED_MPS = 90.0  # 324 km/h: anything faster is a tracker fault, not a car
MAX_ACCELERATION_MPS2 = 15.0  # beyond any road vehicle's braking or traction limit
MAX_ABS_POSITION_M = 1.0e7  # larger |s| or |d| are corrupt values
MAX_LANE_COUNT = 20  # most lanes side by side of a road (LaneGeometry's limit)


@dataclass(frozen=True)
class LaneGeometry:
    """
    Uniform lanes across the road: lane k (1 = leftmost) spans d in [(k-1) w, k w).

    ``ramp_lanes`` extra lanes to the right of the mainline (I-80's on-ramp is lane 7 beside six
    mainline lanes) are valid lanes but not counted in ``lane_count``.
    """

    lane_count: int = 6
    lane_width_m: float = LANE_WIDTH_M
    ramp_lanes: int = 1

    def __post_init__(self) -> None:
        """Refuse geometry that cannot describe a road."""
        if not 1 <= self.lane_count <= MAX_LANE_COUNT:
            raise ValueError(f'lane_count must be in [1, {MAX_LANE_COUNT}], '
                             f'got {self.lane_count}')
        if not 1.5 <= self.lane_width_m <= 6.0:
            raise ValueError(f'lane_width_m must be in [1.5, 6.0] m, got {self.lane_width_m}')
        if not 0 <= self.ramp_lanes <= 2:
            raise ValueError(f'ramp_lanes must be in [0, 2], got {self.ramp_lanes}')

    @property
    def max_lane(self) -> int:
        """Return the highest valid lane index (mainline plus ramp lanes)."""
        return self.lane_count + self.ramp_lanes

    def lane_of(self, d: np.ndarray) -> np.ndarray:
        """Return the lane index of lateral positions d (0 where d lies off the road)."""
        lane = np.floor(np.asarray(d, dtype=np.float64) / self.lane_width_m).astype(np.int64) + 1
        return np.where((lane >= 1) & (lane <= self.max_lane), lane, 0)


@dataclass
class ObjectFrame(ColumnTable):
    """
    The objects of one tracker message as aligned arrays (one entry per object).

    ``lane_count`` is the number of lanes side by side at each object's position where the
    input knows it (a map-frame object projected on its lane map: lanes begin and end), 0 where
    it does not (the road-frame message has no such field): there the adapter's fixed
    ``LaneGeometry.lane_count`` applies. Left out, it is 0 for every object.

    ``ad`` is the rate of ``vd`` (m/s^2) where the input knows it (a map-frame object whose
    tracker reports an acceleration vector), NaN where it does not; left out, NaN for every
    object. Only the resampler uses it, to interpolate ``vd`` between off-grid samples.

    A missing ``vd`` or ``a`` is ``has_vd`` / ``has_a`` false, as the message flags it
    (:func:`sanitize_objects` sets the value there to 0; :func:`fill_causal_rates` then puts
    a causal estimate there and leaves the flag, which says what the tracker measured); ``ad``
    has no flag, NaN is its only "unknown" (a map-frame object without an acceleration vector
    has neither ``a`` nor ``ad``).
    """

    ids: np.ndarray
    is_host: np.ndarray
    s: np.ndarray
    d: np.ndarray
    v: np.ndarray
    vd: np.ndarray
    has_vd: np.ndarray
    a: np.ndarray
    has_a: np.ndarray
    length: np.ndarray
    width: np.ndarray
    lane: np.ndarray
    lane_count: np.ndarray | None = None
    ad: np.ndarray | None = None
    KINDS: ClassVar[dict[str, type]] = {'ids': np.int64, 'lane': np.int64, 'is_host': bool,
                                        'has_vd': bool, 'has_a': bool, 'lane_count': np.int64}

    def __post_init__(self) -> None:
        """Give every object an unknown lane count (0) and rate of vd (NaN) unless given."""
        n = np.asarray(self.ids).reshape(-1).shape[0]
        if self.lane_count is None:
            self.lane_count = np.zeros(n, np.int64)
        if self.ad is None:
            self.ad = np.full(n, np.nan)
        super().__post_init__()


@dataclass
class SanitizeReport:
    """What sanitize_objects dropped or repaired, by reason."""

    received: int = 0
    kept: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    lane_derived: int = 0

    def add(self, reason: str, count: int) -> None:
        """Count objects dropped for one reason."""
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(count)

    @property
    def total_dropped(self) -> int:
        """Return the number of dropped objects."""
        return sum(self.dropped.values())

    def describe(self) -> str:
        """Return a one-line summary, e.g. 'dropped 2 of 40 objects (non-finite state: 2)'."""
        reasons = ', '.join(f'{k}: {v}' for k, v in sorted(self.dropped.items()))
        return f'dropped {self.total_dropped} of {self.received} objects ({reasons})'


def sanitize_objects(frame: ObjectFrame,
                     geometry: LaneGeometry) -> tuple[ObjectFrame, SanitizeReport]:
    """
    Drop objects that cannot be used and resolve unknown or invalid lanes from d.

    Dropped: non-finite s, d or speed; |s| or |d| beyond MAX_ABS_POSITION_M; speeds outside
    [-1, MAX_SPEED_MPS] m/s (small negative speeds are tracker noise and clipped to 0); a
    repeated id (every copy but the first); objects whose lane is neither given in range (up
    to ``geometry.max_lane``, or to the object's own ``lane_count`` where known) nor derivable
    from d. Non-finite or implausible optional values (lateral speed, acceleration, size, a
    lane count outside [1, MAX_LANE_COUNT]) are marked unknown rather than dropping the object.

    :param frame: the objects of one message.
    :param geometry: lane layout used to check and derive lane indices.
    :return: the usable objects and a report of what was dropped.
    """
    report = SanitizeReport(received=len(frame))
    keep = np.ones(len(frame), dtype=bool)

    finite = np.isfinite(frame.s) & np.isfinite(frame.d) & np.isfinite(frame.v)
    report.add('non-finite state', np.count_nonzero(keep & ~finite))
    keep &= finite
    with np.errstate(invalid='ignore'):
        in_range = ((np.abs(frame.s) <= MAX_ABS_POSITION_M)
                    & (np.abs(frame.d) <= MAX_ABS_POSITION_M))
        report.add('position out of range', np.count_nonzero(keep & ~in_range))
        keep &= in_range
        speed_ok = (frame.v >= -1.0) & (frame.v <= MAX_SPEED_MPS)
    report.add('speed out of range', np.count_nonzero(keep & ~speed_ok))
    keep &= speed_ok

    _, first = np.unique(frame.ids, return_index=True)
    unique = np.zeros(len(frame), dtype=bool)
    unique[first] = True
    report.add('duplicate id', np.count_nonzero(keep & ~unique))
    keep &= unique

    out = frame.select(keep)
    # a lane count outside LaneGeometry's range is not a road's: unknown, the fixed count applies
    out.lane_count = np.where((out.lane_count >= 1) & (out.lane_count <= MAX_LANE_COUNT),
                              out.lane_count, 0)
    given_ok = (out.lane >= 1) & ((out.lane <= geometry.max_lane) | (out.lane <= out.lane_count))
    derived = geometry.lane_of(out.d)
    report.lane_derived = int(np.count_nonzero(~given_ok))
    lane = np.where(given_ok, out.lane, derived)
    resolvable = lane > 0
    report.add('lane unknown and d off the road', np.count_nonzero(~resolvable))
    out.lane = lane
    out = out.select(resolvable)

    out.v = np.maximum(out.v, 0.0)
    with np.errstate(invalid='ignore'):
        vd_ok = out.has_vd & np.isfinite(out.vd) & (np.abs(out.vd) <= 10.0)
        a_ok = out.has_a & np.isfinite(out.a) & (np.abs(out.a) <= MAX_ACCELERATION_MPS2)
        length_ok = np.isfinite(out.length) & (out.length > 0.5) & (out.length < 30.0)
        width_ok = np.isfinite(out.width) & (out.width > 0.3) & (out.width < 5.0)
        ad_ok = vd_ok & np.isfinite(out.ad) & (np.abs(out.ad) <= MAX_ACCELERATION_MPS2)
    out.has_vd, out.vd = vd_ok, np.where(vd_ok, out.vd, 0.0)
    out.ad = np.where(ad_ok, out.ad, np.nan)  # NaN: unknown (the resampler then takes vd linear)
    out.has_a, out.a = a_ok, np.where(a_ok, out.a, 0.0)
    out.length = np.where(length_ok, out.length, 4.5)  # a typical car when the size is unknown
    out.width = np.where(width_ok, out.width, 1.8)
    report.kept = len(out)
    return out, report


def fill_causal_rates(frame: ObjectFrame, time_s: float,
                      kinematics: CausalKinematics) -> ObjectFrame:
    """
    Give objects without lateral speed (acceleration) the causal estimate of their track.

    Every object updates its track's filters (so a track keeps its state while the tracker's
    own value comes and goes); only the values the tracker did not give (``has_vd`` /
    ``has_a`` false) are replaced. Takes sanitised objects (finite, distinct ids).

    :param frame: the sanitised objects of one message.
    :param time_s: the message stamp (s).
    :param kinematics: the adapter's per-track state, updated in place.
    :return: the objects with ``vd`` and ``a`` filled in.
    """
    vd, a = kinematics.update(frame.ids, time_s, frame.d, frame.v)
    return replace(frame, vd=np.where(frame.has_vd, frame.vd, vd),
                   a=np.where(frame.has_a, frame.a, a))


def to_trajectories(frame: ObjectFrame, time_s: float) -> Trajectories:
    """Return the (sanitised) objects as a one-frame Trajectories table at time time_s."""
    n = len(frame)
    frame_index = int(round(time_s / FRAME_PERIOD_S))
    return Trajectories(
        vehicle_id=frame.ids, frame=np.full(n, frame_index), time_s=np.full(n, time_s),
        s=frame.s, d=frame.d, v=frame.v, a=frame.a, length=frame.length, width=frame.width,
        lane=frame.lane, vd=frame.vd)
