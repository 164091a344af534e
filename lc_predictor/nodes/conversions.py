"""
Convert lc_predictor_msgs messages to and from the core's numpy tables.

The only place that knows both the message layout and the core's arrays. Every value written
into a message is finite: the core guarantees it, and ``_finite`` makes sure of it at the edge.
Ids that do not fit the message's uint32 are not clipped (that would alias another vehicle):
their entries are left out and counted (:func:`reject_out_of_range`).

Speed: primitive sequence fields are filled from numpy in one copy (``array.array`` built from
the array's bytes, which rclpy stores and serialises as is); nested messages are built from
per-column Python lists, never one numpy scalar at a time (``tools/bench_conversions.py``).
"""

from __future__ import annotations

import array
from collections.abc import Callable, MutableMapping, Sequence
import logging
import math
from operator import attrgetter
import struct
import time
from typing import Any

from builtin_interfaces.msg import Duration
from lc_predictor.maneuvers import LANE_NONE
from lc_predictor.road.map_objects import MapObjects
from lc_predictor.traffic.neighbourhood import Neighbourhoods, NUM_SLOTS
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
from lc_predictor_msgs.msg import (DrivingCharacteristics, DrivingCharacteristicsArray,
                                   LaneChangePrediction, LaneChangePredictionArray,
                                   MapObjectArray, NeighbourhoodArray, TrackedObjectArray)
import numpy as np
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

_UINT32_MAX = 2**32 - 1
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_LOG = logging.getLogger(__name__)
_FALLBACK_THROTTLE_S = 5.0
_LAST_FALLBACK_LOG: dict[str, float] = {}
if NeighbourhoodArray.SLOT_COUNT != NUM_SLOTS:
    raise ImportError('NeighbourhoodArray.msg SLOT_COUNT and traffic.neighbourhood.SLOTS differ')


def _finite(values: np.ndarray) -> list[float]:
    """Return values as Python floats with any non-finite entry replaced by 0."""
    array_ = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(array_), array_, 0.0).tolist()


def _array(code: str, values: np.ndarray, dtype: type) -> array.array:
    """Return values as an ``array.array`` of a message's primitive sequence (one copy)."""
    return array.array(code, np.ascontiguousarray(values, dtype=dtype).tobytes())


def id_out_of_range(ids: np.ndarray) -> np.ndarray:
    """Return a mask of the ids a uint32 message field cannot hold."""
    ids = np.asarray(ids)
    if ids.dtype.kind == 'f':
        return ~np.isfinite(ids) | (ids < 0) | (ids > _UINT32_MAX) | (ids != np.round(ids))
    return (ids < 0) | (ids > _UINT32_MAX)


def throttle_due(last: MutableMapping[Any, float], key: Any, period_s: float) -> bool:
    """
    Return whether ``key``'s throttled message is due (and note it as sent now).

    :param last: monotonic time each key's message was last sent, updated in place.
    :param period_s: at most one message per key in this period.
    """
    now = time.monotonic()
    if now - last.get(key, -math.inf) < period_s:
        return False
    last[key] = now
    return True


def reject_out_of_range(count: int, what: str,
                        on_rejected: Callable[[int], None] | None) -> None:
    """
    Report entries left out of a message because their id does not fit uint32.

    :param count: number of entries left out.
    :param what: what an entry is (for the fallback log line).
    :param on_rejected: the caller's handler (a node logs a throttled warning and counts); when
        None the count goes to Python logging, throttled, so it is never silent.
    """
    if on_rejected is not None:
        on_rejected(count)
        return
    if throttle_due(_LAST_FALLBACK_LOG, what, _FALLBACK_THROTTLE_S):
        _LOG.warning('%d %s(s) with an id outside 0..%d left out (logged at most every %.0f s)',
                     count, what, _UINT32_MAX, _FALLBACK_THROTTLE_S)


