"""
Left/right lane existence from each object's own lane count, with the fixed count as fallback.

A road-frame input has no lane count per object: its neighbourhoods must stay those of the fixed
``lane_count`` bit for bit (the bundled bag, through the adapter stage as the nodes run it and
as the offline tables are built). A map-frame input projected on a YAML lane map with a lane
that begins and ends (an on-ramp lane from 300 m that drops at 700 m) carries the lane count at
each object's position, and the right-lane flag of a car in the lane beside it follows the map.
"""

from __future__ import annotations

from dataclasses import fields, replace
import hashlib
from pathlib import Path

from lc_predictor.bag.convert import read_bag, read_traffic_bag
from lc_predictor.nodes.conversions import objects_from_msg, stamp_seconds
from lc_predictor.road import load_lane_map, MapInput, MapObjects, RoadProjection
from lc_predictor.road.map_objects import to_object_frame
from lc_predictor.road.resampling import GridResampler
from lc_predictor.stages import AdapterSettings
from lc_predictor.stages.adapter import AdapterStage
from lc_predictor.traffic.neighbourhood import (build_neighbourhoods, LEFT_FOLLOWING,
                                                LEFT_PRECEDING, Neighbourhoods)
from lc_predictor.traffic.tracked_objects import LaneGeometry, sanitize_objects
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest
import yaml

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'sumo_i80_demo'
WIDTH_M = 3.66
RAMP_FROM_M, RAMP_TO_M = 300.0, 700.0  # where lane 3 exists (x of the map = s of the road)
# sha256 (first 16 hex) of the bundled bag's neighbourhoods with lane_count 6, computed with
# the code before per-object lane counts (commit adbd5a0): the fixed-count result, unchanged
OFFLINE_BAG_DIGEST = '04ce16dd74807c4a'


def _digest(tables: list[Neighbourhoods]) -> str:
    """Return a digest of every field (name, dtype, bytes) of the tables, in order."""
    h = hashlib.sha256()
    for nbh in tables:
        for f in fields(nbh):
            column = np.ascontiguousarray(getattr(nbh, f.name))
            h.update(f.name.encode())
            h.update(str(column.dtype).encode())
            h.update(column.tobytes())
    return h.hexdigest()[:16]


def _assert_same(a: list[Neighbourhoods], b: list[Neighbourhoods]) -> None:
    """Assert two lists of neighbourhoods are equal field by field, dtypes included."""
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for f in fields(x):
            u, v = getattr(x, f.name), getattr(y, f.name)
            assert u.dtype == v.dtype, f.name
            np.testing.assert_array_equal(u, v, err_msg=f.name)


def _stage_neighbourhoods(messages, *, lane_count: int | None, resample: bool
                          ) -> list[Neighbourhoods]:
    """Run road-frame messages through the adapter stage; optionally set every lane count."""
    stage = AdapterStage(AdapterSettings(LaneGeometry()),
                         resampler=GridResampler() if resample else None)
    out = []
    for time_s, objects in messages:
        if lane_count is not None:
            objects = replace(objects, lane_count=np.full(len(objects), lane_count))
        out += [o.neighbourhoods for o in stage.step(objects, time_s).outputs]
    return out


def test_road_frame_bag_neighbourhoods_are_those_of_the_fixed_count():
    messages = [(stamp_seconds(m.header), objects_from_msg(m))
                for _, _, m in read_bag(BAG, ['/tracked_objects'])]
    assert len(messages) == 400
    assert all((objects.lane_count == 0).all() for _, objects in messages)
    for resample in (False, True):
        unknown = _stage_neighbourhoods(messages, lane_count=None, resample=resample)
        fixed = _stage_neighbourhoods(messages, lane_count=6, resample=resample)
        _assert_same(unknown, fixed)
        # a different count per object does change the flags: the comparison can fail
        five = _stage_neighbourhoods(messages, lane_count=5, resample=resample)
        assert sum(int(np.count_nonzero(a.right_lane_exists != b.right_lane_exists))
                   for a, b in zip(unknown, five)) > 100
    traj, _ = read_traffic_bag(BAG)
    offline = build_neighbourhoods(traj, 6)
    assert _digest([offline]) == OFFLINE_BAG_DIGEST
    _assert_same([offline], [build_neighbourhoods(traj, 6, lane_counts=np.zeros(len(traj)))])
    _assert_same([offline], [build_neighbourhoods(traj, 6, lane_counts=np.full(len(traj), 6))])
    np.testing.assert_array_equal(offline.right_lane_exists,
                                  offline.lane[:, 0] < 6)


