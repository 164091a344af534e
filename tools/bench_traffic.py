"""
Benchmark the traffic-data layer on a synthetic million-row NGSIM file.

Generates plausible I-80-like traffic (6 mainline lanes and an on-ramp lane 7, about 2000
vehicles over 15 minutes on a 503 m section, some lane changes and merges, position noise),
writes it with :func:`write_txt`, and times reading, smoothing, neighbourhoods and labels.
Nothing here reads the real data.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import tempfile
import time

from lc_predictor.traffic.labels import label_rows, lane_change_events
from lc_predictor.traffic.neighbourhood import build_neighbourhoods
from lc_predictor.traffic.ngsim import I80_LANE_COUNT, read_txt, write_txt
from lc_predictor.traffic.smoothing import smooth_kinematics
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M, Trajectories
import numpy as np

SECTION_M = 503.0
DURATION_FRAMES = 9000  # 15 min


def synthetic_traffic(vehicles: int = 2000, seed: int = 0) -> Trajectories:
    """Return synthetic highway trajectories (about 500 rows per vehicle)."""
    rng = np.random.default_rng(seed)
    ramp = rng.random(vehicles) < 0.1
    lane0 = np.where(ramp, I80_LANE_COUNT + 1, rng.integers(1, I80_LANE_COUNT + 1, vehicles))
    speed = np.clip(rng.normal(12.0 - 0.5 * lane0, 2.0), 5.0, 25.0)
    frames = np.ceil(SECTION_M / (speed * FRAME_PERIOD_S)).astype(np.int64)
    entry = rng.integers(0, DURATION_FRAMES - 100, vehicles)
    frames = np.minimum(frames, DURATION_FRAMES - entry)
    vehicle = np.repeat(np.arange(1, vehicles + 1), frames)
    k = np.arange(vehicle.size) - np.repeat(np.cumsum(frames) - frames, frames)
    t = k * FRAME_PERIOD_S
    v_of = np.repeat(speed, frames)
    s = v_of * t + 0.5 * np.sin(0.3 * t + np.repeat(rng.random(vehicles), frames) * 6.0)
    s += rng.normal(0.0, 0.05, s.size)
    # One lateral move of one lane (3 s, linear) for merging vehicles and 30 % of the others.
    moves = ramp | (rng.random(vehicles) < 0.3)
    direction = np.where(ramp | (lane0 == I80_LANE_COUNT), -1,
                         np.where(lane0 == 1, 1, rng.choice([-1, 1], vehicles)))
    direction = np.where(moves, direction, 0)
    start = rng.uniform(2.0, 30.0, vehicles)
    progress = np.clip((t - np.repeat(start, frames)) / 3.0, 0.0, 1.0)
    d = (np.repeat(lane0, frames) - 0.5 + np.repeat(direction, frames) * progress) * LANE_WIDTH_M
    d += rng.normal(0.0, 0.05, d.size)
    lane = np.clip(np.floor(d / LANE_WIDTH_M).astype(np.int64) + 1, 1, I80_LANE_COUNT + 1)
    frame = np.repeat(entry, frames) + k
    length = np.repeat(rng.choice([4.5, 5.0, 12.0], vehicles, p=[0.6, 0.35, 0.05]), frames)
    return Trajectories(
        vehicle_id=vehicle, frame=frame, time_s=frame * FRAME_PERIOD_S, s=s, d=d, v=v_of,
        a=np.zeros(s.size), length=length, width=np.full(s.size, 1.8), lane=lane)


def main(argv: list[str] | None = None) -> int:
    """Write the synthetic file, time every stage and print rows/s."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--vehicles', type=int, default=2000)
    args = parser.parse_args(argv)
    traj = synthetic_traffic(args.vehicles)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / 'synthetic.txt'
        began = time.perf_counter()
        write_txt(traj, path)
        write_s = time.perf_counter() - began
        size_mb = path.stat().st_size / 1e6
        print(f'synthetic: {len(traj)} rows, {args.vehicles} vehicles, {size_mb:.0f} MB; '
              f'write_txt {write_s:.1f} s (not counted below)')
        stages = []
        began = time.perf_counter()
        loaded = read_txt(path, smooth=False)
        stages.append(('read_txt', time.perf_counter() - began))
    began = time.perf_counter()
    smoothed = smooth_kinematics(loaded)
    stages.append(('smooth_kinematics', time.perf_counter() - began))
    began = time.perf_counter()
    nbh = build_neighbourhoods(smoothed, I80_LANE_COUNT)
    stages.append(('build_neighbourhoods', time.perf_counter() - began))
    began = time.perf_counter()
    events = lane_change_events(smoothed, lane_count=I80_LANE_COUNT)
    labels = label_rows(smoothed, events)
    stages.append(('events + label_rows', time.perf_counter() - began))
    rows = len(loaded)
    for name, seconds in stages:
        print(f'{name:22s} {seconds:6.2f} s  {rows / seconds:12,.0f} rows/s')
    print(f'total {sum(s for _, s in stages):.2f} s for {rows} rows '
          f'({len(nbh)} neighbourhoods, {len(events)} events, '
          f'{np.bincount(labels.label, minlength=256)[[0, 1, 2, 255]].tolist()} '
          f'LCL/LCR/LK/UNDEFINED rows)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
