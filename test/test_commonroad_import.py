"""Tests of the CommonRoad importer: a hand-built scenario, then the real US-101 dev set."""

from __future__ import annotations

import math

from commonroad.common.common_lanelet import LaneletType
from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
from commonroad.common.util import FileFormat
from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
from commonroad.planning.planning_problem import PlanningProblemSet
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import Lanelet
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
from commonroad.scenario.scenario import Scenario, ScenarioID
from commonroad.scenario.state import ExtendedPMState, InitialState
from commonroad.scenario.trajectory import Trajectory
from conftest import require_shared
from lc_predictor.traffic.commonroad_import import (import_recordings, load_dev_set,
                                                    RECORDING_ID_FACTOR, REUSE_ID_FACTOR)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M
import numpy as np
import pytest

W = LANE_WIDTH_M
HEADING = math.radians(-40.0)  # the road runs south-east, like US-101 in these files
ALONG = np.array([math.cos(HEADING), math.sin(HEADING)])
RIGHT = np.array([ALONG[1], -ALONG[0]])
ORIGIN = np.array([-30.0, 20.0])  # left road edge at the start of the road
SPEED = 20.0
LENGTH, WIDTH_CAR = 4.0, 2.0
STEPS = 41  # frames 0..40
CHANGE_FROM, CHANGE_TO = 10, 31  # lane 1 -> 2, crossing the marking between frames 20 and 21


