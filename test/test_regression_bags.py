"""
Regression on bags: the nodes give what the offline composition of the same stages gives.

The ROS path is the fused ``pipeline`` node or the three node processes; the offline path is
:func:`lc_predictor.offline_pipeline.predict_traffic` (a ``PipelineStage`` stepped per frame).
Probabilities are float32 on the topic, so they must agree within float32 rounding; the
manoeuvre (argmax) of every prediction, the number of prediction messages (every input frame
answered) and the scores must be equal; every process exits 0 on SIGINT with no traceback.
"""

from lc_predictor import demo
from lc_predictor.bag.convert import (frame_slices, read_bag, read_predictions, read_traffic_bag,
                                      RowLabelArrays, write_traffic_bag)
from lc_predictor.nodes.launcher import replay_through_nodes
from lc_predictor.offline_pipeline import objects_of
from lc_predictor.stages import AdapterSettings, AdapterStage, EstimatorStage
from lc_predictor.traffic.car_following_pairs import pairs_as_traffic
from lc_predictor.traffic.tracked_objects import LaneGeometry
import numpy as np
import pytest
from ros_helpers import BASE_DOMAIN

pytestmark = pytest.mark.ros

PROBABILITY_TOLERANCE = 1e-6  # float32 rounding of probabilities in [0, 1]


def _assert_equal_to_offline(summary: dict) -> None:
    assert summary['exit_codes'] and not any(summary['exit_codes'].values()), \
        summary['exit_codes']
    assert not summary['tracebacks']
    assert summary['prediction_messages'] == summary['frames_in_bag']  # no dropped frame
    agreement = summary['agreement']
    assert agreement['online'] == agreement['offline'] == agreement['matched']
    assert agreement['max_abs_diff'] <= PROBABILITY_TOLERANCE
    assert agreement['same_maneuver'] == 1.0
    for key in ('accuracy', 'macro_f1', 'scored'):
        assert summary['online'][key] == summary['offline'][key]


def _short_bag(tmp_path, frames: int):
    traj, labels = read_traffic_bag(demo.DEFAULT_BAG)
    keep = traj.frame < traj.frame.min() + frames
    short = tmp_path / 'short_bag'
    write_traffic_bag(short, traj.select(keep),
                      RowLabelArrays(labels.label[keep], labels.time_to_change_s[keep],
                                     labels.horizon_s))
    return short


def test_bundled_bag_through_the_fused_node_equals_offline(tmp_path):
    summary = demo.run(demo.DEFAULT_BAG, tmp_path, domain_id=BASE_DOMAIN + 11,
                       make_plot=False)
    _assert_equal_to_offline(summary)
    assert summary['exit_codes'].keys() == {'replay', 'recorder', 'pipeline'}
    assert summary['frames_in_bag'] == 400
    assert summary['online']['scored'] > 5000


def test_three_processes_equal_offline(tmp_path):
    summary = demo.run(_short_bag(tmp_path, 120), tmp_path / 'out', domain_id=BASE_DOMAIN + 12,
                       three_nodes=True, make_plot=False)
    _assert_equal_to_offline(summary)
    assert summary['exit_codes'].keys() == {'replay', 'recorder', 'tracker_adapter',
                                            'estimator', 'predictor'}
    assert summary['online']['scored'] > 1000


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
    _assert_equal_to_offline(summary)
    # every vehicle seen for at least 10 consecutive frames (1 s) got predictions
    vehicles, rows = np.unique(traj.vehicle_id, return_counts=True)
    seen = dict(zip(vehicles.tolist(), rows.tolist()))
    ids, _, _, _, _ = read_predictions(summary['predictions_bag'])
    assert {v for v, n in seen.items() if n >= 10} <= set(ids.tolist())


def test_real_i80_pairs_adapter_and_estimator_processes_equal_the_stages(tmp_path, shared_path):
    path = shared_path('ngsim', 'i80_0400_0415_car_following_pairs.csv')
    traj = pairs_as_traffic(path, pairs=2)  # two, so that the pause between pairs is crossed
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
    adapter, estimator = AdapterStage(AdapterSettings(LaneGeometry())), EstimatorStage()
    offline, valid = 0, 0
    for _, rows in frame_slices(traj):
        t = float(traj.time_s[rows[0]])
        for adapted in adapter.step(objects_of(traj, rows), t).outputs:
            for out in estimator.step(adapted.neighbourhoods, adapted.time_s).outputs:
                c = out.characteristics
                for i, vid in enumerate(out.vehicle_ids.tolist()):
                    got = online[(vid, out.frame)]
                    want = (c.time_headway[i], c.max_acceleration[i], c.exponent[i],
                            c.incentive_left[i], bool(c.idm_valid[i]))
                    np.testing.assert_allclose(got[:4], want[:4], rtol=1e-12, atol=1e-12)
                    assert got[4] == want[4]
                    offline += 1
                    valid += want[4]
    assert offline == len(online) > 0  # every frame of every vehicle answered
    # followers behind a leader get real estimates: a driver's T is valid once enough OK
    # windows combine to sd <= max_time_headway_sd_s, on these two pairs 9 % of the rows (27 %
    # over ten pairs; 44 % when one OK window made it valid)
    assert valid > offline // 20
