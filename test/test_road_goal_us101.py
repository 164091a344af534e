"""
Issue 13 goal on a real US-101 recording: map-frame input at any rate vs the road-frame path.

The recording's road-frame table (tracker input mode: raw positions, causal lateral speed) is
predicted frame by frame; the same traffic rebuilt to x, y, yaw and velocity on its lanelet
network is published as map-frame messages, projected, resampled and predicted
(:mod:`lc_predictor.road.map_stream`).

Without jitter the two paths agree exactly, also with a stray stamp slipped in. With +-20 ms
jitter and 2 % dropped messages they cannot agree to the issue's 0.02 on 99 %: the resampled
values differ from the 10 Hz samples by millimetres (more in noisy raw vd), and each vehicle's
GA amplifies any change of its own input (its random numbers no longer depend on other vehicles,
but a near-tie in its ranking still sends its search elsewhere; 1 mm of noise on s alone leaves
99.1 % within 0.02 over the dev set, ``tools/verify_map_input.py --floor``). These tests hold
what is reached (96.3-97.8 % here) with a margin, and no track-frame missing or extra except
next to a dropped message.
"""

from __future__ import annotations

from conftest import require_shared
import numpy as np
import pytest

LAST_FRAME = 60  # the first 6 s of the recording keep the test short


@pytest.fixture(scope='module')
def case():
    """Return USA_US101-2: table, lane map projection, geometry, reference predictions."""
    from lc_predictor.offline_pipeline import predict_traffic
    from lc_predictor.road import LaneMap, RoadProjection
    from lc_predictor.shared_data import shared_file
    from lc_predictor.traffic.causal_kinematics import apply_input_mode
    from lc_predictor.traffic.commonroad_import import DEV_TARBALL, load_dev_set, unpack
    from lc_predictor.traffic.tracked_objects import LaneGeometry
    require_shared(*DEV_TARBALL)
    rec = next(r for r in load_dev_set(smooth=False) if r.name == 'USA_US101-2')
    table = apply_input_mode(rec.trajectories, 'tracker')
    table = table.select(table.frame <= LAST_FRAME).sorted_by_vehicle()
    road = RoadProjection(LaneMap.from_commonroad_file(
        unpack(shared_file(*DEV_TARBALL)) / rec.source_files[0]))
    geometry = LaneGeometry(lane_count=rec.lane_count, ramp_lanes=0)
    return table, road, geometry, predict_traffic(table, geometry=geometry)


def _compare(case, stream):
    """Predict a map-frame stream and compare it with the road-frame path."""
    from lc_predictor.road.map_stream import compare_predictions, predict_map_stream
    table, road, geometry, reference = case
    result = predict_map_stream(stream, road, geometry=geometry)
    return compare_predictions(reference, result.predictions), result


def test_exact_stamps_give_identical_predictions_with_a_stray_stamp(case):
    """20 Hz without jitter, and 10 Hz with one message stamped 3 s ahead: the same output."""
    from lc_predictor.road.map_stream import map_stream
    table, road, _, reference = case
    stats, _ = _compare(case, map_stream(table, road, 20.0, jitter_s=0.0, drop=0.0))
    assert stats['missing'] == 0 and stats['extra'] == 0 and stats['reference'] > 1000
    assert stats['dp_max'] <= 1e-6

    def with_stray():
        for i, (stamp, objects) in enumerate(map_stream(table, road, 10.0, jitter_s=0.0,
                                                        drop=0.0)):
            if i == 30:
                yield stamp + 3.0, objects
            yield stamp, objects

    stats, result = _compare(case, with_stray())
    assert stats['missing'] == 0 and stats['extra'] == 0 and stats['dp_max'] <= 1e-6
    assert result.resampling.dropped == {'stray stamp': 1}


@pytest.mark.parametrize('rate_hz', [20.0, 12.5, 10.0])
def test_jittered_streams_with_drops_stay_close(case, rate_hz):
    """+-20 ms jitter, 2 % drops: nearly all predictions there and close to the 10 Hz path."""
    from lc_predictor.road.map_stream import map_stream
    table, road, _, reference = case
    messages = list(map_stream(table, road, rate_hz, seed=3))
    stats, result = _compare(case, iter(messages))
    assert stats['missing'] + stats['extra'] <= 0.005 * stats['reference'], stats
    # a track's grid frame is missing or extra only next to a lost message (the grid time lies
    # nearer to the received message on the other side of the loss, which lacks or has it)
    stamps = np.array([stamp for stamp, _ in messages])
    ours = result.predictions
    differ = (set(zip(reference.vehicle_id.tolist(), reference.frame.tolist()))
              ^ set(zip(ours.vehicle_id.tolist(), ours.frame.tolist())))
    for _, frame in differ:
        t = frame * 0.1
        assert stamps[stamps >= t].min() - stamps[stamps < t].max() > 1.5 / rate_hz, frame
    assert stats['share_within'] >= 0.94, stats
    assert stats['dp_p50'] <= 1e-3, stats
    assert result.resampling.rate_ok and not result.resampling.dropped
    assert result.conversion.dropped == {}
