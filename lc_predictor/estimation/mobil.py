"""
MOBIL lane-change incentives and safety criterion from IDM accelerations, batched.

Kesting, Treiber & Helbing, "General lane-changing model MOBIL for car-following models",
Transp. Res. Record 1999 (2007), eqs. (1)-(2), for a change of the target T to direction d::

    I_d = (a~_T - a_T) + p ((a~_N - a_N) + (a~_O - a_O))         incentive (m/s^2)
    a~_N >= -b_safe                                               safety criterion

``N`` is the new follower (``d``-lane following), ``O`` the old follower, a tilde the
acceleration after the change. All accelerations are IDM
(:func:`lc_predictor.estimation.idm.idm_acceleration`) with each vehicle's own parameters:

- ``a_T``: behind the old preceding vehicle; ``a~_T``: behind the ``d``-lane preceding vehicle.
- ``a_N``: behind the ``d``-lane preceding vehicle; ``a~_N``: behind the target.
- ``a_O``: behind the target; ``a~_O``: behind the old preceding vehicle.

Defined values: a missing preceding vehicle means free road (interaction term 0); a missing
follower contributes 0 to its bracket and is always safe; a missing lane gives incentive 0,
``valid`` False and ``safe`` False, never a fake incentive. Gaps <= 0 (overlap) make the change
unsafe. Accelerations are limited below by ``-b_max`` (9 m/s^2, the physical limit of
Kesting et al.) so that tiny gaps give large but finite values.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.estimation.idm import idm_acceleration, IdmFixedParameters
from lc_predictor.traffic.neighbourhood import (LEFT_FOLLOWING, LEFT_PRECEDING, OLD_FOLLOWING,
                                                OLD_PRECEDING, RIGHT_FOLLOWING, RIGHT_PRECEDING,
                                                TARGET)
import numpy as np

_SIDES = {'left': (LEFT_PRECEDING, LEFT_FOLLOWING), 'right': (RIGHT_PRECEDING, RIGHT_FOLLOWING)}

B_MAX_MPS2 = 9.0  # physically possible deceleration (Kesting et al. 2007)


@dataclass
class MobilIncentives:
    """Incentives (m/s^2) and flags per row; all (N,), finite."""

    left: np.ndarray
    right: np.ndarray
    left_valid: np.ndarray
    right_valid: np.ndarray
    safe_left: np.ndarray
    safe_right: np.ndarray


# (follower, leader) slot pairs of every IDM acceleration MOBIL needs, evaluated in one batch
_OLD_PAIRS = ((TARGET, OLD_PRECEDING), (OLD_FOLLOWING, TARGET), (OLD_FOLLOWING, OLD_PRECEDING))
_SIDE_PAIRS = {side: ((TARGET, preceding), (following, preceding), (following, TARGET))
               for side, (preceding, following) in _SIDES.items()}
_PAIRS = np.array(_OLD_PAIRS + _SIDE_PAIRS['left'] + _SIDE_PAIRS['right'])


def _accelerations(s: np.ndarray, v: np.ndarray, length: np.ndarray, present: np.ndarray,
                   params: np.ndarray, fixed: IdmFixedParameters
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Return the IDM acceleration of each ``_PAIRS`` follower behind its leader, and the gap."""
    follower, leader = _PAIRS[:, 0], _PAIRS[:, 1]
    p = params[:, follower]  # (N, pairs, 3)
    has = present[:, leader]
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        gap = np.where(has, s[:, leader] - length[:, leader] - s[:, follower], np.inf)
        v_lead = np.where(has, v[:, leader], 0.0)
        acc = idm_acceleration(v[:, follower], gap, v_lead, p[..., 0], p[..., 1], p[..., 2],
                               fixed)
    # overflow from absurd inputs reads as the strongest braking, never NaN or inf
    acc = np.nan_to_num(acc, nan=-B_MAX_MPS2, posinf=-B_MAX_MPS2, neginf=-B_MAX_MPS2)
    return np.clip(acc, -B_MAX_MPS2, np.maximum(p[..., 1], 0.0)), np.nan_to_num(gap, nan=-1.0)


def mobil_incentives(s: np.ndarray, v: np.ndarray, length: np.ndarray, present: np.ndarray,
                     left_lane_exists: np.ndarray, right_lane_exists: np.ndarray,
                     params: np.ndarray, politeness: float = 0.35, b_safe: float = 4.0,
                     fixed: IdmFixedParameters = IdmFixedParameters()) -> MobilIncentives:
    """
    Return the MOBIL incentives to the left and right for every neighbourhood row.

    :param s: (N, 7) front-bumper positions (m) in the Neighbourhoods slot order.
    :param v: (N, 7) speeds (m/s).
    :param length: (N, 7) vehicle lengths (m).
    :param present: (N, 7) bool, slot occupied.
    :param left_lane_exists: (N,) bool.
    :param right_lane_exists: (N,) bool.
    :param params: (N, 7, 3) [T, a, delta] per slot (each vehicle's estimate or the defaults).
    :param politeness: MOBIL politeness factor p.
    :param b_safe: safe deceleration limit (m/s^2, positive).
    :param fixed: fixed IDM parameters.
    :return: incentives, validity and safety flags.
    """
    s, v, length = (np.asarray(x, dtype=np.float64) for x in (s, v, length))
    present = np.asarray(present, dtype=bool)
    finite = np.isfinite(s) & np.isfinite(v) & np.isfinite(length)
    finite &= np.isfinite(params).all(axis=2)
    present = present & finite
    s, v, length = (np.where(present, x, 0.0) for x in (s, v, length))
    params = np.where(present[..., None], params, 1.0)
    acc, gap = _accelerations(s, v, length, present, params, fixed)
    target_ok = present[:, TARGET]
    a_t, a_o, a_o_new = acc[:, 0], acc[:, 1], acc[:, 2]
    has_old_f = present[:, OLD_FOLLOWING]
    old_term = np.where(has_old_f, a_o_new - a_o, 0.0)
    out = {}
    for k, (side, lane_exists) in enumerate((('left', left_lane_exists),
                                             ('right', right_lane_exists))):
        _, following = _SIDES[side]
        first = len(_OLD_PAIRS) + len(_SIDE_PAIRS[side]) * k
        a_t_new, a_n, a_n_new = acc[:, first], acc[:, first + 1], acc[:, first + 2]
        gap_front, gap_back = gap[:, first], gap[:, first + 2]
        has_new_f = present[:, following]
        new_term = np.where(has_new_f, a_n_new - a_n, 0.0)
        valid = np.asarray(lane_exists, dtype=bool) & target_ok
        incentive = a_t_new - a_t + politeness * (new_term + old_term)
        safe = (~has_new_f | ((a_n_new >= -b_safe) & (gap_back > 0.0))) & (gap_front > 0.0)
        out[side] = np.where(valid, incentive, 0.0)
        out[side + '_valid'] = valid
        out['safe_' + side] = valid & safe
    return MobilIncentives(**out)