def stamp_seconds(header: Header) -> float:
    """Return a header stamp in seconds."""
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def frame_index(header: Header) -> int:
    """Return the 0.1 s frame index of a header stamp."""
    return int(round(stamp_seconds(header) / FRAME_PERIOD_S))


_OBJECT_FIELDS = ('ids', 'is_host', 's', 'd', 'v', 'vd', 'has_vd', 'a', 'has_a', 'length', 'width',
                  'lane')
_OBJECT_ATTRS = attrgetter('id', 'is_host', 's', 'd', 'longitudinal_velocity',
                           'lateral_velocity', 'has_lateral_velocity',
                           'longitudinal_acceleration', 'has_acceleration', 'length', 'width',
                           'lane_index')


def objects_from_msg(msg: TrackedObjectArray) -> ObjectFrame:
    """Return a tracker message's objects as arrays (not yet validated)."""
    columns = list(zip(*map(_OBJECT_ATTRS, msg.objects))) or [()] * len(_OBJECT_FIELDS)
    return ObjectFrame(**dict(zip(_OBJECT_FIELDS, columns)))


# TrackedObject in little-endian CDR (XCDR1, what ROS 2's DDS middlewares send), by where an
# element starts: 8-aligned (only ever the first), else 4 past it; fields in _OBJECT_FIELDS order
_CDR_OBJECT_FORMATS = ['<u4', 'u1', '<f8', '<f8', '<f8', '<f8', 'u1', '<f8', 'u1', '<f4', '<f4',
                       'u1']
_CDR_OBJECT_LAYOUTS = {
    0: (np.dtype({'names': list(_OBJECT_FIELDS), 'formats': _CDR_OBJECT_FORMATS,
                  'offsets': [0, 4, 8, 16, 24, 40, 32, 56, 48, 64, 68, 72], 'itemsize': 76}),
        73),
    4: (np.dtype({'names': list(_OBJECT_FIELDS), 'formats': _CDR_OBJECT_FORMATS,
                  'offsets': [0, 4, 12, 20, 28, 44, 36, 60, 52, 68, 72, 76], 'itemsize': 80}),
        77),
}
_CDR_LITTLE_ENDIAN = b'\x00\x01'


def objects_from_serialized(data: bytes) -> tuple[Header, ObjectFrame]:
    """
    Return the header and objects of a serialized TrackedObjectArray (a raw subscription's).

    Read straight into arrays (about 12 times faster than rclpy's deserialisation into 100
    TrackedObject instances and :func:`objects_from_msg`, ``tools/bench_conversions.py``);
    anything but the plain little-endian layout goes through rclpy, so the result is the same.

    :raises ValueError: when the data is not a TrackedObjectArray.
    """
    parsed = _parse_objects(memoryview(data))
    if parsed is not None:
        return parsed
    try:
        msg = deserialize_message(bytes(data), TrackedObjectArray)
    except RuntimeError as err:  # rclpy's RMWError
        raise ValueError(f'not a serialized TrackedObjectArray: {err}') from err
    return msg.header, objects_from_msg(msg)


