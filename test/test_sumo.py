"""Tests of the SUMO highway generator: files, netconvert, recording, export, reproducibility."""

from __future__ import annotations

import csv
from dataclasses import replace
import xml.etree.ElementTree as ET

from lc_predictor.traffic.ngsim import read_txt
from lc_predictor.traffic.sumo_scenario import (build_scenario, draw_drivers,
                                                draw_lateral_drivers, lane_flow_vph,
                                                LATERAL_GROUND_TRUTH_COLUMNS, ScenarioConfig,
                                                write_ground_truth_csv, write_network)
from lc_predictor.traffic.sumo_sim import (add_lane_wander, export, lane_change_counts,
                                           lateral_statistics, simulate)
from lc_predictor.traffic.trajectories import LANE_WIDTH_M, Trajectories
import numpy as np
import pytest


@pytest.fixture(scope='module')
def three_minutes():
    """Run 3 minutes of demand once for the range and lane-change tests."""
    return simulate(ScenarioConfig(minutes=3.0, seed=1))


def _table(vehicle_id, lane):
    """Build a table with the given ids and lanes, one frame per row."""
    n = len(vehicle_id)
    zeros = np.zeros(n)
    return Trajectories(vehicle_id=vehicle_id, frame=np.arange(n), time_s=zeros, s=zeros,
                        d=zeros, v=zeros, a=zeros, length=zeros, width=zeros, lane=lane)


def test_network_generates_and_netconvert_accepts_it(tmp_path):
    """Convert the network and find 7 lanes at the merge, each at its NGSIM lateral place."""
    config = ScenarioConfig()
    net = write_network(config, tmp_path)
    root = ET.parse(net).getroot()
    edges = {e.get('id'): e for e in root.iter('edge') if e.get('function') != 'internal'}
    assert set(edges) == {'warmup', 'observed_up', 'merge', 'observed_down', 'exit', 'ramp'}
    assert len(edges['merge'].findall('lane')) == 7
    assert len(edges['warmup'].findall('lane')) == 6
    for lane in edges['merge'].findall('lane'):
        index = int(lane.get('index'))
        ys = [float(p.split(',')[1]) for p in lane.get('shape').split()]
        # NGSIM lane 7 - index, centre at d = (lane - 0.5) * width, d = -y
        assert -ys[0] == pytest.approx((7 - index - 0.5) * LANE_WIDTH_M, abs=0.01)
        assert float(lane.get('width')) == pytest.approx(LANE_WIDTH_M)
    length = sum(float(edges[e].find('lane').get('length'))
                 for e in ('observed_up', 'merge', 'observed_down'))
    assert 480.0 < length <= 500.0  # the rest of the 500 m lies inside the junctions


def test_demand_is_a_raised_cosine_from_high_to_low():
    """Give the high flow at t = 0, the low one at half the period, the mean between."""
    config = ScenarioConfig(lane_flow_high_vph=2000.0, lane_flow_low_vph=600.0,
                            demand_period_min=20.0)
    flow = lane_flow_vph(config, np.array([0.0, 300.0, 600.0, 1200.0]))
    np.testing.assert_allclose(flow, [2000.0, 1300.0, 600.0, 2000.0])


def test_driver_draws_are_seeded_and_in_range():
    """Draw the same drivers from the same seed, within bounds, trucks longer and slower."""
    a = draw_drivers(np.random.default_rng(5), 2000, 0.1)
    b = draw_drivers(np.random.default_rng(5), 2000, 0.1)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert np.all((a['T_s'] >= 0.6) & (a['T_s'] <= 3.0))
    assert np.all((a['delta'] >= 2.0) & (a['delta'] <= 6.0))
    trucks = a['vtype'] == 'truck'
    assert 0.05 < trucks.mean() < 0.15
    assert np.all(a['length_m'][trucks] >= 10.0) and np.all(a['length_m'][~trucks] <= 6.0)
    assert np.median(a['v0_mps'][trucks]) < np.median(a['v0_mps'][~trucks])


