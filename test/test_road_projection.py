"""Tests of the lane map and its projection: a curved road with an on-ramp, YAML, US-101."""

from __future__ import annotations

import math

from conftest import require_shared
from lc_predictor.road import (from_road_frame, LaneMap, LaneMapError, load_lane_map,
                               MapObjects, RoadProjection, to_object_frame)
from lc_predictor.road.projection import Polyline
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M
import numpy as np
import pytest
import yaml

RADIUS_M = 300.0  # left road edge; the road turns left (counter-clockwise)
WIDTH_M = 3.5  # real lane width, d is expressed in LANE_WIDTH_M lanes
RAMP_DEG = (30.0, 60.0)  # the fourth lane (on the right) begins and ends here
STEP_DEG = 0.05


def _arc(radius: float, start_deg: float, end_deg: float, step: float) -> list[list[float]]:
    """Return an arc of the circle around the origin as [x, y] points."""
    phi = np.radians(np.arange(start_deg, end_deg + 1e-9, step))
    return np.column_stack((radius * np.cos(phi), radius * np.sin(phi))).tolist()


def _lane(lane_id: int, column: int, start: float, end: float, step: float, **links) -> dict:
    """Return one YAML lane entry of column ``column`` (0 = innermost = leftmost)."""
    inner = RADIUS_M + column * WIDTH_M
    return {'id': lane_id, 'left': _arc(inner, start, end, step),
            'right': _arc(inner + WIDTH_M, start, end, step), **links}


def _curved_map(step: float = STEP_DEG) -> dict:
    """Three lanes over 90 degrees (lane 1 in two lanelets) and a ramp lane on the right."""
    return {'format': 'lc_predictor.lane_map', 'version': 1, 'frame_id': 'map', 'lanes': [
        _lane(11, 0, 0.0, 45.0, step, successors=[12], right_neighbour=2),
        _lane(12, 0, 45.0, 90.0, step, right_neighbour=2),
        _lane(2, 1, 0.0, 90.0, step, left_neighbour=11, right_neighbour=3),
        _lane(3, 2, 0.0, 90.0, step, left_neighbour=2, right_neighbour=4),
        _lane(4, 3, *RAMP_DEG, step, left_neighbour=3)]}


@pytest.fixture(scope='module')
def road() -> RoadProjection:
    """Project with the curved map."""
    return RoadProjection(LaneMap.from_dict(_curved_map()))


def _polar(radius: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Return points at radius and angle (degrees)."""
    phi = np.radians(deg)
    return np.column_stack((radius * np.cos(phi), radius * np.sin(phi)))


def test_curved_road_projects_exactly(road):
    """The s along lane 1's centre, d in uniform lanes, the lane and its heading follow the arc."""
    rng = np.random.default_rng(1)
    deg = rng.uniform(2.0, 88.0, 400)
    across = rng.uniform(0.05, 2.95, 400) * WIDTH_M
    in_ramp = (deg > RAMP_DEG[0] + 1.0) & (deg < RAMP_DEG[1] - 1.0)
    across = np.where(in_ramp & (rng.random(400) < 0.3), 3.0 * WIDTH_M + 1.7, across)
    centre = _polar(RADIUS_M + across, deg)
    s, d, lane, heading = road.project(centre, centre)
    np.testing.assert_allclose(s, np.radians(deg) * (RADIUS_M + 0.5 * WIDTH_M), atol=2e-3)
    np.testing.assert_allclose(d, across / WIDTH_M * LANE_WIDTH_M, atol=1e-3)
    np.testing.assert_array_equal(lane, np.floor(across / WIDTH_M).astype(int) + 1)
    expected = np.radians(deg) + math.pi / 2
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - expected))), 0.0, atol=2e-3)


def test_lane_count_follows_the_ramp(road):
    """Three lanes before and after the ramp lane, four beside it; lanes counted from the left."""
    assert road.lane_count == 4
    s = np.radians([10.0, 45.0, 80.0]) * (RADIUS_M + 0.5 * WIDTH_M)
    assert road.lane_count_at(s).tolist() == [3, 4, 3]
    centre = _polar(np.full(2, RADIUS_M + 3.5 * WIDTH_M), np.array([45.0, 80.0]))
    state = road.project_states(centre, np.radians([135.0, 170.0]), np.full(2, 4.0),
                                np.zeros((2, 2)))
    assert state.lane.tolist() == [4, 0]  # in the ramp lane; beyond the road where it ended
    assert state.lane_count.tolist() == [4, 3]


