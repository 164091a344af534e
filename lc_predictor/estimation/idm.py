"""
Intelligent Driver Model (IDM): fixed parameters, defaults and the vectorised acceleration.

Treiber, Hennecke & Helbing (2000), in the form of Treiber & Kesting, *Traffic Flow Dynamics*
(2013), eqs. (11.2)-(11.3)::

    dv/dt = a (1 - (v / v0)^delta - (s*(v, dv) / s)^2)
    s*(v, dv) = s0 + max(0, v T + v dv / (2 sqrt(a b))),   dv = v - v_preceding

with ``s`` the bumper-to-bumper gap. The ``max(0, .)`` keeps the desired gap from dropping
below ``s0`` when the leader pulls away fast (Treiber & Kesting's recommended form).

The estimated parameters are ``T`` (time headway, s), ``a`` (maximum acceleration, m/s^2) and
``delta`` (acceleration exponent); they are always stored in that order, ``[T, a, delta]``.
``v0``, ``s0`` and ``b`` are fixed and configurable (:class:`IdmFixedParameters`).

Free road (no preceding vehicle) is an infinite gap: the interaction term is 0. Gaps at or below
zero (overlap, bad data) are clipped to :data:`MIN_GAP_M` so that the result stays finite; the
estimator masks such steps, MOBIL flags them unsafe. SI units throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PARAMETER_NAMES = ('time_headway', 'max_acceleration', 'exponent')  # column order [T, a, delta]

# Hard bounds of the estimation (the issue / paper): T (s), a (m/s^2), delta (1).
LOWER_BOUNDS = np.array([0.1, 0.1, 3.8])
UPPER_BOUNDS = np.array([5.0, 9.0, 4.2])

# Used for vehicles without an estimate: Treiber & Kesting (2013) Table 11.2, highway
# (T = 1.0 s, a = 1.0 m/s^2, delta = 4).
DEFAULT_PARAMETERS = np.array([1.0, 1.0, 4.0])

MIN_GAP_M = 0.1  # gaps are clipped to this before dividing, so that overlaps stay finite


@dataclass(frozen=True)
class IdmFixedParameters:
    """
    IDM parameters that a window fit holds fixed.

    Defaults are Treiber & Kesting, *Traffic Flow Dynamics* (2013), Table 11.2 (highway):
    desired speed 120 km/h, minimum gap 2 m, comfortable deceleration 1.5 m/s^2. On the
    congested I-80/US-101 data ``v / v0`` is small, so ``v0`` matters little; that ``s0`` and
    ``b`` lie within published NGSIM calibrations (Punzo, Montanino & Ciuffo 2015: s0 about
    1-3 m, b 1-2 m/s^2) is unverified (from memory, not checked against the paper).

    A window does not estimate them: within a 3 s window s0 trades off against T (``s* = s0 +
    v T`` at nearly constant v) and v0 against delta. Instead the window's uncertainty of T
    treats them as nuisance parameters (:func:`~lc_predictor.estimation.identifiability.
    parameter_sd`), so only windows where they cannot absorb T count. Over many windows they
    are estimated per driver: the pooled joint fit (:mod:`lc_predictor.estimation.driver_pool`)
    fits them beside T and a where the pooled speeds spread, and its T and a are published
    there; these values are its prior centre. Effect of other defaults on T recovery:
    ``tools/verify_estimator_sumo.py --nuisance``.

    :param v0_mps: desired speed (m/s).
    :param s0_m: minimum (standstill) gap (m).
    :param b_mps2: comfortable deceleration (m/s^2, positive).
    """

    v0_mps: float = 120.0 / 3.6
    s0_m: float = 2.0
    b_mps2: float = 1.5

    def validate(self) -> None:
        """Raise ValueError unless every parameter is finite and positive (s0 may be 0)."""
        if not (np.isfinite(self.v0_mps) and self.v0_mps > 0.0):
            raise ValueError(f'v0_mps must be finite and > 0, got {self.v0_mps}')
        if not (np.isfinite(self.s0_m) and self.s0_m >= 0.0):
            raise ValueError(f's0_m must be finite and >= 0, got {self.s0_m}')
        if not (np.isfinite(self.b_mps2) and self.b_mps2 > 0.0):
            raise ValueError(f'b_mps2 must be finite and > 0, got {self.b_mps2}')


def idm_acceleration(v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray,
                     time_headway: np.ndarray, max_acceleration: np.ndarray,
                     exponent: np.ndarray,
                     fixed: IdmFixedParameters = IdmFixedParameters()) -> np.ndarray:
    """
    Return the IDM acceleration (m/s^2); all arguments broadcast against each other.

    :param v: own speed (m/s); negative values are treated as 0.
    :param gap: bumper-to-bumper gap (m); ``inf`` means free road, values <= 0 are clipped to
        :data:`MIN_GAP_M`.
    :param v_lead: speed of the preceding vehicle (m/s); ignored where ``gap`` is infinite.
    :param time_headway: ``T`` (s).
    :param max_acceleration: ``a`` (m/s^2).
    :param exponent: ``delta``.
    :param fixed: ``v0``, ``s0``, ``b``.
    :return: the acceleration, finite wherever the inputs are.
    """
    v = np.maximum(np.asarray(v, dtype=np.float64), 0.0)
    gap = np.asarray(gap, dtype=np.float64)
    a = np.asarray(max_acceleration, dtype=np.float64)
    free_road = np.isinf(gap)
    safe_gap = np.where(free_road, 1.0, np.maximum(gap, MIN_GAP_M))
    dv = v - np.where(free_road, v, np.asarray(v_lead, dtype=np.float64))
    dynamic = v * np.asarray(time_headway) + v * dv / (2.0 * np.sqrt(a * fixed.b_mps2))
    s_star = fixed.s0_m + np.maximum(dynamic, 0.0)
    interaction = np.where(free_road, 0.0, (s_star / safe_gap) ** 2)
    return a * (1.0 - (v / fixed.v0_mps) ** np.asarray(exponent) - interaction)


def default_parameters(n: int) -> np.ndarray:
    """Return an (n, 3) array of :data:`DEFAULT_PARAMETERS` rows."""
    return np.tile(DEFAULT_PARAMETERS, (n, 1))
