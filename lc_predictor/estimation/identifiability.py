"""
Whether a window can tell a driver's T and a: reason codes and per-window uncertainty.

A fit that explains a window perfectly says nothing about T when T barely changes the modelled
acceleration there: on a free road, with a far leader, in stopped traffic. Issue 11 measured
exactly that (near-perfect fits, T worse than a constant guess). So every window gets a reason
code (:data:`VALIDITY_NAMES`, also the constants of ``DrivingCharacteristics.msg``), decided in
this order:

1. ``TOO_SHORT``: fewer than ``min_valid_steps`` observed samples (new track, dropped frames).
2. ``NO_LEADER``: fewer than ``min_valid_steps`` steps with a leader.
3. ``STANDSTILL``: fewer than ``min_valid_steps`` of them moving (``v >= min_speed_mps``).
4. ``FREE_ROAD``: fewer usable steps than that (e.g. leader beyond ``MAX_GAP_M``), or the
   median time gap ``gap / v`` over the usable steps above ``max_time_gap_s``: IDM's
   interaction term, the only one holding T, is then small against the free-road term.
5. ``POOR_FIT``: the fitted IDM misses the measured acceleration by more than
   ``max_fitting_error_mps2`` on average (lane changes, another leader, not car-following).
6. ``NOT_IDENTIFIABLE``: the standard deviation of T from the curvature of the fit is above
   ``max_window_time_headway_sd_s``.
7. ``OK`` otherwise.

Uncertainty. Around the fit ``theta = [T, a, delta]`` the sum of squared residuals is locally
quadratic with Gauss-Newton curvature ``J^T J`` (``J`` = derivative of the modelled
acceleration per step, :meth:`~lc_predictor.estimation.cost.IdmWindows.residuals`). With the
residual scale ``sigma`` (root mean square of the window's residuals, at least
``noise_floor_mps2``) the covariance is ``(J^T J / sigma^2 + Lambda)^-1``; ``Lambda`` is a weak
prior, the hard bounds read as uniform (variance ``width^2 / 12``), which keeps the inverse
finite where a parameter has no influence at all. Its diagonal gives ``sd(T)`` and ``sd(a)``.
Everything is batched numpy; no loop over vehicles.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.idm import LOWER_BOUNDS, UPPER_BOUNDS
import numpy as np

VALIDITY_OK = 0
VALIDITY_NO_DATA = 1  # no estimate at all yet (the vehicle is unknown to the estimator)
VALIDITY_TOO_SHORT = 2
VALIDITY_NO_LEADER = 3
VALIDITY_STANDSTILL = 4
VALIDITY_FREE_ROAD = 5
VALIDITY_POOR_FIT = 6
VALIDITY_NOT_IDENTIFIABLE = 7
VALIDITY_NAMES = {
    VALIDITY_OK: 'ok', VALIDITY_NO_DATA: 'no data', VALIDITY_TOO_SHORT: 'too short',
    VALIDITY_NO_LEADER: 'no leader', VALIDITY_STANDSTILL: 'standstill',
    VALIDITY_FREE_ROAD: 'free road', VALIDITY_POOR_FIT: 'poor fit',
    VALIDITY_NOT_IDENTIFIABLE: 'not identifiable'}

# sd of [T, a, delta] under the hard bounds read as uniform: the uncertainty without data
PRIOR_SD = (UPPER_BOUNDS - LOWER_BOUNDS) / np.sqrt(12.0)
# Spread of the parameters a driver has but the estimator fixes, as uniform ranges: delta 2-6
# (wider than its estimation bounds), v0 +- 5 m/s, s0 1-3.5 m, b 1.5-3 m/s^2. Chosen, not from a
# calibration.
DELTA_SD = 4.0 / np.sqrt(12.0)
NUISANCE_SD = np.array([10.0, 2.5, 1.5]) / np.sqrt(12.0)
_PRIOR_PRECISION = 1.0 / np.r_[PRIOR_SD[:2], DELTA_SD, NUISANCE_SD] ** 2


@dataclass(frozen=True)
class IdentifiabilitySettings:
    """
    Thresholds of the reason codes.

    :param min_valid_steps: fewest steps of each kind (observed, with leader, moving, usable).
    :param min_speed_mps: slower steps are standstill.
    :param max_time_gap_s: median time gap above which the window is free road.
    :param max_fitting_error_mps2: mean absolute fitting error above which the fit is poor.
    :param max_window_time_headway_sd_s: sd(T) above which T is not identifiable in the window
        (looser than a valid driver T's limit: OK windows are combined, see
        :mod:`lc_predictor.estimation.estimator`).
    :param noise_floor_mps2: smallest residual scale used for the uncertainty.
    """

    min_valid_steps: int = 10
    min_speed_mps: float = 0.5
    max_time_gap_s: float = 4.0
    max_fitting_error_mps2: float = 0.5
    max_window_time_headway_sd_s: float = 0.14
    noise_floor_mps2: float = 0.05


def row_nanmedian(x: np.ndarray) -> np.ndarray:
    """
    Return the median of each row of a 2-D array, NaN left out (rows need one number).

    Equal to ``np.nanmedian(x, axis=1)`` bit for bit (a sort puts NaN last; the mean of the two
    middle values is the same sum halved), about 8 times faster on (100, 30): numpy's goes
    through masked arrays for small inputs.
    """
    ordered = np.sort(x, axis=1)
    count = np.count_nonzero(~np.isnan(x), axis=1)
    rows = np.arange(x.shape[0])
    return (ordered[rows, (count - 1) // 2] + ordered[rows, count // 2]) / 2


def data_reasons(observed: np.ndarray | None, leader: np.ndarray, v: np.ndarray,
                 gap: np.ndarray, usable: np.ndarray, settings: IdentifiabilitySettings
                 ) -> np.ndarray:
    """
    Return the (N,) reason code that the data alone decide (steps 1-4; OK if none applies).

    :param observed: (N, W) samples that exist, or None if unknown (step 1 skipped).
    :param leader: (N, W) steps marked valid (a leader, finite data).
    :param v: (N, W) own speed (m/s).
    :param gap: (N, W) bumper gap (m).
    :param usable: (N, W) steps that enter the fitting error.
    :param settings: thresholds.
    """
    need = settings.min_valid_steps
    reason = np.full(leader.shape[0], VALIDITY_OK, dtype=np.int64)
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):  # huge gaps: inf
        moving = leader & (v >= settings.min_speed_mps)
        time_gap = np.where(usable, gap / np.maximum(v, settings.min_speed_mps), np.nan)
    count = usable.sum(axis=1)
    median_gap = np.full(leader.shape[0], np.inf)
    has = count > 0
    if has.any():
        median_gap[has] = row_nanmedian(time_gap[has])
    checks = ((count < need) | (median_gap > settings.max_time_gap_s), VALIDITY_FREE_ROAD), (
        moving.sum(axis=1) < need, VALIDITY_STANDSTILL), (
        leader.sum(axis=1) < need, VALIDITY_NO_LEADER)
    for failed, code in checks:
        reason[failed] = code
    if observed is not None:
        reason[observed.sum(axis=1) < need] = VALIDITY_TOO_SHORT
    return reason


def parameter_sd(windows: IdmWindows, theta: np.ndarray, noise_floor_mps2: float,
                 terms: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """
    Return the (N, 3) standard deviations of [T, a, delta] at the fits ``theta``.

    The fixed v0, s0 and b enter as nuisance parameters with prior sd :data:`NUISANCE_SD`, and
    delta with :data:`DELTA_SD` instead of its narrow bounds: T is only identifiable where
    the window tells it apart from a driver's unknown v0, s0, b and delta (issue 11: estimates
    ran 0.3 s high on fast traffic, where ``(v / v0)^delta`` absorbs the misfit).

    :param windows: the prepared windows.
    :param theta: (N, 3) fitted parameters.
    :param noise_floor_mps2: smallest residual scale (m/s^2).
    :param terms: ``windows.residuals(theta)`` when the caller has them (the fit's last).
    """
    residual, jac = windows.residuals(theta) if terms is None else terms
    jac = np.concatenate([jac, windows.nuisance_jacobian(theta)], axis=2)
    return posterior_sd(np.einsum('nwi,nwj->nij', jac, jac), residual, windows.count, 3,
                        _PRIOR_PRECISION, noise_floor_mps2)[:, :3]


def posterior_sd(curvature: np.ndarray, residual: np.ndarray, count: np.ndarray, fitted: int,
                 prior_precision: np.ndarray, noise_floor_mps2: float) -> np.ndarray:
    """
    Return the (N, P) standard deviations of a Gauss-Newton fit with a Gaussian prior.

    :param curvature: (N, P, P) ``J^T J`` of the masked Jacobian.
    :param residual: (N, W) masked residuals at the fit; their root mean square over the
        ``count - fitted`` degrees of freedom (at least ``noise_floor_mps2``) is the noise.
    :param count: (N,) steps in each fit.
    :param fitted: parameters fitted to the data (for the degrees of freedom).
    :param prior_precision: (P,) inverse prior variances.
    :param noise_floor_mps2: smallest residual scale (m/s^2).
    """
    dof = np.maximum(count - fitted, 1)
    sigma2 = np.maximum((residual * residual).sum(axis=1) / dof, noise_floor_mps2 ** 2)
    information = curvature / sigma2[:, None, None]
    information += np.diag(prior_precision)[None]
    covariance = np.linalg.inv(information)
    return np.sqrt(np.maximum(np.einsum('nii->ni', covariance), 0.0))


def fit_reasons(reason: np.ndarray, fitting_error: np.ndarray, sd: np.ndarray,
                settings: IdentifiabilitySettings) -> np.ndarray:
    """Return the reasons after the fit (steps 5-6) for windows the data left OK."""
    out = reason.copy()
    ok = out == VALIDITY_OK
    out[ok & (sd[:, 0] > settings.max_window_time_headway_sd_s)] = VALIDITY_NOT_IDENTIFIABLE
    out[ok & (fitting_error > settings.max_fitting_error_mps2)] = VALIDITY_POOR_FIT
    return out