def header_and_objects(msg: TrackedObjectArray | bytes) -> tuple[Header, ObjectFrame]:
    """Return the header and objects of a tracker message or of its serialized form."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return objects_from_serialized(msg)
    return msg.header, objects_from_msg(msg)


def _parse_objects(data: memoryview) -> tuple[Header, ObjectFrame] | None:
    """
    Return header and objects of little-endian CDR; None for anything else or too short.

    Bytes after the last object are ignored, as rclpy's deserialisation ignores them.
    """
    if len(data) < 20 or data[:2] != _CDR_LITTLE_ENDIAN:
        return None
    payload = data[4:]  # CDR alignment counts from the end of the encapsulation header
    sec, nanosec, name_size = struct.unpack_from('<iII', payload, 0)
    start = 12 + name_size
    at = (start + 3) & ~3
    if name_size < 1 or at + 4 > len(payload) or payload[start - 1] != 0:
        return None
    try:
        frame_id = bytes(payload[12:start - 1]).split(b'\0', 1)[0].decode('utf-8')  # as rclpy
    except UnicodeDecodeError:
        return None
    count = struct.unpack_from('<I', payload, at)[0]
    at += 4
    parts = []
    while count > 0:
        layout, size = _CDR_OBJECT_LAYOUTS[at % 8]
        n = 1 if at % 8 == 0 else count
        end = at + (n - 1) * layout.itemsize + size
        if end > len(payload):
            return None
        padded = bytes(payload[at:end]) + bytes(layout.itemsize - size)
        parts.append(np.frombuffer(padded, dtype=layout, count=n))
        at, count = at + n * layout.itemsize, count - n
    columns = {name: np.concatenate([part[name] for part in parts]) if parts else np.zeros(0)
               for name in _OBJECT_FIELDS}
    for name in ('is_host', 'has_vd', 'has_a'):
        columns[name] = columns[name] != 0
    header = Header(frame_id=frame_id)
    header.stamp.sec, header.stamp.nanosec = sec, nanosec
    return header, ObjectFrame(**columns)


_MAP_OBJECT_FIELDS = ('ids', 'is_host', 'x', 'y', 'yaw', 'vx', 'vy', 'has_acceleration', 'ax',
                      'ay', 'length', 'width')
_MAP_OBJECT_ATTRS = attrgetter('id', 'is_host', 'x', 'y', 'yaw', 'vx', 'vy', 'has_acceleration',
                               'ax', 'ay', 'length', 'width')


def map_objects_from_msg(msg: MapObjectArray) -> MapObjects:
    """Return a map-frame tracker message's objects as columns (not yet projected)."""
    columns = list(zip(*map(_MAP_OBJECT_ATTRS, msg.objects))) or [()] * len(_MAP_OBJECT_FIELDS)
    return MapObjects(**dict(zip(_MAP_OBJECT_FIELDS, columns)))


def neighbourhoods_to_msg(nbh: Neighbourhoods, header: Header, *,
                          on_rejected: Callable[[int], None] | None = None
                          ) -> NeighbourhoodArray:
    """
    Return all rows of a Neighbourhoods table as one column-array message.

    Absent slots and non-finite values are written as zeros; a row whose target or present
    neighbour has an id outside uint32 is left out (see :func:`reject_out_of_range`).
    """
    present = np.asarray(nbh.present, dtype=bool).reshape(-1, NUM_SLOTS)
    ids = np.asarray(nbh.ids, dtype=np.int64).reshape(-1, NUM_SLOTS)
    keep = ~np.any(present & ((ids < 0) | (ids > _UINT32_MAX)), axis=1)
    if not keep.all():
        reject_out_of_range(int(np.count_nonzero(~keep)), 'neighbourhood', on_rejected)
        nbh, present, ids = nbh.select(keep), present[keep], ids[keep]

    def column(values: np.ndarray, code: str, dtype: type) -> array.array:
        values = np.asarray(values, dtype=np.float64)
        values = np.where(present & np.isfinite(values), values, 0.0)
        return _array(code, values, dtype)

    return NeighbourhoodArray(
        header=header, present=present.ravel().tolist(),
        id=_array('I', np.where(present, ids, 0), np.uint32),
        position=column(nbh.s, 'd', np.float64), velocity=column(nbh.v, 'd', np.float64),
        acceleration=column(nbh.a, 'd', np.float64),
        lane=_array('B', np.where(present, np.clip(nbh.lane, 0, 255), 0), np.uint8),
        length=column(np.clip(nbh.length, -_FLOAT32_MAX, _FLOAT32_MAX), 'f', np.float32),
        lateral_offset=column(nbh.lateral_offset, 'd', np.float64),
        lateral_velocity=column(nbh.vd, 'd', np.float64),
        left_lane_exists=np.asarray(nbh.left_lane_exists, dtype=bool).tolist(),
        right_lane_exists=np.asarray(nbh.right_lane_exists, dtype=bool).tolist())


