#!/usr/bin/env python3
"""
Map-frame input at any rate against the road-frame 10 Hz path on the real US-101 dev set.

For each recording: its road-frame table in an input mode (``tracker``: raw positions, causal
lateral speed; ``as-recorded``: the centred smoothing, for comparison only) is predicted frame
by frame (:func:`lc_predictor.offline_pipeline.predict_traffic`), and the same traffic,
rebuilt to x, y, yaw and velocity on the recording's lanelet network, is published as a
map-frame tracker at each rate with stamp jitter and dropped messages, projected, resampled
and predicted (:mod:`lc_predictor.road.map_stream`). Printed and written to
``reports/map_input/summary.json``: predictions matched, missing, extra, the share with
max |dp| <= 0.02 and dp percentiles. ``--floor`` adds the pipeline's own sensitivity: the
road-frame path again with 1 mm of noise on s. The road-frame rows carry the lane count of the
lane map at their position (the projection of their own rebuilt map-frame state), as the
projected map-frame objects do, so that both paths see the same lanes where lanes begin and
end (USA_US101-10); ``--fixed-lane-count`` gives the road-frame path the map's largest count
everywhere instead.

    python tools/verify_map_input.py --rates 20,12.5,10 --modes tracker,as-recorded --floor
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from lc_predictor.offline_pipeline import objects_of, predict_traffic
from lc_predictor.road import LaneMap, RoadProjection
from lc_predictor.road.map_objects import from_road_frame
from lc_predictor.road.map_stream import compare_predictions, map_stream, predict_map_stream
from lc_predictor.shared_data import PROJECT_ROOT, shared_file
from lc_predictor.traffic.causal_kinematics import apply_input_mode
from lc_predictor.traffic.commonroad_import import DEV_TARBALL, load_dev_set, unpack
from lc_predictor.traffic.tracked_objects import LaneGeometry
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np


def _row(label: str, stats: dict) -> str:
    """Format one comparison."""
    return (f'{label:<34} {stats["reference"]:>6} {stats["missing"]:>5} {stats["extra"]:>5} '
            f'{stats["share_within"]:>8.4f} {stats["dp_p50"]:>8.5f} {stats["dp_p99"]:>7.4f} '
            f'{stats["dp_max"]:>6.3f}')


def _lane_counts(table: Trajectories, road: RoadProjection) -> np.ndarray:
    """Return the lane count at each row: the projection of the row's rebuilt map-frame state."""
    rebuilt = from_road_frame(road, objects_of(table, np.arange(len(table))))
    return road.project_states(np.column_stack((rebuilt.x, rebuilt.y)), rebuilt.yaw,
                               rebuilt.length, np.column_stack((rebuilt.vx, rebuilt.vy))
                               ).lane_count


def _add(total: dict, stats: dict, dp_share_weight: int) -> None:
    """Accumulate counts and the weighted share over recordings."""
    for key in ('reference', 'matched', 'missing', 'extra'):
        total[key] = total.get(key, 0) + stats[key]
    total['within'] = total.get('within', 0.0) + stats['share_within'] * dp_share_weight
    total['dp_max'] = max(total.get('dp_max', 0.0), stats['dp_max'])


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', default='20,12.5,10')
    parser.add_argument('--modes', default='tracker')
    parser.add_argument('--recordings', default='all', help='indices, e.g. 0,3,5, or all')
    parser.add_argument('--jitter-s', type=float, default=0.02)
    parser.add_argument('--drop', type=float, default=0.02)
    parser.add_argument('--linear', action='store_true',
                        help='also with states interpolated linearly between rows')
    parser.add_argument('--floor', action='store_true',
                        help='also the road-frame path with 1 mm noise on s')
    parser.add_argument('--fixed-lane-count', action='store_true',
                        help='road-frame path: one lane count for the whole road, not the '
                             "map's count at each row")
    args = parser.parse_args(argv)
    rates = [float(r) for r in args.rates.split(',')]
    recordings = load_dev_set(smooth=False)
    chosen = (range(len(recordings)) if args.recordings == 'all'
              else [int(i) for i in args.recordings.split(',')])
    folder = unpack(shared_file(*DEV_TARBALL))
    totals: dict[str, dict] = {}
    print(f'{"recording / mode / input":<34} {"preds":>6} {"miss":>5} {"extra":>5} '
          f'{"<=0.02":>8} {"dp p50":>8} {"p99":>7} {"max":>6}')
    start = time.time()
    for index in chosen:
        rec = recordings[index]
        road = RoadProjection(LaneMap.from_commonroad_file(folder / rec.source_files[0]))
        geometry = LaneGeometry(lane_count=rec.lane_count, ramp_lanes=0)
        for mode in args.modes.split(','):
            table = apply_input_mode(rec.trajectories, mode).sorted_by_vehicle()
            counts = None if args.fixed_lane_count else _lane_counts(table, road)
            reference = predict_traffic(table, geometry=geometry, lane_counts=counts)
            runs = []
            for rate in rates:
                runs.append((f'{rate:g} Hz', {'cubic': True, 'rate': rate}))
                if args.linear:
                    runs.append((f'{rate:g} Hz linear', {'cubic': False, 'rate': rate}))
            for label, run in runs:
                stream = map_stream(table, road, run['rate'], jitter_s=args.jitter_s,
                                    drop=args.drop, seed=index, cubic=run['cubic'])
                result = predict_map_stream(stream, road, geometry=geometry)
                stats = compare_predictions(reference, result.predictions)
                stats['resampling'] = result.resampling.describe()
                stats['conversion_dropped'] = result.conversion.dropped
                key = f'{mode} {label}'
                _add(totals.setdefault(key, {}), stats, stats['matched'])
                print(_row(f'{rec.name} {key}', stats), flush=True)
            if args.floor:
                noisy = table.select(np.arange(len(table)))
                noisy.s = noisy.s + np.random.default_rng(index).normal(0.0, 1e-3, len(noisy))
                stats = compare_predictions(reference, predict_traffic(
                    noisy, geometry=geometry, lane_counts=counts))
                _add(totals.setdefault(f'{mode} floor: s + 1 mm noise', {}), stats,
                     stats['matched'])
                print(_row(f'{rec.name} {mode} floor (s + 1 mm)', stats), flush=True)
    print(f'\nall recordings ({time.time() - start:.0f} s):')
    summary = {}
    for key, total in totals.items():
        share = total['within'] / max(total['matched'], 1)
        summary[key] = {**{k: v for k, v in total.items() if k != 'within'},
                        'share_within': share}
        print(f'{key:<34} {total["reference"]:>6} {total["missing"]:>5} {total["extra"]:>5} '
              f'{share:>8.4f} {"":>8} {"":>7} {total["dp_max"]:>6.3f}')
    out = PROJECT_ROOT / 'reports' / 'map_input'
    out.mkdir(parents=True, exist_ok=True)
    (out / 'summary.json').write_text(json.dumps({'args': vars(args), 'totals': summary},
                                                 indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