def _xy(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Return global points at road coordinates u (along) and w (right of the left edge)."""
    return ORIGIN + np.outer(u, ALONG) + np.outer(w, RIGHT)


def _lanelet(lane: int, u0: float, u1: float, lanelet_id: int, **links) -> Lanelet:
    """Return a straight lanelet of lane ``lane`` (1 = leftmost) from u0 to u1."""
    u = np.linspace(u0, u1, 5)
    return Lanelet(_xy(u, np.full(5, (lane - 1) * W)), _xy(u, np.full(5, (lane - 0.5) * W)),
                   _xy(u, np.full(5, lane * W)), lanelet_id,
                   lanelet_type={LaneletType.HIGHWAY}, **links)


def _network() -> list[Lanelet]:
    """Return 3 lanes of two lanelets each (ids 10*lane + 1, 10*lane + 2), 0-60-200 m."""
    lanelets = []
    for lane in (1, 2, 3):
        for part, (u0, u1) in enumerate(((0.0, 60.0), (60.0, 200.0)), start=1):
            lid = 10 * lane + part
            links = {'predecessor': [lid - 1] if part == 2 else [],
                     'successor': [lid + 1] if part == 1 else []}
            if lane > 1 and not (lane == 3 and part == 1):  # like the data: one link missing
                links.update(adjacent_left=lid - 10, adjacent_left_same_direction=True)
            if lane < 3 and not (lane == 2 and part == 1):
                links.update(adjacent_right=lid + 10, adjacent_right_same_direction=True)
            lanelets.append(_lanelet(lane, u0, u1, lid, **links))
    return lanelets


def _changer_path() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return u, w of the centre and the orientation of the car that changes lane 1 -> 2."""
    frames = np.arange(STEPS)
    u = 10.0 + SPEED * FRAME_PERIOD_S * frames
    ramp = np.clip((frames - CHANGE_FROM) / (CHANGE_TO - CHANGE_FROM), 0.0, 1.0)
    w = (0.5 + ramp) * W
    lateral_speed = np.where((frames > CHANGE_FROM) & (frames <= CHANGE_TO),
                             W / ((CHANGE_TO - CHANGE_FROM) * FRAME_PERIOD_S), 0.0)
    return u, w, HEADING - np.arctan2(lateral_speed, SPEED)


def _obstacle(obstacle_id: int, u: np.ndarray, w: np.ndarray,
              orientation: np.ndarray) -> DynamicObstacle:
    """Return a car whose centre follows (u, w) with the given orientation, speed along road 20."""
    xy = _xy(u, w)
    velocity = SPEED / np.cos(orientation - HEADING)
    states = [ExtendedPMState(time_step=i, position=xy[i], velocity=float(velocity[i]),
                              orientation=float(orientation[i]), acceleration=0.0)
              for i in range(1, len(u))]
    shape = RectObstacleShape(width=WIDTH_CAR, length=LENGTH)
    initial = InitialState(time_step=0, position=xy[0], orientation=float(orientation[0]),
                           velocity=float(velocity[0]), acceleration=0.0, yaw_rate=0.0,
                           slip_angle=0.0)
    return DynamicObstacle(obstacle_id, ObstacleType.CAR, shape, initial,
                           TrajectoryPrediction(Trajectory(1, states), shape))


def _write(path, obstacles: list[DynamicObstacle]) -> None:
    """Write the test network and obstacles as a CommonRoad XML file."""
    scenario = Scenario(FRAME_PERIOD_S, ScenarioID(country_id='ZAM', map_name='Test'))
    scenario.add_objects(_network())
    scenario.add_objects(obstacles)
    CommonRoadFileWriter(scenario, PlanningProblemSet(), 'test', 'test', 'test', set(),
                         file_format=FileFormat.XML).write_to_file(
        str(path), OverwriteExistingFile.ALWAYS)


@pytest.fixture(scope='module')
def synthetic_folder(tmp_path_factory):
    """Write two variants of recording 7 and return their folder."""
    folder = tmp_path_factory.mktemp('commonroad')
    u, w, heading = _changer_path()
    straight = np.full(STEPS, HEADING)
    keeper = (u[:30] + 15.0, np.full(30, 2.5 * W), straight[:30])  # lane 3, frames 0..29
    other = (u[:20] - 5.0, np.full(20, 1.5 * W), straight[:20])  # lane 2, reuses id 1
    # variant 1: changer (id 1) and keeper (id 2); variant 2: changer again as id 5 (ids need
    # not match) and a different car that reuses id 1; the keeper is its planning problem
    _write(folder / 'ZAM_Test-7_1_T-1.xml', [_obstacle(1, u, w, heading), _obstacle(2, *keeper)])
    _write(folder / 'ZAM_Test-7_2_T-1.xml', [_obstacle(5, u, w, heading), _obstacle(1, *other)])
    return folder


@pytest.fixture(scope='module')
def synthetic(synthetic_folder):
    """Import the synthetic variants without smoothing, so that values are exact."""
    return import_recordings(synthetic_folder, smooth=False)


def test_synthetic_recording_is_merged_over_variants(synthetic):
    """Two variants of one recording give one recording with each real car once."""
    assert len(synthetic) == 1
    rec = synthetic[0]
    assert rec.name == 'ZAM_Test-7'
    assert rec.lane_count == 3
    assert rec.source_files == ('ZAM_Test-7_1_T-1.xml', 'ZAM_Test-7_2_T-1.xml')
    base = 7 * RECORDING_ID_FACTOR
    ids = np.unique(rec.trajectories.vehicle_id)
    assert ids.tolist() == [base + 1, base + 2, base + REUSE_ID_FACTOR + 1]


def test_synthetic_projection_is_exact(synthetic):
    """s, d, lane, v and vd of the lane-changing car follow from its road coordinates."""
    traj = synthetic[0].trajectories
    rows = traj.vehicle_id == 7 * RECORDING_ID_FACTOR + 1
    u, w, heading = _changer_path()
    np.testing.assert_array_equal(traj.frame[rows], np.arange(STEPS))
    np.testing.assert_allclose(traj.time_s[rows], np.arange(STEPS) * FRAME_PERIOD_S)
    # s of the front bumper along lane 1's centreline, d of the centre from the left edge
    expected_s = u + 0.5 * LENGTH * np.cos(heading - HEADING)
    np.testing.assert_allclose(traj.s[rows], expected_s, atol=1e-3)
    np.testing.assert_allclose(traj.d[rows], w, atol=1e-3)
    expected_lane = np.where(np.arange(STEPS) <= 20, 1, 2)
    np.testing.assert_array_equal(traj.lane[rows], expected_lane)
    np.testing.assert_allclose(traj.v[rows], SPEED, atol=1e-3)
    lateral = W / ((CHANGE_TO - CHANGE_FROM) * FRAME_PERIOD_S)
    np.testing.assert_allclose(traj.vd[rows][CHANGE_FROM + 1:CHANGE_TO], lateral, atol=1e-2)
    np.testing.assert_allclose(traj.vd[rows][:CHANGE_FROM], 0.0, atol=1e-2)
    assert np.all(traj.length[rows] == LENGTH) and np.all(traj.width[rows] == WIDTH_CAR)


def test_synthetic_successor_lanelet_is_not_a_lane_change(synthetic):
    """The keeper crosses from lanelet 31 into 32 (u = 60 m) and stays in lane 3."""
    traj = synthetic[0].trajectories
    rows = traj.vehicle_id == 7 * RECORDING_ID_FACTOR + 2
    assert traj.s[rows].min() < 60.0 < traj.s[rows].max()
    assert np.all(traj.lane[rows] == 3)
    np.testing.assert_allclose(traj.d[rows], 2.5 * W, atol=1e-3)


def test_synthetic_smoothing_keeps_straight_motion(synthetic_folder):
    """Smoothing (the default) keeps s, d, v of uniform motion and the raw lanes."""
    traj = import_recordings(synthetic_folder)[0].trajectories
    rows = traj.vehicle_id == 7 * RECORDING_ID_FACTOR + 2
    u = 10.0 + SPEED * FRAME_PERIOD_S * np.arange(30) + 15.0
    np.testing.assert_allclose(traj.s[rows], u + 0.5 * LENGTH, atol=1e-3)
    np.testing.assert_allclose(traj.d[rows], 2.5 * W, atol=1e-3)
    np.testing.assert_allclose(traj.v[rows], SPEED, atol=1e-2)
    np.testing.assert_allclose(traj.vd[rows], 0.0, atol=1e-2)
    changer = traj.vehicle_id == 7 * RECORDING_ID_FACTOR + 1
    np.testing.assert_array_equal(traj.lane[changer], np.where(np.arange(STEPS) <= 20, 1, 2))


@pytest.fixture(scope='module')
def dev_set():
    """Import the real dev set (cached after the first run)."""
    require_shared('commonroad', 'commonroad_us101_dev.tar.xz')
    return load_dev_set()


def test_dev_set_imports(dev_set):
    """All 48 files of the 17 recordings are read; ids are unique across recordings."""
    assert len(dev_set) == 17
    assert sum(len(rec.source_files) for rec in dev_set) == 48
    ids = [np.unique(rec.trajectories.vehicle_id) for rec in dev_set]
    assert len(np.unique(np.concatenate(ids))) == sum(len(i) for i in ids)


def test_dev_set_lanes_and_d_agree(dev_set):
    """Lanes lie in 1..lane_count; smoothed d leaves its lane's band only near a marking."""
    rows = off = 0
    for rec in dev_set:
        traj = rec.trajectories
        assert traj.lane.min() >= 1 and traj.lane.max() <= rec.lane_count
        band = np.clip(np.floor(traj.d / LANE_WIDTH_M).astype(int) + 1, 1, rec.lane_count)
        outside = band != traj.lane
        marking = np.round(traj.d[outside] / LANE_WIDTH_M) * LANE_WIDTH_M
        assert np.all(np.abs(traj.d[outside] - marking) < 0.3)
        rows += len(traj)
        off += int(np.count_nonzero(outside))
        assert np.all(np.isfinite(traj.s)) and np.all(np.isfinite(traj.vd))
    assert off < 0.01 * rows


def test_dev_set_raw_d_lies_in_its_lane(dev_set):
    """Unsmoothed, d is exactly in its lane's band; the lanes are those of the smoothed set."""
    raw = load_dev_set(smooth=False)
    for rec, smoothed in zip(raw, dev_set):
        traj = rec.trajectories
        band = np.clip(np.floor(traj.d / LANE_WIDTH_M).astype(int) + 1, 1, rec.lane_count)
        np.testing.assert_array_equal(band, traj.lane)
        np.testing.assert_array_equal(traj.lane, smoothed.trajectories.lane)
        np.testing.assert_array_equal(traj.v_raw, smoothed.trajectories.v_raw)


def test_dev_set_s_increases_for_moving_cars(dev_set):
    """Along every car's track, s never decreases while it moves (v > 1 m/s)."""
    steps = moving = 0
    for rec in dev_set:
        traj = rec.trajectories.sorted_by_vehicle()
        same = np.diff(traj.vehicle_id) == 0
        ds = np.diff(traj.s)[same & (traj.v[1:] > 1.0)]
        assert ds.min() >= 0.0
        steps += ds.size
        moving += int(np.count_nonzero(ds > 0.0))
    assert moving >= 0.999 * steps > 0


def test_dev_set_is_deduplicated(dev_set):
    """Fewer unique cars than obstacles over all variants; README count holds."""
    unique = sum(len(np.unique(rec.trajectories.vehicle_id)) for rec in dev_set)
    # 961 over dev + acceptance in the README; the dev set holds 641 of them
    assert unique == 641
    for rec in dev_set:
        traj = rec.trajectories
        key = np.stack([traj.frame, np.round(traj.s, 3), np.round(traj.d, 3)], axis=1)
        assert len(np.unique(key, axis=0)) == len(traj)  # no car imported twice


def test_dev_set_lane_change_counts(dev_set):
    """Lane index steps of +-1 number about as many as the README's lanelet look-ups give."""
    left = right = other = 0
    for rec in dev_set:
        traj = rec.trajectories.sorted_by_vehicle()
        same = np.diff(traj.vehicle_id) == 0
        step = np.diff(traj.lane)[same]
        left += int(np.count_nonzero(step == -1))
        right += int(np.count_nonzero(step == 1))
        other += int(np.count_nonzero(np.abs(step) > 1))
    # dev + acceptance: 73 left and 38 right in the README
    assert other == 0
    assert 35 <= left <= 73 and 15 <= right <= 38