def neighbourhoods_from_msg(msg: NeighbourhoodArray) -> Neighbourhoods:
    """
    Return a NeighbourhoodArray message as a Neighbourhoods table (one frame).

    :raises ValueError: when the column lengths do not fit one another (7 slots per target).
    """
    n = len(msg.left_lane_exists)

    def column(name: str, dtype: type, size: int) -> np.ndarray:
        values = np.asarray(getattr(msg, name), dtype=dtype)
        if values.shape != (size,):
            raise ValueError(f'NeighbourhoodArray.{name} has {values.size} entries, expected '
                             f'{size} ({n} targets in left_lane_exists)')
        return values

    def slots(name: str, dtype: type) -> np.ndarray:
        return column(name, dtype, n * NUM_SLOTS).reshape(n, NUM_SLOTS)

    present = slots('present', bool)
    return Neighbourhoods(
        frame=np.full(n, frame_index(msg.header), dtype=np.int64),
        time_s=np.full(n, stamp_seconds(msg.header)),
        ids=np.where(present, slots('id', np.int64), -1), present=present,
        s=slots('position', np.float64), v=slots('velocity', np.float64),
        a=slots('acceleration', np.float64), lane=slots('lane', np.int64),
        length=slots('length', np.float64), lateral_offset=slots('lateral_offset', np.float64),
        vd=slots('lateral_velocity', np.float64),
        left_lane_exists=column('left_lane_exists', bool, n),
        right_lane_exists=column('right_lane_exists', bool, n))


CHARACTERISTIC_FIELDS = (
    'time_headway', 'max_acceleration', 'acceleration_exponent', 'fitting_error',
    'window_length', 'idm_valid', 'incentive_left', 'incentive_right', 'left_lane_exists',
    'right_lane_exists', 'safe_left', 'safe_right', 'cluster_index', 'cluster_count',
    'time_headway_std', 'max_acceleration_std', 'validity')
_INT_FIELDS = {'window_length': (0, 65535), 'cluster_index': (-1, 2**31 - 1),
               'cluster_count': (0, 65535), 'validity': (0, 255)}
# the message's own field types decide how a column is written: a Python value of the wrong type
# makes rclpy's C conversion abort the process, so this must follow the .msg file by itself
_FIELD_TYPES = DrivingCharacteristics.get_fields_and_field_types()
_TYPE_RANGES = {'uint8': (0, 255), 'uint16': (0, 65535), 'uint32': (0, _UINT32_MAX),
                'int8': (-128, 127), 'int16': (-32768, 32767), 'int32': (-2**31, 2**31 - 1)}
_BOOL_FIELDS = {name for name, kind in _FIELD_TYPES.items() if kind == 'boolean'}


def characteristics_to_msg(vehicle_ids: np.ndarray, values: dict[str, np.ndarray],
                           header: Header, *,
                           on_rejected: Callable[[int], None] | None = None
                           ) -> DrivingCharacteristicsArray:
    """
    Return per-vehicle characteristic arrays (keys: CHARACTERISTIC_FIELDS) as a message.

    Vehicles whose id does not fit uint32 are left out (see :func:`reject_out_of_range`).
    """
    ids = np.asarray(vehicle_ids).reshape(-1)
    keep = ~id_out_of_range(ids)
    if not keep.all():
        reject_out_of_range(int(np.count_nonzero(~keep)), 'characteristic', on_rejected)
    columns = [ids[keep].astype(np.int64).tolist()]
    for name in CHARACTERISTIC_FIELDS:
        column = np.asarray(values[name]).reshape(-1)[keep]
        kind = _FIELD_TYPES[name]
        if kind == 'boolean':
            columns.append(column.astype(bool).tolist())
        elif kind in _TYPE_RANGES:
            low, high = _INT_FIELDS.get(name, _TYPE_RANGES[kind])
            integers = np.where(np.isfinite(column), column, 0) if column.dtype.kind == 'f' \
                else column
            columns.append(np.clip(integers, low, high).astype(np.int64).tolist())
        else:
            columns.append(_finite(column))
    names = ('vehicle_id',) + CHARACTERISTIC_FIELDS
    return DrivingCharacteristicsArray(header=header, characteristics=[
        DrivingCharacteristics(**dict(zip(names, row))) for row in zip(*columns)])


