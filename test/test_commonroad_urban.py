"""Per-lanelet import of branching lanelet networks (NGSIM urban arterials)."""

from types import SimpleNamespace

from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_KEEP
from lc_predictor.model.sources import dataset_from_recordings
from lc_predictor.traffic.commonroad_import import (check_unique_vehicle_ids,
                                                    RECORDING_ID_FACTOR, RoadFrame,
                                                    SITE_ID_FACTOR)
from lc_predictor.traffic.commonroad_urban import build_recordings, urban_site, UrbanRoads
from lc_predictor.traffic.labels import lane_change_events
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M
import numpy as np
import pytest

WIDTH = 3.5  # lanelet width of the synthetic network (m), not LANE_WIDTH_M on purpose


def _lanelet(lanelet_id: int, centre: list, **links) -> Lanelet:
    """Return a lanelet of width WIDTH around a centre line (left = +normal to the left)."""
    centre = np.asarray(centre, dtype=float)
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    left_normal = np.column_stack((-tangent[:, 1], tangent[:, 0]))
    return Lanelet(centre + 0.5 * WIDTH * left_normal, centre,
                   centre - 0.5 * WIDTH * left_normal, lanelet_id, **links)


def _line(x0: float, x1: float, y: float) -> list:
    return [[x, y] for x in np.linspace(x0, x1, 11)]


TURN = [[100.0, 1.75], [104.0, 2.3], [107.0, 4.0], [109.0, 7.0], [110.0, 11.0], [110.0, 25.0]]


def branching_network() -> LaneletNetwork:
    """
    Two lanes along +x in three lanelet rows; at x = 100 the left lane branches (straight, turn).

    A1-A2-A3 left (A2 has two successors: A3 and the turn T), B1-B2-B3 right, and an
    oncoming lanelet O beside A1 (adjacent, opposite direction).
    """
    left, right = 0.5 * WIDTH, -0.5 * WIDTH
    lanelets = [
        _lanelet(1, _line(0, 50, left), successor=[2], adjacent_right=11,
                 adjacent_right_same_direction=True, adjacent_left=99,
                 adjacent_left_same_direction=False),
        _lanelet(2, _line(50, 100, left), predecessor=[1], successor=[3, 7], adjacent_right=12,
                 adjacent_right_same_direction=True),
        _lanelet(3, _line(100, 150, left), predecessor=[2], adjacent_right=13,
                 adjacent_right_same_direction=True),
        _lanelet(7, TURN, predecessor=[2]),
        _lanelet(11, _line(0, 50, right), successor=[12], adjacent_left=1,
                 adjacent_left_same_direction=True),
        _lanelet(12, _line(50, 100, right), predecessor=[11], successor=[13], adjacent_left=2,
                 adjacent_left_same_direction=True),
        _lanelet(13, _line(100, 150, right), predecessor=[12], adjacent_left=3,
                 adjacent_left_same_direction=True),
        _lanelet(99, _line(150, 0, left + WIDTH), adjacent_left=1,
                 adjacent_left_same_direction=False),
    ]
    return LaneletNetwork.create_from_lanelet_list(lanelets, cleanup_ids=False)


def _vehicle(xy: np.ndarray) -> SimpleNamespace:
    """Return a vehicle moving along the points xy, one per frame."""
    step = np.gradient(xy, axis=0)
    speed = np.hypot(*step.T) / FRAME_PERIOD_S
    return SimpleNamespace(frame=np.arange(len(xy)), xy=xy,
                           orientation=np.arctan2(step[:, 1], step[:, 0]), velocity=speed,
                           acceleration=np.gradient(speed, FRAME_PERIOD_S), length=4.5,
                           width=1.8)


