"""
Compare the lane changes of simulated SUMO traffic with the real I-80 events, and time runs.

Runs ``lc_predictor.traffic.sumo_sim`` for a few seeds and prints, beside the 823 real events of
../shared/ngsim/i80_lane_change_events.csv (feet, converted to metres here): left / right /
merge counts (7 -> 6 is a merge, any other lower lane id a change to the left), the left:right
ratio, changes per vehicle and where along the section they happen. The real file carries no
vehicle count; the highest vehicle ID stands in for it (an upper bound, so the real rates
per vehicle printed are lower bounds).

Usage: ``python tools/sumo_lane_change_stats.py --minutes 10 --seeds 1 2 3 [--lateral-model
sublane]``
"""

from __future__ import annotations

import argparse
import csv
import sys
import time

from lc_predictor.shared_data import shared_file
from lc_predictor.traffic.ngsim import FEET_TO_M
from lc_predictor.traffic.sumo_scenario import RAMP_LANE, ScenarioConfig
from lc_predictor.traffic.sumo_sim import simulate, summarize
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np


def real_statistics() -> dict[str, float] | None:
    """Return the counts and positions of the real I-80 events (None if the file is absent)."""
    path = shared_file('ngsim', 'i80_lane_change_events.csv')
    if not path.exists():
        return None
    with open(path, newline='') as stream:
        rows = list(csv.DictReader(stream))
    prev = np.array([int(r['Previous_Lane']) for r in rows])
    new = np.array([int(r['New_Lane']) for r in rows])
    s = np.array([float(r['Local_Y']) for r in rows]) * FEET_TO_M
    merge = (prev == RAMP_LANE) & (new == RAMP_LANE - 1)
    vehicles = max(int(r['ID']) for r in rows)
    return _figures(prev, new, s, merge, vehicles)


def _figures(prev: np.ndarray, new: np.ndarray, s: np.ndarray, merge: np.ndarray,
             vehicles: int) -> dict[str, float]:
    """Return the compared figures of one set of events."""
    left = (new < prev) & ~merge
    right = new > prev
    lane_change = left | right
    return {
        'left': int(left.sum()), 'right': int(right.sum()), 'merge': int(merge.sum()),
        'vehicles': vehicles, 'left_per_vehicle': left.sum() / vehicles,
        'right_per_vehicle': right.sum() / vehicles, 'merge_per_vehicle': merge.sum() / vehicles,
        'left_right_ratio': left.sum() / max(int(right.sum()), 1),
        'median_s_m': float(np.median(s[lane_change])) if lane_change.any() else float('nan'),
        'median_merge_s_m': float(np.median(s[merge])) if merge.any() else float('nan'),
    }


def simulated_statistics(traj: Trajectories) -> dict[str, float]:
    """Return the same figures for recorded trajectories (sorted by vehicle, frame)."""
    same = np.diff(traj.vehicle_id) == 0
    prev = traj.lane[:-1][same]
    new = traj.lane[1:][same]
    s = traj.s[1:][same]
    changed = prev != new
    prev, new, s = prev[changed], new[changed], s[changed]
    merge = (prev == RAMP_LANE) & (new == RAMP_LANE - 1)
    return _figures(prev, new, s, merge, int(np.unique(traj.vehicle_id).size))


def _print_table(columns: dict[str, dict[str, float]]) -> None:
    """Print figures side by side."""
    names = list(columns)
    print(f'{"":22s}' + ''.join(f'{n:>14s}' for n in names))
    for key in next(iter(columns.values())):
        cells = []
        for name in names:
            value = columns[name][key]
            cells.append(f'{value:14d}' if isinstance(value, (int, np.integer))
                         else f'{value:14.3f}')
        print(f'{key:22s}' + ''.join(cells))


def main(argv: list[str] | None = None) -> int:
    """Run the seeds, print timings and the lane-change comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--seeds', type=int, nargs='+', default=[1, 2, 3])
    parser.add_argument('--lateral-model', choices=('lc2013', 'sublane'), default='lc2013',
                        help='ScenarioConfig.lateral_model (see tools/lateral_stats.py)')
    args = parser.parse_args(argv)

    columns: dict[str, dict[str, float]] = {}
    real = real_statistics()
    if real is not None:
        columns['real I-80'] = real
    for seed in args.seeds:
        started = time.perf_counter()
        result = simulate(ScenarioConfig(minutes=args.minutes, seed=seed,
                                         lateral_model=args.lateral_model))
        elapsed = time.perf_counter() - started
        summary = summarize(result)
        print(f'seed {seed}: {args.minutes:g} min in {elapsed:.1f} s wall '
              f'(SUMO loop {result.wall_time_s:.1f} s), {summary["vehicles_departed"]} departed, '
              f'{summary["rows"]} rows, mean speed {summary["mean_speed_mps"]:.1f} m/s',
              flush=True)
        columns[f'sim seed {seed}'] = simulated_statistics(result.trajectories)
    _print_table(columns)
    return 0


if __name__ == '__main__':
    sys.exit(main())
