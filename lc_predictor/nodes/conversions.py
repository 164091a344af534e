"""
Convert lc_predictor_msgs messages to and from the core's numpy tables.

The only place that knows both the message layout and the core's arrays. Every value written
into a message is finite: the core guarantees it, and ``_finite`` makes sure of it at the edge.
"""

from __future__ import annotations

from collections.abc import Sequence

from lc_predictor.traffic.neighbourhood import Neighbourhoods, SLOTS
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
from lc_predictor_msgs.msg import (DrivingCharacteristics, DrivingCharacteristicsArray,
                                   LaneChangePrediction, LaneChangePredictionArray, Neighbourhood,
                                   NeighbourhoodArray, TrackedObjectArray, VehicleState)
import numpy as np
from std_msgs.msg import Header

_UINT32_MAX = 2**32 - 1


def _finite(values: np.ndarray) -> list[float]:
    """Return values as Python floats with any non-finite entry replaced by 0."""
    array = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(array), array, 0.0).tolist()


def stamp_seconds(header: Header) -> float:
    """Return a header stamp in seconds."""
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def frame_index(header: Header) -> int:
    """Return the 0.1 s frame index of a header stamp."""
    return int(round(stamp_seconds(header) / FRAME_PERIOD_S))


def objects_from_msg(msg: TrackedObjectArray) -> ObjectFrame:
    """Return a tracker message's objects as arrays (not yet validated)."""
    objects = msg.objects
    return ObjectFrame(
        ids=[o.id for o in objects], is_host=[o.is_host for o in objects],
        s=[o.s for o in objects], d=[o.d for o in objects],
        v=[o.longitudinal_velocity for o in objects], vd=[o.lateral_velocity for o in objects],
        has_vd=[o.has_lateral_velocity for o in objects],
        a=[o.longitudinal_acceleration for o in objects],
        has_a=[o.has_acceleration for o in objects], length=[o.length for o in objects],
        width=[o.width for o in objects], lane=[o.lane_index for o in objects])


def neighbourhoods_to_msg(nbh: Neighbourhoods, header: Header) -> NeighbourhoodArray:
    """Return all rows of a Neighbourhoods table as one message with the given header."""
    present = nbh.present.tolist()
    ids = np.clip(nbh.ids, 0, _UINT32_MAX).tolist()
    s, v, a = _finite(nbh.s), _finite(nbh.v), _finite(nbh.a)
    lane = np.clip(nbh.lane, 0, 255).tolist()
    length = _finite(nbh.length)
    offset, vd = _finite(nbh.lateral_offset), _finite(nbh.vd)
    left, right = nbh.left_lane_exists.tolist(), nbh.right_lane_exists.tolist()
    out = NeighbourhoodArray(header=header)
    for i in range(len(nbh)):
        states = []
        for k in range(len(SLOTS)):
            if present[i][k]:
                states.append(VehicleState(
                    present=True, id=ids[i][k], position=s[i][k], velocity=v[i][k],
                    acceleration=a[i][k], lane=lane[i][k], length=length[i][k],
                    lateral_offset=offset[i][k], lateral_velocity=vd[i][k]))
            else:
                states.append(VehicleState())
        out.neighbourhoods.append(Neighbourhood(
            **dict(zip(SLOTS, states)), left_lane_exists=left[i], right_lane_exists=right[i]))
    return out


def neighbourhoods_from_msg(msg: NeighbourhoodArray) -> Neighbourhoods:
    """Return a NeighbourhoodArray message as a Neighbourhoods table (one frame)."""
    n = len(msg.neighbourhoods)
    k = len(SLOTS)
    states = [[getattr(item, slot) for slot in SLOTS] for item in msg.neighbourhoods]

    def column(attr: str, dtype: type) -> np.ndarray:
        return np.array([[getattr(st, attr) for st in row] for row in states],
                        dtype=dtype).reshape(n, k)

    present = column('present', bool)
    ids = np.where(present, column('id', np.int64), -1)
    return Neighbourhoods(
        frame=np.full(n, frame_index(msg.header), dtype=np.int64),
        time_s=np.full(n, stamp_seconds(msg.header)), ids=ids, present=present,
        s=column('position', np.float64), v=column('velocity', np.float64),
        a=column('acceleration', np.float64), lane=column('lane', np.int64),
        length=column('length', np.float64), lateral_offset=column('lateral_offset', np.float64),
        vd=column('lateral_velocity', np.float64),
        left_lane_exists=np.array([m.left_lane_exists for m in msg.neighbourhoods], dtype=bool),
        right_lane_exists=np.array([m.right_lane_exists for m in msg.neighbourhoods],
                                   dtype=bool))