def test_velocity_and_acceleration_in_the_road_frame(road):
    """The v along the lane, vd the rate of d (scaled to uniform lanes), a along the lane."""
    deg = np.array([20.0, 70.0])
    centre = _polar(np.full(2, RADIUS_M + 1.5 * WIDTH_M), deg)
    phi = np.radians(deg)
    tangent = np.column_stack((-np.sin(phi), np.cos(phi)))
    outward = np.column_stack((np.cos(phi), np.sin(phi)))  # to the right of the driving direction
    velocity = 25.0 * tangent + 0.8 * outward
    state = road.project_states(centre, phi + math.pi / 2, np.full(2, 4.0), velocity,
                                -2.0 * tangent)
    np.testing.assert_allclose(state.v, 25.0, atol=1e-3)
    np.testing.assert_allclose(state.vd, 0.8 * LANE_WIDTH_M / WIDTH_M, atol=1e-3)
    np.testing.assert_allclose(state.a, -2.0, atol=1e-3)


def test_polyline_projection_is_continuous_around_bends():
    """Far from a kinked line s still grows smoothly and point_at inverts project."""
    line = Polyline(np.array([[0.0, 0.0], [10.0, 0.0], [20.0, -1.0], [30.0, -1.0]]))
    points = np.column_stack((np.linspace(-5.0, 35.0, 801), np.full(801, -40.0)))
    s, o, _ = line.project(points)
    steps = np.diff(s)
    assert steps.min() > 0.5 * steps.max()  # plain nearest-segment projection sticks (step 0)
    np.testing.assert_allclose(line.point_at(s, o), points, atol=1e-9)


def test_map_objects_round_trip_and_drops(road):
    """from_road_frame inverts to_object_frame; off-road, oncoming and NaN objects are dropped."""
    n = 6
    frame = ObjectFrame(ids=np.arange(n), is_host=np.zeros(n, bool),
                        s=np.linspace(50.0, 400.0, n), d=np.array([1.0, 5.0, 9.0, 2.0, 6.0, 10.5]),
                        v=np.linspace(20.0, 30.0, n), vd=np.linspace(-0.5, 0.5, n),
                        has_vd=np.ones(n, bool), a=np.linspace(-1.0, 1.0, n),
                        has_a=np.ones(n, bool), length=np.full(n, 4.6), width=np.full(n, 1.9),
                        lane=np.array([1, 2, 3, 1, 2, 3]))
    objects = from_road_frame(road, frame)
    back, report = to_object_frame(objects, road)
    assert report.dropped == {} and len(back) == n
    for name in ('s', 'd', 'v', 'vd', 'a'):
        np.testing.assert_allclose(getattr(back, name), getattr(frame, name), atol=1e-6)
    np.testing.assert_array_equal(back.lane, frame.lane)
    bad = objects.select(np.arange(4))
    bad.x[0] += 200.0  # far off the road
    bad.vx[1], bad.vy[1] = -bad.vx[1], -bad.vy[1]  # oncoming
    bad.yaw[2] = np.nan
    kept, report = to_object_frame(bad, road)
    assert kept.ids.tolist() == [3]
    assert report.dropped == {'off the road': 1, 'against the driving direction': 1,
                              'non-finite pose or velocity': 1}


def test_yaml_file_and_errors(tmp_path):
    """The documented YAML format loads; malformed files raise LaneMapError with a reason."""
    path = tmp_path / 'road.yaml'
    path.write_text(yaml.safe_dump(_curved_map(step=1.0)))
    lane_map = load_lane_map(path)
    assert [p.lane_ids for p in lane_map.pieces()] == [(11, 12), (2,), (3,), (4,)]
    assert [p.column for p in lane_map.pieces()] == [0, 1, 2, 3]
    bad = _curved_map(step=1.0)
    bad['lanes'][1]['successors'] = [99]
    with pytest.raises(LaneMapError, match='unknown lane 99'):
        LaneMap.from_dict(bad)
    bad = _curved_map(step=1.0)
    bad['lanes'][3]['left_neighbour'] = 11  # lane 3 cannot be right of lane 1 and of lane 2
    with pytest.raises(LaneMapError, match='disagree'):
        LaneMap.from_dict(bad).pieces()
    with pytest.raises(LaneMapError, match='format'):
        LaneMap.from_dict({'lanes': []})
    (tmp_path / 'road.txt').write_text('x')
    with pytest.raises(LaneMapError, match='expected a CommonRoad'):
        load_lane_map(tmp_path / 'road.txt')


