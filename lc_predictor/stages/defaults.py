"""
Defaults of the per-frame core, defined once: nodes, offline pipeline, training and YAML use these.

The estimator's GA settings live in :class:`lc_predictor.estimation.estimator.EstimatorConfig`;
the values here are the ones the stages add around it (MOBIL, forgetting, time rules, history).
"""

from __future__ import annotations

from pathlib import Path

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M, MAX_STAMP_JUMP_S

__all__ = ['B_SAFE_MPS2', 'DEFAULT_MODEL', 'ESTIMATOR_FORGET_S', 'FRAME_PERIOD_S',
           'JUMP_TOLERANCE_S', 'LANE_COUNT', 'LANE_WIDTH_M', 'LOOP_BACK_S', 'MAX_PENDING_FRAMES',
           'MIN_HISTORY_STEPS', 'POLITENESS', 'PREDICTOR_FORGET_S', 'RAMP_LANES',
           'RESET_AFTER_GAP_S', 'SEED', 'TARGET_RANGE_M']

DEFAULT_MODEL = (Path(__file__).resolve().parents[1] / 'models'
                 / 'lane_change_lstm.pt')  # the shipped model

LANE_COUNT = 6  # I-80 mainline lanes
RAMP_LANES = 1  # I-80's on-ramp beside them
TARGET_RANGE_M = 150.0  # target_selection=host_range: targets within this distance of the host

POLITENESS = 0.35  # MOBIL politeness p
B_SAFE_MPS2 = 4.0  # MOBIL safe deceleration of the new follower (m/s^2)
ESTIMATOR_FORGET_S = 1.0  # the estimator forgets a vehicle unseen this long
SEED = 0  # seed of the GA's random generator

PREDICTOR_FORGET_S = 2.0  # the predictor forgets a vehicle's history unseen this long
MIN_HISTORY_STEPS = 10  # steps of history before a target is predicted (1 s)
MAX_PENDING_FRAMES = 20  # separate nodes: frames waiting for their characteristics

LOOP_BACK_S = 5.0  # a stamp this far behind the last accepted one means time restarted
JUMP_TOLERANCE_S = MAX_STAMP_JUMP_S  # a larger step forward waits for the next message
RESET_AFTER_GAP_S = 10.0  # the estimator restarts all state after a confirmed gap this long
