"""
A driver's T and a from a joint fit over the steps of all its identifiable windows (issue 11).

Why. Within one 3 s window the speed barely changes, so the free-road term ``(v / v0)^delta``
is a constant the window cannot tell from ``a``: IDM's acceleration is then
``a (1 - F) - a (s* / s)^2`` and only ``a (1 - F)`` and ``s* sqrt(a)`` are identified. With
v0, s0 and b fixed and delta held near 4 the window fit's a absorbs the driver's own free-road
term and desired gap. On SUMO drivers with delta 2-6 and v0, s0, b of their own it ran low (a
median 0.6 of the truth in free flow, even in windows fitted to 0.01 m/s^2), and the a-validity
rule picked exactly those windows; the published a was worse than a constant guess. Fitting v0,
s0, b and delta per window does not help (the window has no information on them), so
the steps of a driver's windows with reason OK (and sd(T) at most ``max_time_headway_sd_s``,
see :mod:`lc_predictor.estimation.estimator`) are pooled: over many windows the speed, gap and
approach rate vary enough to tell a from the nuisances.

What. Each vehicle slot keeps the last ``capacity`` usable steps (v, measured acceleration,
gap, leader speed) of those windows, each step once (a ring buffer, so a slow change of style
is followed). Once ``refit_steps`` new steps have come in since its last fit (the pool holds
many more, so a fit barely moves in fewer), a vehicle's ``[T, a, delta, v0, s0, b]`` is refitted
to its pool by a few Levenberg-Marquardt iterations
(:func:`~lc_predictor.estimation.levenberg_marquardt.fit`, ``joint=True``),
warm-started from its last pooled fit: a Gaussian prior centred on the defaults and the fixed
set (sds of :mod:`lc_predictor.estimation.identifiability`), the polish's robust loss. The
sds of T and a are the joint posterior's at the residual scale of the fit (at least the noise
floor); the estimator publishes the pooled a where its sd is at most ``max_acceleration_sd``
and the fit's residuals' root mean square at most ``pool_max_residual_mps2`` (noisy input),
the pooled T where its sd is at most ``max_time_headway_sd_s`` (a valid driver T's limit), each
only where the pooled speeds span at least ``pool_min_speed_range_mps``
(:meth:`DriverPool.identified`). Both stand until a later refit tells them again
(:meth:`DriverPool.tell` keeps the T; the memory keeps the a) or the pool restarts, so the
published T does not flip back to the memory of the window fits whenever a refit's ring has
lost the steps that spread its speeds (I-80 dev pairs as recorded: within-pair sd of the
published driver T 0.344 s, 0.353 with the flip, 0.31 with the memory alone).

The driver's T (issue 11, the nuisance parameters). A window fit's T absorbs the driver's own
s0 and b (``s* = s0 + v T + ...``: a driver with s0 3 m read with the fixed 2 m gets 1 m / v
more T, 0.2 s at 5 m/s), so the Kalman memory of the window fits carries that bias, and it
moves with the speed. The pooled fit estimates s0, v0 and b beside T where the speeds spread.
Measured on SUMO drivers (``tools/verify_estimator_sumo.py``, exact input, T medAE / Pearson r
over the drivers with 10 OK windows): replaying each vehicle with its own true v0, s0 and b
instead of the fixed set took congested T from 0.084 to 0.025 s (seeds 1-2), so most of the
error was the fixed set. Publishing the pooled T where told: seeds 1-2 0.082 / 0.834 -> 0.048 /
0.873 (congested 0.084 -> 0.038, free flow 0.076 -> 0.072); seeds 3-4 0.081-0.084 / 0.861 ->
0.051 / 0.885; with the AR(1) noise of ``--noise`` (seeds 1-2) 0.122 / 0.819 -> 0.115 / 0.814
(these two and the thresholds below measured before the told T was kept, see :meth:`tell`).
Held out then, once on that release (all scenarios): seeds 31-32 0.094 / 0.76 -> 0.069 /
0.78, 21-22 0.084 / 0.76 -> 0.058 / 0.77, 11-12 0.101 / 0.81 -> 0.063 / 0.83 (31-32 and 21-22
have since chosen the window limit, see the estimator).
The thresholds are the (then) window rule's and the a rule's, not tuned: sd(T) 0.1 and 1 m/s of
speed range gave 0.048 / 0.872 exact and 0.115 / 0.825 noisy, 0.3 and none 0.042 / 0.873
exact but 0.136 / 0.817 noisy.

A change of regime. The pool holds the last ``capacity`` steps, so after another driver takes
the id (or a style changes) its fit mixes both for as long. Where the driver memory restarts
(its innovation rule, :mod:`lc_predictor.estimation.driver_memory`) the estimator asks
:meth:`DriverPool.misfits` whether the pooled fit still explains the current window and
empties the pool where it does not, so the pooled T follows within seconds
(``test_driver_pool``); where it does explain it, the restart came from the window fits' bias
moving with the traffic, and the pool is kept.

Why the speed range. A free-flow pool of steady following spans a metre or two per second;
there ``a`` times IDM's bracket is one number, and the fit may split it into a small a with a
large bracket. Linearised at that small a the other parameters barely act, so its sd is small
too. On SUMO tuning seeds 1-4 (``tools/verify_estimator_sumo.py``, exact input) the published
free-flow a erred 0.22 m/s^2 (median), as much as a constant guess (0.22), only 63 % of the
errors were within 2 sd (congested 78 %), and a tighter sd limit made it worse (sd <= 0.1:
0.89 m/s^2). Requiring 3 m/s of pooled speed range gives 0.047 (constant 0.22) on 25 of
those 139 free-flow drivers (76 % within 2 sd) and 0.025 (0.255) on 325 of the 481
congested ones (0.051 / 0.245 before; 88 % within 2 sd).
Everything is causal: only steps already seen enter.
"""