CHARACTERISTIC_FIELDS = (
    'time_headway', 'max_acceleration', 'acceleration_exponent', 'fitting_error',
    'window_length', 'idm_valid', 'incentive_left', 'incentive_right', 'left_lane_exists',
    'right_lane_exists', 'safe_left', 'safe_right', 'cluster_index', 'cluster_count')
_INT_FIELDS = {'window_length': (0, 65535), 'cluster_index': (-1, 2**31 - 1),
               'cluster_count': (0, 65535)}
_BOOL_FIELDS = {'idm_valid', 'left_lane_exists', 'right_lane_exists', 'safe_left', 'safe_right'}


def characteristics_to_msg(vehicle_ids: np.ndarray, values: dict[str, np.ndarray],
                           header: Header) -> DrivingCharacteristicsArray:
    """Return per-vehicle characteristic arrays (keys: CHARACTERISTIC_FIELDS) as a message."""
    columns = {}
    for name in CHARACTERISTIC_FIELDS:
        if name in _BOOL_FIELDS:
            columns[name] = np.asarray(values[name], dtype=bool).tolist()
        elif name in _INT_FIELDS:
            low, high = _INT_FIELDS[name]
            columns[name] = np.clip(np.asarray(values[name], dtype=np.int64), low, high).tolist()
        else:
            columns[name] = _finite(values[name])
    ids = np.clip(np.asarray(vehicle_ids, dtype=np.int64), 0, _UINT32_MAX).tolist()
    out = DrivingCharacteristicsArray(header=header)
    for i, vid in enumerate(ids):
        out.characteristics.append(DrivingCharacteristics(
            vehicle_id=vid, **{name: columns[name][i] for name in CHARACTERISTIC_FIELDS}))
    return out


def characteristics_from_msg(msg: DrivingCharacteristicsArray
                             ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Return (vehicle ids, arrays keyed by CHARACTERISTIC_FIELDS) of a characteristics message."""
    items = msg.characteristics
    ids = np.array([c.vehicle_id for c in items], dtype=np.int64)
    return ids, {name: np.array([getattr(c, name) for c in items]) for name in
                 CHARACTERISTIC_FIELDS}


def align_characteristics(target_ids: np.ndarray, char_ids: np.ndarray,
                          values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Return characteristic arrays aligned with target_ids; targets without one are invalid."""
    position = {int(v): i for i, v in enumerate(char_ids.tolist())}
    index = np.array([position.get(int(v), -1) for v in target_ids], dtype=np.int64)
    found = index >= 0
    out = {}
    for name, column in values.items():
        column = np.asarray(column)
        picked = column[np.where(found, index, 0)] if column.size else \
            np.zeros(len(target_ids), dtype=column.dtype)
        out[name] = np.where(found, picked, False if column.dtype == bool else 0)
    # an empty message gives float64 columns: cast, so that an empty frame does not raise
    out['idm_valid'] = np.asarray(out.get('idm_valid', np.zeros(len(target_ids), bool)),
                                  dtype=bool) & found
    out['found'] = found
    return out


def predictions_to_msg(vehicle_ids: Sequence[int], probabilities: np.ndarray,
                       history_length: np.ndarray, characteristics_valid: np.ndarray,
                       header: Header) -> LaneChangePredictionArray:
    """Return (N, 3) probabilities [LCL, LCR, LK] as a predictions message (argmax = maneuver)."""
    p = np.asarray(probabilities, dtype=np.float64).reshape(-1, 3)
    ok = np.all(np.isfinite(p), axis=1) & np.all(p >= 0.0, axis=1)
    p = np.where(ok[:, None], p, 0.0)
    total = p.sum(axis=1, keepdims=True)
    uniform = np.full_like(p, 1.0 / 3.0)
    p = np.where(total > 0, p / np.where(total > 0, total, 1.0), uniform)
    maneuver = p.argmax(axis=1).tolist()
    rows = p.astype(np.float32).tolist()
    hist = np.clip(np.asarray(history_length, dtype=np.int64), 0, 65535).tolist()
    valid = np.asarray(characteristics_valid, dtype=bool).tolist()
    out = LaneChangePredictionArray(header=header)
    for i, vid in enumerate(vehicle_ids):
        out.predictions.append(LaneChangePrediction(
            vehicle_id=int(vid), probability_lane_change_left=rows[i][0],
            probability_lane_change_right=rows[i][1], probability_lane_keep=rows[i][2],
            maneuver=maneuver[i], history_length=hist[i], characteristics_valid=valid[i]))
    return out