def characteristics_from_msg(msg: DrivingCharacteristicsArray
                             ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Return (vehicle ids, arrays keyed by CHARACTERISTIC_FIELDS) of a characteristics message."""
    rows = map(attrgetter('vehicle_id', *CHARACTERISTIC_FIELDS), msg.characteristics)
    columns = list(zip(*rows)) or [()] * (1 + len(CHARACTERISTIC_FIELDS))
    return np.array(columns[0], dtype=np.int64), {
        name: np.array(column) for name, column in zip(CHARACTERISTIC_FIELDS, columns[1:])}


_PREDICTION_FIELDS = ('vehicle_id', 'probability_lane_change_left',
                      'probability_lane_change_right', 'probability_lane_keep', 'maneuver',
                      'history_length', 'characteristics_valid', 'current_lane', 'target_lane',
                      'has_time_to_lane_change', 'time_to_lane_change', 'time_to_lane_change_std')


def _duration(seconds: float) -> Duration:
    """Return a non-negative finite number of seconds as a Duration (anything else: 0)."""
    ns = int(round(seconds * 1e9)) if math.isfinite(seconds) and seconds > 0.0 else 0
    return Duration(sec=min(ns // 1_000_000_000, 2**31 - 1), nanosec=ns % 1_000_000_000)


def _column(values: np.ndarray | None, n: int, keep: np.ndarray, fill: float = 0) -> np.ndarray:
    """Return an optional per-vehicle column for the kept rows (``fill`` when absent)."""
    if values is None:
        return np.full(int(np.count_nonzero(keep)), fill)
    values = np.asarray(values).reshape(-1)
    if values.shape[0] != n:
        raise ValueError(f'{n} vehicle ids but {values.shape[0]} entries in a column')
    return values[keep]


def predictions_to_msg(vehicle_ids: Sequence[int], probabilities: np.ndarray,
                       history_length: np.ndarray, characteristics_valid: np.ndarray,
                       header: Header, *, horizon_s: float = 0.0,
                       current_lane: np.ndarray | None = None,
                       target_lane: np.ndarray | None = None,
                       ttlc_s: np.ndarray | None = None, ttlc_spread_s: np.ndarray | None = None,
                       maneuver: np.ndarray | None = None,
                       on_rejected: Callable[[int], None] | None = None,
                       reuse: list[LaneChangePrediction] | None = None
                       ) -> LaneChangePredictionArray:
    """
    Return (N, 3) probabilities [LCL, LCR, LK] as a predictions message.

    A row that is not a distribution (non-finite, negative or all zero) becomes uniform, with
    target lane LANE_NONE; the others are normalised to sum 1. Vehicles whose id does not fit
    uint32 are left out (see :func:`reject_out_of_range`). The optional columns
    (:class:`~lc_predictor.stages.PredictorOutput`'s) default to 0 (lanes unknown) and to no
    time to lane change; a time is only flagged ``has_time_to_lane_change`` where it and its
    spread are finite. All predictions share one ``horizon`` Duration object.

    :param horizon_s: the model's label horizon (s).
    :param current_lane: (N,) lane index of each vehicle (1 = leftmost).
    :param target_lane: (N,) lane of each vehicle's likeliest manoeuvre (LANE_NONE: none).
    :param ttlc_s: (N,) expected time to the lane change (s), or None without a TTLC head.
    :param ttlc_spread_s: (N,) its standard deviation (s).
    :param maneuver: (N,) the decided manoeuvre (the alarm decision); None: the argmax. A row
        that is not a distribution keeps the argmax of its uniform replacement.
    :param reuse: entries to overwrite instead of building new ones (grown as needed; three
        times faster). For a publisher only: the message it got from the previous call changes.
    """
    ids = np.asarray(vehicle_ids).reshape(-1)
    p = np.asarray(probabilities, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] != ids.shape[0]:
        raise ValueError(f'{ids.shape[0]} vehicle ids but {p.shape[0]} probability rows')
    n = ids.shape[0]
    keep = ~id_out_of_range(ids)
    if not keep.all():
        reject_out_of_range(int(np.count_nonzero(~keep)), 'prediction', on_rejected)
    p = p[keep]
    ok = np.all(np.isfinite(p), axis=1) & np.all(p >= 0.0, axis=1)
    p = np.where(ok[:, None], p, 0.0)
    total = p.sum(axis=1, keepdims=True)
    ok &= total[:, 0] > 0
    uniform = np.full_like(p, 1.0 / 3.0)
    p = np.where(total > 0, p / np.where(total > 0, total, 1.0), uniform)
    rows = p.astype(np.float32).T.tolist()
    hist = np.clip(np.asarray(history_length, dtype=np.int64).reshape(-1)[keep], 0, 65535)
    valid = np.asarray(characteristics_valid, dtype=bool).reshape(-1)[keep]
    lanes = [np.clip(np.nan_to_num(_column(lane, n, keep).astype(np.float64)), 0, 255)
             .astype(np.int64) for lane in (current_lane, target_lane)]
    lanes[1] = np.where(ok, lanes[1], LANE_NONE)
    ttlc, spread = (_column(column, n, keep, math.nan).astype(np.float64)
                    for column in (ttlc_s, ttlc_spread_s))
    has_ttlc = np.isfinite(ttlc) & np.isfinite(spread)
    ttlc, spread = (np.clip(np.where(has_ttlc, column, 0.0), 0.0, _FLOAT32_MAX)
                    for column in (ttlc, spread))
    decided = p.argmax(axis=1)
    if maneuver is not None:
        decided = np.where(ok, np.asarray(maneuver, dtype=np.int64).reshape(-1)[keep], decided)
    columns = (ids[keep].astype(np.int64).tolist(), *rows, decided.tolist(),
               hist.tolist(), valid.tolist(), lanes[0].tolist(), lanes[1].tolist(),
               has_ttlc.tolist(), ttlc.tolist(), spread.tolist())
    horizon = _duration(float(horizon_s))
    if reuse is not None:
        return LaneChangePredictionArray(header=header,
                                         predictions=_refill(reuse, columns, horizon))
    return LaneChangePredictionArray(header=header, predictions=[
        LaneChangePrediction(horizon=horizon, **dict(zip(_PREDICTION_FIELDS, row)))
        for row in zip(*columns)])


def _refill(entries: list[LaneChangePrediction], columns: tuple[list, ...],
            horizon: Duration) -> list[LaneChangePrediction]:
    """Overwrite the first entries with the columns (in ``_PREDICTION_FIELDS`` order)."""
    count = len(columns[0])
    entries.extend(LaneChangePrediction() for _ in range(count - len(entries)))
    used = entries[:count]
    for entry, (vehicle, left, right, keep, maneuver, history, valid, lane, target, has_ttlc,
                ttlc, spread) in zip(used, zip(*columns)):
        entry.vehicle_id = vehicle
        entry.probability_lane_change_left = left
        entry.probability_lane_change_right = right
        entry.probability_lane_keep = keep
        entry.maneuver = maneuver
        entry.history_length = history
        entry.characteristics_valid = valid
        entry.current_lane = lane
        entry.target_lane = target
        entry.has_time_to_lane_change = has_ttlc
        entry.time_to_lane_change = ttlc
        entry.time_to_lane_change_std = spread
        entry.horizon = horizon
    return used
