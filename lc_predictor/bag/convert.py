"""
Convert traffic tables to rosbag2 MCAP bags of tracker input and ground truth, and back.

One ``TrackedObjectArray`` per 0.1 s frame on the adapter's input topic, header stamps from the
data's own time (seconds since the start of the recording unless an offset is given), plus a
``LaneChangeLabelArray`` ground-truth topic at the same stamps. The layout is standard rosbag2
(``metadata.yaml`` + one ``.mcap`` file), so ``ros2 bag play`` reads the same bags.
:func:`write_map_bag` writes a map-frame tracker stream instead (``MapObjectArray`` on
``/map_objects`` at the stream's own stamps, for a node started with ``lane_map_file``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from lc_predictor.bag.errors import BagError
from lc_predictor.bag.msg_types import msgtype, typestore
from lc_predictor.road.map_objects import MapObjects
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

OBJECTS_TOPIC = '/tracked_objects'
MAP_OBJECTS_TOPIC = '/map_objects'
LABELS_TOPIC = '/lane_change_labels'
FRAME_ID = 'road'


@dataclass
class RowLabelArrays:
    """Ground truth aligned with a Trajectories table's rows."""

    label: np.ndarray  # uint8, lc_predictor.maneuvers constants
    time_to_change_s: np.ndarray  # float64, -1 where no change follows within the horizon
    horizon_s: float


def _stamp(ns: int) -> object:
    time = msgtype('builtin_interfaces/msg/Time')
    return time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(ns: int, frame_id: str = FRAME_ID) -> object:
    header = msgtype('std_msgs/msg/Header')
    return header(stamp=_stamp(ns), frame_id=frame_id)


@contextmanager
def _new_bag(path: Path) -> Iterator[Writer]:
    """Open a new MCAP bag for writing; any failure but our own becomes one BagError."""
    if path.exists():
        raise BagError(f'{path}: already exists; choose a new bag folder')
    try:
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            yield writer
    except BagError:
        raise
    except Exception as err:  # rosbags raises several unrelated types here
        raise BagError(f'{path}: cannot write bag: {err}') from err


def frame_slices(traj: Trajectories) -> Iterator[tuple[int, np.ndarray]]:
    """Yield (frame, row indices) for every frame of a table, in frame order."""
    order = np.lexsort((traj.vehicle_id, traj.frame))
    frames = traj.frame[order]
    bounds = np.flatnonzero(np.diff(frames)) + 1
    for rows in np.split(order, bounds):
        if rows.size:
            yield int(traj.frame[rows[0]]), rows


def write_traffic_bag(path: Path | str, traj: Trajectories, labels: RowLabelArrays | None = None,
                      *, host_id: int | None = None, start_time_ns: int = 0,
                      objects_topic: str = OBJECTS_TOPIC,
                      labels_topic: str = LABELS_TOPIC) -> int:
    """
    Write traffic (and optionally its labels) as an MCAP rosbag2 bag; return frames written.

    :param path: bag folder to create (must not exist).
    :param traj: the traffic, SI units; lane indices 1 = leftmost.
    :param labels: ground truth aligned with ``traj`` rows, written on ``labels_topic``.
    :param host_id: vehicle id flagged as the host vehicle, if any.
    :param start_time_ns: added to the data's own time to form the stamps.
    :raises BagError: when the bag cannot be written.
    """
    path = Path(path)
    if labels is not None and labels.label.shape[0] != len(traj):
        raise BagError(f'{path}: {labels.label.shape[0]} labels for {len(traj)} rows')
    store = typestore()
    tracked_object = msgtype('TrackedObject')
    tracked_array = msgtype('TrackedObjectArray')
    label_msg = msgtype('LaneChangeLabel')
    label_array = msgtype('LaneChangeLabelArray')
    frames = 0
    with _new_bag(path) as writer:
        objects_conn = writer.add_connection(objects_topic, tracked_array.__msgtype__,
                                             typestore=store)
        labels_conn = None
        if labels is not None:
            labels_conn = writer.add_connection(labels_topic, label_array.__msgtype__,
                                                typestore=store)
        for _, rows in frame_slices(traj):
            ns = start_time_ns + int(round(float(traj.time_s[rows[0]]) * 1e9))
            objects = [
                tracked_object(
                    id=int(traj.vehicle_id[i]), is_host=bool(host_id == traj.vehicle_id[i]),
                    s=float(traj.s[i]), d=float(traj.d[i]),
                    longitudinal_velocity=float(traj.v[i]), has_lateral_velocity=True,
                    lateral_velocity=float(traj.vd[i]), has_acceleration=True,
                    longitudinal_acceleration=float(traj.a[i]),
                    length=np.float32(traj.length[i]), width=np.float32(traj.width[i]),
                    lane_index=np.uint8(traj.lane[i]))
                for i in rows]
            message = tracked_array(header=_header(ns), objects=objects)
            writer.write(objects_conn, ns, store.serialize_cdr(message,
                                                               tracked_array.__msgtype__))
            if labels_conn is not None:
                items = [label_msg(vehicle_id=int(traj.vehicle_id[i]),
                                   label=np.uint8(labels.label[i]),
                                   time_to_lane_change=float(labels.time_to_change_s[i]))
                         for i in rows]
                message = label_array(header=_header(ns), horizon_s=float(labels.horizon_s),
                                      labels=items)
                writer.write(labels_conn, ns,
                             store.serialize_cdr(message, label_array.__msgtype__))
            frames += 1
    return frames