def test_per_row_lane_counts_are_checked():
    traj, _ = read_traffic_bag(BAG)
    part = traj.select(np.arange(50))
    with pytest.raises(ValueError, match='lane_counts has 49 entries for 50 rows'):
        build_neighbourhoods(part, 6, lane_counts=np.ones(49))
    with pytest.raises(ValueError, match='must not be negative'):
        build_neighbourhoods(part, 6, lane_counts=np.full(50, -1))


def _ramp_map(path: Path) -> RoadProjection:
    """Write two lanes 0-1000 m along x and a third on their right from 300 to 700 m."""
    def lane(k: int, start: float, end: float) -> dict:
        left, right = (2 - k) * WIDTH_M, (1 - k) * WIDTH_M
        return {'id': k + 1, 'left': [[start, left], [end, left]],
                'right': [[start, right], [end, right]],
                'left_neighbour': k if k else None,
                'right_neighbour': k + 2 if k < 2 else None}
    path.write_text(yaml.safe_dump({'format': 'lc_predictor.lane_map', 'version': 1,
                                    'frame_id': 'map',
                                    'lanes': [lane(0, 0.0, 1000.0), lane(1, 0.0, 1000.0),
                                              lane(2, RAMP_FROM_M, RAMP_TO_M)]}))
    return RoadProjection(load_lane_map(path))


def _cars(x: list[float], lane: list[int]) -> MapObjects:
    """Cars at x (m) in lanes 1-3 of the ramp map, driving along x at 25 m/s."""
    n = len(x)
    y = (2.5 - np.asarray(lane, dtype=np.float64)) * WIDTH_M
    return MapObjects(ids=np.arange(1, n + 1), is_host=np.zeros(n, bool), x=x, y=y,
                      yaw=np.zeros(n), vx=np.full(n, 25.0), vy=np.zeros(n),
                      has_acceleration=np.zeros(n, bool), ax=np.zeros(n), ay=np.zeros(n),
                      length=np.full(n, 4.5), width=np.full(n, 1.8))


def test_projection_gives_the_lane_count_at_each_object(tmp_path):
    road = _ramp_map(tmp_path / 'ramp.yaml')
    assert road.lane_count == 3
    frame, report = to_object_frame(_cars([150.0, 500.0, 500.0, 900.0], [2, 2, 3, 2]), road)
    assert report.kept == 4
    np.testing.assert_array_equal(frame.lane, [2, 2, 3, 2])
    np.testing.assert_array_equal(frame.lane_count, [2, 3, 3, 2])
    sane, _ = sanitize_objects(frame, LaneGeometry(lane_count=3, ramp_lanes=0))
    np.testing.assert_array_equal(sane.lane_count, [2, 3, 3, 2])


