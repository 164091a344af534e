"""
Fitting error of IDM parameters over a window of car-following data, batched over vehicles.

The paper's cost: the error between the IDM acceleration (:mod:`lc_predictor.estimation.idm`)
and the measured acceleration (forward difference of speed) over the moving window. Here the
fitting error ``E`` is the **mean absolute error in m/s^2** over the usable steps of the window::

    E(theta) = 1 / |K| * sum_{k in K} | a_IDM(v_k, s_k, v_lead_k; theta) - a_meas_k |

``K`` are the steps of the window marked valid (leader present, finite data, gap > 0, not
stopped). The same window terms also give residuals and their Jacobian for least squares.
Everything that does not depend on ``theta = [T, a, delta]`` is computed once per window, so one
evaluation for all vehicles and individuals is a handful of array operations.
"""

from __future__ import annotations

from lc_predictor.estimation.idm import IdmFixedParameters
import numpy as np

_SAFE_V = 10.0  # m/s, placed in masked steps so that no NaN or inf reaches the arithmetic
_SAFE_GAP = 20.0  # m


def _bracket(s_ratio: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Return IDM's bracket 1 - (v / v0)^delta - (s* / s)^2 (the acceleration over a)."""
    return 1.0 - free - s_ratio * s_ratio


class IdmWindows:
    """Windows of N vehicles prepared for fast evaluation of the IDM fitting error."""

    def __init__(self, v: np.ndarray, a: np.ndarray, gap: np.ndarray, v_lead: np.ndarray,
                 mask: np.ndarray, fixed: IdmFixedParameters) -> None:
        """
        Precompute the parameter-free terms.

        :param v: own speed (N, W), m/s.
        :param a: measured acceleration (N, W), m/s^2.
        :param gap: bumper-to-bumper gap (N, W), m; must be > 0 where ``mask``.
        :param v_lead: leader speed (N, W), m/s.
        :param mask: (N, W) bool, steps that enter the error.
        :param fixed: fixed IDM parameters.
        """
        mask = np.asarray(mask, dtype=bool)
        self.mask = mask
        self.count = mask.sum(axis=1)
        self._weight = mask / np.maximum(self.count, 1)[:, None]
        v = np.where(mask, v, _SAFE_V)
        gap = np.where(mask, gap, _SAFE_GAP)
        v_lead = np.where(mask, v_lead, _SAFE_V)
        self._a_meas = np.where(mask, a, 0.0)
        self._fixed = fixed
        self._v = v
        self._log_x = np.log(np.maximum(v, 1e-6) / fixed.v0_mps)
        self._approach = v * (v - v_lead) / (2.0 * np.sqrt(fixed.b_mps2))
        self._inv_gap = 1.0 / gap
        self._dv = v - v_lead

    def __len__(self) -> int:
        """Return the number of vehicles."""
        return int(self.mask.shape[0])

    def subset(self, rows: np.ndarray) -> 'IdmWindows':
        """Return the windows of the selected vehicles (bool mask or indices), no recompute."""
        out = object.__new__(IdmWindows)
        for name, value in vars(self).items():
            setattr(out, name, value[rows] if isinstance(value, np.ndarray) else value)
        return out

    def _terms(self, params: np.ndarray, axis: int) -> tuple[np.ndarray, ...]:
        """Return per-step terms for params broadcast along a new axis before the window."""
        expand = (slice(None),) + (None,) * axis
        t = params[..., 0][..., None]
        a = params[..., 1][..., None]
        delta = params[..., 2][..., None]
        v, log_x = self._v[expand], self._log_x[expand]
        approach, inv_gap = self._approach[expand], self._inv_gap[expand]
        inv_sqrt_a = 1.0 / np.sqrt(a)
        dynamic = v * t + approach * inv_sqrt_a
        positive = dynamic > 0.0
        s_ratio = (self._fixed.s0_m + np.where(positive, dynamic, 0.0)) * inv_gap
        free = np.exp(delta * log_x)
        return t, a, delta, inv_sqrt_a, positive, s_ratio, free

    def steps(self) -> tuple[np.ndarray, ...]:
        """Return the (N, W) v, a, gap, v_lead and mask (safe values where masked)."""
        return (self._v, self._a_meas, 1.0 / self._inv_gap, self._v - self._dv, self.mask)

    def errors(self, params: np.ndarray) -> np.ndarray:
        """Return the fitting error E (m/s^2) of (N, P, 3) parameter sets as (N, P)."""
        _, a, _, _, _, s_ratio, free = self._terms(params, 1)
        residual = np.abs(a * _bracket(s_ratio, free) - self._a_meas[:, None, :])
        return np.einsum('npw,nw->np', residual, self._weight)

    def absolute_residuals(self, params: np.ndarray) -> np.ndarray:
        """Return the masked (N, W) |a_IDM - a_meas| (0 where masked) for (N, 3) params."""
        _, a, _, _, _, s_ratio, free = self._terms(params, 0)
        return np.where(self.mask, np.abs(a * _bracket(s_ratio, free) - self._a_meas), 0.0)

    def residuals(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the masked (N, W) residual and its (N, W, 3) Jacobian for (N, 3) params."""
        t, a, delta, inv_sqrt_a, positive, s_ratio, free = self._terms(params, 0)
        bracket = _bracket(s_ratio, free)
        m = self.mask
        residual = np.where(m, a * bracket - self._a_meas, 0.0)
        d_interaction = -2.0 * a * s_ratio * self._inv_gap * positive  # d acc / d s*
        jac = np.empty(residual.shape + (3,))
        jac[..., 0] = d_interaction * self._v
        jac[..., 1] = bracket + d_interaction * self._approach * (-0.5) * inv_sqrt_a / a
        jac[..., 2] = -a * free * self._log_x
        jac *= m[..., None]
        return residual, jac

    def nuisance_jacobian(self, params: np.ndarray) -> np.ndarray:
        """
        Return the masked (N, W, 3) derivative of the modelled acceleration by [v0, s0, b].

        :param params: (N, 3) [T, a, delta] at which to take it.
        """
        _, a, delta, _, positive, s_ratio, free = self._terms(params, 0)
        jac = np.empty(free.shape + (3,))
        jac[..., 0] = a * delta * free / self._fixed.v0_mps
        d_s_star = -2.0 * a * s_ratio * self._inv_gap  # d acc / d s*; d s* / d s0 = 1
        jac[..., 1] = d_s_star
        # d s* / d b of the term v dv / (2 sqrt(a b)) = approach / sqrt(a) is -0.5 of it / b
        jac[..., 2] = d_s_star * positive * self._approach * (-0.5) / (
            np.sqrt(a) * self._fixed.b_mps2)
        return jac * self.mask[..., None]

    def joint_residuals(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the masked (N, W) residual and (N, W, 6) Jacobian of [T, a, delta, v0, s0, b].

        The fixed v0, s0 and b become parameters (the pooled fit of
        :mod:`~lc_predictor.estimation.driver_pool`); with ``params[:, 3:]`` the fixed set it
        equals :meth:`residuals` beside :meth:`nuisance_jacobian`.

        :param params: (N, 6) [T, a, delta, v0, s0, b].
        """
        t, a, delta, v0, s0, b = (params[:, j][:, None] for j in range(6))
        v = self._v
        log_x = np.log(np.maximum(v, 1e-6) / v0)
        approach = v * self._dv / (2.0 * np.sqrt(a * b))
        dynamic = v * t + approach
        positive = dynamic > 0.0
        s_ratio = (s0 + np.where(positive, dynamic, 0.0)) * self._inv_gap
        free = np.exp(delta * log_x)
        bracket = _bracket(s_ratio, free)
        m = self.mask
        residual = np.where(m, a * bracket - self._a_meas, 0.0)
        d_s_star = -2.0 * a * s_ratio * self._inv_gap  # d acc / d s*
        d_dynamic = d_s_star * positive
        jac = np.empty(residual.shape + (6,))
        jac[..., 0] = d_dynamic * v
        jac[..., 1] = bracket - 0.5 * d_dynamic * approach / a
        jac[..., 2] = -a * free * log_x
        jac[..., 3] = a * delta * free / v0
        jac[..., 4] = d_s_star
        jac[..., 5] = -0.5 * d_dynamic * approach / b
        jac *= m[..., None]
        return residual, jac