def _vehicles() -> list:
    t = np.arange(100) * FRAME_PERIOD_S
    straight = _vehicle(np.column_stack((5 + 14 * t, np.full(t.size, -1.75))))
    # right to left lane, crossing the marking at t = 3.75 s, x = 50 (the joint of lanelets)
    u = np.clip((t - 2.5) / 2.5, 0, 1)
    changer = _vehicle(np.column_stack((5 + 12 * t, -1.75 + 3.5 * (3 * u ** 2 - 2 * u ** 3))))
    turn = np.asarray(TURN)
    arc = np.concatenate(([0], np.cumsum(np.hypot(*np.diff(turn, axis=0).T))))
    along = 5 + 12 * t
    turner = np.where(along[:, None] <= 100, np.column_stack((along, np.full(t.size, 1.75))),
                      np.column_stack((np.interp(along - 100, arc, turn[:, 0]),
                                       np.interp(along - 100, arc, turn[:, 1]))))
    return [straight, changer, _vehicle(turner)]


def test_branching_network_is_refused_by_the_road_importer():
    with pytest.raises(ValueError):
        RoadFrame.from_lanelet_network(branching_network())


def test_sections_lanes_and_adjacency():
    roads = UrbanRoads.from_lanelet_network(branching_network())
    multi = [s for s in roads.sections if s.lane_count >= 2]
    assert len(multi) == 1 and multi[0].lane_count == 2
    assert set(multi[0].lanelet_ids) == {1, 2, 3, 11, 12, 13}
    assert roads.lanelet_section(1)[1] == roads.lanelet_section(3)[1] == 0  # left column
    assert roads.lanelet_section(13)[1] == 1
    assert roads.sideways(11, 2) and roads.sideways(12, 2)  # across, also over a joint
    assert not roads.sideways(2, 3) and not roads.sideways(2, 7)  # successors


def test_lane_change_is_a_move_to_the_adjacent_lanelet_not_a_successor():
    roads = UrbanRoads.from_lanelet_network(branching_network())
    recordings = build_recordings('TEST-1', 1, _vehicles(), roads, site=1)
    assert len(recordings) == 1  # the turn and the oncoming lanelet have one lane: left out
    rec = recordings[0]
    traj = rec.trajectories
    ids = np.unique(traj.vehicle_id)
    assert ids.size == 3 and rec.lane_count == 2
    straight, changer, turner = (traj.select(traj.vehicle_id == i) for i in ids)
    # successor moves (B1 -> B2 -> B3, A1 -> A2 -> A3) keep lane and d
    assert len(straight) == 100 and np.all(straight.lane == 2)
    np.testing.assert_allclose(straight.d, 1.5 * LANE_WIDTH_M, atol=1e-6)
    np.testing.assert_allclose(np.diff(straight.s), 14 * FRAME_PERIOD_S, atol=1e-6)
    # the turner's rows on the turn lanelet are not in the section
    assert turner.frame.max() < 100 and np.all(turner.lane == 1)
    assert np.all(np.abs(np.diff(changer.d)) < 0.3)  # continuous across the marking
    events = lane_change_events(traj, lane_count=rec.lane_count)
    assert events.vehicle_id.tolist() == [changer.vehicle_id[0]]
    assert events.kind.tolist() == [LANE_CHANGE_LEFT]
    crossing = int(np.flatnonzero(changer.lane == 1)[0])
    assert abs(changer.time_s[crossing] - 3.75) < 0.15 and events.frame[0] == crossing


def test_the_window_pipeline_runs_on_the_sections():
    roads = UrbanRoads.from_lanelet_network(branching_network())
    recordings = build_recordings('TEST-1', 1, _vehicles(), roads, site=1)
    data = dataset_from_recordings(recordings, 'P_A', lk_stride=1, min_steps=10, progress=False)
    lcl = data.label == LANE_CHANGE_LEFT
    assert lcl.any() and np.unique(data.vehicle_id[lcl]).size == 1
    assert (data.label == LANE_KEEP).sum() > 100
    assert np.all(data.time_to_lane_change[lcl] <= 3.0 + 1e-9)


