"""
Synthetic neighbourhoods with planted lane-change cues, for tests and smoke runs of training.

Each vehicle drives alone on a three-lane road for ``frames`` steps (0.1 s). A lane-changing
vehicle changes at a random frame; in the ``approach_s`` before it the gap to its old-lane
leader shrinks, its speed falls behind that leader, its MOBIL incentive towards the target side
rises and it drifts laterally towards the boundary. Lane-keeping vehicles show none of this.
The cues are noisy but learnable; the data says nothing about real traffic.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP, UNDEFINED
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np


@dataclass
class SyntheticNeighbourhoods:
    """The columns of the ``Neighbourhoods`` contract that the model reads."""

    frame: np.ndarray
    time_s: np.ndarray
    ids: np.ndarray
    present: np.ndarray
    s: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    lateral_offset: np.ndarray
    vd: np.ndarray
    left_lane_exists: np.ndarray
    right_lane_exists: np.ndarray

    def __len__(self) -> int:
        """Return the number of rows."""
        return int(self.frame.shape[0])


@dataclass
class SyntheticScene:
    """Neighbourhoods with per-row characteristics and ground truth."""

    nbh: SyntheticNeighbourhoods
    characteristics: dict
    label: np.ndarray
    time_to_lane_change: np.ndarray


def synthetic_scene(n_vehicles: int = 60, frames: int = 70, *, horizon_s: float = 3.0,
                    approach_s: float = 3.0, seed: int = 0) -> SyntheticScene:
    """
    Generate independent vehicles with planted lane-change cues.

    :param n_vehicles: number of target vehicles.
    :param frames: frames per vehicle.
    :param horizon_s: label horizon H (LCL/LCR if the change is at most H ahead).
    :param approach_s: how long before the change the cues build up.
    :param seed: random seed.
    :return: the scene, rows sorted by (frame, vehicle).
    """
    rng = np.random.default_rng(seed)
    horizon = int(round(horizon_s / FRAME_PERIOD_S))
    approach = int(round(approach_s / FRAME_PERIOD_S))
    parts = []
    for vid in range(1, n_vehicles + 1):
        cls = rng.choice([LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP], p=[0.3, 0.3, 0.4])
        lane = {LANE_CHANGE_LEFT: rng.integers(2, 4), LANE_CHANGE_RIGHT: rng.integers(1, 3),
                LANE_KEEP: rng.integers(1, 4)}[cls]
        f = np.arange(frames)
        change = int(rng.integers(frames // 2, frames)) if cls != LANE_KEEP else frames + 10**6
        progress = np.clip((f - (change - approach)) / approach, 0.0, 1.0)
        progress[f >= change] = 0.0
        side = {LANE_CHANGE_LEFT: -1.0, LANE_CHANGE_RIGHT: 1.0, LANE_KEEP: 0.0}[cls]
        present = rng.random(7) < 0.75
        present[0] = present[1] = True
        v0 = rng.uniform(20.0, 30.0)
        s0 = rng.uniform(0.0, 100.0) + v0 * f * FRAME_PERIOD_S
        s = np.zeros((frames, 7))
        v = np.zeros((frames, 7))
        s[:, 0] = s0
        v[:, 0] = v0 - 2.0 * progress + rng.normal(0.0, 0.3, frames)
        for k in range(1, 7):
            ahead = 1.0 if k % 2 == 1 else -1.0
            gap = ahead * rng.uniform(15.0, 45.0) * np.ones(frames)
            dv = rng.normal(0.0, 1.0) * np.ones(frames)
            if k == 1:
                gap = gap - 12.0 * progress
                dv = dv - 3.0 * progress
            s[:, k] = s0 + gap + rng.normal(0.0, 0.5, frames)
            v[:, k] = v[:, 0] + dv
        lanes = np.zeros((frames, 7), dtype=np.int64)
        lanes[:, [0, 1, 2]] = lane
        lanes[:, [3, 4]] = lane - 1
        lanes[:, [5, 6]] = lane + 1
        offset = np.zeros((frames, 7))
        offset[:, 0] = side * 1.6 * progress ** 2 + rng.normal(0.0, 0.15, frames)
        vd = np.zeros((frames, 7))
        vd[:, 0] = np.gradient(offset[:, 0], FRAME_PERIOD_S) * 0.3
        mask = np.tile(present, (frames, 1))
        mask[:, 3:5] &= lane > 1
        mask[:, 5:7] &= lane < 3
        incentive_noise = rng.normal(0.0, 0.25, (frames, 2))
        incentive_left = -0.4 + incentive_noise[:, 0] + (1.2 * progress if side < 0 else 0.0)
        incentive_right = -0.4 + incentive_noise[:, 1] + (1.2 * progress if side > 0 else 0.0)
        ttlc = np.where(f < change, (change - f) * FRAME_PERIOD_S, -1.0)
        label = np.full(frames, UNDEFINED, dtype=np.int64)
        within = (change - f >= 1) & (change - f <= horizon)
        label[within] = cls
        label[(change - f > horizon) & (f + horizon < frames)] = LANE_KEEP
        ttlc[~within] = -1.0
        ids = np.where(mask, np.arange(7)[None, :] + 10 * (n_vehicles + vid), -1)
        ids[:, 0] = vid
        parts.append({
            'frame': f, 'ids': ids, 'present': mask, 's': np.where(mask, s, 0.0),
            'v': np.where(mask, v, 0.0), 'lane': np.where(mask, lanes, 0),
            'lateral_offset': offset, 'vd': vd,
            'left': np.full(frames, lane > 1), 'right': np.full(frames, lane < 3),
            'time_headway': rng.uniform(0.8, 2.0) + rng.normal(0.0, 0.05, frames),
            'max_acceleration': rng.uniform(0.8, 2.0) + rng.normal(0.0, 0.05, frames),
            'incentive_left': incentive_left, 'incentive_right': incentive_right,
            'label': label, 'ttlc': ttlc})
    merged = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    order = np.lexsort((merged['ids'][:, 0], merged['frame']))
    merged = {key: value[order] for key, value in merged.items()}
    n = len(order)
    nbh = SyntheticNeighbourhoods(
        frame=merged['frame'], time_s=merged['frame'] * FRAME_PERIOD_S, ids=merged['ids'],
        present=merged['present'], s=merged['s'], v=merged['v'], lane=merged['lane'],
        lateral_offset=merged['lateral_offset'], vd=merged['vd'],
        left_lane_exists=merged['left'], right_lane_exists=merged['right'])
    characteristics = {
        'time_headway': merged['time_headway'], 'max_acceleration': merged['max_acceleration'],
        'exponent': np.full(n, 4.0), 'fitting_error': np.full(n, 0.1),
        'idm_valid': np.ones(n, dtype=bool), 'incentive_left': merged['incentive_left'],
        'incentive_right': merged['incentive_right'],
    }
    return SyntheticScene(nbh, characteristics, merged['label'], merged['ttlc'])
