"""
make demo: replay the bundled bag through the nodes and show what they predicted.

Starts the fused ``pipeline`` node (or, with ``--three-nodes``, tracker_adapter, estimator and
predictor as separate processes) as ``ros2 run`` would, replays ``bags/sumo_i80_demo`` as fast
as they keep up, records their predictions to an MCAP bag (open it in Foxglove beside the input
bag), scores them against the bag's ground-truth topic and against the same method run offline,
and writes a summary and a plot to ``reports/demo/``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import shutil
import sys
import time

from lc_predictor.bag.convert import read_predictions, read_traffic_bag
from lc_predictor.maneuvers import CLASS_NAMES, LANE_KEEP
from lc_predictor.nodes.launcher import replay_through_nodes
from lc_predictor.offline_pipeline import (DEFAULT_MODEL, predict_traffic, PredictionTable,
                                           score_table)
from lc_predictor.shared_data import PROJECT_ROOT
from lc_predictor.stages.defaults import FRAME_PERIOD_S
from lc_predictor.traffic.tracked_objects import LaneGeometry
import numpy as np

DEFAULT_BAG = PROJECT_ROOT / 'bags' / 'sumo_i80_demo'


def compare(online: PredictionTable, offline: PredictionTable) -> dict:
    """Return how far the ROS path's probabilities are from the offline ones (vehicle, frame)."""
    index = {(int(v), int(f)): i for i, (v, f) in
             enumerate(zip(offline.vehicle_id.tolist(), offline.frame.tolist()))}
    pairs = [(i, index.get((int(v), int(f)))) for i, (v, f) in
             enumerate(zip(online.vehicle_id.tolist(), online.frame.tolist()))]
    matched = np.array([(i, j) for i, j in pairs if j is not None], dtype=np.int64).reshape(-1, 2)
    diff = np.abs(online.probabilities[matched[:, 0]] - offline.probabilities[matched[:, 1]])
    same_argmax = (online.probabilities[matched[:, 0]].argmax(axis=1)
                   == offline.probabilities[matched[:, 1]].argmax(axis=1))
    return {'online': len(online), 'offline': len(offline), 'matched': int(len(matched)),
            'max_abs_diff': float(diff.max()) if diff.size else 0.0,
            'mean_abs_diff': float(diff.mean()) if diff.size else 0.0,
            'same_maneuver': float(same_argmax.mean()) if same_argmax.size else 1.0}


