"""Bag round trips: traffic -> MCAP -> rosbags AnyReader and the mcap_ros2 decoder."""

from lc_predictor.bag.convert import (LABELS_TOPIC, OBJECTS_TOPIC, read_bag, read_traffic_bag,
                                      RowLabelArrays, write_traffic_bag)
from lc_predictor.bag.errors import BagError
from lc_predictor.traffic.trajectories import Trajectories
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest


def _traffic() -> tuple[Trajectories, RowLabelArrays]:
    rng = np.random.default_rng(3)
    rows = [(vid, f) for f in range(5) for vid in (10, 11, 12) if not (vid == 12 and f == 0)]
    n = len(rows)
    traj = Trajectories(
        vehicle_id=[r[0] for r in rows], frame=[r[1] for r in rows],
        time_s=[r[1] * 0.1 for r in rows], s=rng.uniform(0, 500, n), d=rng.uniform(0, 20, n),
        v=rng.uniform(0, 30, n), a=rng.normal(0, 1, n), length=np.full(n, 4.5),
        width=np.full(n, 1.75), lane=rng.integers(1, 7, n), vd=rng.normal(0, 0.3, n))
    labels = RowLabelArrays(label=rng.integers(0, 3, n).astype(np.uint8),
                            time_to_change_s=rng.uniform(0, 3, n), horizon_s=3.0)
    return traj, labels


def test_round_trip_anyreader(tmp_path):
    traj, labels = _traffic()
    frames = write_traffic_bag(tmp_path / 'bag', traj, labels)
    assert frames == 5
    back, back_labels = read_traffic_bag(tmp_path / 'bag')
    order = np.lexsort((traj.vehicle_id, traj.frame))
    assert np.array_equal(back.vehicle_id, traj.vehicle_id[order])
    assert np.array_equal(back.frame, traj.frame[order])
    np.testing.assert_allclose(back.s, traj.s[order])
    np.testing.assert_allclose(back.vd, traj.vd[order])
    np.testing.assert_allclose(back.length, traj.length[order], rtol=1e-6)
    assert np.array_equal(back.lane, traj.lane[order])
    assert np.array_equal(back_labels.label, labels.label[order])
    np.testing.assert_allclose(back_labels.time_to_change_s, labels.time_to_change_s[order])


def test_mcap_ros2_decoder_reads_bag(tmp_path):
    traj, labels = _traffic()
    write_traffic_bag(tmp_path / 'bag', traj, labels)
    (mcap_file,) = (tmp_path / 'bag').glob('*.mcap')
    counts = {OBJECTS_TOPIC: 0, LABELS_TOPIC: 0}
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == OBJECTS_TOPIC:
                assert decoded.header.stamp.nanosec == message.log_time % 1_000_000_000
                assert {o.id for o in decoded.objects} <= {10, 11, 12}
    assert counts == {OBJECTS_TOPIC: 5, LABELS_TOPIC: 5}


def test_errors_name_the_file(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        list(read_bag(tmp_path / 'missing'))
    traj, _ = _traffic()
    write_traffic_bag(tmp_path / 'bag', traj)
    with pytest.raises(BagError, match='already exists'):
        write_traffic_bag(tmp_path / 'bag', traj)
    (mcap_file,) = (tmp_path / 'bag').glob('*.mcap')
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=str(tmp_path / 'bag')):
        list(read_bag(tmp_path / 'bag'))