from __future__ import annotations

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.identifiability import (DELTA_SD, NUISANCE_SD, posterior_sd,
                                                     PRIOR_SD)
from lc_predictor.estimation.idm import DEFAULT_PARAMETERS, IdmFixedParameters
from lc_predictor.estimation.levenberg_marquardt import fit as lm_fit
from lc_predictor.estimation.slots import grow_rows
import numpy as np

# Prior of the pooled fit [T, a, delta, v0, s0, b]: the sds of the window uncertainty.
POOL_PRIOR_SD = np.r_[PRIOR_SD[:2], DELTA_SD, NUISANCE_SD]
_FIELDS = ('v', 'a', 'gap', 'v_lead')
# a pooled fit that errs this many times more than a window's own fails it (see misfits)
CHANGE_ERROR_RATIO = 1.2


class DriverPool:
    """Ring buffers of each slot's usable steps of OK windows and the pooled joint fit."""

    def __init__(self, slots: int, capacity: int, fixed: IdmFixedParameters) -> None:
        """Allocate ``slots`` empty pools of ``capacity`` steps each."""
        self.capacity = capacity
        self.fixed = fixed
        self.prior_mean = np.r_[DEFAULT_PARAMETERS, fixed.v0_mps, fixed.s0_m, fixed.b_mps2]
        self.data = {name: np.zeros((slots, capacity)) for name in _FIELDS}
        self.count = np.zeros(slots, dtype=np.int64)
        self.head = np.zeros(slots, dtype=np.int64)
        self.since = np.full(slots, -1, dtype=np.int64)  # cycles since the last add, -1 never
        self.pending = np.zeros(slots, dtype=np.int64)  # steps added since the last refit
        self.fit = np.tile(self.prior_mean, (slots, 1))
        self.sd = np.tile(POOL_PRIOR_SD[:2], (slots, 1))  # sd of the pooled [T, a]
        self.speed_range = np.zeros(slots)  # max - min pooled speed at the last refit, m/s
        self.residual_rms = np.zeros(slots)  # root mean square residual of the last refit, m/s^2
        self.fitted = np.zeros(slots, dtype=bool)  # refitted since the last reset
        # the last refit's T that was told, and its sd (NaN: none since the last reset)
        self.told_time_headway = np.full((slots, 2), np.nan)

    def resize(self, slots: int) -> None:
        """Grow to ``slots`` slots."""
        old = self.count.shape[0]
        if slots <= old:
            return
        for name in _FIELDS:
            self.data[name] = grow_rows(self.data[name], slots)
        self.count = grow_rows(self.count, slots)
        self.head = grow_rows(self.head, slots)
        self.since = grow_rows(self.since, slots, -1)
        self.pending = grow_rows(self.pending, slots)
        self.fit = grow_rows(self.fit, slots, self.prior_mean)
        self.sd = grow_rows(self.sd, slots, POOL_PRIOR_SD[:2])
        self.speed_range = grow_rows(self.speed_range, slots)
        self.residual_rms = grow_rows(self.residual_rms, slots)
        self.fitted = grow_rows(self.fitted, slots, False)
        self.told_time_headway = grow_rows(self.told_time_headway, slots, np.nan)

    def reset(self, slots: np.ndarray) -> None:
        """Forget the given slots."""
        self.count[slots] = 0
        self.head[slots] = 0
        self.since[slots] = -1
        self.pending[slots] = 0
        self.fit[slots] = self.prior_mean
        self.sd[slots] = POOL_PRIOR_SD[:2]
        self.speed_range[slots] = 0.0
        self.residual_rms[slots] = 0.0
        self.fitted[slots] = False
        self.told_time_headway[slots] = np.nan

    def age(self, slots: np.ndarray) -> None:
        """Count one more cycle for the slots of this cycle."""
        self.since[slots] = np.where(self.since[slots] >= 0, self.since[slots] + 1, -1)

    def add(self, slots: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
            v_lead: np.ndarray, usable: np.ndarray) -> None:
        """
        Add the steps of these OK windows that no earlier add of the slot covered.

        A window's newest step has no forward-difference acceleration yet, so an add covers
        the window up to its second newest step; ``g`` cycles after the last add, the ``g``
        columns before the newest are new (all of them at the first add).

        :param slots: (N,) distinct slots with an OK window this cycle.
        :param v: (N, W) speed; ``a``, ``gap``, ``v_lead`` likewise.
        :param usable: (N, W) steps that may enter a fit.
        """
        w = usable.shape[1]
        since = self.since[slots]
        new = np.where(since < 0, w, since)
        column = np.arange(w)[None, :]
        take = usable & (column >= (w - 1 - new)[:, None]) & (column < w - 1)
        rank = np.cumsum(take, axis=1) - 1
        row, col = np.nonzero(take)
        target = slots[row]
        position = (self.head[target] + rank[row, col]) % self.capacity
        for name, values in zip(_FIELDS, (v, a, gap, v_lead)):
            self.data[name][target, position] = values[row, col]
        added = take.sum(axis=1)
        self.head[slots] = (self.head[slots] + added) % self.capacity
        self.count[slots] = np.minimum(self.count[slots] + added, self.capacity)
        self.pending[slots] += added
        self.since[slots] = 0

    def due(self, slots: np.ndarray, min_steps: int, refit_steps: int) -> np.ndarray:
        """Return the slots with at least ``min_steps`` pooled and ``refit_steps`` new ones."""
        return slots[(self.count[slots] >= min_steps) & (self.pending[slots] >= refit_steps)]

    def refit(self, slots: np.ndarray, iterations: int, noise_mps2: float,
              robust_mps2: float | None, noise_floor_mps2: float) -> None:
        """
        Refit the pooled [T, a, delta, v0, s0, b] of the slots, the sd of T and a, the speed range.

        :param slots: (N,) distinct slots to refit.
        :param iterations: Levenberg-Marquardt iterations (warm start from the last fit).
        :param noise_mps2: residual scale that weighs the prior against the data.
        :param robust_mps2: pseudo-Huber scale, None for squared residuals.
        :param noise_floor_mps2: smallest residual scale of the sd.
        """
        if slots.size == 0:
            return
        mask = np.arange(self.capacity)[None, :] < self.count[slots][:, None]
        windows = IdmWindows(*(self.data[name][slots] for name in _FIELDS),
                             mask, self.fixed)
        fit, residual, jac = lm_fit(windows, self.fit[slots], iterations, self.prior_mean,
                                    POOL_PRIOR_SD, noise_mps2, robust_mps2, joint=True)
        sd = posterior_sd(jac.transpose(0, 2, 1) @ jac, residual, windows.count, fit.shape[1],
                          1.0 / POOL_PRIOR_SD ** 2, noise_floor_mps2)
        self.fit[slots] = fit
        self.pending[slots] = 0
        self.sd[slots] = sd[:, :2]
        self.residual_rms[slots] = np.sqrt((residual * residual).sum(axis=1)
                                           / np.maximum(windows.count, 1))
        v = self.data['v'][slots]  # the pooled speeds as stored
        self.speed_range[slots] = (np.where(mask, v, -np.inf).max(axis=1)
                                   - np.where(mask, v, np.inf).min(axis=1))
        self.fitted[slots] = True

    def misfits(self, slots: np.ndarray, windows: IdmWindows, window_error: np.ndarray,
                ratio: float = CHANGE_ERROR_RATIO) -> np.ndarray:
        """
        Return (N,) whether each slot's pooled fit fails its vehicle's current window.

        Failing: the pooled fit's mean absolute error over the window exceeds ``ratio`` times
        the window's own fit's (``window_error``, fixed v0, s0, b); a slot never refitted
        fails. Told apart so that a restart of the driver memory (its window fits, biased by
        the fixed v0, s0 and b, moved with the traffic) empties the pool only where the driver
        really changed. Measured (``tools/verify_estimator_sumo.py`` on SUMO seeds 1-2, exact
        input; ``tools/verify_estimator_synthetic.py``): with :data:`CHANGE_ERROR_RATIO` 1.2
        and with 2 no SUMO driver's pool restarts (their T as without restarts), while on the
        square waves the driver's mean |dT| on clean cycles is 0.118 / 0.328 s (noiseless /
        noisy) at 1.2, as with a restart at every memory restart, against 0.118 / 0.418 at 2;
        without a restart 0.606 / 0.663 (the pool mixes the regimes); all before the told T
        was kept (:meth:`tell`), with it 0.120 / 0.335 at 1.2 (0.092 / 0.311 before the
        pooled T).

        :param slots: (N,) slots.
        :param windows: their vehicles' current windows (N rows).
        :param window_error: (N,) mean absolute error of the windows' own fits (m/s^2).
        :param ratio: failing error as a multiple of ``window_error``.
        """
        residual = np.abs(windows.joint_residuals(self.fit[slots])[0])
        error = residual.sum(axis=1) / np.maximum(windows.count, 1)
        return ~(error <= ratio * window_error) | ~self.fitted[slots]

    def tell(self, slots: np.ndarray, max_sd: tuple[float, float], min_speed_range_mps: float,
             max_residual_mps2: float = np.inf) -> np.ndarray:
        """
        Judge the slots' last refit (:meth:`identified`) and keep its T where it tells T.

        The kept T (:attr:`told_time_headway`, with its sd) stands until a later refit tells
        T again or the slot is reset: a refit that does not tell T (the ring lost the steps
        that spread its speeds) leaves it, so the published T does not flip between the
        pooled fit and the memory of the window fits from one refit to the next.

        :return: (N, 2) whether the refit tells T, resp. a (see :meth:`identified`).
        """
        told = self.identified(slots, max_sd, min_speed_range_mps, max_residual_mps2)
        keep = slots[told[:, 0]]
        self.told_time_headway[keep] = np.stack([self.fit[keep, 0], self.sd[keep, 0]], axis=1)
        return told

    def identified(self, slots: np.ndarray, max_sd: tuple[float, float],
                   min_speed_range_mps: float, max_residual_mps2: float = np.inf
                   ) -> np.ndarray:
        """
        Return (N, 2) whether each slot's last pooled fit tells T, resp. a.

        A parameter is told where its sd is at most ``max_sd`` and the pooled speeds spread.
        Within a narrow speed band the data cannot split the terms: ``s* = s0 + v T`` is one
        number (a larger s0 with a smaller T fits as well), and ``a (1 - (v / v0)^delta -
        (s* / s)^2)`` is one number a small a with a large bracket fits as well as the
        driver's own; the Gauss-Newton sd, taken at such a point, can be small too
        (over-confident). A spread of the pooled speeds makes ``v T`` and the bracket vary
        against ``s0`` and ``a``, which is what tells them apart. The a is told only where the
        fit's residuals' root mean square is at most ``max_residual_mps2`` too: above it the
        input is noisy, and its noise biases a in a way the sd does not hold (see
        ``pool_max_residual_mps2`` in :mod:`lc_predictor.estimation.estimator`).

        :param slots: (N,) slots just refitted.
        :param max_sd: largest sd of [T (s), a (m/s^2)].
        :param min_speed_range_mps: smallest max - min of the pooled speeds (m/s).
        :param max_residual_mps2: largest root mean square residual for a (m/s^2).
        """
        spread = self.speed_range[slots] >= min_speed_range_mps
        told = (self.sd[slots] <= np.asarray(max_sd)[None, :]) & spread[:, None]
        told[:, 1] &= self.residual_rms[slots] <= max_residual_mps2
        return told
