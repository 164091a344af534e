"""
Latency, CPU and memory against the number of vehicles: relay floor, three processes, pipeline.

For every vehicle count (default 10, 20, 50, 100, 200, 400) and every configuration -- the bare
rclpy relay of ``tools/relay.py`` (the floor), the three node processes, and the one-process
``pipeline`` executable (the fused node once it is installed) -- this starts the processes
afresh, publishes synthetic highway traffic (``bench_nodes.Traffic``, messages built before the
run) as TrackedObjectArray at a real 10 Hz from this separate client process, and records when
the ``lane_change_predictions`` message of each stamp arrives. Figures, after the first
``--warmup`` seconds (histories filling): end-to-end latency (publish -> predictions received)
median and p99, dropped frames (measured stamps never answered), CPU of the node processes
(percent of one core, summed; and CPU time per measured frame, total and per vehicle: the cost
itself, which a busy machine inflates much less than the latency) and their resident memory,
total and per tracked vehicle (above the same processes at start-up, before any input). Every
latency is also given as a ratio to the relay's at the same count, measured in the same run,
because the machine is shared and noisy.

Writes ``reports/bench/curve.json``, ``curve.txt`` (the table) and ``curve.png``.

    source tools/env.sh && python tools/bench_curve.py [--vehicles 10 100] [--seconds 15]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from bench_nodes import BenchClient, cpu_seconds, Traffic
from lc_predictor.nodes.common import ns_to_stamp, stamp_to_ns
from lc_predictor.nodes.launcher import NodeProcess, ros_env
from lc_predictor.shared_data import PROJECT_ROOT
from lc_predictor_msgs.msg import LaneChangePredictionArray, TrackedObjectArray
import numpy as np

RELAY = Path(__file__).resolve().parent / 'relay.py'
OUT_DIR = PROJECT_ROOT / 'reports' / 'bench'
CONFIGS = {'relay': ['relay'], '3 processes': ['tracker_adapter', 'estimator', 'predictor'],
           'pipeline': ['pipeline']}


class RelayProcess(NodeProcess):
    """tools/relay.py in its own process; stopped and read like any NodeProcess."""

    def __init__(self, domain_id: int) -> None:
        """Start the relay (NodeProcess starts installed executables only)."""
        self.name = 'relay'
        self._out = tempfile.TemporaryFile(mode='w+')
        self._err = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen([sys.executable, str(RELAY)], stdout=self._out,
                                        stderr=self._err, env=ros_env(domain_id))
        self.returncode = None


def rss_mb(pid: int) -> float:
    """Return the resident memory of a process in MB."""
    with open(f'/proc/{pid}/status') as handle:
        for line in handle:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def pipeline_label() -> str:
    """Return "fused" when the installed pipeline runs the stages in one callback."""
    spec = importlib.util.find_spec('lc_predictor.nodes.pipeline')  # found, not imported
    return 'fused' if 'PipelineStage' in Path(spec.origin).read_text() else '1 process'


def run_case(config: str, vehicles: int, args: argparse.Namespace) -> dict:
    """Start one configuration, drive it for args.seconds at 10 Hz and return its figures."""
    frames = int(round(args.seconds * 10))
    traffic = Traffic(vehicles, seed=vehicles)
    messages = [traffic.step() for _ in range(frames)]
    processes = [RelayProcess(args.domain) if name == 'relay'
                 else NodeProcess(name, domain_id=args.domain) for name in CONFIGS[config]]
    client = BenchClient('bench_curve_client', args.domain)
    node, executor, qos = client.node, client.executor, BenchClient.QOS
    arrived: dict[int, float] = {}
    node.create_subscription(
        LaneChangePredictionArray, 'lane_change_predictions',
        lambda msg: arrived.setdefault(stamp_to_ns(msg.header.stamp), time.perf_counter()), qos)
    publisher = node.create_publisher(TrackedObjectArray, 'tracked_objects', qos)
    started = time.monotonic()
    while time.monotonic() - started < 60.0 and (
            publisher.get_subscription_count() < 1
            or node.count_publishers('lane_change_predictions') < 1):
        executor.spin_once(timeout_sec=0.1)
    settle = time.monotonic() + 2.0  # the nodes' internal topics match too
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.1)
    pids = [p.process.pid for p in processes]
    rss_start = sum(rss_mb(pid) for pid in pids)
    cpu_start = sum(cpu_seconds(pid) for pid in pids)
    sent: dict[int, float] = {}
    wall_start = time.perf_counter()
    base_ns = 1_000_000_000_000
    warm_frames = int(round(args.warmup * 10))
    cpu_warm = cpu_start
    for k, msg in enumerate(messages):
        due = wall_start + 0.1 * k
        while (now := time.perf_counter()) < due:
            executor.spin_once(timeout_sec=min(0.005, due - now))
        if k == warm_frames:
            cpu_warm = sum(cpu_seconds(pid) for pid in pids)
        stamp = base_ns + k * 100_000_000
        msg.header.stamp = ns_to_stamp(stamp)
        sent[stamp] = time.perf_counter()
        publisher.publish(msg)
    drain = time.perf_counter() + 3.0
    while time.perf_counter() < drain and len(arrived) < frames:
        executor.spin_once(timeout_sec=0.05)
    wall = time.perf_counter() - wall_start
    alive = all(p.process.poll() is None for p in processes)
    cpu_end = sum(cpu_seconds(pid) for pid in pids) if alive else np.nan
    cpu = (cpu_end - cpu_start) / wall * 100
    # CPU time per measured frame: the cost itself, which a shared machine inflates far less
    # than the latency (a starved node queues frames, its CPU per frame stays what it is)
    cpu_ms = (cpu_end - cpu_warm) / max(1, frames - warm_frames) * 1e3
    rss_end = sum(rss_mb(pid) for pid in pids) if alive else np.nan
    client.close()
    exit_codes = [p.stop() for p in processes]
    for p, code in zip(processes, exit_codes):
        if code != 0:
            print(f'{p.name} exited with {code}:', p.output()[1][-2000:], file=sys.stderr)
    measured = sorted(sent)[warm_frames:]
    latency = np.array([(arrived[s] - sent[s]) * 1e3 for s in measured if s in arrived])
    return {'config': config, 'vehicles': vehicles, 'frames': len(measured),
            'dropped': sum(1 for s in measured if s not in arrived),
            'median_ms': float(np.median(latency)) if latency.size else np.nan,
            'p99_ms': float(np.percentile(latency, 99)) if latency.size else np.nan,
            'cpu_percent': float(cpu), 'cpu_ms_per_frame': float(cpu_ms),
            'rss_mb': float(rss_end),
            'rss_per_vehicle_kb': float((rss_end - rss_start) * 1024 / vehicles),
            'exit_codes': exit_codes}


def table(results: list[dict], labels: dict[str, str]) -> str:
    """Return the results as a text table with ratios to the relay at the same count."""
    relay = {r['vehicles']: r for r in results if r['config'] == 'relay'}
    lines = [f"{'config':16s}{'veh':>5s}{'median':>8s}{'p99':>8s}{'p99/relay':>10s}"
             f"{'drop':>6s}{'CPU %':>7s}{'CPU ms/frame':>13s}{'us CPU/veh':>11s}{'RSS MB':>8s}"
             f"{'kB/veh':>8s}"]
    for r in results:
        floor = relay.get(r['vehicles'], {}).get('p99_ms', np.nan)
        lines.append(
            f"{labels.get(r['config'], r['config']):16s}{r['vehicles']:5d}{r['median_ms']:8.1f}"
            f"{r['p99_ms']:8.1f}{r['p99_ms'] / floor:10.1f}"
            f"{r['dropped']:6d}{r['cpu_percent']:7.0f}{r['cpu_ms_per_frame']:13.1f}"
            f"{r['cpu_ms_per_frame'] / r['vehicles'] * 1e3:11.0f}{r['rss_mb']:8.0f}"
            f"{r['rss_per_vehicle_kb']:8.1f}")
    return '\n'.join(lines)


def plot(results: list[dict], labels: dict[str, str], path: Path) -> None:
    """Draw latency, CPU and per-vehicle cost against vehicles."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for config in dict.fromkeys(r['config'] for r in results):
        rows = [r for r in results if r['config'] == config and np.isfinite(r['p99_ms'])]
        if not rows:
            continue
        n = np.array([r['vehicles'] for r in rows])
        label = labels.get(config, config)
        line, = axes[0].plot(n, [r['p99_ms'] for r in rows], 'o-', label=f'{label} p99')
        axes[0].plot(n, [r['median_ms'] for r in rows], 's--', color=line.get_color(),
                     label=f'{label} median')
        axes[1].plot(n, [r['cpu_percent'] for r in rows], 'o-', label=label)
        axes[2].plot(n, [r['cpu_ms_per_frame'] / r['vehicles'] * 1e3 for r in rows], 'o-',
                     label=label)
    axes[0].axhline(25, color='grey', lw=0.8, ls=':')
    axes[0].axhline(50, color='grey', lw=0.8, ls=':')
    titles = ('latency, objects publish -> predictions received (ms)',
              'CPU of the node processes (% of one core)',
              'CPU time per frame and vehicle (us)')
    for ax, title in zip(axes, titles):
        ax.set_xscale('log')
        ax.set_xlabel('vehicles (10 Hz)')
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_yscale('log')
    axes[2].set_yscale('log')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    """Run the curve, print the table and write the report files."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--vehicles', type=int, nargs='+', default=[10, 20, 50, 100, 200, 400])
    parser.add_argument('--configs', nargs='+', default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument('--seconds', type=float, default=12.0, help='per case, incl. warm-up')
    parser.add_argument('--warmup', type=float, default=4.0, help='seconds left out per case')
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 0)))
    parser.add_argument('--out', type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    labels = {'pipeline': f'pipeline ({pipeline_label()})'}
    results = []
    for vehicles in args.vehicles:
        for config in args.configs:  # side by side per count: the relay is the same-minute floor
            results.append(run_case(config, vehicles, args))
            r = results[-1]
            print(f"{config:12s}{vehicles:5d} vehicles: median {r['median_ms']:.1f} ms, p99 "
                  f"{r['p99_ms']:.1f} ms, dropped {r['dropped']}, exit {r['exit_codes']}",
                  flush=True)
    results.sort(key=lambda r: (args.configs.index(r['config']), r['vehicles']))
    text = table(results, labels)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'curve.txt').write_text(text + '\n')
    (args.out / 'curve.json').write_text(json.dumps(
        {'seconds': args.seconds, 'warmup_s': args.warmup, 'labels': labels,
         'results': results}, indent=1))
    plot(results, labels, args.out / 'curve.png')
    print(f'wrote {args.out}/curve.txt, curve.json, curve.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