def test_route_file_carries_the_ground_truth(tmp_path):
    """Write one IDM/LC2013 vType per vehicle with exactly the ground-truth parameters."""
    files = build_scenario(ScenarioConfig(minutes=1.0, seed=3), tmp_path)
    root = ET.parse(files.routes).getroot()
    vtypes = {t.get('id'): t for t in root.iter('vType')}
    vehicles = list(root.iter('vehicle'))
    gt = files.ground_truth
    assert len(vehicles) == gt['vehicle_id'].size == len(vtypes)
    departs = [float(v.get('depart')) for v in vehicles]
    assert departs == sorted(departs)
    for i in (0, len(vehicles) // 2, len(vehicles) - 1):
        vtype = vtypes[vehicles[i].get('type')]
        assert int(vehicles[i].get('id')) == gt['vehicle_id'][i]
        assert vtype.get('carFollowModel') == 'IDM'
        assert vtype.get('laneChangeModel') == 'LC2013'
        assert float(vtype.get('tau')) == pytest.approx(gt['T_s'][i], abs=1e-4)
        assert float(vtype.get('delta')) == pytest.approx(gt['delta'][i], abs=1e-4)
        assert float(vtype.get('maxSpeed')) == pytest.approx(gt['v0_mps'][i], abs=1e-4)
        assert float(vtype.get('minGap')) == pytest.approx(gt['s0_m'][i], abs=1e-4)


def test_lane_change_counts_by_hand():
    """Count left, right and merge changes of a hand-made table."""
    # vehicle 1: 3 -> 2 (left) -> 3 (right); vehicle 2: 7 -> 6 (merge) -> 5 (left);
    # the jump between vehicles 1 and 2 is not a change
    traj = _table(np.array([1, 1, 1, 2, 2, 2]), np.array([3, 2, 3, 7, 6, 5]))
    assert lane_change_counts(traj) == {'left': 2, 'right': 1, 'merge': 1, 'vehicles': 2}


def test_recorded_lanes_units_and_ranges_are_sane(three_minutes):
    """Record lanes 1..7, s in the 500 m, d inside its lane, v within [0, v0], 0.1 s frames."""
    traj = three_minutes.trajectories
    assert len(traj) > 10000
    assert set(np.unique(traj.lane)) <= set(range(1, 8))
    assert np.all(traj.v >= 0.0)
    assert np.all((traj.s >= 0.0) & (traj.s <= 500.0))
    centre = (traj.lane - 0.5) * LANE_WIDTH_M
    assert np.max(np.abs(traj.d - centre)) <= 0.5 * LANE_WIDTH_M + 0.05
    # the ramp lane exists only beside the merge area
    ramp = traj.lane == 7
    assert ramp.any() and traj.s[ramp].max() < 270.0
    # IDM with speedFactor 1: nobody exceeds their drawn v0
    gt = three_minutes.ground_truth
    v0 = dict(zip(gt['vehicle_id'].tolist(), gt['v0_mps'].tolist()))
    assert np.all(traj.v <= np.array([v0[i] for i in traj.vehicle_id.tolist()]) + 1e-6)
    # frames are consecutive per vehicle and 0.1 s apart
    same = np.diff(traj.vehicle_id) == 0
    assert np.all(np.diff(traj.frame)[same] == 1)
    np.testing.assert_allclose(np.diff(traj.time_s)[same], 0.1, atol=1e-9)
    # lateral motion during a change is continuous (at most about 1.2 m/s)
    assert np.max(np.abs(np.diff(traj.d)[same])) < 0.2
    assert 0.5 < np.max(np.abs(traj.vd)) < 2.0


def test_lane_changes_occur_in_both_directions(three_minutes):
    """Change lanes left, right and merge within 3 minutes, more to the left."""
    counts = lane_change_counts(three_minutes.trajectories)
    assert counts['left'] > 20
    assert counts['right'] > 5
    assert counts['merge'] > 5
    assert counts['left'] > counts['right']


def test_export_is_reproducible_and_seed_dependent(tmp_path):
    """Export byte-identical files for one seed, different ones for another; read them back."""
    outputs = []
    for run, seed in enumerate((7, 7, 8)):
        result = simulate(ScenarioConfig(minutes=1.0, seed=seed))
        outputs.append(export(result, tmp_path / f'run{run}'))
        if run == 0:
            first_result = result.trajectories
    back = read_txt(outputs[0]['trajectories'], smooth=False).sorted_by_vehicle()
    np.testing.assert_array_equal(back.vehicle_id, first_result.vehicle_id)
    np.testing.assert_array_equal(back.lane, first_result.lane)
    np.testing.assert_allclose(back.s, first_result.s, atol=1e-3)
    np.testing.assert_allclose(back.d, first_result.d, atol=1e-3)
    for name in ('trajectories', 'ground_truth', 'summary'):
        assert outputs[0][name].read_bytes() == outputs[1][name].read_bytes()
        assert outputs[0][name].read_bytes() != outputs[2][name].read_bytes()
    with open(outputs[0]['ground_truth']) as stream:
        rows = list(csv.DictReader(stream))
    ids = [int(r['vehicle_id']) for r in rows]
    assert len(ids) == len(set(ids))
    lines = outputs[0]['trajectories'].read_text().splitlines()
    recorded = {int(line.split()[0]) for line in lines}
    assert set(ids) == recorded
    first = lines[0].split()
    assert len(first) == 18
    # Local_Y in feet: within the 500 m observed area
    assert all(0.0 <= float(line.split()[5]) <= 500.0 / 0.3048 + 1e-3 for line in lines[:500])


def test_lane_drop_bottleneck_makes_stop_and_go_traffic():
    free = simulate(replace(ScenarioConfig(), minutes=4.0, seed=2))
    jam = simulate(replace(ScenarioConfig(), minutes=4.0, seed=2, exit_lanes=4))
    assert np.mean(free.trajectories.v < 10.0) < 0.1
    assert np.mean(jam.trajectories.v < 10.0) > 0.3


def _lane_change_table():
    """
    Build two hand-made tracks: a wander then a left change at 1 m/s, and a truncated change.

    Vehicle 1 keeps lane 2 for 10 s with a 0.2 m square-wave wander (sd 0.2 m), then moves
    left at 1 m/s to the centre of lane 1 and keeps it for 2 s. Vehicle 2 starts 0.8 m right
    of the centre of lane 1 and changes right, so the start of its change is not recorded.
    """
    w = LANE_WIDTH_M
    keep = 1.5 * w + 0.2 * np.where(np.arange(100) % 20 < 10, 1.0, -1.0)
    move = 1.5 * w - 0.1 * np.arange(1, int(round(w / 0.1)) + 1)
    d1 = np.concatenate([keep, np.linspace(1.5 * w, move[0], 2)[:1], move,
                         np.full(20, 0.5 * w)])
    d2 = np.concatenate([np.linspace(0.72 * w, 0.98 * w, 15), np.linspace(1.02 * w, 1.5 * w, 10),
                         np.full(60, 1.5 * w)])
    d = np.concatenate([d1, d2])
    vid = np.concatenate([np.ones(d1.size, np.int64), np.full(d2.size, 2)])
    frame = np.concatenate([np.arange(d1.size), np.arange(d2.size)])
    lane = np.floor(d / w).astype(np.int64) + 1
    zeros = np.zeros(d.size)
    return Trajectories(vehicle_id=vid, frame=frame, time_s=frame * 0.1, s=frame * 2.0, d=d,
                        v=zeros + 20.0, a=zeros, length=zeros + 4.5, width=zeros + 1.8,
                        lane=lane)


def test_lateral_statistics_by_hand():
    """Measure the duration, peak lateral speed and wander of hand-made tracks."""
    stats = lateral_statistics(_lane_change_table(), lane_count=6)
    assert (stats.left, stats.right, stats.truncated) == (1, 1, 1)
    # from 0.5 m off the old centre to 0.5 m off the new one at 1 m/s: (W - 1 m) / 1 m/s
    np.testing.assert_allclose(stats.durations_s, [LANE_WIDTH_M - 1.0], atol=0.11)
    np.testing.assert_allclose(stats.peak_lateral_speed_mps, [1.0], atol=0.05)
    # in-lane rows: 3 s or more from the change (vehicle 1: its first 9 s of wander)
    assert stats.offset_sd_m.size == 2
    assert stats.offset_sd_m[0] == pytest.approx(0.2, abs=0.01)
    assert stats.offset_sd_m[1] == pytest.approx(0.0, abs=1e-9)
    summary = stats.summary()
    assert summary['left_share'] == 0.5 and summary['complete_changes'] == 1


def test_sublane_scenario_files_and_driver_correlation(tmp_path):
    """Write SL2015 vTypes with the drawn lateral parameters; eagerness follows driver style."""
    config = ScenarioConfig(minutes=2.0, seed=3, lateral_model='sublane')
    files = build_scenario(config, tmp_path)
    gt = files.ground_truth
    legacy = build_scenario(replace(config, lateral_model='lc2013'), tmp_path / 'lc2013')
    for column in ('T_s', 'a_mps2', 'delta', 'v0_mps'):
        np.testing.assert_array_equal(gt[column], legacy.ground_truth[column])
    assert 'eagerness' not in legacy.ground_truth
    cfg = ET.parse(files.sumocfg).getroot()
    assert cfg.find('processing/lateral-resolution') is not None
    assert cfg.find('processing/lanechange.duration') is None
    vtypes = {t.get('id'): t for t in ET.parse(files.routes).getroot().iter('vType')}
    for i in (0, gt['vehicle_id'].size - 1):
        vtype = vtypes[f'd{i}']
        assert vtype.get('laneChangeModel') == 'SL2015'
        assert float(vtype.get('maxSpeedLat')) == pytest.approx(gt['max_speed_lat_mps'][i],
                                                                abs=1e-4)
        assert float(vtype.get('lcSpeedGain')) == pytest.approx(gt['lc_speed_gain'][i],
                                                                rel=1e-3)
        assert float(vtype.get('lcSigma')) == pytest.approx(gt['lc_sigma'][i], rel=1e-3)
    drivers = draw_drivers(np.random.default_rng(5), 4000, 0.0)
    lateral = draw_lateral_drivers(np.random.default_rng(6), drivers, config)
    style = np.log(1.2 / drivers['T_s']) + np.log(drivers['a_mps2'] / 1.2)
    assert np.corrcoef(style, lateral['eagerness'])[0, 1] == pytest.approx(0.6, abs=0.05)
    assert np.corrcoef(lateral['eagerness'], np.log(lateral['lc_speed_gain']))[0, 1] > 0.99
    written = write_ground_truth_csv(gt, tmp_path / 'gt.csv')
    with open(written) as stream:
        header = next(csv.reader(stream))
    assert header[-len(LATERAL_GROUND_TRUTH_COLUMNS):] == list(LATERAL_GROUND_TRUTH_COLUMNS)


def test_sublane_traffic_wanders_and_changes_lanes_at_varied_speeds():
    """Run 2 minutes of the sublane scenario: in-lane wander and spread-out change durations."""
    result = simulate(ScenarioConfig(minutes=2.0, seed=1, lateral_model='sublane'))
    traj = result.trajectories
    centre = (traj.lane - 0.5) * LANE_WIDTH_M
    assert np.max(np.abs(traj.d - centre)) <= 0.5 * LANE_WIDTH_M + 0.05
    stats = lateral_statistics(traj, lane_count=6)
    assert stats.left > 10 and stats.right > 5
    assert np.median(stats.offset_sd_m) > 0.03  # lc2013 keeps lane centres exactly: 0
    assert np.quantile(stats.durations_s, 0.9) - np.quantile(stats.durations_s, 0.1) > 1.0
    assert 0.3 < np.median(stats.peak_lateral_speed_mps) < 2.5


def test_lane_wander_is_smooth_seeded_and_keeps_lanes_consistent():
    """Add each driver's wander at its sd, smoothly, reproducibly; lanes follow the new d."""
    n = 3000
    vid = np.repeat([1, 2], n)
    lane = np.full(2 * n, 3)
    d = (lane - 0.5) * LANE_WIDTH_M
    d[n:] += 1.5  # vehicle 2 drives 1.5 m right of its lane centre: wander crosses the marking
    drivers = {'vehicle_id': np.array([2, 1]), 'wander_sd_m': np.array([0.3, 0.2]),
               'wander_tau_s': np.array([2.0, 2.0])}
    new_d, new_lane = add_lane_wander(vid, d, lane, drivers, np.random.default_rng(1))
    again, _ = add_lane_wander(vid, d, lane, drivers, np.random.default_rng(1))
    np.testing.assert_array_equal(new_d, again)
    wander = new_d - d
    assert np.std(wander[:n]) == pytest.approx(0.2, rel=0.25)
    assert np.std(wander[n:]) == pytest.approx(0.3, rel=0.25)
    assert np.max(np.abs(wander)) <= 0.5 + 1e-12
    # smooth: lateral speed sd about sqrt(2) sd / tau = 0.14 m/s; a first-order process with
    # the same sd and time constant steps 0.06 m per frame (0.6 m/s)
    assert np.max(np.abs(np.diff(wander[:n]))) < 0.06
    np.testing.assert_array_equal(new_lane, np.floor(new_d / LANE_WIDTH_M).astype(int) + 1)
    assert np.any(new_lane[n:] == 4) and np.all(new_lane[:n] == 3)
