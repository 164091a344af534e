"""
The example planner (examples/cut_in_monitor.py): its rule, and the node on the bundled bag.

The node test plays 10 s of ``bags/sumo_i80_demo`` with vehicle 158 flagged as the host (it
follows in lane 2 while a vehicle ahead changes from lane 1 into lane 2, and a lane keeper drives
ahead in lane 3) through the fused ``pipeline`` and the installed ``cut_in_monitor``, and checks
against the bag's ground truth that the monitor reports the vehicles that really cut in, before
they do, and nobody else.
"""

from __future__ import annotations

from collections import deque
import time
from types import SimpleNamespace

from examples.cut_in_monitor import (CutInMonitor, find_cut_ins, host_view, RecentFrames,
                                     WAITING_PREDICTIONS)
from lc_predictor.bag.convert import read_traffic_bag, RowLabelArrays, write_traffic_bag
from lc_predictor.demo import DEFAULT_BAG
from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model.inference import Predictor
from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor.stages.defaults import DEFAULT_MODEL, FRAME_PERIOD_S, MIN_HISTORY_STEPS
from lc_predictor.traffic.tracked_objects import LaneGeometry
from lc_predictor_msgs.msg import LaneChangePredictionArray
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import BASE_DOMAIN, RosGraph
from std_msgs.msg import Bool

DOMAIN = BASE_DOMAIN + 41
HOST = 158
FIRST, LAST = 750, 850  # frames of the bundled bag that are played
MAX_GAP_M = 40.0
MIN_PROBABILITY = 0.5


def test_rule_takes_adjacent_vehicles_ahead_changing_towards_the_host_lane():
    # the host, id 1, in lane 2 (the tracker gives lane 0: derived from d) with its front at 100 m
    ids = np.array([1, 2, 3, 4, 5, 6, 7])
    s = np.array([100.0, 120.0, 130.0, 125.0, 95.0, 150.0, 120.0])
    lane = np.array([0, 1, 1, 3, 1, 3, 2])
    length = np.full(7, 5.0)
    view = host_view(ids, ids == 1, s, np.full(7, 1.5 * 3.66), lane, length, -1, LaneGeometry())
    assert view.host_lane == 2 and view.host_s == 100.0
    # predicted: 2 left lane, LCR 0.8, rear 15 m ahead: in; 3 left lane, changing away: out;
    # 4 right lane, LCL 0.6, 20 m: in; 5 behind the host: out; 6 right lane, 45 m: out;
    # 7 in the host's lane: out; 99 not in the tracker frame: out
    predicted = np.array([2, 3, 4, 5, 6, 7, 99])
    lanes = np.array([1, 1, 3, 1, 3, 2, 1])
    p_left = np.array([0.1, 0.9, 0.6, 0.0, 0.9, 0.9, 0.0])
    p_right = np.array([0.8, 0.05, 0.1, 0.9, 0.0, 0.0, 0.9])
    found = find_cut_ins(view, predicted, lanes, p_left, p_right, MAX_GAP_M, MIN_PROBABILITY)
    assert found.vehicle_id.tolist() == [2, 4] and found.index.tolist() == [0, 2]
    assert found.gap_m.tolist() == [15.0, 20.0] and found.from_left.tolist() == [True, False]
    np.testing.assert_allclose(found.probability, [0.8, 0.6])
    strict = find_cut_ins(view, predicted, lanes, p_left, p_right, MAX_GAP_M, 0.6)
    assert strict.vehicle_id.tolist() == [2]  # P must exceed the threshold
    near = find_cut_ins(view, predicted, lanes, p_left, p_right, 16.0, MIN_PROBABILITY)
    assert near.vehicle_id.tolist() == [2]  # and the rear be within max_gap_m
    no_host = np.zeros(7, bool)
    assert host_view(ids, no_host, s, np.zeros(7), lane, length, -1, LaneGeometry()) is None
    assert host_view(ids, no_host, s, np.zeros(7), lane, length, 3,
                     LaneGeometry()).host_lane == 1  # host by id


