"""
Regression on bags: the ROS path gives what the library gives offline, frame for frame.

The ROS path is the three node processes or the one-process pipeline.
Tolerance: probabilities equal within 1e-3 (they are float32 on the topic) and the manoeuvre
(argmax) of every prediction equal; every input frame answered; every process exits 0 on SIGINT
with no traceback.
"""

from lc_predictor import demo
from lc_predictor.bag.convert import (read_bag, read_predictions, read_traffic_bag, RowLabelArrays,
                                      write_traffic_bag)
from lc_predictor.estimation.characteristics import estimate_characteristics
from lc_predictor.nodes.launcher import replay_through_nodes
from lc_predictor.offline_pipeline import DEFAULT_MODEL
from lc_predictor.traffic.car_following_pairs import pairs_as_traffic
from lc_predictor.traffic.neighbourhood import build_neighbourhoods
import numpy as np
import pytest
from ros_helpers import BASE_DOMAIN

pytestmark = pytest.mark.ros

PROBABILITY_TOLERANCE = 1e-3


def _assert_clean(summary: dict) -> None:
    assert summary['exit_codes'] and not any(summary['exit_codes'].values()), \
        summary['exit_codes']
    assert not summary['tracebacks']
    assert summary['prediction_messages'] == summary['frames_in_bag']  # no dropped frame
    agreement = summary['agreement']
    assert agreement['online'] == agreement['offline'] == agreement['matched']
    assert agreement['max_abs_diff'] <= PROBABILITY_TOLERANCE
    assert agreement['same_maneuver'] == 1.0
    for key in ('accuracy', 'macro_f1'):
        assert abs(summary['online'][key] - summary['offline'][key]) <= 1e-3


def _short_bag(tmp_path, frames: int):
    traj, labels = read_traffic_bag(demo.DEFAULT_BAG)
    keep = traj.frame < traj.frame.min() + frames
    short = tmp_path / 'short_bag'
    write_traffic_bag(short, traj.select(keep),
                      RowLabelArrays(labels.label[keep], labels.time_to_change_s[keep],
                                     labels.horizon_s))
    return short


def test_bundled_bag_through_three_processes_matches_offline(tmp_path):
    summary = demo.run(demo.DEFAULT_BAG, tmp_path, domain_id=BASE_DOMAIN + 11,
                       make_plot=False)
    _assert_clean(summary)
    assert summary['frames_in_bag'] == 400
    assert summary['online']['scored'] > 5000


def test_single_process_pipeline_matches_offline(tmp_path):
    summary = demo.run(_short_bag(tmp_path, 120), tmp_path / 'out', domain_id=BASE_DOMAIN + 12,
                       single_process=True, make_plot=False)
    _assert_clean(summary)
    assert summary['exit_codes'].keys() == {'replay', 'recorder', 'pipeline'}


def test_real_commonroad_recording_through_nodes(tmp_path, shared_path):
    shared_path('commonroad', 'commonroad_us101_dev.tar.xz')
    from lc_predictor.traffic.commonroad_import import load_dev_set
    from lc_predictor.traffic.labels import label_rows, lane_change_events
    recording = max(load_dev_set(), key=lambda r: len(r.trajectories))
    traj = recording.trajectories
    events = lane_change_events(traj, lane_count=recording.lane_count)
    labels = label_rows(traj, events, horizon_s=3.0)
    bag = tmp_path / 'us101_bag'
    write_traffic_bag(bag, traj, RowLabelArrays(labels.label, labels.time_to_change_s, 3.0))
    summary = demo.run(bag, tmp_path / 'out', domain_id=BASE_DOMAIN + 13,
                       lane_count=recording.lane_count, make_plot=False)
    _assert_clean(summary)
    # every vehicle seen for at least 10 consecutive frames (1 s) got predictions
    vehicles, rows = np.unique(traj.vehicle_id, return_counts=True)
    seen = dict(zip(vehicles.tolist(), rows.tolist()))
    ids, _, _, _, _ = read_predictions(summary['predictions_bag'])
    assert {v for v, n in seen.items() if n >= 10} <= set(ids.tolist())


def test_real_i80_pairs_adapter_and_estimator_equal_the_library(tmp_path, shared_path):
    path = shared_path('ngsim', 'i80_0400_0415_car_following_pairs.csv')
    traj = pairs_as_traffic(path, pairs=3)
    traj.length = traj.length.astype(np.float32).astype(np.float64)  # as on the topic
    bag = tmp_path / 'pairs_bag'
    write_traffic_bag(bag, traj)
    results = replay_through_nodes(bag, tmp_path / 'chars_bag', domain_id=BASE_DOMAIN + 14,
                                   with_predictor=False)
    assert not any(rc for rc, _ in results.values()), {k: v[0] for k, v in results.items()}
    assert not any('Traceback' in err for _, err in results.values())
    online = {}
    for _, _, message in read_bag(tmp_path / 'chars_bag', ['/driving_characteristics']):
        frame = round((message.header.stamp.sec + message.header.stamp.nanosec * 1e-9) / 0.1)
        for c in message.characteristics:
            online[(c.vehicle_id, frame)] = (c.time_headway, c.max_acceleration,
                                             c.acceleration_exponent, c.incentive_left,
                                             c.idm_valid)
    nbh = build_neighbourhoods(traj, 6)
    offline = estimate_characteristics(nbh)
    assert len(online) == len(nbh)  # every frame of every vehicle answered
    valid = 0
    for i in range(len(nbh)):
        got = online[(int(nbh.target_id[i]), int(nbh.frame[i]))]
        want = (offline.time_headway[i], offline.max_acceleration[i], offline.exponent[i],
                offline.incentive_left[i], bool(offline.idm_valid[i]))
        np.testing.assert_allclose(got[:4], want[:4], rtol=1e-12, atol=1e-12)
        assert got[4] == want[4]
        valid += want[4]
    assert valid > len(nbh) // 4  # followers behind a leader get real estimates


def test_default_model_is_shipped():
    assert DEFAULT_MODEL.exists(), f'{DEFAULT_MODEL} missing: run make train'
    assert DEFAULT_MODEL.stat().st_size < 5 * 2**20