def test_us101_lanes_agree_with_commonroad_lookups():
    """On real US-101 lanelets the projected lane is the chain of the lanelet holding the car."""
    from commonroad.common.file_reader import CommonRoadFileReader
    from lc_predictor.shared_data import shared_file
    from lc_predictor.traffic.commonroad_import import DEV_TARBALL, unpack
    require_shared(*DEV_TARBALL)
    folder = unpack(shared_file(*DEV_TARBALL))
    checked = agree = 0
    for path in sorted(folder.glob('*_T-1.xml'))[::12]:
        scenario, _ = CommonRoadFileReader(str(path)).open()
        network = scenario.lanelet_network
        road = RoadProjection(LaneMap.from_lanelet_network(network))
        rank_of = {}
        for piece in road.profiles:
            for lanelet in piece.lane_ids:
                rank_of[lanelet] = piece.column + 1  # no lane begins on the left here
        for obstacle in scenario.dynamic_obstacles[:20]:
            states = obstacle.prediction.trajectory.state_list[::5]
            xy = np.array([st.position for st in states])
            found = network.find_lanelet_by_position(list(xy))
            _, _, lane, _ = road.project(xy, xy)
            for ids, got in zip(found, lane):
                if len(ids) == 1:
                    checked += 1
                    agree += rank_of[ids[0]] == got
    assert checked > 500
    assert agree / checked >= 0.995


def test_map_input_projects_and_resamples_a_jittered_20hz_stream(road):
    """A car driving lane 2 of the curve at 25 m/s, sent at 20 Hz: s on the grid as analytic."""
    from lc_predictor.road import MapInput
    radius = RADIUS_M + 1.5 * WIDTH_M
    speed = 25.0
    rng = np.random.default_rng(4)
    stamps = 1.0 + np.arange(0.0, 4.0, 0.05) + rng.uniform(-0.02, 0.02, 80)
    adapter = MapInput(road)
    grid = []
    for t in stamps:
        phi = np.array([speed * t / radius + np.radians(5.0)])
        xy = _polar(np.array([radius]), np.degrees(phi))
        yaw = phi + math.pi / 2
        objects = MapObjects(ids=[7, 8], is_host=[False, False], x=[xy[0, 0], 1e4],
                             y=[xy[0, 1], 1e4], yaw=[yaw[0], 0.0],
                             vx=[-speed * np.sin(phi[0]), 0.0], vy=[speed * np.cos(phi[0]), 0.0],
                             has_acceleration=[False, False], ax=[0.0, 0.0], ay=[0.0, 0.0],
                             length=[4.0, 4.0], width=[1.8, 1.8])
        grid += adapter.push(float(t), objects)
    times = np.array([t for t, _ in grid])
    np.testing.assert_allclose(np.diff(times), FRAME_PERIOD_S)
    assert times[-1] <= stamps[-1] and len(grid) == round((times[-1] - times[0]) / 0.1) + 1
    s = np.array([frame.s[0] for _, frame in grid])
    reference_radius = RADIUS_M + 0.5 * WIDTH_M
    expected = (speed * times / radius + np.radians(5.0)) * reference_radius
    # s of the front bumper: 2 m ahead along the lane, scaled onto the reference radius
    expected += 2.0 * reference_radius / radius
    np.testing.assert_allclose(s[1:], expected[1:], atol=5e-3)
    assert all(frame.lane.tolist() == [2] for _, frame in grid)
    np.testing.assert_allclose([frame.v[0] for _, frame in grid], speed, atol=1e-3)
    assert adapter.conversion.dropped == {'off the road': len(stamps)}
    assert adapter.resampler.report.rate_ok


def test_rate_of_lateral_speed_takes_the_turning_lane_into_account(road):
    """
    The rate of vd (ad): a car that follows the bend (centripetal acceleration) has ad = 0.

    On the 300 m arc the lane's normal turns with the car; the acceleration to the right
    alone would give ad = -v^2 / r (2 m/s^2 at 25 m/s). A lateral push of 0.6 m/s^2 outward
    on top of the centripetal one is ad = 0.6 scaled to uniform lanes.
    """
    deg = np.array([20.0, 70.0])
    radius = RADIUS_M + 1.5 * WIDTH_M
    centre = _polar(np.full(2, radius), deg)
    phi = np.radians(deg)
    tangent = np.column_stack((-np.sin(phi), np.cos(phi)))
    outward = np.column_stack((np.cos(phi), np.sin(phi)))
    centripetal = -(25.0 ** 2 / radius) * outward
    for push in (0.0, 0.6):
        state = road.project_states(centre, phi + math.pi / 2, np.full(2, 4.0), 25.0 * tangent,
                                    centripetal + push * outward)
        np.testing.assert_allclose(state.ad, push * LANE_WIDTH_M / WIDTH_M, atol=0.02)
    state = road.project_states(centre, phi + math.pi / 2, np.full(2, 4.0), 25.0 * tangent)
    assert np.isnan(state.ad).all()  # no acceleration given: unknown