def test_predictions_find_the_tracker_frame_nearest_their_stamp():
    frames = RecentFrames(size=3)
    assert frames.nearest(1.0) == (False, None)
    for k, stamp in enumerate([1.02, 1.08, 1.13, 1.18]):  # 20 Hz with jitter; size 3 keeps 3
        frames.add(stamp, f'view {k}')
    assert frames.nearest(1.1) == (True, 'view 1')  # a 0.1 s grid time: 1.08 is nearest
    assert frames.nearest(1.2) == (True, 'view 3')
    assert frames.nearest(1.05, tolerance_s=0.01) == (False, None)
    assert frames.nearest(1.0) == (True, 'view 1')  # 1.02 was forgotten: 1.08 within 0.1 s
    assert frames.nearest(0.9) == (False, None)
    assert frames.reached(1.18) and not frames.reached(1.2)
    assert not frames.add(1.15, 'late') and frames.reached(1.18)  # out of order: only added
    assert frames.add(0.1, 'again') and not frames.reached(1.0)  # a stream played again
    assert frames.nearest(1.1) == (False, None) and frames.nearest(0.1) == (True, 'again')


class _Logger:
    """Collects the monitor's warnings."""

    def __init__(self) -> None:
        self.warnings = []

    def warning(self, text, **_) -> None:
        self.warnings.append(text)


def test_predictions_wait_for_their_tracker_frame_and_not_forever():
    """Predictions that overtake their tracker frame are answered when it comes, in order."""
    logger, answered = _Logger(), []
    monitor = SimpleNamespace(frames=RecentFrames(), waiting=deque(),
                              answer=lambda msg, stamp_s: answered.append(msg),
                              get_logger=lambda: logger)
    monitor.match_waiting = lambda: CutInMonitor.match_waiting(monitor)

    def predictions(stamp_s: float) -> LaneChangePredictionArray:
        msg = LaneChangePredictionArray()
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), round(stamp_s % 1 * 1e9)
        return msg

    monitor.frames.add(1.0, 'view 1.0')
    early = [predictions(1.0), predictions(1.1), predictions(1.2)]
    for msg in early:
        CutInMonitor.on_predictions(monitor, msg)
    assert answered == early[:1]  # 1.1 and 1.2 are ahead of the tracker stream: they wait
    monitor.frames.add(1.1, 'view 1.1')
    monitor.match_waiting()
    assert answered == early[:2]
    for k in range(WAITING_PREDICTIONS + 1):  # a tracker that stopped: the queue stays bounded
        CutInMonitor.on_predictions(monitor, predictions(2.0 + 0.1 * k))
    assert len(monitor.waiting) == WAITING_PREDICTIONS and logger.warnings
    assert answered == early[:2]


def _played_bag(tmp_path):
    """Write frames FIRST..LAST of the bundled bag with HOST flagged; return bag, table, labels."""
    traj, labels = read_traffic_bag(DEFAULT_BAG)
    rows = np.flatnonzero((traj.frame >= FIRST) & (traj.frame <= LAST))
    table = traj.select(rows)
    cut = RowLabelArrays(labels.label[rows], labels.time_to_change_s[rows], labels.horizon_s)
    write_traffic_bag(tmp_path / 'bag', table, cut, host_id=HOST)
    return tmp_path / 'bag', table, cut.label


def _ground_truth(table, label) -> tuple[set, set, dict, dict]:
    """
    Return the cut-ins and lane keepers next to the host by the labels, and lanes by frame.

    Only vehicles the monitor watches count: in a lane next to the host's, front ahead of the
    host's front, rear at most MAX_GAP_M ahead. A cut-in is labelled as changing towards the
    host's lane there and is later seen in it; a lane keeper is labelled LK at every such frame.
    """
    host_lane, entered, towards, kept = {}, {}, set(), {}
    for f in np.unique(table.frame).tolist():
        rows = np.flatnonzero(table.frame == f)
        h = rows[table.vehicle_id[rows] == HOST]
        if h.size == 0:
            continue
        h = int(h[0])
        host_lane[f] = int(table.lane[h])
        ids, lane, lab = table.vehicle_id[rows], table.lane[rows], label[rows]
        for v in ids[lane == host_lane[f]].tolist():
            entered.setdefault(v, f)
        gap = table.s[rows] - table.length[rows] - table.s[h]
        watched = (np.abs(lane - host_lane[f]) == 1) & (table.s[rows] > table.s[h]) & \
            (gap <= MAX_GAP_M)
        change = np.where(lane < host_lane[f], LANE_CHANGE_RIGHT, LANE_CHANGE_LEFT)
        towards |= set(ids[watched & (lab == change)].tolist())
        for v, keeps in zip(ids[watched].tolist(), (lab[watched] == LANE_KEEP).tolist()):
            kept[v] = kept.get(v, True) and keeps
    first_in_lane = {v: f for v, f in entered.items() if v in towards}
    cut_ins = set(first_in_lane)
    keepers = {v for v, keeps in kept.items() if keeps and v not in entered}
    return cut_ins, keepers, first_in_lane, host_lane


