"""
Soak benchmark: an hour of simulated SUMO traffic through the three node processes.

Simulates ``--minutes`` of the project's I-80-like SUMO scenario (thousands of vehicles pass),
writes it as a bag into the git-ignored cache, starts ``tracker_adapter``, ``estimator`` and
``predictor`` as separate processes and replays the bag with ``--rate 0 --wait-for
/lane_change_predictions`` (each frame waits for the previous frame's predictions, so nothing is
dropped). Every ``--every`` predicted frames it samples the resident memory (VmRSS) of each node
process and the mean wall-clock cycle per frame (time between consecutive predictions
messages). Prints the memory curve and the cycle-time trend (first vs last quarter of the run)
and writes ``soak.csv`` and ``soak.png`` to the output folder (default ``reports/soak``).

The predictor needs a checkpoint: ``--model`` names one; without it the shipped model is used if
present, else an untrained P_A model is written to the cache (cycle time and memory do not
depend on the weights).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]  # the source tree, also when lc_predictor is installed

NODES = ('tracker_adapter', 'estimator', 'predictor')
DOMAIN_ID = 79


def rss_mb(pid: int) -> float:
    """Return the resident memory of a process in MB (NaN when it is gone)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')


def make_bag(minutes: float, seed: int) -> tuple[Path, dict[str, int]]:
    """Simulate and write the bag once per (minutes, seed); return it and its size."""
    from lc_predictor.bag.convert import write_traffic_bag
    from lc_predictor.traffic.traffic_bag import simulated_traffic
    folder = ROOT / '.cache' / 'soak'
    folder.mkdir(parents=True, exist_ok=True)
    bag = folder / f'sumo_{minutes:g}min_seed{seed}'
    summary = folder / f'{bag.name}.txt'
    if not bag.exists() or not summary.exists():
        started = time.monotonic()
        traj = simulated_traffic(minutes, seed)
        write_traffic_bag(bag, traj)
        summary.write_text(f'{len(traj)} {len(np.unique(traj.vehicle_id))} '
                           f'{len(np.unique(traj.frame))} {time.monotonic() - started:.0f}\n')
    rows, vehicles, frames, seconds = summary.read_text().split()
    return bag, {'rows': int(rows), 'vehicles': int(vehicles), 'frames': int(frames),
                 'simulate_s': int(seconds)}


def model_path(given: str | None) -> Path:
    """Return the checkpoint to run (see the module docstring)."""
    if given:
        return Path(given)
    shipped = ROOT / 'lc_predictor' / 'models' / 'lane_change_lstm.pt'
    if shipped.exists():
        return shipped
    path = ROOT / '.cache' / 'soak' / 'untrained_p_a.pt'
    if not path.exists():
        from lc_predictor.model.checkpoint import LoadedModel, save_checkpoint
        from lc_predictor.model.features import layout_features, Normalisation
        from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
        set_deterministic(0)
        names = layout_features('P_A')
        save_checkpoint(path, LoadedModel(
            LaneChangeLSTM(len(names)).eval(),
            Normalisation(np.zeros(len(names), np.float32), np.ones(len(names), np.float32)),
            names, 'P_A', 3.0, 30, {'source': 'untrained, soak benchmark'}, {}))
    return path