def read_bag(path: Path | str, topics: list[str] | None = None
             ) -> Iterator[tuple[str, int, object]]:
    """
    Yield (topic, log time ns, deserialised message) from a bag, in time order.

    :raises BagError: for a missing, unreadable or truncated bag, or an unknown message type.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            connections = [c for c in reader.connections if topics is None or c.topic in topics]
            for connection in connections:
                if connection.msgtype not in reader.typestore.types:
                    raise BagError(f'{path}: topic {connection.topic} has unknown message '
                                   f'type {connection.msgtype}')
            for connection, timestamp, raw in reader.messages(connections=connections):
                yield connection.topic, timestamp, reader.deserialize(raw, connection.msgtype)
    except BagError:
        raise
    except Exception as err:  # AnyReaderError, MCAP decode errors, OSError, ...
        detail = ' '.join(str(err).split())  # one line: YAML and MCAP errors span several
        raise BagError(f'{path}: cannot read bag: {type(err).__name__}: {detail}') from err


def read_traffic_bag(path: Path | str, *, objects_topic: str = OBJECTS_TOPIC,
                     labels_topic: str = LABELS_TOPIC
                     ) -> tuple[Trajectories, RowLabelArrays | None]:
    """Read a bag written by write_traffic_bag back into a table (and its labels, if any)."""
    columns: dict[str, list] = {name: [] for name in (
        'vehicle_id', 'frame', 'time_s', 's', 'd', 'v', 'a', 'length', 'width', 'lane', 'vd')}
    label_rows: dict[tuple[int, int], tuple[int, float]] = {}
    horizon = None
    for topic, _, message in read_bag(path, [objects_topic, labels_topic]):
        t = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
        frame = int(round(t / 0.1))
        if topic == objects_topic:
            for o in message.objects:
                for name, value in (('vehicle_id', o.id), ('frame', frame), ('time_s', t),
                                    ('s', o.s), ('d', o.d), ('v', o.longitudinal_velocity),
                                    ('a', o.longitudinal_acceleration), ('length', o.length),
                                    ('width', o.width), ('lane', o.lane_index),
                                    ('vd', o.lateral_velocity)):
                    columns[name].append(value)
        else:
            horizon = message.horizon_s
            for item in message.labels:
                label_rows[(frame, item.vehicle_id)] = (item.label, item.time_to_lane_change)
    traj = Trajectories(**{k: np.asarray(v) for k, v in columns.items()})
    if horizon is None:
        return traj, None
    keys = zip(traj.frame.tolist(), traj.vehicle_id.tolist())
    found = [label_rows.get(k, (255, -1.0)) for k in keys]
    return traj, RowLabelArrays(label=np.array([f[0] for f in found], dtype=np.uint8),
                                time_to_change_s=np.array([f[1] for f in found]),
                                horizon_s=float(horizon))


def read_predictions(path: Path | str, topic: str = '/lane_change_predictions'
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Read recorded predictions: ids, frames, probabilities (N, 3), history and message count."""
    ids, frames, probabilities, history = [], [], [], []
    messages = 0
    for _, _, message in read_bag(path, [topic]):
        messages += 1
        t = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
        frame = int(round(t / 0.1))
        for p in message.predictions:
            ids.append(p.vehicle_id)
            frames.append(frame)
            probabilities.append((p.probability_lane_change_left,
                                  p.probability_lane_change_right, p.probability_lane_keep))
            history.append(p.history_length)
    return (np.asarray(ids, dtype=np.int64), np.asarray(frames, dtype=np.int64),
            np.asarray(probabilities, dtype=np.float64).reshape(-1, 3),
            np.asarray(history, dtype=np.int64), messages)


def write_map_bag(path: Path | str, messages: Iterable[tuple[float, MapObjects]], frame_id: str,
                  *, start_time_ns: int = 0, topic: str = MAP_OBJECTS_TOPIC) -> int:
    """
    Write a map-frame tracker stream as an MCAP rosbag2 bag; return the messages written.

    :param path: bag folder to create (must not exist).
    :param messages: (stamp in s, objects in the lane map's frame), in arrival order, e.g. from
        :func:`lc_predictor.road.map_stream.map_stream`.
    :param frame_id: the lane map's frame (``header.frame_id`` of every message).
    :param start_time_ns: added to the stamps.
    :param topic: the MapObjectArray topic.
    :raises BagError: when the bag cannot be written.
    """
    path = Path(path)
    store = typestore()
    map_object = msgtype('MapObject')
    map_array = msgtype('MapObjectArray')
    written = 0
    with _new_bag(path) as writer:
        connection = writer.add_connection(topic, map_array.__msgtype__, typestore=store)
        for stamp_s, objects in messages:
            ns = start_time_ns + int(round(stamp_s * 1e9))
            if ns < 0:
                raise BagError(f'{path}: stamp {stamp_s} s + start_time_ns is negative')
            items = [map_object(
                id=int(objects.ids[i]), is_host=bool(objects.is_host[i]),
                x=float(objects.x[i]), y=float(objects.y[i]), yaw=float(objects.yaw[i]),
                vx=float(objects.vx[i]), vy=float(objects.vy[i]),
                has_acceleration=bool(objects.has_acceleration[i]), ax=float(objects.ax[i]),
                ay=float(objects.ay[i]), length=np.float32(objects.length[i]),
                width=np.float32(objects.width[i]), has_covariance=False,
                pose_covariance=np.zeros(9), velocity_covariance=np.zeros(4))
                for i in range(len(objects))]
            message = map_array(header=_header(ns, frame_id), objects=items)
            writer.write(connection, ns, store.serialize_cdr(message, map_array.__msgtype__))
            written += 1
    return written