def _frame(stamp) -> int:
    return int(round((stamp.sec + stamp.nanosec * 1e-9) / FRAME_PERIOD_S))


@pytest.mark.ros
def test_monitor_reports_the_real_cut_in_early_and_stays_quiet_for_lane_keepers(tmp_path):
    bag, table, label = _played_bag(tmp_path)
    cut_ins, keepers, first_in_lane, host_lane = _ground_truth(table, label)
    assert cut_ins and keepers  # the played piece has both, or the test would prove nothing
    lanes = {(int(v), int(f)): int(lane) for v, f, lane in
             zip(table.vehicle_id.tolist(), table.frame.tolist(), table.lane.tolist())}
    model = Predictor.from_checkpoint(DEFAULT_MODEL)
    graph = RosGraph(DOMAIN)
    reported, warnings, predictions = [], [], []
    qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    graph.node.create_subscription(LaneChangePredictionArray, 'cut_ins', reported.append, qos)
    graph.node.create_subscription(Bool, 'cut_in_warning', warnings.append, qos)
    graph.node.create_subscription(LaneChangePredictionArray, 'lane_change_predictions',
                                   predictions.append, qos)
    processes = [NodeProcess('pipeline', domain_id=DOMAIN,
                             ros_args=['-p', 'adapter.lane_count:=6']),
                 NodeProcess('cut_in_monitor', domain_id=DOMAIN,
                             ros_args=['-p', f'max_gap_m:={MAX_GAP_M}',
                                       '-p', f'min_probability:={MIN_PROBABILITY}'])]
    frames = LAST - FIRST + 1
    try:
        assert graph.spin_until(lambda: graph.node.count_publishers('/cut_ins') > 0, 60.0)
        replay = NodeProcess('replay', [
            str(bag), '--rate', '0', '--topics', '/tracked_objects', '--wait-for',
            '/lane_change_predictions', '--wait-timeout', '5', '--subscriber-timeout', '60',
            '--require', '/tracked_objects:2', '/lane_change_predictions:3'], domain_id=DOMAIN)
        processes.append(replay)
        deadline = time.monotonic() + 60.0
        while replay.running() and time.monotonic() < deadline:
            graph.executor.spin_once(timeout_sec=0.05)
        graph.spin_until(lambda: len(reported) >= len(host_lane) and len(predictions) >= frames,
                         5.0)
    finally:
        for process in processes:
            process.stop()
        graph.close()
    for process in processes:
        assert process.returncode == 0, process.output()[1]
        assert 'Traceback' not in process.output()[1]

    # the predictions a planner reads: every frame, the input's stamp, horizon, lanes, TTLC
    assert [_frame(m.header.stamp) for m in predictions] == list(range(FIRST, LAST + 1))
    for msg in predictions:
        f = _frame(msg.header.stamp)
        assert bool(msg.predictions) == (f >= FIRST + MIN_HISTORY_STEPS - 1)
        for p in msg.predictions:
            assert p.horizon.sec + p.horizon.nanosec * 1e-9 == model.loaded.horizon_s
            assert p.current_lane == lanes[(p.vehicle_id, f)]
            assert p.has_time_to_lane_change == model.has_ttlc

    # the monitor: one answer per frame with a host (before the host appears: a warning);
    # the true cut-ins reported before they change lane, nobody else
    assert [_frame(m.header.stamp) for m in reported] == sorted(host_lane)
    assert len(warnings) == len(reported) and min(host_lane) > FIRST
    assert [w.data for w in warnings] == [bool(m.predictions) for m in reported]
    hits = [(p.vehicle_id, _frame(m.header.stamp), p) for m in reported for p in m.predictions]
    assert {v for v, _, _ in hits} == cut_ins
    assert not keepers & {v for v, _, _ in hits}
    for v in cut_ins:
        assert min(f for u, f, _ in hits if u == v) < first_in_lane[v]
    for v, f, p in hits:
        assert p.target_lane == host_lane[f] and abs(p.current_lane - host_lane[f]) == 1
    stderr = processes[1].output()[1]
    assert all(f'cut-in: vehicle {v} ' in stderr for v in cut_ins)
    assert 'no host in the tracker frame' in stderr
