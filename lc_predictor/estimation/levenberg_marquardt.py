"""
Batched, box-projected Levenberg-Marquardt on IDM windows, optionally with a Gaussian prior.

Minimises, for N vehicles at once, the sum of squared residuals of
:class:`~lc_predictor.estimation.cost.IdmWindows` plus an optional prior term::

    F(theta) = sum_k r_k(theta)^2 + sigma^2 * sum_j ((theta_j - mu_j) / sd_j)^2

(Levenberg 1944, Marquardt 1963, with Marquardt's diagonal scaling). Read as a maximum a
posteriori estimate with residual noise ``sigma``, the prior decides only the directions the
window cannot tell (a T that barely changes the modelled acceleration): there the minimum is
unique and moves smoothly with the data, where the fitting error alone has a flat valley and
the end point would depend on where the search started. One iteration solves N 3x3 systems
with ``numpy.linalg.solve``; each step is projected onto the hard bounds; a step that does not
lower F is rejected and the damping raised.
"""

from __future__ import annotations

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.idm import LOWER_BOUNDS, UPPER_BOUNDS
import numpy as np

_DAMPING_START = 1e-2
_DAMPING_MAX = 1e8
# Box of the joint fit [T, a, delta, v0 (m/s), s0 (m), b (m/s^2)]: the hard bounds for T and a,
# physical limits for the rest (the priors keep them near their defaults where the data do not
# tell them).
JOINT_LOWER = np.r_[LOWER_BOUNDS[:2], 1.0, 5.0, 0.0, 0.3]
JOINT_UPPER = np.r_[UPPER_BOUNDS[:2], 10.0, 60.0, 10.0, 9.0]


def fit(windows: IdmWindows, start: np.ndarray, iterations: int,
        prior_mean: np.ndarray | None = None, prior_sd: np.ndarray | None = None,
        noise_mps2: float = 0.1, robust_scale_mps2: float | None = None,
        joint: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return (N, P) parameters after ``iterations`` projected LM steps from ``start``.

    Also the masked residuals (N, W) and their Jacobian (N, W, P) there, so that a caller that
    needs them (a posterior sd) does not evaluate them again.

    :param windows: the N prepared windows.
    :param start: (N, 3) start [T, a, delta]; clipped to the hard bounds.
    :param iterations: LM iterations (each one residual and Jacobian evaluation).
    :param prior_mean: (3,) or (N, 3) prior centre; None: no prior (plain least squares).
    :param prior_sd: (3,) prior standard deviations (required with ``prior_mean``).
    :param noise_mps2: sigma, the residual scale that weighs the prior against the data.
    :param robust_scale_mps2: with a value c, the squared residuals become the pseudo-Huber
        loss ``2 c^2 (sqrt(1 + (r / c)^2) - 1)``: quadratic below c, absolute above, so that
        steps that no single IDM explains (a window straddling a change of style) count as in
        the GA's mean absolute error; solved by iteratively reweighted steps. None: squares.
    :param joint: fit P = 6 parameters [T, a, delta, v0, s0, b]
        (:meth:`~lc_predictor.estimation.cost.IdmWindows.joint_residuals`) inside
        :data:`JOINT_LOWER` / :data:`JOINT_UPPER`; else P = 3, [T, a, delta] inside the hard
        bounds.
    """
    lower, upper = (JOINT_LOWER, JOINT_UPPER) if joint else (LOWER_BOUNDS, UPPER_BOUNDS)
    residuals = windows.joint_residuals if joint else windows.residuals
    theta = np.clip(start, lower, upper)
    if prior_mean is None:
        precision = np.zeros(theta.shape[1])
        mean = np.zeros(theta.shape[1])
    else:
        precision = noise_mps2 ** 2 / np.asarray(prior_sd, dtype=float) ** 2
        mean = np.asarray(prior_mean, dtype=float)

    def loss(residual: np.ndarray) -> np.ndarray:
        if robust_scale_mps2 is None:
            return residual * residual
        c = robust_scale_mps2
        return 2.0 * c * c * (np.sqrt(1.0 + (residual / c) ** 2) - 1.0)

    def weight(residual: np.ndarray) -> np.ndarray | float:
        if robust_scale_mps2 is None:
            return 1.0
        return 1.0 / np.sqrt(1.0 + (residual / robust_scale_mps2) ** 2)

    def objective(residual: np.ndarray, params: np.ndarray) -> np.ndarray:
        return loss(residual).sum(axis=1) + ((params - mean) ** 2 * precision).sum(axis=1)

    damping = np.full(theta.shape[0], _DAMPING_START)
    residual, jac = residuals(theta)
    value = objective(residual, theta)
    eye = np.eye(theta.shape[1])
    for _ in range(iterations):
        weighted = jac * weight(residual)[..., None] if robust_scale_mps2 else jac
        if joint:  # batched matmul, 10x faster on the long pools than einsum's generic loop
            jtj = weighted.transpose(0, 2, 1) @ jac + precision * eye
        else:  # kept as it was: the window fits stay the same bit for bit
            jtj = np.einsum('nwi,nwj->nij', weighted, jac) + precision * eye
        gradient = np.einsum('nwi,nw->ni', weighted, residual) + precision * (theta - mean)
        diag = np.einsum('nii->ni', jtj) + 1e-9
        system = jtj + damping[:, None, None] * diag[:, :, None] * eye
        step = np.linalg.solve(system, -gradient[..., None])[..., 0]
        candidate = np.clip(theta + step, lower, upper)
        new_residual, new_jac = residuals(candidate)
        new_value = objective(new_residual, candidate)
        better = new_value < value
        theta = np.where(better[:, None], candidate, theta)
        residual = np.where(better[:, None], new_residual, residual)
        jac = np.where(better[:, None, None], new_jac, jac)
        value = np.where(better, new_value, value)
        damping = np.clip(np.where(better, damping / 3.0, damping * 4.0), 1e-9, _DAMPING_MAX)
    return theta, residual, jac
