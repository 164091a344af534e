"""
Faster alternative to the GA: batched, box-projected Levenberg-Marquardt on the IDM window.

Same interface and window handling as :class:`~lc_predictor.estimation.estimator.
OnlineIdmEstimator`, same hard bounds, but it minimises the *squared* residuals of
:class:`~lc_predictor.estimation.cost.IdmWindows` (Levenberg 1944, Marquardt 1963, with
Marquardt's diagonal scaling) and reports the same MAE fitting error. All vehicles iterate
together: one iteration solves N 3x3 systems with ``numpy.linalg.solve``. Each step is projected
onto the box; a step that does not lower the sum of squares is rejected and the damping raised.
Warm start: each cycle starts from the vehicle's last estimate (defaults for a new vehicle).
No clustering: ``cluster_index`` is always -1 and ``cluster_count`` 0.
"""

from __future__ import annotations

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.estimator import EstimatorBase, EstimatorConfig, IdmEstimate
from lc_predictor.estimation.idm import LOWER_BOUNDS, UPPER_BOUNDS
import numpy as np

_DAMPING_START = 1e-2
_DAMPING_MAX = 1e8


def levenberg_marquardt(windows: IdmWindows, start: np.ndarray, iterations: int
                        ) -> np.ndarray:
    """Return (N, 3) parameters after ``iterations`` projected LM steps from ``start``."""
    theta = np.clip(start, LOWER_BOUNDS, UPPER_BOUNDS)
    damping = np.full(theta.shape[0], _DAMPING_START)
    residual, jac = windows.residuals(theta)
    sse = (residual * residual).sum(axis=1)
    eye = np.eye(3)
    for _ in range(iterations):
        jtj = np.einsum('nwi,nwj->nij', jac, jac)
        jtr = np.einsum('nwi,nw->ni', jac, residual)
        diag = np.einsum('nii->ni', jtj) + 1e-9
        system = jtj + damping[:, None, None] * diag[:, :, None] * eye
        step = np.linalg.solve(system, -jtr[..., None])[..., 0]
        candidate = np.clip(theta + step, LOWER_BOUNDS, UPPER_BOUNDS)
        new_residual, new_jac = windows.residuals(candidate)
        new_sse = (new_residual * new_residual).sum(axis=1)
        better = new_sse < sse
        theta = np.where(better[:, None], candidate, theta)
        residual = np.where(better[:, None], new_residual, residual)
        jac = np.where(better[:, None, None], new_jac, jac)
        sse = np.where(better, new_sse, sse)
        damping = np.clip(np.where(better, damping / 3.0, damping * 4.0), 1e-9, _DAMPING_MAX)
    return theta


class LeastSquaresIdmEstimator(EstimatorBase):
    """Online IDM estimation by warm-started batched Levenberg-Marquardt."""

    def __init__(self, config: EstimatorConfig) -> None:
        """Create an estimator with no vehicles (uses ``config.lm_iterations``)."""
        super().__init__(config)

    def update(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
               v_lead: np.ndarray, valid: np.ndarray,
               observed: np.ndarray | None = None) -> IdmEstimate:
        """Run one estimation cycle; arguments and result as ``OnlineIdmEstimator.update``."""
        cfg = self.config
        ids, slots, (v, a, gap, v_lead), mask, count, usable, reason = self._prepare(
            vehicle_ids, v, a, gap, v_lead, valid, observed)
        run = slots[usable]
        windows = None
        if run.size:
            windows = IdmWindows(v[usable], a[usable], gap[usable], v_lead[usable],
                                 mask[usable], cfg.fixed)
            theta = levenberg_marquardt(windows, self._params[run], cfg.lm_iterations)
            self._params[run] = theta
            self._error[run] = windows.errors(theta[:, None, :])[:, 0]
            self._known[run] = True
        n = ids.shape[0]
        return self._finish(ids, slots, count, usable, reason, windows,
                            np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.int64))
