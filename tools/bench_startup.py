"""
Start-up: how long a (re)started node takes to its first prediction, and where the time goes.

Streams synthetic traffic (``bench_nodes.Traffic``, default 100 vehicles) at 10 Hz from this
client, with the upstream nodes already running (for ``predictor``: tracker_adapter and
estimator), then starts the node under test and records, from the moment its process is
started: when its input subscription appears in the graph (imports, rclpy init, model load,
discovery), the first input published after that, and the first predictions message with at
least one entry. "first input -> first prediction" is what a restarted node costs the planner
beyond its own start-up; with ``min_history_steps`` = 10 at 10 Hz it cannot be below 0.9 s.
Also prints the import time of the node's module by top-level package (``python -X importtime``).

``--compare-torch`` alternates each run with one of the same node given a copy of the shipped
``.pt`` without its ``.npz`` export, so that it loads torch (what every start cost before the
nodes ran the numpy export): before and after under the same load of the shared machine.

    source tools/env.sh && python tools/bench_startup.py [--node predictor] [--runs 3]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

from bench_nodes import BenchClient, Traffic
from lc_predictor.nodes.common import ns_to_stamp
from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor.shared_data import cache_dir
from lc_predictor.stages.defaults import DEFAULT_MODEL
from lc_predictor_msgs.msg import LaneChangePredictionArray, TrackedObjectArray
import numpy as np

# node under test: (upstream nodes started first, its input topic, subscribers of it before)
GRAPHS = {'predictor': (['tracker_adapter', 'estimator'], 'neighbourhoods', 1),
          'pipeline': ([], 'tracked_objects', 0)}
MODEL_PARAMETER = {'predictor': 'model_path', 'pipeline': 'predictor.model_path'}


def import_times(module: str) -> list[tuple[str, float]]:
    """Return (top-level package, seconds) of importing module in a fresh interpreter."""
    run = subprocess.run([sys.executable, '-X', 'importtime', '-c', f'import {module}'],
                         capture_output=True, text=True, cwd='/')
    totals: dict[str, float] = {}
    for line in run.stderr.splitlines():
        fields = line.removeprefix('import time:').split('|')
        if len(fields) != 3 or not fields[0].strip().isdigit():
            continue  # the header line
        top = fields[2].strip().split('.')[0]
        totals[top] = totals.get(top, 0.0) + int(fields[0]) * 1e-6  # self time of the module
    return sorted(totals.items(), key=lambda item: -item[1])


def one_start(node_name: str, args: argparse.Namespace,
              model: Path | None = None) -> dict[str, float]:
    """Stream traffic, start the node (with ``model`` if given), return the start-up times (s)."""
    upstream, input_topic, baseline = GRAPHS[node_name]
    running = [NodeProcess(name, domain_id=args.domain) for name in upstream]
    client = BenchClient('bench_startup_client', args.domain)
    node, executor, qos = client.node, client.executor, BenchClient.QOS
    first: dict[str, float] = {}

    def on_predictions(msg: LaneChangePredictionArray) -> None:
        first.setdefault('message', time.perf_counter())
        if msg.predictions:
            first.setdefault('prediction', time.perf_counter())

    node.create_subscription(LaneChangePredictionArray, 'lane_change_predictions',
                             on_predictions, qos)
    publisher = node.create_publisher(TrackedObjectArray, 'tracked_objects', qos)
    traffic = Traffic(args.vehicles, seed=1)
    k, tick = 0, time.perf_counter()

    def stream(until) -> None:
        nonlocal k, tick
        while not until():
            now = time.perf_counter()
            if now >= tick:
                msg = traffic.step()
                msg.header.stamp = ns_to_stamp(1_000_000_000_000 + k * 100_000_000)
                if 'subscribed' in first and 'input' not in first:
                    first['input'] = time.perf_counter()
                publisher.publish(msg)
                k, tick = k + 1, tick + 0.1
            executor.spin_once(timeout_sec=max(0.0, min(0.01, tick - time.perf_counter())))

    deadline = time.monotonic() + 60.0
    stream(lambda: time.monotonic() > deadline or (
        node.count_subscribers('tracked_objects') >= bool(upstream)
        and node.count_subscribers(input_topic) >= baseline))
    start_k = k
    stream(lambda: k >= start_k + 30)  # the upstream nodes are matched and have history
    start = time.perf_counter()
    ros_args = ['-p', f'{MODEL_PARAMETER[node_name]}:={model}'] if model else None
    tested = NodeProcess(node_name, domain_id=args.domain, ros_args=ros_args)
    deadline = time.monotonic() + 60.0

    def subscribed() -> bool:
        if 'subscribed' not in first and node.count_subscribers(input_topic) > baseline:
            first['subscribed'] = time.perf_counter()
        return 'prediction' in first or time.monotonic() > deadline

    stream(subscribed)
    for process in [tested] + running:
        process.stop()
    client.close()
    return {'start_to_subscribed': first.get('subscribed', np.nan) - start,
            'start_to_first_prediction': first.get('prediction', np.nan) - start,
            'first_input_to_first_prediction': first.get('prediction', np.nan)
            - first.get('input', np.nan)}


def main(argv: list[str] | None = None) -> int:
    """Print the start-up figures and the import-time breakdown."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--node', choices=list(GRAPHS), default='predictor')
    parser.add_argument('--vehicles', type=int, default=100)
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 0)))
    parser.add_argument('--compare-torch', action='store_true',
                        help='alternate with runs that load the .pt with torch (no .npz)')
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    cases: dict[str, Path | None] = {'shipped model': None}
    if args.compare_torch:
        torch_only = cache_dir('bench_startup') / DEFAULT_MODEL.name  # a .pt without its .npz
        shutil.copy2(DEFAULT_MODEL, torch_only)
        torch_only.with_suffix('.npz').unlink(missing_ok=True)
        cases['.pt with torch'] = torch_only
    runs: dict[str, list[dict[str, float]]] = {case: [] for case in cases}
    for _ in range(args.runs):
        for case, model in cases.items():
            runs[case].append(one_start(args.node, args, model))
    for case, results in runs.items():
        print(f'{args.node} ({case}) started {args.runs} times into a 10 Hz stream of '
              f'{args.vehicles} vehicles (s; median, max):')
        for key in results[0]:
            values = np.array([r[key] for r in results])
            print(f'  {key:34s}{np.median(values):7.2f}{values.max():7.2f}')
    print(f'import of lc_predictor.nodes.{args.node} by top-level package (s):')
    for package, seconds in import_times(f'lc_predictor.nodes.{args.node}')[:8]:
        print(f'  {package:34s}{seconds:7.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