def run(bag: Path, model: Path, every: int, timeout_s: float) -> list[dict[str, float]]:
    """Replay the bag through the node processes; return one sample per ``every`` frames."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lc_predictor.nodes.launcher import NodeProcess
    from lc_predictor_msgs.msg import LaneChangePredictionArray

    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    listener = Node('soak_listener', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    arrivals: list[float] = []
    vehicles: list[int] = []

    def on_predictions(msg: LaneChangePredictionArray) -> None:
        arrivals.append(time.perf_counter())
        vehicles.append(len(msg.predictions))

    listener.create_subscription(LaneChangePredictionArray, '/lane_change_predictions',
                                 on_predictions,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    nodes = [NodeProcess('tracker_adapter', domain_id=DOMAIN_ID),
             NodeProcess('estimator', domain_id=DOMAIN_ID),
             NodeProcess('predictor', domain_id=DOMAIN_ID,
                         ros_args=['-p', f'model_path:={model}'])]
    samples: list[dict[str, float]] = []
    replay = None
    try:
        time.sleep(3.0)
        replay = NodeProcess('replay', [str(bag), '--rate', '0', '--wait-for',
                                        '/lane_change_predictions', '--topics',
                                        '/tracked_objects', '--wait-timeout', '5'],
                             domain_id=DOMAIN_ID)
        started = time.monotonic()
        next_sample = every
        while replay.running() and time.monotonic() - started < timeout_s:
            executor.spin_once(timeout_sec=0.05)
            if len(arrivals) >= next_sample:
                recent = np.diff(arrivals[next_sample - every:next_sample])
                sample = {'frame': next_sample, 'wall_s': round(time.monotonic() - started, 1),
                          'cycle_ms': float(recent.mean() * 1e3) if recent.size else np.nan,
                          'vehicles': float(np.mean(vehicles[next_sample - every:next_sample]))}
                for node in nodes:
                    sample[f'rss_mb_{node.name}'] = rss_mb(node.process.pid)
                samples.append(sample)
                print(' '.join(f'{k}={v:.1f}' if isinstance(v, float) else f'{k}={v}'
                               for k, v in sample.items()), flush=True)
                next_sample += every
        for _ in range(40):
            executor.spin_once(timeout_sec=0.05)
    finally:
        if replay is not None:
            replay.stop()
            print(f'replay: {replay.output()[1].strip()[-600:]}')
        codes = {node.name: node.stop() for node in nodes}
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown(context=context)
    crashed = {name: code for name, code in codes.items() if code != 0}
    if crashed:
        for node in nodes:
            if node.name in crashed:
                print(f'{node.name} exit {crashed[node.name]}:\n{node.output()[1][-2000:]}',
                      file=sys.stderr)
    print(f'predicted frames: {len(arrivals)}; node exit codes: {codes}')
    return samples


def report(samples: list[dict[str, float]], out: Path) -> None:
    """Print the memory curve and cycle-time trend; write the CSV and PNG."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / 'soak.csv', 'w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(samples[0]))
        writer.writeheader()
        writer.writerows(samples)
    quarter = max(1, len(samples) // 4)
    first, last = samples[:quarter], samples[-quarter:]
    for key in ['cycle_ms', 'vehicles'] + [f'rss_mb_{n}' for n in NODES]:
        a = np.nanmean([s[key] for s in first])
        b = np.nanmean([s[key] for s in last])
        peak = np.nanmax([s[key] for s in samples])
        print(f'{key:24s} first quarter {a:9.1f}  last quarter {b:9.1f}  '
              f'change {100 * (b - a) / a if a else float("nan"):+6.1f} %  max {peak:9.1f}')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    frames = [s['frame'] for s in samples]
    figure, (memory, cycle) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name in NODES:
        memory.plot(frames, [s[f'rss_mb_{name}'] for s in samples], label=name)
    memory.set_ylabel('VmRSS (MB)')
    memory.legend()
    cycle.plot(frames, [s['cycle_ms'] for s in samples], label='cycle per frame')
    cycle.set_ylabel('wall ms per frame')
    cycle.set_xlabel('predicted frame (0.1 s of traffic each)')
    figure.tight_layout()
    figure.savefig(out / 'soak.png', dpi=100)
    print(f'wrote {out / "soak.csv"} and {out / "soak.png"}')


def main(argv: list[str] | None = None) -> int:
    """Run the soak benchmark (see --help); return non-zero if a node crashed or nothing ran."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--minutes', type=float, default=60.0, help='simulated minutes')
    parser.add_argument('--seed', type=int, default=11)
    parser.add_argument('--every', type=int, default=600, help='frames per sample')
    parser.add_argument('--model', default=None, help='checkpoint for the predictor')
    parser.add_argument('--timeout-h', type=float, default=6.0, help='give up after hours')
    parser.add_argument('--out', type=Path, default=ROOT / 'reports' / 'soak')
    args = parser.parse_args(argv)
    if args.minutes <= 0 or args.every < 2:
        parser.error('--minutes must be > 0 and --every >= 2')
    bag, size = make_bag(args.minutes, args.seed)
    print(f'bag {bag}: {size["frames"]} frames, {size["vehicles"]} vehicles, '
          f'{size["rows"]} vehicle-frames (simulated in {size["simulate_s"]} s)', flush=True)
    samples = run(bag, model_path(args.model), args.every, args.timeout_h * 3600.0)
    if not samples:
        print('error: no samples (did the nodes start?)', file=sys.stderr)
        return 1
    report(samples, args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
