"""
Per-driver memory: successive window estimates of T and a combined into one with an uncertainty.

A driver keeps its style between windows, so the published T and a are not the last window's
fit but a running combination of the identifiable ones (reason ``OK``,
:mod:`lc_predictor.estimation.identifiability`). Two updates, selected by ``kind``:

- ``'kalman'`` (default): a scalar Kalman filter per parameter with a random-walk state
  (recursive Bayesian / inverse-variance weighting). A window with estimate ``x`` and standard
  deviation ``sd`` is an observation of variance ``R = sd^2 W``: successive windows share all
  but one of their ``W`` steps, so counting each fully would count every step ``W`` times; with
  the factor, ``W`` consecutive windows carry the information of one. Between updates the
  variance grows by ``drift^2`` per cycle (a slow drift of the style). A regime change
  (another driver behind the same id, a new mood) shows as innovations
  ``|x - m| > change_sigma sqrt(P + sd^2)``; after ``change_steps`` of them in a row the state
  restarts from the new window. A change point the estimator detects in the data
  (``regime_steps``) only shortens the windows: this rule alone restarts the state (counting
  each detected change as a run but its last cost T's r on SUMO drivers, whose parameters never
  change; :mod:`lc_predictor.estimation.estimator`).
- A driver fitted only every ``refit_period`` = k cycles (the estimator's ``refit_period``)
  gets successive windows that share ``W - k`` steps: the overlap factor is ``W / k`` (at
  least 1), the drift stays per cycle (every cycle ages the state, fitted or not) and a restart
  takes ``ceil(change_steps / k)`` outlying fits, the same time as at k = 1.
- ``'ewma'``: exponentially weighted mean with rate ``ewma_rate`` per identifiable window, the
  standard deviation from the same weighting of the squared deviations (a comparison; measured
  worse, see ``tools/verify_estimator_sumo.py``); with ``refit_period`` k a fit weighs
  ``1 - (1 - ewma_rate)^k``, the weight of k cycles' windows.

The published standard deviation is ``sqrt(P)`` (Kalman) or the weighted spread (EWMA); it
covers the noise of the windows, not the bias from the fixed v0, s0, b. With the estimator's
driver pool on (default) the a column is not updated here but set by :meth:`DriverMemory.assign`
from the pooled joint fit (:mod:`lc_predictor.estimation.driver_pool`), and where that fit
tells T the estimator publishes its T instead of this memory's; :meth:`DriverMemory.update`
reports the restarts, so that the estimator can empty the pool at a change of regime.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.estimation.slots import grow_rows
import numpy as np

MEMORY_KINDS = ('kalman', 'ewma')


@dataclass(frozen=True)
class MemorySettings:
    """
    Settings of the per-driver memory.

    :param kind: ``'kalman'`` or ``'ewma'``.
    :param window_steps: W, the overlap factor of successive windows.
    :param drift: per-cycle random-walk standard deviation of [T (s), a (m/s^2)].
    :param change_sigma: innovation (in standard deviations) that counts as a regime change.
    :param change_steps: consecutive regime-change innovations before the state restarts.
    :param ewma_rate: weight of a new window in the EWMA.
    :param refit_period: cycles between a driver's window fits (see the module docstring).
    """

    kind: str = 'kalman'
    window_steps: int = 30
    drift: tuple[float, float] = (0.002, 0.004)
    change_sigma: float = 4.0
    change_steps: int = 10
    ewma_rate: float = 0.03
    refit_period: int = 1

    def validate(self) -> None:
        """Raise ValueError naming the valid range of the first bad setting."""
        if self.kind not in MEMORY_KINDS:
            raise ValueError(f'memory kind must be one of {MEMORY_KINDS}, got {self.kind!r}')
        if not (min(self.drift) >= 0.0 and self.change_sigma > 0.0 and self.change_steps >= 1
                and 0.0 < self.ewma_rate <= 1.0 and self.refit_period >= 1):
            raise ValueError('memory: drift >= 0, change_sigma > 0, change_steps >= 1, '
                             f'ewma_rate in (0, 1] and refit_period >= 1 required, got {self}')

    def overlap(self) -> float:
        """Return the factor of a window's variance: windows that share one's steps (>= 1)."""
        return max(self.window_steps / self.refit_period, 1.0)

    def change_fits(self) -> int:
        """Return the outlying fits in a row that restart the state."""
        return -(-self.change_steps // self.refit_period)

    def fit_rate(self) -> float:
        """Return the EWMA weight of one fit."""
        if self.refit_period == 1:
            return self.ewma_rate
        return 1.0 - (1.0 - self.ewma_rate) ** self.refit_period


class DriverMemory:
    """Combined [T, a] estimate and its standard deviation per vehicle slot."""

    def __init__(self, capacity: int, settings: MemorySettings = MemorySettings()) -> None:
        """Allocate ``capacity`` empty slots (validated settings, ValueError)."""
        settings.validate()
        self.settings = settings
        self.mean = np.zeros((capacity, 2))
        self.variance = np.zeros((capacity, 2))
        self.windows = np.zeros((capacity, 2), dtype=np.int64)
        self._outliers = np.zeros((capacity, 2), dtype=np.int64)

    def resize(self, capacity: int) -> None:
        """Grow to ``capacity`` slots."""
        self.mean = grow_rows(self.mean, capacity)
        self.variance = grow_rows(self.variance, capacity)
        self.windows = grow_rows(self.windows, capacity)
        self._outliers = grow_rows(self._outliers, capacity)

    def reset(self, slots: np.ndarray, column: int | slice = slice(None)) -> None:
        """Forget the given slots (only parameter ``column`` of them, if given)."""
        self.mean[slots, column] = 0.0
        self.variance[slots, column] = 0.0
        self.windows[slots, column] = 0
        self._outliers[slots, column] = 0

    def known(self, slots: np.ndarray) -> np.ndarray:
        """Return (N, 2) whether each slot has a combined estimate of T, resp. a."""
        return self.windows[slots] > 0

    def std(self, slots: np.ndarray) -> np.ndarray:
        """Return the (N, 2) standard deviations (0 where unknown)."""
        return np.sqrt(self.variance[slots])

    def update(self, slots: np.ndarray, estimate: np.ndarray, sd: np.ndarray,
               ok: np.ndarray) -> np.ndarray:
        """
        Feed one cycle: every slot ages, the ``ok`` ones take their window estimate.

        Call it every cycle for every vehicle of the cycle, fitted or held, so the drift is
        per cycle.

        :param slots: (N,) distinct slots of this cycle.
        :param estimate: (N, 2) window [T, a].
        :param sd: (N, 2) window standard deviations (> 0).
        :param ok: (N, 2) windows identifiable for T, resp. a.
        :return: (N,) whether each slot's T restarted at a change of regime (Kalman only; a
            first window is no restart).
        """
        cfg = self.settings
        drift = np.square(np.asarray(cfg.drift))
        if cfg.kind == 'kalman':
            self.variance[slots] += np.where(self.known(slots), drift, 0.0)
        changed = np.zeros(slots.shape, dtype=bool)
        for j in range(2):
            take = slots[ok[:, j]]
            x, s2 = estimate[ok[:, j], j], np.square(sd[ok[:, j], j])
            first = self.windows[take, j] == 0
            mean, var = self.mean[take, j], self.variance[take, j]
            if cfg.kind == 'kalman':
                r = s2 * cfg.overlap()
                change = np.abs(x - mean) > cfg.change_sigma * np.sqrt(var + s2)
                outliers = np.where(change, self._outliers[take, j] + 1, 0)
                restart = first | (outliers >= cfg.change_fits())
                gain = var / (var + r)
                mean = np.where(restart, x, mean + np.where(change, 0.0, gain) * (x - mean))
                var = np.where(restart, r, np.where(change, var, (1.0 - gain) * var))
                self._outliers[take, j] = np.where(restart, 0, outliers)
                if j == 0:
                    changed[ok[:, 0]] = restart & ~first
            else:
                lam = cfg.fit_rate()
                delta = x - mean
                mean = np.where(first, x, mean + lam * delta)
                var = np.where(first, s2, (1.0 - lam) * (var + lam * delta * delta))
            self.mean[take, j] = mean
            self.variance[take, j] = var
            self.windows[take, j] += 1
        return changed

    def assign(self, slots: np.ndarray, column: int, mean: np.ndarray, sd: np.ndarray) -> None:
        """Set parameter ``column`` of the slots to an estimate made elsewhere (pooled a)."""
        self.mean[slots, column] = mean
        self.variance[slots, column] = np.square(sd)
        self.windows[slots, column] += 1
        self._outliers[slots, column] = 0
