"""
Choose the lateral causal filter's noise on the CommonRoad US-101 dev set (never acceptance).

For each (measurement sd, lateral acceleration sd) of a small grid, the raw dev recordings go
through :func:`lc_predictor.traffic.causal_kinematics.causal_kinematics` and the causal lateral
speed is compared with the centred 1.5 s Savitzky-Golay lateral speed of the same rows (the best
non-causal estimate at hand): RMSE over all rows, and over rows within 3 s of a lane change.

    python tools/causal_filter_grid.py
"""

from __future__ import annotations

import argparse
import itertools

from lc_predictor.traffic.causal_kinematics import (causal_kinematics, CausalKinematics,
                                                    LATERAL_SETTINGS, RateFilterSettings)
from lc_predictor.traffic.commonroad_import import load_dev_set
from lc_predictor.traffic.labels import label_rows, lane_change_events
from lc_predictor.traffic.smoothing import smooth_kinematics
import numpy as np


def main() -> None:
    """Print the grid as a table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--measurement-sd', type=float, nargs='+',
                        default=[0.1, 0.15, 0.25, 0.4])
    parser.add_argument('--acceleration-sd', type=float, nargs='+',
                        default=[0.3, 0.5, 1.0, 2.0])
    args = parser.parse_args()
    recordings = load_dev_set(smooth=False)
    reference, near = [], []
    for rec in recordings:
        traj = rec.trajectories
        reference.append(smooth_kinematics(traj).vd)
        events = lane_change_events(traj, lane_count=rec.lane_count)
        ttc = label_rows(traj, events, horizon_s=3.0).time_to_change_s
        near.append(ttc >= 0)
    reference, near = np.concatenate(reference), np.concatenate(near)
    print('measurement_sd  acceleration_sd  rmse_all  rmse_near_change  (m/s)')
    for r, q in itertools.product(args.measurement_sd, args.acceleration_sd):
        settings = RateFilterSettings(measurement_sd=r, rate_change_sd=q,
                                      initial_rate_sd=LATERAL_SETTINGS.initial_rate_sd)
        vd = np.concatenate([causal_kinematics(rec.trajectories,
                                               CausalKinematics(lateral=settings)).vd
                             for rec in recordings])
        err = vd - reference
        print(f'{r:14.2f}  {q:15.2f}  {np.sqrt(np.mean(err ** 2)):8.4f}  '
              f'{np.sqrt(np.mean(err[near] ** 2)):16.4f}')


if __name__ == '__main__':
    main()
