"""
Traffic as a rosbag2 MCAP bag of tracker input and ground-truth labels, from any source.

Sources: the project's SUMO I-80-like scenario (exported in the NGSIM format and read back by
the same loader as real NGSIM data, feet and smoothing included), an NGSIM highway ``.txt`` or
data.transportation.gov CSV export a user downloads, or CommonRoad scenarios. Lane-change labels
come from the same labelling code for all of them (see
:func:`lc_predictor.bag.convert.write_traffic_bag` for the bag layout). ``--map-frame`` with one
CommonRoad file writes its recording as a map-frame tracker instead (``MapObjectArray`` on
``/map_objects``, x/y rebuilt on its lanelet network, tracker input mode, at ``--map-rate-hz``
with jitter and dropped messages; no labels), for a node started with that file as
``lane_map_file``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
import sys
import tempfile

from lc_predictor.bag.convert import RowLabelArrays, write_map_bag, write_traffic_bag
from lc_predictor.bag.errors import BagError
from lc_predictor.traffic import ngsim
from lc_predictor.traffic.labels import label_rows, lane_change_events
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import export, simulate
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np

HORIZON_S = 3.0
MAP_START_NS = 1_000_000_000  # map-frame bags: stamps are the recording's time + 1 s


def simulated_traffic(minutes: float, seed: int) -> Trajectories:
    """Run the SUMO scenario and return its traffic as read back from the NGSIM export."""
    result = simulate(replace(ScenarioConfig(), minutes=minutes, seed=seed))
    with tempfile.TemporaryDirectory(prefix='lc_sumo_export_') as tmp:
        paths = export(result, Path(tmp))
        return ngsim.read_txt(paths['trajectories'])


def labelled(traj: Trajectories, lane_count: int = ngsim.I80_LANE_COUNT,
             horizon_s: float = HORIZON_S) -> RowLabelArrays:
    """Return the lane-change labels of every row (default: I-80's 6 lanes + ramp)."""
    events = lane_change_events(traj, lane_count=lane_count)
    labels = label_rows(traj, events, horizon_s=horizon_s)
    return RowLabelArrays(label=labels.label, time_to_change_s=labels.time_to_change_s,
                          horizon_s=horizon_s)


def write_bag(path: Path, traj: Trajectories, lane_count: int, *, start_s: float | None = None,
              duration_s: float | None = None) -> dict[str, float]:
    """
    Label traffic and write the frames in [start_s, start_s + duration_s) as a bag.

    Labels are computed on the whole table before cutting, so windows near the cut keep their
    true future.
    """
    labels = labelled(traj, lane_count)
    keep = np.ones(len(traj), dtype=bool)
    if start_s is not None:
        keep &= traj.time_s >= start_s - 1e-9
        if duration_s is not None:
            keep &= traj.time_s < start_s + duration_s - 1e-9
    cut = traj.select(keep)
    cut_labels = RowLabelArrays(label=labels.label[keep],
                                time_to_change_s=labels.time_to_change_s[keep],
                                horizon_s=labels.horizon_s)
    frames = write_traffic_bag(path, cut, cut_labels)
    counts = {name: int((cut_labels.label == code).sum())
              for name, code in (('LCL', 0), ('LCR', 1), ('LK', 2))}
    return {'frames': frames, 'rows': len(cut),
            'vehicles': int(len(set(cut.vehicle_id.tolist()))), **counts}


def one_after_another(parts: list[Trajectories], pause_s: float = 2.0) -> Trajectories:
    """
    Concatenate recordings in time, each starting pause_s after the previous one ended.

    Recordings of one site all start at t = 0; played together their vehicles would meet.
    """
    shifted, offset = [], 0.0
    for part in parts:
        start = float(part.time_s.min())
        moved = part.select(np.arange(len(part)))
        moved.time_s = part.time_s - start + offset
        moved.frame = np.round(moved.time_s / FRAME_PERIOD_S).astype(np.int64)
        shifted.append(moved)
        offset = float(moved.time_s.max()) + pause_s
    return Trajectories.concatenate(shifted)


def load_source(args: argparse.Namespace) -> tuple[Trajectories, int]:
    """Return the traffic named on the command line and its mainline lane count."""
    if args.ngsim_txt:
        return ngsim.read_txt(args.ngsim_txt), args.lane_count
    if args.ngsim_csv:
        return ngsim.read_export_csv(args.ngsim_csv, location=args.location), args.lane_count
    if args.commonroad:
        from lc_predictor.traffic.commonroad_import import import_recordings
        recordings = import_recordings(args.commonroad)
        lane_count = max(r.lane_count for r in recordings)
        return one_after_another([r.trajectories for r in recordings]), lane_count
    return simulated_traffic(args.minutes, args.seed), ngsim.I80_LANE_COUNT


def write_map_frame_bag(path: Path, scenario: Path, rate_hz: float, jitter_s: float,
                        drop: float, seed: int) -> dict[str, float]:
    """
    Write one CommonRoad recording as map-frame tracker messages on its own lanelet network.

    :param path: bag folder to create.
    :param scenario: a CommonRoad scenario ``.xml`` (recording and lane map).
    :param rate_hz: the tracker's rate.
    :param jitter_s: uniform stamp jitter (s).
    :param drop: share of lost messages.
    :param seed: of jitter and drops.
    """
    from lc_predictor.road import LaneMap, RoadProjection
    from lc_predictor.road.map_stream import map_stream
    from lc_predictor.traffic.commonroad_import import import_recordings
    if scenario.suffix.lower() != '.xml' or not scenario.is_file():
        raise ValueError(f'--map-frame needs one CommonRoad .xml file, got {scenario}')
    (recording,) = import_recordings(scenario, input_mode='tracker')
    road = RoadProjection(LaneMap.from_commonroad_file(scenario))
    messages = map_stream(recording.trajectories, road, rate_hz, jitter_s=jitter_s, drop=drop,
                          seed=seed)
    # the tracker reports half a period before the recording's first row (t = 0): start at 1 s
    written = write_map_bag(path, messages, road.frame_id, start_time_ns=MAP_START_NS)
    return {'messages': written, 'rows': len(recording.trajectories),
            'lane_count': recording.lane_count, 'frame_id': road.frame_id}


def main(argv: list[str] | None = None) -> int:
    """Write a bag of simulated or real traffic (see --help)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('output', type=Path, help='bag folder to create')
    source = parser.add_mutually_exclusive_group()
    source.add_argument('--ngsim-txt', type=Path, help='NGSIM highway trajectories .txt')
    source.add_argument('--ngsim-csv', type=Path, help='data.transportation.gov NGSIM export')
    source.add_argument('--commonroad', type=Path,
                        help='CommonRoad scenario .xml or a folder of them')
    parser.add_argument('--location', help='with --ngsim-csv: the site, e.g. i-80')
    parser.add_argument('--lane-count', type=int, default=ngsim.I80_LANE_COUNT,
                        help='mainline lanes of an NGSIM site (I-80: 6)')
    parser.add_argument('--minutes', type=float, default=2.0, help='SUMO: simulated minutes')
    parser.add_argument('--seed', type=int, default=7, help='SUMO: seed')
    parser.add_argument('--start', type=float, default=None, help='first second kept')
    parser.add_argument('--duration', type=float, default=None, help='seconds kept')
    parser.add_argument('--map-frame', action='store_true',
                        help='with --commonroad FILE.xml: MapObjectArray at --map-rate-hz')
    parser.add_argument('--map-rate-hz', type=float, default=20.0, help='map frame: rate')
    parser.add_argument('--map-jitter-s', type=float, default=0.02,
                        help='map frame: uniform stamp jitter (s)')
    parser.add_argument('--map-drop', type=float, default=0.02,
                        help='map frame: share of dropped messages')
    args = parser.parse_args(argv)
    if args.output.exists():
        print(f'error: {args.output} already exists', file=sys.stderr)
        return 1
    try:
        if args.map_frame:
            if not args.commonroad:
                raise ValueError('--map-frame needs --commonroad FILE.xml')
            summary = write_map_frame_bag(args.output, args.commonroad, args.map_rate_hz,
                                          args.map_jitter_s, args.map_drop, args.seed)
            print(' '.join(f'{k}={v}' for k, v in summary.items()))
            return 0
        traj, lane_count = load_source(args)
    except (OSError, ValueError, BagError) as err:  # NgsimFormatError: a ValueError naming line
        print(f'error: {err}', file=sys.stderr)
        return 1
    summary = write_bag(args.output, traj, lane_count, start_s=args.start,
                        duration_s=args.duration)
    print(' '.join(f'{k}={v}' for k, v in summary.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