def test_map_objects_carry_the_rate_of_lateral_speed_only_with_an_acceleration(road):
    """to_object_frame gives ad where has_acceleration, NaN elsewhere; road frames NaN too."""
    deg = np.array([20.0, 70.0])
    radius = RADIUS_M + 1.5 * WIDTH_M
    centre = _polar(np.full(2, radius), deg)
    phi = np.radians(deg)
    velocity = 25.0 * np.column_stack((-np.sin(phi), np.cos(phi)))
    acceleration = -(25.0 ** 2 / radius) * np.column_stack((np.cos(phi), np.sin(phi)))
    objects = MapObjects(ids=[1, 2], is_host=[False, False], x=centre[:, 0], y=centre[:, 1],
                         yaw=phi + math.pi / 2, vx=velocity[:, 0], vy=velocity[:, 1],
                         has_acceleration=[True, False], ax=acceleration[:, 0],
                         ay=acceleration[:, 1], length=[4.0, 4.0], width=[1.8, 1.8])
    frame, _ = to_object_frame(objects, road)
    assert abs(frame.ad[0]) < 0.02 and np.isnan(frame.ad[1])
    assert np.isnan(ObjectFrame(ids=[1], is_host=[False], s=[0.0], d=[1.0], v=[1.0], vd=[0.0],
                                has_vd=[True], a=[0.0], has_a=[True], length=[4.0],
                                width=[1.8], lane=[1]).ad).all()


def test_lane_headings_are_smoothed_over_the_zig_zag_of_mapped_centre_lines():
    """
    Centimetre zig-zag of the mapped bounds does not reach the heading; a real bend does.

    A straight road whose bounds zig-zag by +-2 cm every metre: raw headings from 1 m pieces
    swing by about 0.02 rad (0.5 m/s of lateral speed at 25 m/s); smoothed over 40 m they
    stay within 2 mrad. On the 300 m arc the smoothed heading is still exact.
    """
    x = np.arange(0.0, 301.0, 1.0)
    wiggle = 0.02 * (-1.0) ** np.arange(x.size)

    def lanes() -> dict:
        return {'format': 'lc_predictor.lane_map', 'version': 1, 'frame_id': 'map', 'lanes': [
            {'id': 1, 'left': np.column_stack((x, wiggle)).tolist(),
             'right': np.column_stack((x, wiggle - WIDTH_M)).tolist()}]}

    raw = RoadProjection(LaneMap.from_dict(lanes()), heading_window_m=0.0)
    smooth = RoadProjection(LaneMap.from_dict(lanes()))
    points = np.column_stack((np.linspace(30.0, 270.0, 500), np.full(500, -0.5 * WIDTH_M)))
    assert np.abs(raw.project(points, points)[3]).max() > 0.01
    assert np.abs(smooth.project(points, points)[3]).max() < 2e-3
    curved = RoadProjection(LaneMap.from_dict(_curved_map()))
    deg = np.linspace(5.0, 85.0, 200)
    centre = _polar(np.full(200, RADIUS_M + 1.5 * WIDTH_M), deg)
    heading = curved.project(centre, centre)[3]
    expected = np.radians(deg) + math.pi / 2
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - expected))), 0.0, atol=2e-3)


@pytest.mark.parametrize('cubic', [True, False])
def test_the_stream_accelerations_are_the_rates_of_its_velocities(cubic):
    """map_stream's acceleration is the derivative of its own velocity path, ends included."""
    from lc_predictor.road.map_stream import _interpolate, _rate
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    f = np.array([1.0, 1.3, 1.2, 1.6, 2.5])
    at = np.linspace(-0.04, 0.44, 97)
    h = 1e-6
    numeric = (_interpolate(t, f, at + h, cubic) - _interpolate(t, f, at - h, cubic)) / (2 * h)
    inside = np.min(np.abs(at[:, None] - t[None, :]), axis=1) > 2 * h  # not on a kink
    np.testing.assert_allclose(_rate(t, f, at, cubic)[inside], numeric[inside], atol=1e-5)