def test_right_lane_flag_follows_the_lane_map(tmp_path):
    """A car in lane 2 for 36 s at 20 Hz (jittered): a lane on its right only beside the ramp."""
    road = _ramp_map(tmp_path / 'ramp.yaml')
    rng = np.random.default_rng(3)
    stamps = 10.0 + 0.05 * np.arange(720) + rng.uniform(-0.02, 0.02, 720)
    geometry = LaneGeometry(lane_count=3, ramp_lanes=0)
    map_input = MapInput(road)
    stage = AdapterStage(AdapterSettings(geometry))
    s, right, left, count = [], [], [], []
    for stamp in stamps:
        x = 30.0 + 25.0 * (stamp - 10.0)
        for time_s, grid in map_input.push(float(stamp), _cars([x, x - 30.0], [2, 1])):
            for out in stage.step(grid, time_s).outputs:
                nbh = out.neighbourhoods
                row = int(np.flatnonzero(nbh.target_id == 1)[0])
                s.append(nbh.s[row, 0])
                right.append(bool(nbh.right_lane_exists[row]))
                left.append(bool(nbh.left_lane_exists[row]))
                count.append(int(out.objects.lane_count[out.objects.ids == 1][0]))
    s, right = np.array(s), np.array(right)
    centre = s - 2.25
    assert len(s) > 300 and centre.min() < RAMP_FROM_M - 50 and centre.max() > RAMP_TO_M + 50
    assert all(left)
    beside = (centre > RAMP_FROM_M + 3.0) & (centre < RAMP_TO_M - 3.0)
    away = (centre < RAMP_FROM_M - 3.0) | (centre > RAMP_TO_M + 3.0)
    assert right[beside].all() and beside.sum() > 100
    assert not right[away].any() and away.sum() > 100
    np.testing.assert_array_equal(np.array(count)[beside | away], np.where(beside, 3, 2)[
        beside | away])
    # the fixed count of the geometry alone would claim a lane on the right everywhere
    fixed = AdapterStage(AdapterSettings(geometry))
    frame, _ = to_object_frame(_cars([150.0, 120.0], [2, 1]), road)
    nbh = fixed.step(replace(frame, lane_count=np.zeros(2, np.int64)), 1.0).outputs[0]
    assert nbh.neighbourhoods.right_lane_exists[nbh.neighbourhoods.target_id == 1].all()


def test_on_ramp_car_has_the_lane_on_its_left_and_none_on_its_right(tmp_path):
    road = _ramp_map(tmp_path / 'ramp.yaml')
    frame, _ = to_object_frame(_cars([500.0, 530.0, 470.0], [3, 2, 2]), road)
    nbh = AdapterStage(AdapterSettings(LaneGeometry(lane_count=3, ramp_lanes=0))).step(
        frame, 1.0).outputs[0].neighbourhoods
    row = int(np.flatnonzero(nbh.target_id == 1)[0])
    assert nbh.left_lane_exists[row] and not nbh.right_lane_exists[row]
    assert nbh.ids[row, LEFT_PRECEDING] == 2 and nbh.ids[row, LEFT_FOLLOWING] == 3


def test_a_table_with_per_row_counts_from_the_map(tmp_path):
    """build_neighbourhoods alone: rows of one frame with counts 2 and 3 (the offline form)."""
    n = 3
    traj = Trajectories(vehicle_id=np.arange(1, n + 1), frame=np.zeros(n, np.int64),
                        time_s=np.zeros(n), s=[150.0, 500.0, 900.0],
                        d=np.full(n, 1.5 * WIDTH_M), v=np.full(n, 25.0), a=np.zeros(n),
                        length=np.full(n, 4.5), width=np.full(n, 1.8), lane=np.full(n, 2))
    nbh = build_neighbourhoods(traj, 3, lane_counts=[2, 3, 0])
    np.testing.assert_array_equal(nbh.right_lane_exists, [False, True, True])
    np.testing.assert_array_equal(nbh.left_lane_exists, [True, True, True])


def test_offline_rows_can_carry_the_maps_lane_counts():
    """objects_of (predict_traffic's messages): per-row counts reach the objects, else 0."""
    from lc_predictor.offline_pipeline import objects_of
    traj, _ = read_traffic_bag(BAG)
    rows = np.flatnonzero(traj.frame == traj.frame.min())
    counts = np.arange(len(traj)) % 3 + 4
    np.testing.assert_array_equal(objects_of(traj, rows, counts).lane_count, counts[rows])
    assert (objects_of(traj, rows).lane_count == 0).all()


def test_resampler_takes_the_lane_count_of_the_sample_nearer_in_time(tmp_path):
    """Between a sample with 2 lanes and one with 3, a grid frame gets the nearer one's count."""
    road = _ramp_map(tmp_path / 'ramp.yaml')
    for before_s, after_s, want in ((0.07, 0.12, 3), (0.09, 0.16, 2)):
        resampler = GridResampler()
        out = []
        for stamp, x in ((before_s, 295.0), (after_s, 305.0)):
            frame, _ = to_object_frame(_cars([x], [2]), road)
            out += resampler.push(stamp, frame)
        assert [k for k, _ in out] == [1]
        assert out[0][1].lane_count.tolist() == [want]
