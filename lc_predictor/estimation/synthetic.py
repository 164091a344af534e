"""
Synthetic single-lane IDM car-following, for verifying and benchmarking the estimators.

Each of N independent followers drives behind its own leader whose speed oscillates (a slow
wave plus a faster one, 4-20 m/s, like congested freeway traffic). The follower is a pure IDM
(:mod:`lc_predictor.estimation.idm`) whose parameters may change over time, e.g. square waves
as in the paper's Fig. 3. Integration is ballistic at ``FRAME_PERIOD_S``; the "measured"
acceleration is the forward difference of speed, so a noiseless run is fitted exactly by the
true parameters. :func:`add_measurement_noise` adds NGSIM-like noise.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.estimation.idm import idm_acceleration, IdmFixedParameters
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np


@dataclass
class CarFollowingRun:
    """Time-major (K, N) arrays of K steps for N followers, plus the true (K, N, 3) params."""

    s: np.ndarray  # follower front-bumper position, m
    s_lead_rear: np.ndarray  # leader rear-bumper position, m (gap = s_lead_rear - s)
    v: np.ndarray
    a: np.ndarray
    gap: np.ndarray
    v_lead: np.ndarray
    true_parameters: np.ndarray


def square_wave_parameters(steps: int, n: int, period_s: float = 60.0,
                           low: tuple[float, float, float] = (1.0, 1.0, 3.9),
                           high: tuple[float, float, float] = (2.0, 2.0, 4.1),
                           seed: int = 0) -> np.ndarray:
    """
    Return (steps, n, 3) [T, a, delta] that switch between ``low`` and ``high``.

    Each parameter has its own square wave (periods ``period_s``, ``1.5 period_s`` and
    ``2 period_s``); each follower gets a random phase.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(steps)[:, None] * FRAME_PERIOD_S
    phase = rng.uniform(0.0, 1.0, (n, 3))
    out = np.empty((steps, n, 3))
    for j, factor in enumerate((1.0, 1.5, 2.0)):
        upper = ((t / (factor * period_s) + phase[None, :, j]) % 1.0) < 0.5
        out[..., j] = np.where(upper, high[j], low[j])
    return out


def simulate(parameters: np.ndarray, fixed: IdmFixedParameters = IdmFixedParameters(),
             seed: int = 0) -> CarFollowingRun:
    """Simulate N followers for K steps with the given (K, N, 3) IDM parameters."""
    steps, n, _ = parameters.shape
    rng = np.random.default_rng(seed)
    t = np.arange(steps + 1)[:, None] * FRAME_PERIOD_S
    phase = rng.uniform(0.0, 2.0 * np.pi, (2, n))
    v_lead = 12.0 + 5.0 * np.sin(2 * np.pi * t / 45.0 + phase[0]) + 3.0 * np.sin(
        2 * np.pi * t / 11.0 + phase[1])
    x_lead = 50.0 + np.concatenate([np.zeros((1, n)), np.cumsum(v_lead[:-1], 0)]) * (
        FRAME_PERIOD_S)
    v = np.empty((steps + 1, n))
    x = np.empty((steps + 1, n))
    v[0] = v_lead[0]
    p0 = parameters[0]
    x[0] = x_lead[0] - (fixed.s0_m + v[0] * p0[:, 0]) - 5.0
    acc = np.empty((steps, n))
    for k in range(steps):
        gap = x_lead[k] - x[k]
        p = parameters[k]
        acc[k] = idm_acceleration(v[k], gap, v_lead[k], p[:, 0], p[:, 1], p[:, 2], fixed)
        v_next = np.maximum(v[k] + acc[k] * FRAME_PERIOD_S, 0.0)
        x[k + 1] = x[k] + 0.5 * (v[k] + v_next) * FRAME_PERIOD_S
        v[k + 1] = v_next
    measured = np.diff(v, axis=0) / FRAME_PERIOD_S
    return CarFollowingRun(s=x[:-1], s_lead_rear=x_lead[:-1], v=v[:-1], a=measured,
                           gap=(x_lead - x)[:-1], v_lead=v_lead[:-1], true_parameters=parameters)


def add_measurement_noise(run: CarFollowingRun, seed: int = 0, gap_sd_m: float = 0.3,
                          speed_sd_mps: float = 0.1, acc_sd_mps2: float = 0.15,
                          correlation_steps: float = 10.0) -> CarFollowingRun:
    """
    Return a copy with NGSIM-like noise: AR(1) errors of about 1 s correlation time.

    The standard deviations are those of the residual error of smoothed NGSIM trajectories
    (Montanino & Punzo 2015 report about 0.2-0.5 m in position and 0.1-0.2 m/s^2 in
    acceleration after their reconstruction).
    """
    rng = np.random.default_rng(seed)
    rho = np.exp(-1.0 / correlation_steps)

    def ar1(sd: float) -> np.ndarray:
        e = rng.normal(0.0, sd * np.sqrt(1 - rho * rho), run.v.shape)
        e[0] = rng.normal(0.0, sd, run.v.shape[1])
        for k in range(1, e.shape[0]):
            e[k] += rho * e[k - 1]
        return e

    return CarFollowingRun(s=run.s, s_lead_rear=run.s_lead_rear, v=run.v + ar1(speed_sd_mps),
                           a=run.a + ar1(acc_sd_mps2), gap=run.gap + ar1(gap_sd_m),
                           v_lead=run.v_lead + ar1(speed_sd_mps),
                           true_parameters=run.true_parameters)
