#!/usr/bin/env python3
"""
Cost of projecting 100 map-frame objects onto the road (issue 13 target: <= 2 ms).

Uses the lanelet network of a real US-101 recording when ../shared is there (else the curved
four-lane test road of ``test/test_road_projection.py`` rebuilt here), places 100 objects on
its lanes and times :func:`lc_predictor.road.to_object_frame` (projection, velocities, drops)
and :meth:`RoadProjection.project_states` alone.

    python tools/bench_projection.py [--objects 100] [--repeats 500]
"""

from __future__ import annotations

import argparse
import sys
import time

from lc_predictor.road import from_road_frame, LaneMap, RoadProjection, to_object_frame
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor.traffic.trajectories import LANE_WIDTH_M
import numpy as np


def _lane_map() -> tuple[LaneMap, str]:
    """Return a US-101 lanelet network if the data is there, else a synthetic curved road."""
    from lc_predictor.shared_data import shared_file
    from lc_predictor.traffic.commonroad_import import DEV_TARBALL, unpack
    tarball = shared_file(*DEV_TARBALL)
    if tarball.exists():
        path = sorted(unpack(tarball).glob('*_T-1.xml'))[0]
        return LaneMap.from_commonroad_file(path), path.name
    phi = np.radians(np.arange(0.0, 90.0, 0.5))
    lanes = []
    for k in range(4):
        left, right = 300.0 + 3.5 * k, 303.5 + 3.5 * k
        lanes.append({'id': k + 1, 'left': np.column_stack((left * np.cos(phi),
                                                            left * np.sin(phi))).tolist(),
                      'right': np.column_stack((right * np.cos(phi),
                                                right * np.sin(phi))).tolist(),
                      'left_neighbour': k or None, 'right_neighbour': k + 2 if k < 3 else None})
    return LaneMap.from_dict({'format': 'lc_predictor.lane_map', 'version': 1,
                              'lanes': lanes}), 'synthetic curved road'


def main(argv: list[str] | None = None) -> int:
    """Time the projection; print median and p99 in ms; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--objects', type=int, default=100)
    parser.add_argument('--repeats', type=int, default=500)
    args = parser.parse_args(argv)
    lane_map, name = _lane_map()
    road = RoadProjection(lane_map)
    rng = np.random.default_rng(0)
    n = args.objects
    length = road.reference.length
    s = rng.uniform(0.1 * length, 0.9 * length, n)
    lane = 1 + (rng.random(n) * (road.lane_count_at(s - 2.25) - 1e-9)).astype(np.int64)
    frame = ObjectFrame(ids=np.arange(n), is_host=np.zeros(n, bool), s=s,
                        d=(lane - 1 + rng.uniform(0.1, 0.9, n)) * LANE_WIDTH_M,
                        v=rng.uniform(5.0, 30.0, n), vd=rng.normal(0.0, 0.3, n),
                        has_vd=np.ones(n, bool), a=rng.normal(0.0, 1.0, n),
                        has_a=np.ones(n, bool), length=np.full(n, 4.5), width=np.full(n, 1.8),
                        lane=lane)
    objects = from_road_frame(road, frame)
    xy = np.column_stack((objects.x, objects.y))
    velocity = np.column_stack((objects.vx, objects.vy))
    for label, call in (
            ('to_object_frame (projection, velocities, drops)',
             lambda: to_object_frame(objects, road)),
            ('RoadProjection.project_states',
             lambda: road.project_states(xy, objects.yaw, objects.length, velocity))):
        for _ in range(20):
            call()
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            call()
            times.append(time.perf_counter() - start)
        ms = np.array(times) * 1e3
        print(f'{label}: {n} objects on {name} ({road.lane_count} lanes): median '
              f'{np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
