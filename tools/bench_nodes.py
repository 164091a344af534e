"""
Node latency benchmark: 100 tracked vehicles at 10 Hz through the three nodes.

Publishes synthetic highway traffic (100 vehicles on 6 lanes, some changing lanes) as
TrackedObjectArray at a real 10 Hz, with stamps on the 0.1 s grid, and records the wall time each
stage's output for a stamp arrives: per-stage and end-to-end latency (input publish -> prediction
received) median and p99, CPU use of each node process and dropped frames (inputs with no
prediction). Runs the three nodes as separate processes, then the fused ``pipeline`` node, side
by side in one run (subscribing the intermediate topics makes the fused node publish them too).
The curve against the number of vehicles is ``tools/bench_curve.py``. Anchor: Autoware's
map_based_prediction averages 3-6 ms per cycle for about 12 objects.

    source tools/env.sh && python tools/bench_nodes.py [--vehicles 100] [--seconds 60]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from lc_predictor.nodes.common import ns_to_stamp, stamp_to_ns
from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor_msgs.msg import (DrivingCharacteristicsArray, LaneChangePredictionArray,
                                   NeighbourhoodArray, TrackedObject, TrackedObjectArray)
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

LANE_WIDTH_M = 3.66
CLK_TCK = os.sysconf('SC_CLK_TCK')


class Traffic:
    """Synthetic traffic: vehicles at their own speed, a few drifting across lanes."""

    def __init__(self, n: int, seed: int = 0) -> None:
        """Spread n vehicles over 6 lanes and 1 km."""
        rng = np.random.default_rng(seed)
        self.ids = np.arange(1, n + 1)
        self.lane = rng.integers(1, 7, n)
        self.s = rng.uniform(0, 1000, n)
        self.v = rng.uniform(22, 32, n)
        self.d = (self.lane - 0.5) * LANE_WIDTH_M
        self.vd = np.zeros(n)
        self.rng = rng

    def step(self, dt: float = 0.1) -> TrackedObjectArray:
        """Advance and return one tracker message (without stamp)."""
        start = self.rng.random(self.ids.size) < 0.002
        direction = np.where(self.lane > 3, -1.0, 1.0)
        self.vd = np.where(start & (self.vd == 0), direction * 1.2, self.vd)
        self.d += self.vd * dt
        self.lane = np.clip(np.floor(self.d / LANE_WIDTH_M).astype(int) + 1, 1, 6)
        centre = (self.lane - 0.5) * LANE_WIDTH_M
        arrived = (np.abs(self.d - centre) < 0.1) & (self.rng.random(self.ids.size) < 0.1)
        self.vd = np.where(arrived, 0.0, self.vd)
        self.s = (self.s + self.v * dt) % 1000.0
        msg = TrackedObjectArray()
        msg.header.frame_id = 'road'
        msg.objects = [TrackedObject(id=int(i), s=float(s), d=float(d),
                                     longitudinal_velocity=float(v), has_lateral_velocity=True,
                                     lateral_velocity=float(vd), length=4.5, width=1.8,
                                     lane_index=0)
                       for i, s, d, v, vd in zip(self.ids, self.s, self.d, self.v, self.vd)]
        return msg


class BenchClient:
    """The benchmark's own node, in a private rclpy context of this (separate) process."""

    QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

    def __init__(self, name: str, domain_id: int) -> None:
        """Init the context on the domain and create the node and its executor."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def cpu_seconds(pid: int) -> float:
    """Return the user + system CPU seconds of a process so far."""
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def run_case(name: str, executables: list[tuple[str, list[str]]], args: argparse.Namespace,
             domain_id: int) -> dict:
    """Run one configuration and return its figures."""
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    processes = [NodeProcess(e, extra, domain_id=domain_id) for e, extra in executables]
    client = BenchClient('bench_driver', domain_id)
    node, executor, qos = client.node, client.executor, BenchClient.QOS
    sent: dict[int, float] = {}
    arrived = {'neighbourhoods': {}, 'characteristics': {}, 'predictions': {}}

    def recorder(kind: str):
        def callback(msg) -> None:
            arrived[kind].setdefault(stamp_to_ns(msg.header.stamp), time.perf_counter())
        return callback

    node.create_subscription(NeighbourhoodArray, 'neighbourhoods',
                             recorder('neighbourhoods'), qos)
    node.create_subscription(DrivingCharacteristicsArray, 'driving_characteristics',
                             recorder('characteristics'), qos)
    node.create_subscription(LaneChangePredictionArray, 'lane_change_predictions',
                             recorder('predictions'), qos)
    publisher = node.create_publisher(TrackedObjectArray, 'tracked_objects', qos)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and (
            publisher.get_subscription_count() < 1 or node.count_publishers(
                'lane_change_predictions') < 1):
        executor.spin_once(timeout_sec=0.1)
    settle = time.monotonic() + 3.0
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.1)
    traffic = Traffic(args.vehicles)
    frames = int(args.seconds * 10)
    cpu_start = {p.name: cpu_seconds(p.process.pid) for p in processes}
    wall_start = time.perf_counter()
    base_ns = 1_000_000_000_000
    for k in range(frames):
        due = wall_start + 0.1 * k
        while True:
            now = time.perf_counter()
            if now >= due:
                break
            executor.spin_once(timeout_sec=min(0.005, due - now))
        msg = traffic.step()
        stamp = base_ns + k * 100_000_000
        msg.header.stamp = ns_to_stamp(stamp)
        sent[stamp] = time.perf_counter()
        publisher.publish(msg)
    drain = time.perf_counter() + 5.0
    while time.perf_counter() < drain and len(arrived['predictions']) < frames:
        executor.spin_once(timeout_sec=0.05)
    wall = time.perf_counter() - wall_start
    cpu = {p.name: (cpu_seconds(p.process.pid) - cpu_start[p.name]) / wall * 100
           for p in processes}
    client.close()
    exit_codes = {p.name: p.stop() for p in processes}
    warm = sorted(sent)[50:]  # leave out the first 5 s (histories filling, JIT warm-up)
    out = {'case': name, 'frames': frames, 'exit_codes': exit_codes, 'cpu_percent': cpu,
           'dropped': sum(1 for s in sent if s not in arrived['predictions'])}
    for kind in arrived:
        lat = np.array([(arrived[kind][s] - sent[s]) * 1e3 for s in warm if s in arrived[kind]])
        out[kind] = (float(np.median(lat)), float(np.percentile(lat, 99))) if lat.size else \
            (float('nan'), float('nan'))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run both configurations and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--vehicles', type=int, default=100)
    parser.add_argument('--seconds', type=float, default=60.0)
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    results = [
        run_case('3 processes', [('tracker_adapter', []), ('estimator', []), ('predictor', [])],
                 args, 91),
        run_case('fused', [('pipeline', [])], args, 92)]
    print(f'{args.vehicles} vehicles at 10 Hz for {args.seconds:.0f} s; latency from input '
          'publish to each output received (ms), after the first 5 s')
    print(f"{'case':12s}{'stage':18s}{'median':>9s}{'p99':>9s}")
    for r in results:
        for kind, label in (('neighbourhoods', 'adapter'), ('characteristics', '+ estimator'),
                            ('predictions', '+ predictor (e2e)')):
            print(f"{r['case']:12s}{label:18s}{r[kind][0]:9.1f}{r[kind][1]:9.1f}")
        cpu = ', '.join(f'{k} {v:.0f} %' for k, v in r['cpu_percent'].items())
        print(f"{r['case']:12s}dropped frames {r['dropped']} of {r['frames']}; CPU {cpu}; "
              f"exit codes {r['exit_codes']}")
    print('end-to-end p99 / 100 ms budget: ' + ', '.join(
        f"{r['case']} {r['predictions'][1] / 100:.2f}" for r in results))
    print('anchor: Autoware map_based_prediction averages 3-6 ms per cycle for ~12 objects')
    return 0


if __name__ == '__main__':
    sys.exit(main())
