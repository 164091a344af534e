"""
Compare the lateral motion of simulated SUMO traffic with real US-101 lane changes.

Prints a table and writes ``reports/lateral_stats/lateral_stats.png`` and ``.json``: lane-change
duration (from the last frame within 0.5 m of the old lane centre to the first within 0.5 m of
the new one), peak lateral speed during the change (d difference over 1 s, the same for every
source), in-lane lateral offset spread (per-vehicle sd of the offset from the lane centre, 3 s
or more from any change), the left share of lane changes and the changes per vehicle-hour and
per vehicle-km; see ``sumo_sim.lateral_statistics``.

Real reference: the CommonRoad US-101 dev sets (never the acceptance archives), as imported
(``smooth=False``: raw positions, what a tracker delivers) and smoothed beside it, and the left
share of the real I-80 events (merges left out). Simulated: both lateral models of
``ScenarioConfig`` for the given seeds, on the full 500 m tracks and cut into windows as long as
the real recordings (``--window-s``, default 8 s; changes whose start or end falls outside a
window are truncated as in the real data, which biases the real durations short).

For the sublane model it also prints how lane changes per vehicle go with the drawn driver
style (Spearman rank correlations with T, a and the eagerness of the ground truth).

Usage: ``python tools/lateral_stats.py --minutes 5 --seeds 1 2``
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
from pathlib import Path
import sys
import time

from lc_predictor.shared_data import shared_file
from lc_predictor.traffic.commonroad_import import load_dev_set
from lc_predictor.traffic.labels import lane_change_events, LEFT, RIGHT
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import (lateral_statistics, LateralStatistics, simulate,
                                           SimulationResult)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np

SIM_LANES = 6
ROWS = ('lane_changes', 'complete_changes', 'duration_p10_s', 'duration_median_s',
        'duration_p90_s', 'peak_vd_median_mps', 'peak_vd_p90_mps', 'offset_sd_median_m',
        'offset_sd_p90_m', 'offset_pooled_sd_m', 'left_share', 'changes_per_vehicle_hour',
        'changes_per_vehicle_km', 'mean_speed_mps')


def split_windows(traj: Trajectories, window_s: float) -> Trajectories:
    """
    Cut every track into consecutive windows of ``window_s`` (new vehicle ids).

    :param traj: rows sorted by (vehicle_id, frame)
    :param window_s: window length, s
    :return: the same rows; vehicle ids ``id * 10000 + window index``
    """
    frames = max(1, int(round(window_s / FRAME_PERIOD_S)))
    ids, first = np.unique(traj.vehicle_id, return_index=True)
    start = dict(zip(ids.tolist(), traj.frame[first].tolist()))
    offset = traj.frame - np.array([start[v] for v in traj.vehicle_id.tolist()], np.int64)
    return replace(traj, vehicle_id=traj.vehicle_id * 10000 + offset // frames)


def real_i80_left_share() -> float:
    """Return the left share of the real I-80 lane changes (NaN without the file)."""
    from lc_predictor.traffic.labels import read_lane_change_events_csv
    path = shared_file('ngsim', 'i80_lane_change_events.csv')
    if not path.exists():
        return float('nan')
    events = read_lane_change_events_csv(path)
    left, right = np.sum(events.kind == LEFT), np.sum(events.kind == RIGHT)
    return float(left / (left + right))


def real_columns() -> dict[str, tuple[dict[str, float], LateralStatistics]]:
    """Return the US-101 dev figures, raw and smoothed (empty without the data)."""
    out = {}
    try:
        sets = {'US-101 raw': load_dev_set(smooth=False), 'US-101 smoothed': load_dev_set()}
    except FileNotFoundError as error:
        print(f'real data not found: {error}', file=sys.stderr)
        return out
    for name, recordings in sets.items():
        stats = LateralStatistics.combine(
            [lateral_statistics(r.trajectories, lane_count=r.lane_count) for r in recordings])
        figures = stats.summary()
        figures['mean_speed_mps'] = float(np.mean(np.concatenate(
            [r.trajectories.v for r in recordings])))
        out[name] = (figures, stats)
    return out


def driver_correlations(results: list[SimulationResult]) -> dict[str, float]:
    """Return Spearman correlations of lane changes per vehicle with drawn driver columns."""
    changes, columns = [], {'T_s': [], 'a_mps2': [], 'eagerness': []}
    for result in results:
        traj = result.trajectories
        events = lane_change_events(traj, lane_count=SIM_LANES)
        discretionary = (events.kind == LEFT) | (events.kind == RIGHT)
        ids = np.unique(traj.vehicle_id)
        count = dict(zip(*np.unique(events.vehicle_id[discretionary], return_counts=True)))
        row = {int(v): i for i, v in enumerate(result.ground_truth['vehicle_id'].tolist())}
        index = np.array([row[int(v)] for v in ids])
        changes.append(np.array([count.get(v, 0) for v in ids.tolist()], np.float64))
        for name in columns:
            columns[name].append(np.asarray(result.ground_truth[name])[index])

    def rank(x: np.ndarray) -> np.ndarray:
        order = np.argsort(x, kind='stable')
        ranks = np.empty(x.size)
        ranks[order] = np.arange(x.size)
        return ranks

    n = rank(np.concatenate(changes))
    return {f'spearman(changes, {name})': float(np.corrcoef(n, rank(np.concatenate(v)))[0, 1])
            for name, v in columns.items()}


def _print_table(columns: dict[str, dict[str, float]]) -> None:
    """Print the figures side by side."""
    names = list(columns)
    print(f'{"":26s}' + ''.join(f'{n:>17s}' for n in names))
    for key in ROWS:
        cells = []
        for name in names:
            value = columns[name].get(key, float('nan'))
            cells.append(f'{value:17d}' if isinstance(value, (int, np.integer))
                         else f'{value:17.3f}')
        print(f'{key:26s}' + ''.join(cells))


def _plot(stats: dict[str, LateralStatistics], path: Path) -> None:
    """Write histograms of durations, peak lateral speeds and in-lane offset sd."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = (('durations_s', 'lane-change duration (s)', np.arange(0.0, 12.5, 0.5)),
              ('peak_lateral_speed_mps', 'peak lateral speed (m/s)', np.arange(0.0, 3.01, 0.1)),
              ('offset_sd_m', 'in-lane offset sd per vehicle (m)', np.arange(0.0, 0.81, 0.025)))
    for ax, (name, label, bins) in zip(axes, panels):
        for source, stat in stats.items():
            values = getattr(stat, name)
            if values.size:
                ax.hist(np.clip(values, bins[0], bins[-1]), bins=bins, density=True,
                        histtype='step', linewidth=1.6, label=f'{source} (n={values.size})')
        ax.set_xlabel(label)
        ax.set_ylabel('density')
        ax.legend(fontsize=7)
    fig.suptitle('lateral motion: real US-101 (dev, raw) vs SUMO (8 s windows)')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Measure real and simulated lateral motion; print, plot and save the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, default=5.0)
    parser.add_argument('--seeds', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--window-s', type=float, default=8.0,
                        help='window length of the real-like cut of the simulated tracks')
    parser.add_argument('--models', nargs='+', default=['lc2013', 'sublane'])
    parser.add_argument('--out', type=Path, default=Path('reports/lateral_stats'))
    args = parser.parse_args(argv)

    columns: dict[str, dict[str, float]] = {}
    plotted: dict[str, LateralStatistics] = {}
    for name, (figures, stats) in real_columns().items():
        columns[name] = figures
        if name == 'US-101 raw':
            plotted[name] = stats
    columns['I-80 events'] = {'left_share': real_i80_left_share()}
    extra = {}
    for model in args.models:
        results = []
        for seed in args.seeds:
            started = time.perf_counter()
            results.append(simulate(ScenarioConfig(minutes=args.minutes, seed=seed,
                                                   lateral_model=model)))
            print(f'{model} seed {seed}: {args.minutes:g} min in '
                  f'{time.perf_counter() - started:.1f} s wall', flush=True)
        speed = float(np.mean(np.concatenate([r.trajectories.v for r in results])))
        for label, cut in ((model, None), (f'{model} {args.window_s:g} s', args.window_s)):
            stats = LateralStatistics.combine([lateral_statistics(
                r.trajectories if cut is None else split_windows(r.trajectories, cut),
                lane_count=SIM_LANES) for r in results])
            columns[label] = dict(stats.summary(), mean_speed_mps=speed)
            if cut is not None:
                plotted[label] = stats
        if model == 'sublane':
            extra = driver_correlations(results)
    _print_table(columns)
    for key, value in extra.items():
        print(f'sublane {key}: {value:+.3f}')
    args.out.mkdir(parents=True, exist_ok=True)
    _plot(plotted, args.out / 'lateral_stats.png')
    (args.out / 'lateral_stats.json').write_text(json.dumps(
        {'columns': columns, 'sublane_driver_correlations': extra, 'minutes': args.minutes,
         'seeds': args.seeds, 'window_s': args.window_s}, indent=2, default=float) + '\n')
    print(f'wrote {args.out / "lateral_stats.png"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