def test_maps_with_the_same_recording_number_get_different_vehicle_ids():
    roads = UrbanRoads.from_lanelet_network(branching_network())
    lanker, peach = (build_recordings(name, 1, _vehicles(), roads, site=urban_site(name))
                     for name in ('USA_Lanker-1', 'USA_Peach-1'))
    ids = [np.unique(rec.trajectories.vehicle_id) for rec in lanker + peach]
    assert all(i.size == 3 for i in ids) and np.intersect1d(ids[0], ids[1]).size == 0
    assert ids[0][0] == (1 * SITE_ID_FACTOR + 1) * RECORDING_ID_FACTOR + 1
    assert ids[1][0] == (2 * SITE_ID_FACTOR + 1) * RECORDING_ID_FACTOR + 1
    check_unique_vehicle_ids(lanker + peach)
    # the rows are the same, only the ids differ
    np.testing.assert_array_equal(lanker[0].trajectories.d, peach[0].trajectories.d)


def test_a_vehicle_id_in_two_recordings_is_refused():
    roads = UrbanRoads.from_lanelet_network(branching_network())
    first = build_recordings('TEST-1', 1, _vehicles(), roads, site=1)
    other = build_recordings('OTHER-1', 1, _vehicles(), roads, site=1)  # same site and number
    check_unique_vehicle_ids(first)
    with pytest.raises(ValueError, match=r'vehicle id \d+ is in both TEST-1#0 and OTHER-1#0'):
        check_unique_vehicle_ids(first + other)


def test_every_map_needs_an_id_site():
    assert urban_site('USA_Lanker-2') == 1 and urban_site('USA_Peach-12') == 2
    with pytest.raises(ValueError, match='URBAN_SITES'):
        urban_site('USA_Somewhere-1')


def test_real_urban_sets(shared_path):
    """
    Both NGSIM urban archives import with lane changes in both directions and unique ids.

    Measured: 809 tracks (median 5.1 s), 84 left / 48 right moves to an adjacent lanelet, of
    which 25 / 12 have the 1 s in both lanes that the labels need. Before the id sites, 25 of
    the 809 track ids were also in a recording of the other map.
    """
    for parts in (('commonroad', 'commonroad_ngsim_lankershim_dev.tar.xz'),
                  ('commonroad', 'commonroad_ngsim_peachtree_dev.tar.xz')):
        shared_path(*parts)
    from lc_predictor.traffic.commonroad_urban import load_urban
    recordings = load_urban(input_mode='tracker')
    kinds = np.concatenate([lane_change_events(r.trajectories, lane_count=r.lane_count).kind
                            for r in recordings])
    assert (kinds == LANE_CHANGE_LEFT).sum() >= 20 and (kinds != LANE_CHANGE_LEFT).sum() >= 10
    ids = np.concatenate([np.unique(r.trajectories.vehicle_id) for r in recordings])
    assert ids.size == np.unique(ids).size == 809
    sites = {urban_site(r.name.split('#')[0]) for r in recordings}
    assert sites == {1, 2}
    for rec in recordings:
        traj = rec.trajectories
        site = urban_site(rec.name.split('#')[0])
        assert np.all(traj.vehicle_id // (SITE_ID_FACTOR * RECORDING_ID_FACTOR) == site)
        assert np.all((traj.lane >= 1) & (traj.lane <= rec.lane_count))
        assert np.all(np.floor(traj.d / LANE_WIDTH_M) + 1 == traj.lane)


def test_the_urban_cache_key_holds_the_readers_version(monkeypatch, tmp_path):
    """A change of the commonroad_import readers (their _CACHE_VERSION) rebuilds the import."""
    from lc_predictor.traffic import commonroad_import, commonroad_urban
    monkeypatch.setenv('LC_PREDICTOR_CACHE', str(tmp_path / 'cache'))
    monkeypatch.setattr(commonroad_urban, 'shared_file',
                        lambda *parts: (tmp_path / parts[-1]).resolve())
    for _, name in commonroad_urban.URBAN_TARBALLS:
        (tmp_path / name).write_bytes(b'archive')
    paths = []
    monkeypatch.setattr(commonroad_import, 'cached_import',
                        lambda path, build: paths.append(path.name) or [])
    for version in (7, 8):
        monkeypatch.setattr(commonroad_import, '_CACHE_VERSION', version)
        assert commonroad_urban.load_urban() == []
    assert len(paths) == 4 and len(set(paths)) == 4
