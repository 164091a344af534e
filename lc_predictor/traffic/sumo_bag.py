"""
Simulated I-80-like traffic as a rosbag2 MCAP bag: SUMO -> NGSIM .txt -> loader -> bag.

The simulation is exported in the NGSIM format and read back by the same loader as real NGSIM
data (feet and smoothing included), so bags of simulated and real traffic are made the same way.
The bag holds the tracker input and the ground-truth labels (see
:func:`lc_predictor.bag.convert.write_traffic_bag`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
import sys
import tempfile

from lc_predictor.bag.convert import RowLabelArrays, write_traffic_bag
from lc_predictor.traffic import ngsim
from lc_predictor.traffic.labels import label_rows, lane_change_events
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import export, simulate
from lc_predictor.traffic.trajectories import Trajectories

HORIZON_S = 3.0


def simulated_traffic(minutes: float, seed: int) -> Trajectories:
    """Run the SUMO scenario and return its traffic as read back from the NGSIM export."""
    result = simulate(replace(ScenarioConfig(), minutes=minutes, seed=seed))
    with tempfile.TemporaryDirectory(prefix='lc_sumo_export_') as tmp:
        paths = export(result, Path(tmp))
        return ngsim.read_txt(paths['trajectories'])


def labelled(traj: Trajectories, horizon_s: float = HORIZON_S) -> RowLabelArrays:
    """Return the lane-change labels of every row (I-80 lane layout: 6 lanes + ramp)."""
    events = lane_change_events(traj, lane_count=ngsim.I80_LANE_COUNT)
    labels = label_rows(traj, events, horizon_s=horizon_s)
    return RowLabelArrays(label=labels.label, time_to_change_s=labels.time_to_change_s,
                          horizon_s=horizon_s)


def write_sumo_bag(path: Path, *, minutes: float, seed: int, start_s: float,
                   duration_s: float) -> dict[str, float]:
    """
    Simulate, label and write frames [start_s, start_s + duration_s) as a bag.

    Labels are computed on the whole run before cutting, so windows near the cut keep their
    true future.
    """
    traj = simulated_traffic(minutes, seed)
    labels = labelled(traj)
    keep = (traj.time_s >= start_s - 1e-9) & (traj.time_s < start_s + duration_s - 1e-9)
    cut = traj.select(keep)
    cut_labels = RowLabelArrays(label=labels.label[keep],
                                time_to_change_s=labels.time_to_change_s[keep],
                                horizon_s=labels.horizon_s)
    frames = write_traffic_bag(path, cut, cut_labels)
    counts = {name: int((cut_labels.label == code).sum())
              for name, code in (('LCL', 0), ('LCR', 1), ('LK', 2))}
    return {'frames': frames, 'rows': len(cut),
            'vehicles': int(len(set(cut.vehicle_id.tolist()))), **counts}


def main(argv: list[str] | None = None) -> int:
    """Write a bag of simulated traffic (see --help)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('output', type=Path, help='bag folder to create')
    parser.add_argument('--minutes', type=float, default=2.0, help='simulated minutes')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--start', type=float, default=60.0, help='first second kept')
    parser.add_argument('--duration', type=float, default=40.0, help='seconds kept')
    args = parser.parse_args(argv)
    if args.output.exists():
        print(f'error: {args.output} already exists', file=sys.stderr)
        return 1
    summary = write_sumo_bag(args.output, minutes=args.minutes, seed=args.seed,
                             start_s=args.start, duration_s=args.duration)
    print(' '.join(f'{k}={v}' for k, v in summary.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
