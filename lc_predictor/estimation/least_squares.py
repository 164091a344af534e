"""
Faster alternative to the GA: batched, box-projected Levenberg-Marquardt on the IDM window.

Same interface and window handling as :class:`~lc_predictor.estimation.estimator.
OnlineIdmEstimator`, same hard bounds, but it minimises the *squared* residuals of
:class:`~lc_predictor.estimation.cost.IdmWindows` (Levenberg-Marquardt without a prior,
:mod:`lc_predictor.estimation.levenberg_marquardt`) and reports the same MAE fitting error.
Warm start: each cycle starts from the vehicle's last estimate (defaults for a new vehicle).
No clustering: ``cluster_index`` is always -1 and ``cluster_count`` 0.
"""

from __future__ import annotations

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.estimator import EstimatorBase, EstimatorConfig, IdmEstimate
from lc_predictor.estimation.levenberg_marquardt import fit as lm_fit
import numpy as np


class LeastSquaresIdmEstimator(EstimatorBase):
    """Online IDM estimation by warm-started batched Levenberg-Marquardt."""

    def __init__(self, config: EstimatorConfig) -> None:
        """Create an estimator with no vehicles (uses ``config.lm_iterations``)."""
        super().__init__(config)

    def update(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
               v_lead: np.ndarray, valid: np.ndarray,
               observed: np.ndarray | None = None,
               frame: int | np.ndarray | None = None) -> IdmEstimate:
        """
        Run one estimation cycle; arguments and result as ``OnlineIdmEstimator.update``.

        ``frame`` is taken for the same calls and not used (no random numbers, refit period or
        regime detection here).
        """
        cfg = self.config
        ids, slots, (v, a, gap, v_lead), mask, count, usable, reason = self._prepare(
            vehicle_ids, v, a, gap, v_lead, valid, observed)
        run = slots[usable]
        windows = terms = None
        if run.size:
            windows = IdmWindows(v[usable], a[usable], gap[usable], v_lead[usable],
                                 mask[usable], cfg.fixed)
            theta, residual, jac = lm_fit(windows, self._params[run], cfg.lm_iterations)
            terms = (residual, jac)
            self._params[run] = theta
            self._error[run] = windows.errors(theta[:, None, :])[:, 0]
            self._known[run] = True
        n = ids.shape[0]
        return self._finish(ids, slots, count, usable, reason, windows,
                            np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.int64),
                            terms=terms)
