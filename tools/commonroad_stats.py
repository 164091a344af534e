"""
Print what the CommonRoad US-101 import holds: recordings, unique vehicles, lane changes.

Counts per set (dev; with ``--acceptance`` also the acceptance set and both together, to check
against ../shared/commonroad/README.md: 961 unique vehicles, 73 left and 38 right changes, 35 and
23 of them after at least 3 s of history). Lane changes are counted two ways:

- ``steps``: every step of the lane index by -1 (left) or +1 (right) between consecutive frames,
  the nearest to the README's lanelet look-ups (which also count back-and-forth flicker);
- ``events``: ``labels.lane_change_events`` with ``--min-dwell`` (lanes held shorter are
  flicker), what the label and evaluation code uses.

"History" is the time from a vehicle's first frame to the first frame in the new lane.

Usage (from the project root, or after ``source tools/env.sh``):
``PYTHONPATH=. python tools/commonroad_stats.py [--acceptance] [--min-dwell 1.0]``
"""

from __future__ import annotations

import argparse
import sys

from lc_predictor.traffic.commonroad_import import load_acceptance_set, load_dev_set, Recording
from lc_predictor.traffic.labels import lane_change_events, LEFT, RIGHT
import numpy as np

MIN_HISTORY_S = 3.0


def set_statistics(recordings: list[Recording], min_dwell_s: float) -> dict[str, int]:
    """Return the counts of one set of recordings."""
    out = {'recordings': len(recordings),
           'files': sum(len(rec.source_files) for rec in recordings),
           'vehicles': 0, 'rows': 0}
    for name in ('steps', 'events'):
        for key in ('left', 'right', 'left_3s', 'right_3s'):
            out[f'{name}_{key}'] = 0
    for rec in recordings:
        traj = rec.trajectories.sorted_by_vehicle()
        ids, first = np.unique(traj.vehicle_id, return_index=True)
        out['vehicles'] += len(ids)
        out['rows'] += len(traj)
        start_s = dict(zip(ids.tolist(), traj.time_s[first].tolist()))
        same = np.diff(traj.vehicle_id) == 0
        step = np.diff(traj.lane)
        history = traj.time_s[1:] - np.array([start_s[v] for v in traj.vehicle_id[1:].tolist()])
        long_enough = history >= MIN_HISTORY_S - 1e-9
        for key, sign in (('left', -1), ('right', 1)):
            hit = same & (step == sign)
            out[f'steps_{key}'] += int(hit.sum())
            out[f'steps_{key}_3s'] += int((hit & long_enough).sum())
        events = lane_change_events(traj, lane_count=rec.lane_count, min_dwell_s=min_dwell_s)
        event_history = events.time_s - np.array(
            [start_s[v] for v in events.vehicle_id.tolist()], dtype=np.float64)
        event_long = event_history >= MIN_HISTORY_S - 1e-9
        for key, kind in (('left', LEFT), ('right', RIGHT)):
            hit = events.kind == kind
            out[f'events_{key}'] += int(hit.sum())
            out[f'events_{key}_3s'] += int((hit & event_long).sum())
    return out


def _print(name: str, stats: dict[str, int], min_dwell_s: float) -> None:
    """Print the counts of one set."""
    print(f'{name}: {stats["recordings"]} recordings, {stats["files"]} files, '
          f'{stats["vehicles"]} unique vehicles, {stats["rows"]} rows')
    for kind, label in (('steps', 'lane index steps'),
                        ('events', f'events (min dwell {min_dwell_s:g} s)')):
        print(f'  {label}: left {stats[f"{kind}_left"]}, right {stats[f"{kind}_right"]}; '
              f'after >= {MIN_HISTORY_S:g} s history: left {stats[f"{kind}_left_3s"]}, '
              f'right {stats[f"{kind}_right_3s"]}')


def main(argv: list[str] | None = None) -> int:
    """Print the per-set counts; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--acceptance', action='store_true',
                        help='also count the acceptance set (final figures only)')
    parser.add_argument('--min-dwell', type=float, default=1.0,
                        help='min_dwell_s of labels.lane_change_events (default 1.0)')
    args = parser.parse_args(argv)
    dev = set_statistics(load_dev_set(), args.min_dwell)
    _print('dev', dev, args.min_dwell)
    if args.acceptance:
        acceptance = set_statistics(load_acceptance_set(), args.min_dwell)
        _print('acceptance', acceptance, args.min_dwell)
        _print('dev + acceptance', {key: dev[key] + acceptance[key] for key in dev},
               args.min_dwell)
        print('README (dev + acceptance, lanelet look-ups): 961 unique vehicles, left 73, '
              'right 38; after >= 3 s history: left 35, right 23')
    return 0


if __name__ == '__main__':
    sys.exit(main())