def run(bag: Path, out_dir: Path, *, domain_id: int, model: Path = DEFAULT_MODEL,
        three_nodes: bool = False, lane_count: int = 6, make_plot: bool = True) -> dict:
    """Replay, record, score and compare; return the summary (also written as JSON)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    recorded = out_dir / 'predictions_bag'
    if recorded.exists():
        shutil.rmtree(recorded)
    started = time.monotonic()
    processes = replay_through_nodes(bag, recorded, domain_id=domain_id, model_path=model,
                                     single_process=not three_nodes, lane_count=lane_count)
    wall_s = time.monotonic() - started
    traj, labels = read_traffic_bag(bag)
    frames_in_bag = int(np.unique(traj.frame).size)
    ids, frames, p, history, messages = read_predictions(recorded)
    online = PredictionTable(ids, frames, p, history)
    offline = predict_traffic(traj, model, LaneGeometry(lane_count=lane_count))
    summary = {
        'bag': str(bag), 'frames_in_bag': frames_in_bag, 'prediction_messages': messages,
        'wall_s': wall_s, 'exit_codes': {k: v[0] for k, v in processes.items()},
        'tracebacks': sorted(k for k, v in processes.items() if 'Traceback' in v[1]),
        'online': score_table(online, traj.vehicle_id, traj.frame, labels.label),
        'offline': score_table(offline, traj.vehicle_id, traj.frame, labels.label),
        'agreement': compare(online, offline),
        'predictions_bag': str(recorded),
    }
    (out_dir / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    if make_plot:
        plot(traj, labels, online, out_dir / 'demo.png')
    return summary


def plot(traj, labels, online: PredictionTable, path: Path) -> None:
    """Plot the predicted probabilities of the vehicles that changed lanes most clearly."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    changers = np.unique(traj.vehicle_id[labels.label != LANE_KEEP]
                         [labels.label[labels.label != LANE_KEEP] < LANE_KEEP])
    counts = [(int((online.vehicle_id == v).sum()), int(v)) for v in changers]
    chosen = [v for _, v in sorted(counts, reverse=True)[:3]]
    fig, axes = plt.subplots(max(len(chosen), 1), 1, figsize=(8, 2.4 * max(len(chosen), 1)),
                             squeeze=False)
    for ax, vid in zip(axes[:, 0], chosen):
        rows = np.flatnonzero(online.vehicle_id == vid)
        t = online.frame[rows] * FRAME_PERIOD_S
        for c, colour in zip(range(3), ('tab:blue', 'tab:red', 'tab:green')):
            ax.plot(t, online.probabilities[rows, c], color=colour, label=CLASS_NAMES[c])
        own = (traj.vehicle_id == vid)
        lane = traj.lane[own]
        change_t = traj.time_s[own][1:][np.diff(lane) != 0]
        for x in change_t:
            ax.axvline(x, color='k', linestyle='--', linewidth=1)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel(f'vehicle {vid}')
        ax.legend(loc='center left', fontsize=8)
    axes[-1, 0].set_xlabel('time (s); dashed: lane index changes')
    fig.suptitle('Predicted P(LCL), P(LCR), P(LK) from the ROS nodes')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def print_summary(summary: dict) -> None:
    """Print the summary as a small table."""
    print(f"bag {summary['bag']}: {summary['frames_in_bag']} frames, "
          f"{summary['prediction_messages']} prediction messages, {summary['wall_s']:.1f} s")
    print(f"exit codes {summary['exit_codes']}")
    header = (f"{'':10s}{'scored':>8s}{'acc':>7s}"
              + ''.join(f'{"F1 " + c:>9s}' for c in CLASS_NAMES)
              + ''.join(f'{"AUC " + c:>9s}' for c in CLASS_NAMES))
    print(header)
    for name in ('online', 'offline'):
        s = summary[name]
        print(f"{name:10s}{s['scored']:8d}{s['accuracy']:7.3f}"
              + ''.join(f'{x:9.3f}' for x in s['f1']) + ''.join(f'{x:9.3f}' for x in s['auc']))
    a = summary['agreement']
    print(f"ROS vs offline: {a['matched']} of {a['online']} predictions matched, "
          f"max |dp| {a['max_abs_diff']:.4f}, mean |dp| {a['mean_abs_diff']:.5f}, "
          f"same manoeuvre {a['same_maneuver']:.4f}")
    print(f"predictions bag (open in Foxglove): {summary['predictions_bag']}")


def main(argv: list[str] | None = None) -> int:
    """Run the demo (see --help)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--bag', type=Path, default=DEFAULT_BAG)
    parser.add_argument('--out', type=Path, default=PROJECT_ROOT / 'reports' / 'demo')
    parser.add_argument('--model', type=Path, default=DEFAULT_MODEL)
    parser.add_argument('--domain-id', type=int, default=17)
    parser.add_argument('--three-nodes', action='store_true',
                        help='run tracker_adapter, estimator and predictor as three processes '
                             'instead of the fused pipeline node')
    args = parser.parse_args(argv)
    summary = run(args.bag, args.out, domain_id=args.domain_id, model=args.model,
                  three_nodes=args.three_nodes)
    print_summary(summary)
    print(f"summary {args.out / 'summary.json'}, plot {args.out / 'demo.png'}")
    return 0 if not summary['tracebacks'] and not any(summary['exit_codes'].values()) else 1


if __name__ == '__main__':
    sys.exit(main())
