"""
Online IDM parameter estimation for many vehicles: batched GA with eTS-guided bounds.

One :meth:`OnlineIdmEstimator.update` call is one 0.1 s cycle for all vehicles. Each vehicle's
window of the last W steps (:mod:`lc_predictor.estimation.history`) is scored by the fitting error
of :mod:`lc_predictor.estimation.cost` (MAE, m/s^2). The GA (:mod:`lc_predictor.estimation.ga`)
searches ``[T, a, delta]`` inside per-vehicle bounds; with clustering on, the eTS centre ``c*``
chosen for the new estimate (:mod:`lc_predictor.estimation.ets_clustering`) sets the next
cycle's bounds to ``[0.55 c*, 1.45 c*]`` clipped to the hard bounds, and part of the next
population is seeded around it. The rest of the population is carried over from the previous
cycle (warm start), so a few generations per cycle suffice.

Escaping a stale ``c*`` (issue 4). Taken literally, the bounds around ``c*`` trap the GA after a
regime change: every new estimate lies inside them, so its most similar centre stays ``c*``.
Two readings of the paper's steps fix this and are the defaults: ``ets_memory = 7`` (the paper's
``q`` read as the window of past estimates the potentials are taken over, see
:mod:`lc_predictor.estimation.ets_clustering`) and ``ets_probe`` (each cycle's population, with
a few random individuals over the hard bounds, is evaluated once before the bounds are
narrowed; where its best lies outside ``c*``'s bounds, this cycle searches the hard bounds).
Mean fitting error E (m/s^2; synthetic noiseless / NGSIM-like noise of
``tools/verify_estimator_synthetic.py``, and all full windows of the I-80 pairs file,
``tools/verify_estimator_ngsim.py``)::

    variant                      noiseless  noisy   I-80
    all points, no probe (old)   0.1647     0.4872  0.3886
    memory 7                     0.0805     0.3924  0.2890
    probe                        0.0431     0.3553  0.1867
    memory 7 + probe (default)   0.0395     0.3531  0.1756
    no clustering                0.0383     0.3523  0.1724

So the default closes most of the gap, but on whole windows clustering still does not beat
the plain GA (the paper reports 0.0015 with against 0.0032 without); with the regime-change
detection below (on by default) E is 0.0011 with and 0.0012 without. The old variant's
steadier estimates on I-80 (within-pair spread of T 0.269 s against 0.898 s without
clustering) were the trap itself; the default's spread was 0.844 s in that table's
measurement (0.82 s with the current defaults, README).

Defined behaviour on bad input: steps that are marked invalid, are not finite, have a gap
below ``MIN_GAP_M``, a speed below ``min_speed_mps`` (stopped traffic, where IDM says nothing
about T and a) or implausible values (:func:`usable_steps`) are left out of the error. A
window with fewer than ``min_valid_steps`` usable steps (free road, standstill, no data) keeps
the vehicle's last estimate (defaults if it has none) and reports ``valid = False``. No input
makes an output NaN; only wrong shapes or repeated ids raise ValueError.

Identifiability and memory (issue 11). Every window also gets a reason code and the standard
deviations of its T and a (:mod:`lc_predictor.estimation.identifiability`); the windows with
reason OK feed a per-driver Kalman memory (:mod:`lc_predictor.estimation.driver_memory`) and
pool (below), which are what :meth:`EstimatorBase.parameters` and the published
characteristics use. The GA itself
runs on every usable window as before (Table I is unchanged). The driver's a is not the memory
of the window fits' a, which a window cannot tell from the driver's own v0, s0, b and delta
(it ran low, worse than a constant guess on SUMO drivers), but a joint fit of all six over the
pooled steps of the driver's OK windows (:mod:`lc_predictor.estimation.driver_pool`,
``pool_steps``), published where its sd(a) is at most ``max_acceleration_sd`` and the pooled
speeds span at least ``pool_min_speed_range_mps`` (the sd alone is over-confident on steady
free-flow pools, see there) and its residuals' root mean square is at most
``pool_max_residual_mps2`` (0.25 m/s^2). That last rule is for noisy input: with the AR(1)
tracker-like noise of ``tools/verify_estimator_sumo.py --noise`` the pooled fits' residuals
are 0.41-0.48 m/s^2 (10-90 %; exact SUMO input: 90 % below 0.13), and the a they told was no
better than a constant guess (median error 0.238 against 0.254 m/s^2 on seeds 1-2, 0.225
against 0.196 on 31-32, 0.307 against 0.202 on 41-42): the noise on the speeds enters both the
forward-difference acceleration and the model's input, a bias the sd does not hold. With it,
noisy input tells no a (its std stays the prior's); on exact input 157 instead of 161 drivers
of seeds 1-2 get an a, error 0.018 m/s^2 unchanged; on the real I-80 dev pairs as recorded
(``tools/verify_estimator_ngsim.py``) 34 instead of 46 of the 100 drivers have a told a at
their last frame. The limit is chosen between the two residual distributions, not tuned.
The driver's T is that pooled fit's too where its sd(T) is at most ``max_time_headway_sd_s``
under the same speed-range rule (the pooled fit estimates the
v0, s0 and b the window fits hold fixed; on SUMO drivers T medAE 0.082 -> 0.048 s, see
there), kept until a later refit tells T again or the pool restarts; else the memory of the
window fits. A restart of the memory empties the pool where
the pooled fit no longer explains the driver's current window (a change of regime).

Two limits on sd(T). A window is OK (it feeds the memory) where its sd(T) is at most
``max_window_time_headway_sd_s`` (0.14 s); the driver's T is valid (``driver_valid``, the
published ``idm_valid``) where the driver's sd(T) is at most ``max_time_headway_sd_s``
(0.12 s), the limit that the pool's told T and the windows the pool takes meet too (the pool
weighs every step alike, the memory weighs each window by its sd). The Kalman memory counts a
window as one of ``window_steps / refit_period`` overlapping ones (15 for the GA estimator's
default, 30 for the least-squares one), so a driver whose T comes from the memory becomes valid
after enough OK windows (n >= overlap sd^2 / 0.12^2: about 4 s of windows at sd 0.14 s; one
alone only below 0.031 s) and goes stale when none come for minutes (its sd grows by
``memory_drift``); a T the pool told keeps its sd and stays valid until the pool restarts.
Measured on SUMO drivers (``tools/verify_estimator_sumo.py``,
exact input, all scenarios, drivers scored where valid with 10 OK windows; T medAE / r /
share of the followers scored), one limit of 0.12 s for both and drivers scored by OK windows
alone (the previous release) against 0.14 / 0.12:
seeds 1-2 0.048 / 0.873 / 55 % -> 0.052 / 0.920 / 60 %;
seeds 31-32 0.069 / 0.776 / 48 % -> 0.069 / 0.806 / 54 %;
seeds 21-22 0.058 / 0.768 / 58 % -> 0.053 / 0.847 / 60 %; seeds 3-4 0.051 / 0.925 / 60 %.
A window limit of 0.16 s (the pool then taking every OK window) took 31-32 to 0.076 / 0.782 /
64 %; one limit of 0.12 with the drivers scored by their sd at their last frame, to 0.060 /
0.789 / 41 %. These pairs chose 0.14; seeds 41-42, never run before, were run once on this
code: 0.055 / 0.912 / 67 % (free flow 0.075 / 0.842 / 51 %, congested 0.045 / 0.926 / 75 %;
constant guess 0.214 s).

Polish (issues 11, 13 and 14). After the GA, ``polish_iterations`` Levenberg-Marquardt steps
refine each vehicle's best (:mod:`lc_predictor.estimation.levenberg_marquardt`): a pseudo-Huber
loss of scale ``polish_robust_mps2`` (quadratic below it, absolute above, like the GA's mean
absolute error) plus a weak Gaussian prior (the defaults, sd of the hard bounds read as
uniform, weighed by ``polish_noise_mps2``), over the hard bounds. The GA still chooses the
basin; the polish lands on that basin's minimum, which moves smoothly with the data, where the
GA's best moved with every near-tie of its ranking. On the simulated square waves the
polish with the smaller GA (12 x 3 instead of 24 x 6) lowers E from 0.0475 to 0.044 at about
half the time; 1 mm more gap on every step moves T by more than 0.05 s in 0.3 % of the
estimates instead of 7 %, and the map-frame 20 Hz input of the US-101 dev recordings agrees
with the road-frame path within 0.02 on 99.2 % of the predictions instead of 98.2 %
(``tools/verify_map_input.py``). Kept inside the eTS bounds instead, it agrees on 98.3 %.

Random numbers (issues 11 and 13). The GA's draws are counter-based
(:mod:`lc_predictor.estimation.counter_rng`): each vehicle's numbers in a cycle are a hash of
``seed``, its id and the frame (the ``frame`` of :meth:`OnlineIdmEstimator.update`, else the
number of cycles the vehicle has been in), so a vehicle's estimate depends only on its own
windows, its own past estimates, the seed and the frame: another vehicle that appears, leaves,
gains or loses a usable window, or moves, leaves it bit for bit the same. (One shared generator,
as before, re-dealt every vehicle's numbers whenever the set of vehicles with a usable window
changed.) A seeded run is reproducible. A vehicle's own GA alone amplified changes of its own
input (a near-tie in its ranking sent its search elsewhere); the polish above is what keeps
its estimate close when the input moves a little.

Refit period (issue 14). With ``refit_period`` k a vehicle is fitted (GA, polish, window sd and
reason, driver memory update, eTS, pool) only in the cycles where it is due,
``(cycle + phase(id)) % k == 0`` with the phase a hash of its id (:func:`refit_due`; the cycle
is the ``frame`` as above), and in every cycle while it has no fit yet. In the other cycles it
repeats its last due cycle's estimate: parameters, error, ``valid``, reason, window sd and
cluster index, so the published characteristics do not flicker; its driver memory only ages
(the drift is per cycle) and its pool ages, so the next add takes each step since the last one
once. The due vehicles spread over the k cycles (the per-cycle cost stays flat; only at
start-up do all fit together), and a vehicle's results still depend only on its own data, the
seed and the frame. Successive fits share ``W - k`` steps: the memory's overlap factor is
``W / k`` and a restart takes ``ceil(change_steps / k)`` outlying fits
(:mod:`lc_predictor.estimation.driver_memory`). Measured at 100 vehicles on one core
(``tools/bench_estimator.py``, median / p99 ms per cycle, median of 4 interleaved runs), on
the SUMO drivers (``tools/verify_estimator_sumo.py --refit-periods 2,3,4``, seeds 11 and 12,
exact input, all scenarios: T median absolute error, Pearson r, share of the followers valid;
ranges over GA seeds 0-2, for period 2 over 0-1; measured with ``regime_steps`` 0, before
the one frame clock of replay and the tracker and before the pooled T) and on the square waves
(``tools/verify_estimator_synthetic.py --refit-period k``: mean E with / without clustering)::

    period  ms/cycle      T medAE      r            valid      E noiseless    E noisy
    1       11.4 / 17.7   0.097-0.099  0.811-0.815  0.54       0.0372/0.0370  0.3506/0.3504
    2       8.07 / 11.7   0.097-0.098  0.819-0.823  0.54       0.0374/0.0372  0.3508/0.3507
    3       6.20 / 9.22   0.092-0.097  0.802-0.808  0.52-0.53  0.0375/0.0375  0.3508/0.3507
    4       5.85 / 8.77   0.091-0.092  0.837-0.845  0.53       0.0378/0.0375  0.3510/0.3510

The default 2 is the largest period whose figures stay within the GA-seed spread of period 1:
from 3 on, drivers whose windows are OK for only a cycle or two are missed (fewer valid
followers). What remains per cycle is mostly the fixed cost of the batched numpy calls (GA and
polish for the due share, pooled refits, which come every ``pool_refit_steps`` steps whatever
the period), so the cost does not fall as 1 / k.

Regime changes inside the window (issue 11; ``regime_steps``, on by default). On the square
waves all of the error of whole windows is the 20 % of them that straddle a switch of the
parameters (E 0.0003 on the others): no single parameter set fits them. With ``regime_steps``
m (default 3) a vehicle's window starts at a detected change point instead
(:func:`regime_change`, causal): where each of the newest m usable steps misses the vehicle's
current estimate by more than ``regime_sigma`` times the robust residual scale of the window's
older steps (median absolute residual as a normal sd, at least ``regime_floor_mps2``), the
change point is the first of them and the following fits take only steps from it on, until it
is ``W`` steps old. The short window after a change is judged by the usual rules (TOO_SHORT
below ``min_valid_steps``, NOT_IDENTIFIABLE by sd(T)); E is over the steps a fit takes. The
vehicle is due until its first fit after the change, which searches the hard bounds (the
probe's escape). The cut windows' fits are the published window fits (parameters, E, reason)
but feed neither the driver memory nor the pool: those take a vehicle's windows again once they
are whole, and the memory restarts by its own innovation rule. Measured on the square waves
(``tools/verify_estimator_synthetic.py``, 20 x 180 s, seed 0: mean E with / without
clustering, share of the cycles valid), the I-80 development file
(``tools/verify_estimator_ngsim.py``: mean E over the full windows rated valid, that share, OK
cycles) and the SUMO drivers (``tools/verify_estimator_sumo.py --regime-steps 0``, exact
input, all scenarios: T medAE, r, share of the followers valid; ranges over GA seeds 0-2 on
SUMO seeds 1-2 and 3-4, then seeds 11-12 once, GA seed 0), all with the one frame clock and
before the pooled T (:mod:`lc_predictor.estimation.driver_pool` has its figures)::

    setting                 E noiseless       E noisy        I-80
    off (regime_steps 0)    0.0374/0.0372 1   0.3508/0.3507  0.1696 1.00 29.0 %
    m 3, sigma 6, .01 (def) 0.0011/0.0012 .96 0.3401/0.3396  0.1551 0.95 29.1 %

    setting        SUMO seeds 1-2            SUMO seeds 3-4           SUMO seeds 11-12
    off            0.082-0.083 0.828-0.830 0.53-0.54 0.081-0.083 0.840-0.851 0.57 0.097 0.814 0.54
    m 3 (default)  0.082       0.834-0.837 0.54-0.55 0.081-0.084 0.861-0.863 0.57 0.101 0.813 0.55

Why the memory takes no cut window. On the SUMO drivers (constant parameters: every detection
is a false positive) detection fires about 2.05 times per driver-minute (seeds 1-2; in half of
those windows the leader changed or appeared, in 17 % the speed fell below 5 m/s: lane
changes, cut-ins and SUMO's own departures from the IDM that no single parameter set fits). A
whole-window refit from the current estimate (4 Levenberg-Marquardt steps) that must still miss
the newest steps, as a confirmation, removed only 11 % of them. Where they cost T (seeds 1-2,
GA seed 0, T medAE / r): counting each as a run of outlying innovations but its last (the
first design, the memory restarting at the next outlying window) 0.083 / 0.818 against 0.082
/ 0.830 off; without that restart 0.082 / 0.829, but the short windows' fits still fed the
memory, which cost T on seeds 3-4 (T medAE 0.085-0.087 against 0.081-0.083 off); the first
fit's hard-bounds search cost nothing (0.818 with the restart, either way). Keeping the cut
windows out of the memory and pool gives the table above. The price: after a real switch the
driver's T follows once the windows are whole again (square waves, mean |dT| of the memory on
the clean cycles 0.092 s against 0.089 off, noisy 0.311 against 0.306). Measured before the
one clock: with m 2, sigma 4, floor 0.02 the square waves reach 0.0009, but I-80 windows are
cut so often that OK falls to 25.6 %; a cut that restarted the memory at once and emptied the
pool cost T medAE 0.096 and a medAE 0.108 on SUMO seeds 1-2. Steady noisy followers: no cut in
0.7 vehicle-hours with the forward-difference acceleration of the noisy speeds, about 35 per
vehicle-hour with the 1 s correlated acceleration noise given as the measurement.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.counter_rng import CounterRandom, mix64, problem_keys
from lc_predictor.estimation.driver_memory import DriverMemory, MemorySettings
from lc_predictor.estimation.driver_pool import DriverPool
from lc_predictor.estimation.ets_clustering import EtsClusters
from lc_predictor.estimation.ga import (evolve, GaResult, GaSettings, random_population,
                                        ranked)
from lc_predictor.estimation.identifiability import (data_reasons, fit_reasons,
                                                     IdentifiabilitySettings, parameter_sd,
                                                     PRIOR_SD, row_nanmedian, VALIDITY_NO_DATA,
                                                     VALIDITY_OK)
from lc_predictor.estimation.idm import (DEFAULT_PARAMETERS, IdmFixedParameters, LOWER_BOUNDS,
                                         MIN_GAP_M, UPPER_BOUNDS)
from lc_predictor.estimation.levenberg_marquardt import fit as lm_fit
from lc_predictor.estimation.slots import grow_rows, SlotMap
import numpy as np


@dataclass(frozen=True)
class EstimatorConfig:
    """
    Settings of the online estimators (GA and least squares share them).

    :param window_steps: W, steps per window (30 = 3 s at 10 Hz, as in the paper).
    :param population: GA individuals per vehicle.
    :param generations: GA generations per cycle.
    :param elite: GA individuals kept unchanged.
    :param tournament_size: GA contestants per parent.
    :param crossover_alpha: BLX-alpha of the crossover.
    :param mutation_rate: per-gene mutation probability.
    :param mutation_scale: mutation standard deviation as a fraction of the bound width.
    :param seed_fraction: share of each population re-seeded around ``c*`` every cycle.
    :param seed: seed of the GA's counter-based random numbers.
    :param use_clustering: eTS-guided bounds (else the hard bounds every cycle).
    :param ets_q: the paper's ``q``, read as the number of eTS centres per vehicle
        (see :mod:`lc_predictor.estimation.ets_clustering`).
    :param ets_epsilon: distance (unit-cube scaled parameters) below which a centre is replaced.
    :param bound_scale: next-cycle bounds as factors of ``c*``.
    :param ets_memory: estimates the eTS potentials are computed over; 0 = all (recursive).
    :param ets_probe: evaluate the population once with random individuals over the hard
        bounds first; where the best lies outside ``c*``'s bounds, the cycle uses the hard ones.
    :param min_valid_steps: fewest usable steps for an estimate.
    :param min_speed_mps: steps slower than this are left out (standstill).
    :param lm_iterations: Levenberg-Marquardt iterations per cycle (least-squares estimator).
    :param max_time_gap_s: median time gap above which a window is free road.
    :param max_fitting_error_mps2: mean fitting error above which a window is a poor fit.
    :param max_window_time_headway_sd_s: sd(T) of a window above which T is not identifiable
        there (reason ``NOT_IDENTIFIABLE``): an OK window feeds the driver's estimate.
    :param max_time_headway_sd_s: sd(T) of the driver's estimate above which it is not valid
        (``driver_valid``); of the pooled fit, above which its T is not published; of a
        window, above which the pool does not take its steps.
    :param max_acceleration_sd: sd(a) of the pooled fit (with ``pool_steps`` 0: of an OK
        window) above which it does not update the driver's a (m/s^2).
    :param noise_floor_mps2: smallest residual scale of the window uncertainty.
    :param memory_kind: per-driver memory, ``'kalman'`` or ``'ewma'``
        (:mod:`lc_predictor.estimation.driver_memory`).
    :param memory_drift: per-cycle random-walk sd of the driver's [T, a].
    :param memory_change_sigma: innovation (sd) that counts as a regime change.
    :param memory_change_steps: regime-change innovations in a row before a restart.
    :param memory_ewma_rate: weight of a new window in the EWMA memory.
    :param settle_steps: a settled vehicle (driver sd(T) <= ``settle_std_s`` and its carried
        population still fitting the new window within ``settle_error_ratio`` of the last
        error) skips the GA generations for up to ``settle_steps - 1`` cycles in a row
        (only evaluated); 1 = the GA runs every cycle.
    :param settle_std_s: driver sd(T) below which a vehicle may settle.
    :param settle_error_ratio: allowed growth of the fitting error while settled.
    :param polish_iterations: Levenberg-Marquardt iterations that refine the GA's best every
        cycle (least squares with a weak prior, :mod:`lc_predictor.estimation.
        levenberg_marquardt`); 0 = the GA's best as it is.
    :param polish_noise_mps2: residual scale that weighs the polish's prior against the data.
    :param polish_robust_mps2: scale of the polish's pseudo-Huber loss; 0 = squared residuals.
    :param pool_steps: steps of a driver's OK windows pooled for its T and a
        (:mod:`lc_predictor.estimation.driver_pool`); 0 = the driver's T and a are the Kalman
        memory of the window fits' (fixed v0, s0, b, delta near 4; biased, see there).
    :param pool_min_steps: fewest pooled steps before the pooled T and a are published.
    :param pool_iterations: Levenberg-Marquardt iterations of a refit of the pooled fit.
    :param pool_refit_steps: new pooled steps before a driver's pooled fit is refitted.
    :param pool_min_speed_range_mps: smallest spread (max - min, m/s) of the pooled speeds
        for the pooled T and a to be published
        (:meth:`~lc_predictor.estimation.driver_pool.DriverPool.identified`).
    :param pool_max_residual_mps2: largest root mean square residual of the pooled fit for its
        a to be published: above it the measured accelerations are mostly noise, and so are
        the speeds the fit reads them against (see the module docstring).
    :param refit_period: cycles between a vehicle's fits (GA, polish, window sd, driver memory,
        eTS, pool); in the cycles between, it repeats its last estimate. 1 = every cycle.
        The GA estimator's; the least-squares one fits every cycle.
        A vehicle is due where ``(cycle + phase(id)) % refit_period == 0`` or while it has no
        fit yet (see :func:`refit_due`); must be below ``window_steps``.
    :param regime_steps: m, regime-change detection of the GA estimator (see the module
        docstring): where the newest m usable steps of a vehicle's window all miss its current
        estimate by more than ``regime_sigma`` times the window's robust residual scale, a
        change point is marked at the first of them and the following fits use only steps
        from it on (their fits feed neither the driver memory nor the pool). 0 = off (every
        fit spans the whole window).
    :param regime_sigma: residual, in robust residual scales, that counts as outlying.
    :param regime_floor_mps2: smallest residual scale of the detection (m/s^2), so that a
        near-exact fit does not flag the noise of the next steps.
    :param fixed: fixed IDM parameters.
    """

    window_steps: int = 30
    # the GA's settings, flat so that nodes and tools set them by name; defaults from GaSettings
    population: int = 12
    generations: int = 3
    elite: int = GaSettings.elite
    tournament_size: int = GaSettings.tournament_size
    crossover_alpha: float = GaSettings.crossover_alpha
    mutation_rate: float = GaSettings.mutation_rate
    mutation_scale: float = GaSettings.mutation_scale
    seed_fraction: float = 0.25
    seed: int = 0
    use_clustering: bool = True
    ets_q: float = 7.0
    ets_epsilon: float = 0.45
    bound_scale: tuple[float, float] = (0.55, 1.45)
    ets_memory: int = 7
    ets_probe: bool = True
    min_valid_steps: int = 10
    min_speed_mps: float = 0.5
    lm_iterations: int = 8
    max_time_gap_s: float = IdentifiabilitySettings.max_time_gap_s
    max_fitting_error_mps2: float = IdentifiabilitySettings.max_fitting_error_mps2
    max_window_time_headway_sd_s: float = IdentifiabilitySettings.max_window_time_headway_sd_s
    max_time_headway_sd_s: float = 0.12
    max_acceleration_sd: float = 0.3
    noise_floor_mps2: float = IdentifiabilitySettings.noise_floor_mps2
    memory_kind: str = MemorySettings.kind
    memory_drift: tuple[float, float] = MemorySettings.drift
    memory_change_sigma: float = MemorySettings.change_sigma
    memory_change_steps: int = MemorySettings.change_steps
    memory_ewma_rate: float = MemorySettings.ewma_rate
    settle_steps: int = 1
    settle_std_s: float = 0.05
    settle_error_ratio: float = 1.1
    polish_iterations: int = 8
    polish_noise_mps2: float = 0.03
    polish_robust_mps2: float = 0.02
    pool_steps: int = 200
    pool_min_steps: int = 30
    pool_iterations: int = 4
    pool_refit_steps: int = 20
    pool_min_speed_range_mps: float = 3.0
    pool_max_residual_mps2: float = 0.25
    refit_period: int = 2
    regime_steps: int = 3
    regime_sigma: float = 6.0
    regime_floor_mps2: float = 0.01
    fixed: IdmFixedParameters = field(default_factory=IdmFixedParameters)

    def validate(self) -> None:
        """Raise ValueError naming the valid range of the first bad setting."""
        checks = (
            (self.window_steps >= 2, f'window_steps must be >= 2, got {self.window_steps}'),
            (self.population >= 2, f'population must be >= 2, got {self.population}'),
            (self.generations >= 0, f'generations must be >= 0, got {self.generations}'),
            (1 <= self.elite < self.population,
             f'elite must be in [1, population - 1], got {self.elite}'),
            (self.tournament_size >= 1,
             f'tournament_size must be >= 1, got {self.tournament_size}'),
            (0.0 <= self.crossover_alpha <= 1.0,
             f'crossover_alpha must be in [0, 1], got {self.crossover_alpha}'),
            (0.0 <= self.mutation_rate <= 1.0,
             f'mutation_rate must be in [0, 1], got {self.mutation_rate}'),
            (self.mutation_scale > 0.0,
             f'mutation_scale must be > 0, got {self.mutation_scale}'),
            (0.0 <= self.seed_fraction < 1.0,
             f'seed_fraction must be in [0, 1), got {self.seed_fraction}'),
            (self.ets_q >= 1.0 and float(self.ets_q).is_integer(),
             f'ets_q must be a whole number >= 1, got {self.ets_q}'),
            (self.ets_epsilon > 0.0, f'ets_epsilon must be > 0, got {self.ets_epsilon}'),
            (self.ets_memory >= 0, f'ets_memory must be >= 0, got {self.ets_memory}'),
            (0.0 < self.bound_scale[0] <= 1.0 <= self.bound_scale[1],
             f'bound_scale must satisfy 0 < low <= 1 <= high, got {self.bound_scale}'),
            (1 <= self.min_valid_steps <= self.window_steps,
             f'min_valid_steps must be in [1, window_steps], got {self.min_valid_steps}'),
            (self.min_speed_mps >= 0.0,
             f'min_speed_mps must be >= 0, got {self.min_speed_mps}'),
            (self.lm_iterations >= 1, f'lm_iterations must be >= 1, got {self.lm_iterations}'),
            (self.max_time_gap_s > 0.0, f'max_time_gap_s must be > 0, got {self.max_time_gap_s}'),
            (self.max_fitting_error_mps2 > 0.0,
             f'max_fitting_error_mps2 must be > 0, got {self.max_fitting_error_mps2}'),
            (self.max_window_time_headway_sd_s > 0.0,
             'max_window_time_headway_sd_s must be > 0, got '
             f'{self.max_window_time_headway_sd_s}'),
            (self.max_time_headway_sd_s > 0.0,
             f'max_time_headway_sd_s must be > 0, got {self.max_time_headway_sd_s}'),
            (self.noise_floor_mps2 > 0.0,
             f'noise_floor_mps2 must be > 0, got {self.noise_floor_mps2}'),
            (self.settle_steps >= 1, f'settle_steps must be >= 1, got {self.settle_steps}'),
            (self.settle_error_ratio >= 1.0,
             f'settle_error_ratio must be >= 1, got {self.settle_error_ratio}'),
            (self.polish_iterations >= 0,
             f'polish_iterations must be >= 0, got {self.polish_iterations}'),
            (self.polish_noise_mps2 > 0.0,
             f'polish_noise_mps2 must be > 0, got {self.polish_noise_mps2}'),
            (self.polish_robust_mps2 >= 0.0,
             f'polish_robust_mps2 must be >= 0, got {self.polish_robust_mps2}'),
            (self.pool_steps >= 0, f'pool_steps must be >= 0, got {self.pool_steps}'),
            (self.pool_min_steps >= 1,
             f'pool_min_steps must be >= 1, got {self.pool_min_steps}'),
            (self.pool_iterations >= 1,
             f'pool_iterations must be >= 1, got {self.pool_iterations}'),
            (self.pool_refit_steps >= 1,
             f'pool_refit_steps must be >= 1, got {self.pool_refit_steps}'),
            (self.pool_min_speed_range_mps >= 0.0,
             f'pool_min_speed_range_mps must be >= 0, got {self.pool_min_speed_range_mps}'),
            (self.pool_max_residual_mps2 > 0.0,
             f'pool_max_residual_mps2 must be > 0, got {self.pool_max_residual_mps2}'),
            (1 <= self.refit_period < self.window_steps,
             f'refit_period must be in [1, window_steps - 1], got {self.refit_period}'),
            (0 <= self.regime_steps <= self.window_steps - self.min_valid_steps - 1,
             'regime_steps must be in [0, window_steps - min_valid_steps - 1], '
             f'got {self.regime_steps}'),
            (self.regime_sigma > 0.0, f'regime_sigma must be > 0, got {self.regime_sigma}'),
            (self.regime_floor_mps2 > 0.0,
             f'regime_floor_mps2 must be > 0, got {self.regime_floor_mps2}'),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        self.fixed.validate()
        self.memory_settings().validate()

    def identifiability_settings(self) -> IdentifiabilitySettings:
        """Return the thresholds of the window reason codes."""
        return IdentifiabilitySettings(
            min_valid_steps=self.min_valid_steps, min_speed_mps=self.min_speed_mps,
            max_time_gap_s=self.max_time_gap_s,
            max_fitting_error_mps2=self.max_fitting_error_mps2,
            max_window_time_headway_sd_s=self.max_window_time_headway_sd_s,
            noise_floor_mps2=self.noise_floor_mps2)

    def memory_settings(self) -> MemorySettings:
        """Return the settings of the per-driver memory."""
        return MemorySettings(kind=self.memory_kind, window_steps=self.window_steps,
                              drift=tuple(self.memory_drift),
                              change_sigma=self.memory_change_sigma,
                              change_steps=self.memory_change_steps,
                              ewma_rate=self.memory_ewma_rate, refit_period=self.refit_period)

    def ga_settings(self) -> GaSettings:
        """Return the GA part of the configuration."""
        return GaSettings(population=self.population, generations=self.generations,
                          elite=self.elite, tournament_size=self.tournament_size,
                          crossover_alpha=self.crossover_alpha,
                          mutation_rate=self.mutation_rate, mutation_scale=self.mutation_scale)


@dataclass
class IdmEstimate:
    """
    Estimates of one cycle, one entry per vehicle of the call; all values finite.

    ``time_headway``, ``max_acceleration``, ``exponent`` are the fit of this cycle's window (the
    last fit where ``valid`` is False); ``driver`` and ``driver_std`` the per-driver estimate
    (T: the pooled fit's where it has told one since the pool's last restart,
    :mod:`lc_predictor.estimation.driver_pool`; else, and a: the memory,
    :mod:`lc_predictor.estimation.driver_memory`, whose a the pooled fit sets where it tells
    a), T usable where ``driver_valid`` (a: see its sd).
    A vehicle not due for a fit this cycle (``refit_period``) repeats its last due cycle's
    parameters, error, ``valid``, ``validity``, ``window_sd`` and ``cluster_index``.
    """

    vehicle_id: np.ndarray  # (N,) int64
    time_headway: np.ndarray  # (N,) T, s
    max_acceleration: np.ndarray  # (N,) a, m/s^2
    exponent: np.ndarray  # (N,) delta
    fitting_error: np.ndarray  # (N,) MAE over the window, m/s^2 (last one if not valid)
    window_length: np.ndarray  # (N,) int64, usable steps in this cycle's window
    valid: np.ndarray  # (N,) bool, estimated from a usable window (this cycle or the held fit)
    cluster_index: np.ndarray  # (N,) int64, eTS centre that set this cycle's bounds, -1 none
    cluster_count: np.ndarray  # (N,) int64, eTS centres of the vehicle
    validity: np.ndarray  # (N,) int64 reason code of this window (identifiability.VALIDITY_*)
    window_sd: np.ndarray  # (N, 2) sd of this window's [T, a] (prior sd if not fitted)
    driver: np.ndarray  # (N, 2) per-driver [T, a] (this window's fit if no memory yet)
    driver_std: np.ndarray  # (N, 2) its sd (prior sd if no memory yet)
    driver_valid: np.ndarray  # (N,) bool, the driver's T has sd <= max_time_headway_sd_s

    def parameters(self) -> np.ndarray:
        """Return the (N, 3) [T, a, delta] array."""
        return np.stack([self.time_headway, self.max_acceleration, self.exponent], axis=1)


# Plausibility limits: steps outside them are bad data (and would overflow the IDM terms).
MAX_SPEED_MPS = 100.0
MAX_ABS_ACCELERATION_MPS2 = 30.0
# Farther leaders are free road: at 200 m and 30 m/s the interaction term of T = 2 s, s0 = 2 m
# is (62 / 200)^2 = 0.1 of a; the time-gap rule (identifiability) is the finer test.
MAX_GAP_M = 200.0


def usable_steps(v: np.ndarray, a: np.ndarray, gap: np.ndarray, v_lead: np.ndarray,
                 valid: np.ndarray, min_speed_mps: float) -> np.ndarray:
    """
    Return the (N, W) mask of steps that may enter the fitting error.

    A step is usable if marked valid, finite, not stopped (``v >= min_speed_mps``) and
    plausible: ``MIN_GAP_M <= gap <= MAX_GAP_M``, speeds in ``[0, MAX_SPEED_MPS]``,
    ``|a| <= MAX_ABS_ACCELERATION_MPS2``.
    """
    with np.errstate(invalid='ignore'):
        return (np.asarray(valid, dtype=bool)
                & (gap >= MIN_GAP_M) & (gap <= MAX_GAP_M)
                & (v >= min_speed_mps) & (v <= MAX_SPEED_MPS)
                & (v_lead >= 0.0) & (v_lead <= MAX_SPEED_MPS)
                & (np.abs(a) <= MAX_ABS_ACCELERATION_MPS2))


# regime start of a vehicle without a detected change point (its windows are whole)
_NO_CHANGE = np.iinfo(np.int64).min
# median absolute deviation of a normal sample to its standard deviation
_MAD_TO_SD = 1.4826


def regime_change(residual: np.ndarray, mask: np.ndarray, newest: int, sigma: float,
                  floor_mps2: float) -> np.ndarray:
    """
    Return the (N,) window column of a detected regime change, -1 where there is none.

    A change is where each of the newest ``newest`` usable steps has an absolute residual
    above ``sigma`` times the residual scale of the older usable steps (their median absolute
    residual as a normal sd, at least ``floor_mps2``); it is placed at the first of them.
    Causal: only the window's own (past and present) steps enter. Rows need more than
    ``newest`` usable steps.

    :param residual: (N, W) absolute residuals under the vehicles' current estimates.
    :param mask: (N, W) usable steps.
    :param newest: m, steps that must all be outlying (>= 1).
    :param sigma: outlying residual in residual scales.
    :param floor_mps2: smallest residual scale (m/s^2).
    """
    from_end = np.cumsum(mask[:, ::-1], axis=1)[:, ::-1]
    recent = mask & (from_end <= newest)
    older = mask & (from_end > newest)
    scale = _MAD_TO_SD * row_nanmedian(np.where(older, residual, np.nan))
    threshold = sigma * np.maximum(scale, floor_mps2)
    outlying = np.where(recent, residual > threshold[:, None], True).all(axis=1)
    return np.where(outlying & (recent.sum(axis=1) == newest), np.argmax(recent, axis=1), -1)


def refit_due(vehicle_ids: np.ndarray, cycle: np.ndarray, period: int) -> np.ndarray:
    """
    Return which vehicles are due for a fit in this cycle: ``(cycle + phase(id)) % period == 0``.

    The phase is a hash of the id (:func:`~lc_predictor.estimation.counter_rng.mix64`), so the
    due vehicles spread over the cycles whatever the ids' pattern, and whether a vehicle is due
    depends on its id and cycle only. Vehicles without a fit yet are due regardless (caller).

    :param vehicle_ids: (N,) ids.
    :param cycle: (N,) frame (or the vehicle's own cycle count) of this cycle.
    :param period: ``refit_period``, >= 1.
    """
    if period == 1:
        return np.ones(np.shape(vehicle_ids), dtype=bool)
    phase = mix64(np.asarray(vehicle_ids, dtype=np.int64).astype(np.uint64)) % np.uint64(period)
    return (np.asarray(cycle, dtype=np.int64) + phase.astype(np.int64)) % period == 0


class EstimatorBase:
    """Per-vehicle state shared by the online estimators: last estimate and its flags."""

    # whether update() fits a vehicle only every refit_period cycles (else every cycle)
    refits_periodically = False

    def __init__(self, config: EstimatorConfig) -> None:
        """Validate the configuration and allocate empty state."""
        config.validate()
        self.config = config
        self._slots = SlotMap()
        cap = self._slots.capacity
        self._params = np.tile(DEFAULT_PARAMETERS, (cap, 1))
        self._known = np.zeros(cap, dtype=bool)
        self._error = np.zeros(cap)
        self._window_sd = np.tile(PRIOR_SD[:2], (cap, 1))
        # the last due cycle's outputs, repeated while a vehicle is held (refit_period)
        self._held_valid = np.zeros(cap, dtype=bool)
        self._held_reason = np.full(cap, VALIDITY_NO_DATA, dtype=np.int64)
        self._held_cluster = np.full(cap, -1, dtype=np.int64)
        memory = config.memory_settings()
        if not self.refits_periodically:
            memory = replace(memory, refit_period=1)
        self._memory = DriverMemory(cap, memory)
        self._pool = DriverPool(cap, max(config.pool_steps, 1), config.fixed)
        self._quality = config.identifiability_settings()

    def __len__(self) -> int:
        """Return the number of vehicles with state."""
        return len(self._slots)

    def _acquire(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        slots, new = self._slots.acquire(vehicle_ids)
        self._resize(self._slots.capacity)
        self._reset(slots[new])
        return slots, new

    def _resize(self, capacity: int) -> None:
        self._params = grow_rows(self._params, capacity)
        self._known = grow_rows(self._known, capacity, False)
        self._error = grow_rows(self._error, capacity)
        if capacity > self._window_sd.shape[0]:
            extra = capacity - self._window_sd.shape[0]
            self._window_sd = np.concatenate([self._window_sd, np.tile(PRIOR_SD[:2], (extra, 1))])
        self._held_valid = grow_rows(self._held_valid, capacity, False)
        self._held_reason = grow_rows(self._held_reason, capacity, VALIDITY_NO_DATA)
        self._held_cluster = grow_rows(self._held_cluster, capacity, -1)
        self._memory.resize(capacity)
        self._pool.resize(capacity)

    def _reset(self, slots: np.ndarray) -> None:
        self._params[slots] = DEFAULT_PARAMETERS
        self._known[slots] = False
        self._error[slots] = 0.0
        self._window_sd[slots] = PRIOR_SD[:2]
        self._held_valid[slots] = False
        self._held_reason[slots] = VALIDITY_NO_DATA
        self._held_cluster[slots] = -1
        self._memory.reset(slots)
        self._pool.reset(slots)

    def forget(self, vehicle_ids: np.ndarray) -> None:
        """Drop the state of the given vehicles (unknown ids are ignored)."""
        self._reset(self._slots.release(vehicle_ids))

    def _driver(self, slots: np.ndarray, fallback: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the (N, 2) per-driver [T, a], their sds and (N,) whether the driver's T is valid.

        The pooled fit's T where it told one (:meth:`~lc_predictor.estimation.driver_pool.
        DriverPool.tell`), else the memory's T and a where it has them, else ``fallback`` with
        the prior sd. A told T's sd stays as told; the memory's (with it, a told a's, which
        :meth:`~lc_predictor.estimation.driver_memory.DriverMemory.assign` keeps there) grows
        by the memory's drift between updates. The T is valid where it exists and its sd is
        at most ``max_time_headway_sd_s``: OK windows feed the memory up to the looser
        ``max_window_time_headway_sd_s``, so a memory T is valid only after enough of them,
        and goes stale when none come for long; a told T stays valid until the pool restarts.
        """
        known = self._memory.known(slots)
        mean = np.where(known, self._memory.mean[slots], fallback)
        std = np.where(known, self._memory.std(slots), PRIOR_SD[:2])
        pooled_t = self._pool.told_time_headway[slots]
        told = ~np.isnan(pooled_t[:, 0])
        mean[told, 0] = pooled_t[told, 0]
        std[told, 0] = pooled_t[told, 1]
        valid = (known[:, 0] | told) & (std[:, 0] <= self.config.max_time_headway_sd_s)
        return mean, std, valid

    def parameters(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the current [T, a, delta] (N, 3) and whether each vehicle has an estimate.

        T and a are the driver's (:meth:`_driver`, as published) where it has them, else the
        last window fit; vehicles without any get
        :data:`~lc_predictor.estimation.idm.DEFAULT_PARAMETERS`.
        """
        ids = np.asarray(vehicle_ids, dtype=np.int64)
        slots = self._slots.lookup(ids).reshape(-1)
        have = slots >= 0
        safe = np.maximum(slots, 0)
        own = self._params[safe].copy()
        own[:, :2] = self._driver(safe, own[:, :2])[0]
        params = np.where(have[:, None], own, DEFAULT_PARAMETERS)
        known = have & self._known[safe]
        return params.reshape(ids.shape + (3,)), known.reshape(ids.shape)

    def _prepare(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
                 v_lead: np.ndarray, valid: np.ndarray, observed: np.ndarray | None,
                 reasons: bool = True) -> tuple[np.ndarray, ...]:
        ids = np.asarray(vehicle_ids, dtype=np.int64).reshape(-1)
        arrays = [np.asarray(x, dtype=np.float64) for x in (v, a, gap, v_lead)]
        valid = np.asarray(valid, dtype=bool)
        expected = (ids.shape[0], self.config.window_steps)
        named = list(zip(('v', 'a', 'gap', 'v_lead', 'valid'), arrays + [valid]))
        if observed is not None:
            observed = np.asarray(observed, dtype=bool)
            named.append(('observed', observed))
        for name, x in named:
            if x.shape != expected:
                raise ValueError(f'{name} has shape {x.shape}, expected {expected}')
        if np.unique(ids).shape[0] != ids.shape[0]:
            raise ValueError('vehicle_ids must be distinct')
        mask = usable_steps(*arrays, valid, self.config.min_speed_mps)
        slots, _ = self._acquire(ids)
        count = mask.sum(axis=1)
        usable = count >= self.config.min_valid_steps
        reason = data_reasons(observed, valid, arrays[0], arrays[2], mask,
                              self._quality) if reasons else None  # None: the caller's
        return ids, slots, arrays, mask, count, usable, reason

    def _finish(self, ids: np.ndarray, slots: np.ndarray, count: np.ndarray,
                usable: np.ndarray, reason: np.ndarray, windows: IdmWindows | None,
                cluster_index: np.ndarray, cluster_count: np.ndarray,
                due: np.ndarray | None = None,
                terms: tuple[np.ndarray, np.ndarray] | None = None,
                whole: np.ndarray | None = None) -> IdmEstimate:
        """
        Judge the fitted windows, feed the driver memory and assemble the estimate.

        ``windows`` are the rows ``usable & due`` (``due`` None: every row is due); the rows
        not due repeat their last due cycle's validity, reason and cluster index, and their
        memory and pool only age. Only the OK fits of ``whole`` rows (windows not cut at a
        change point; None: every row) enter the driver memory and pool.
        """
        due = np.ones(ids.shape, dtype=bool) if due is None else due
        fit = usable & due
        run = slots[fit]
        reason = reason.copy()
        if windows is not None and run.size:
            sd = parameter_sd(windows, self._params[run], self._quality.noise_floor_mps2, terms)
            self._window_sd[run] = sd[:, :2]
            reason[fit] = fit_reasons(reason[fit], self._error[run], sd, self._quality)
        reason[~usable & (reason == VALIDITY_OK)] = VALIDITY_NO_DATA
        ok = fit & (reason == VALIDITY_OK)
        remember = ok if whole is None else ok & whole
        held = ~due
        if held.any():
            reason[held] = self._held_reason[slots[held]]
            usable = np.where(held, self._held_valid[slots], usable)
            cluster_index = np.where(held, self._held_cluster[slots], cluster_index)
        cfg = self.config
        pooled = cfg.pool_steps > 0
        ok_a = remember & (self._window_sd[slots, 1] <= cfg.max_acceleration_sd) & (not pooled)
        changed = self._memory.update(slots, self._params[slots, :2], self._window_sd[slots],
                                      np.stack([remember, ok_a], axis=1))
        if pooled:
            if changed.any():  # the memory saw a change of regime: pool anew if the fit fails
                restart = slots[changed]
                restart = restart[self._pool.misfits(restart, windows.subset(changed[fit]),
                                                     self._error[restart])]
                self._pool.reset(restart)
                self._memory.reset(restart, column=1)  # the pooled a went with the pool
            self._pool.age(slots)
            # the pool weighs every step alike, so it takes only windows as sure as a valid T
            take = remember & (self._window_sd[slots, 0] <= cfg.max_time_headway_sd_s)
            if windows is not None and take.any():
                self._pool.add(slots[take], *windows.subset(take[fit]).steps())
                refit = self._pool.due(slots[take], cfg.pool_min_steps, cfg.pool_refit_steps)
                self._pool.refit(refit, cfg.pool_iterations, cfg.polish_noise_mps2,
                                 cfg.polish_robust_mps2 or None, cfg.noise_floor_mps2)
                told_by = (cfg.max_time_headway_sd_s, cfg.max_acceleration_sd)
                publish = refit[self._pool.tell(refit, told_by, cfg.pool_min_speed_range_mps,
                                                cfg.pool_max_residual_mps2)[:, 1]]
                self._memory.assign(publish, 1, self._pool.fit[publish, 1],
                                    self._pool.sd[publish, 1])
        params = self._params[slots]
        driver, driver_std, valid = self._driver(slots, params[:, :2])
        window_sd = np.where(usable[:, None], self._window_sd[slots], PRIOR_SD[:2])
        self._held_valid[slots[due]] = usable[due]
        self._held_reason[slots[due]] = reason[due]
        self._held_cluster[slots[due]] = cluster_index[due]
        return IdmEstimate(
            vehicle_id=ids, time_headway=params[:, 0].copy(),
            max_acceleration=params[:, 1].copy(), exponent=params[:, 2].copy(),
            fitting_error=self._error[slots].copy(), window_length=count.astype(np.int64),
            valid=usable, cluster_index=cluster_index, cluster_count=cluster_count,
            validity=reason, window_sd=window_sd, driver=driver, driver_std=driver_std,
            driver_valid=valid)


class OnlineIdmEstimator(EstimatorBase):
    """Batched online GA estimation of [T, a, delta] with eTS-clustering-guided bounds."""

    refits_periodically = True

    def __init__(self, config: EstimatorConfig) -> None:
        """
        Create an estimator with no vehicles.

        :param config: estimator settings; validated here (ValueError).
        """
        super().__init__(config)
        self._ga = config.ga_settings()
        self._ets = EtsClusters(self._slots.capacity, int(config.ets_q), config.ets_epsilon,
                                int(config.ets_memory))
        self._allocate_ga(self._slots.capacity)

    def _allocate_ga(self, capacity: int) -> None:
        p = self.config.population
        self._population = np.zeros((capacity, p, 3))
        self._has_population = np.zeros(capacity, dtype=bool)
        self._lower = np.tile(LOWER_BOUNDS, (capacity, 1))
        self._upper = np.tile(UPPER_BOUNDS, (capacity, 1))
        self._cluster = np.full(capacity, -1, dtype=np.int64)
        self._skipped = np.zeros(capacity, dtype=np.int64)
        self._cycles = np.zeros(capacity, dtype=np.int64)
        # change point (in the clock of update's cycle) and whether it still awaits its first fit
        self._regime_start = np.full(capacity, _NO_CHANGE, dtype=np.int64)
        self._regime_pending = np.zeros(capacity, dtype=bool)

    def _resize(self, capacity: int) -> None:
        old = self._population.shape[0] if hasattr(self, '_population') else None
        super()._resize(capacity)
        if old is None or capacity <= old:
            return
        self._population = grow_rows(self._population, capacity)
        self._has_population = grow_rows(self._has_population, capacity, False)
        self._lower = np.concatenate([self._lower, np.tile(LOWER_BOUNDS, (capacity - old, 1))])
        self._upper = np.concatenate([self._upper, np.tile(UPPER_BOUNDS, (capacity - old, 1))])
        self._cluster = grow_rows(self._cluster, capacity, -1)
        self._skipped = grow_rows(self._skipped, capacity)
        self._cycles = grow_rows(self._cycles, capacity)
        self._regime_start = grow_rows(self._regime_start, capacity, _NO_CHANGE)
        self._regime_pending = grow_rows(self._regime_pending, capacity, False)
        self._ets.resize(capacity)

    def _reset(self, slots: np.ndarray) -> None:
        super()._reset(slots)
        if not hasattr(self, '_population'):
            return
        self._has_population[slots] = False
        self._lower[slots] = LOWER_BOUNDS
        self._upper[slots] = UPPER_BOUNDS
        self._cluster[slots] = -1
        self._skipped[slots] = 0
        self._cycles[slots] = 0
        self._regime_start[slots] = _NO_CHANGE
        self._regime_pending[slots] = False
        self._ets.reset(slots)

    def _initial_population(self, slots: np.ndarray, rng: CounterRandom) -> np.ndarray:
        cfg = self.config
        lower, upper = self._lower[slots], self._upper[slots]
        fresh = random_population(lower, upper, cfg.population, rng)
        fresh[:, 0] = np.clip(DEFAULT_PARAMETERS, lower, upper)
        carried = self._has_population[slots]
        pop = np.where(carried[:, None, None], self._population[slots], fresh)
        n_seed = int(round(cfg.seed_fraction * cfg.population))
        if n_seed and cfg.use_clustering:
            clustered = carried & (self._cluster[slots] >= 0)
            centre = self._ets.centre(slots, self._cluster[slots])
            spread = cfg.mutation_scale * (upper - lower)
            seeds = centre[:, None, :] + rng.normal(size=(len(slots), n_seed, 3)) * (
                spread[:, None, :])
            seeds[:, 0] = centre
            pop[:, -n_seed:] = np.where(clustered[:, None, None], seeds, pop[:, -n_seed:])
            if cfg.ets_probe:
                probe = random_population(np.tile(LOWER_BOUNDS, (len(slots), 1)),
                                          np.tile(UPPER_BOUNDS, (len(slots), 1)), n_seed,
                                          rng)
                part = slice(-2 * n_seed, -n_seed)
                pop[:, part] = np.where(clustered[:, None, None], probe, pop[:, part])
        elif n_seed:
            pop[:, -n_seed:] = np.where(carried[:, None, None], fresh[:, -n_seed:],
                                        pop[:, -n_seed:])
        return pop

    def _settled(self, run: np.ndarray, costs: np.ndarray | None) -> np.ndarray:
        """Return which vehicles skip this cycle's generations (see ``settle_steps``)."""
        cfg = self.config
        if cfg.settle_steps <= 1:
            return np.zeros(run.size, dtype=bool)
        stable = self._memory.known(run)[:, 0] & (
            self._memory.std(run)[:, 0] <= cfg.settle_std_s)
        fits = costs.min(axis=1) <= cfg.settle_error_ratio * self._error[run]
        return (self._has_population[run] & stable & fits
                & (self._skipped[run] < cfg.settle_steps - 1))

    def _current_regime(self, slots: np.ndarray, cycle: np.ndarray,
                        arrays: list[np.ndarray], valid: np.ndarray,
                        observed: np.ndarray | None, mask: np.ndarray
                        ) -> tuple[np.ndarray, ...]:
        """
        Cut each window to the steps since its vehicle's change point; detect new ones.

        Detection (:func:`regime_change`) runs on vehicles whose current estimate was fitted
        after their last change point. The first fit after a new change point searches the hard
        bounds (:meth:`update`, as the eTS probe does where a fit leaves ``c*``'s bounds). The
        driver memory and pool are not told and take no fit of a cut window (``whole`` of
        :meth:`_finish`): they see the vehicle's windows again once whole, and the memory
        restarts by its own innovation rule (see the module docstring for why).
        The reasons are those of the cut window (a short one is TOO_SHORT).

        :return: the cut mask, usable-step count, usable flag, data reason and whether the
            window is whole (not cut) per vehicle.
        """
        cfg = self.config
        v, a, gap, v_lead = arrays
        w = cfg.window_steps
        ahead = self._regime_start[slots] > cycle  # the clock went back (a replayed bag)
        self._regime_start[slots[ahead]] = _NO_CHANGE
        self._regime_pending[slots[ahead]] = False
        step = cycle[:, None] - (w - 1) + np.arange(w)[None, :]
        keep = step >= self._regime_start[slots][:, None]
        mask = mask & keep
        rows = np.flatnonzero(self._known[slots] & ~self._regime_pending[slots] & (
            mask.sum(axis=1) >= cfg.min_valid_steps + cfg.regime_steps))
        if rows.size:
            windows = IdmWindows(v[rows], a[rows], gap[rows], v_lead[rows], mask[rows],
                                 cfg.fixed)
            column = regime_change(windows.absolute_residuals(self._params[slots[rows]]),
                                   mask[rows], cfg.regime_steps, cfg.regime_sigma,
                                   cfg.regime_floor_mps2)
            changed, column = rows[column >= 0], column[column >= 0]
            if changed.size:
                moved = slots[changed]
                self._regime_start[moved] = cycle[changed] - (w - 1) + column
                self._regime_pending[moved] = True
                keep[changed] &= np.arange(w)[None, :] >= column[:, None]
                mask[changed] &= keep[changed]
        count = mask.sum(axis=1)
        seen = keep if observed is None else observed & keep
        reason = data_reasons(seen, valid & keep, v, gap, mask, self._quality)
        return mask, count, count >= cfg.min_valid_steps, reason, keep[:, 0]

    def _polish(self, windows: IdmWindows, result: GaResult) -> tuple[np.ndarray, np.ndarray]:
        """
        Refine the GA's best in place (hard bounds); it stays the first individual.

        :return: the windows' residuals and Jacobian at the refined best (for its sd).
        """
        cfg = self.config
        best, residual, jac = lm_fit(windows, result.best, cfg.polish_iterations,
                                     DEFAULT_PARAMETERS, PRIOR_SD, cfg.polish_noise_mps2,
                                     cfg.polish_robust_mps2 or None)
        cost = windows.errors(best[:, None, :])[:, 0]
        result.best[:] = best
        result.best_cost[:] = cost
        result.population[:, 0] = best
        result.costs[:, 0] = cost
        return residual, jac

    def update(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
               v_lead: np.ndarray, valid: np.ndarray,
               observed: np.ndarray | None = None,
               frame: int | np.ndarray | None = None) -> IdmEstimate:
        """
        Run one estimation cycle for the given vehicles.

        :param vehicle_ids: (N,) distinct ids.
        :param v: (N, W) own speed (m/s), oldest step first.
        :param a: (N, W) measured acceleration (m/s^2).
        :param gap: (N, W) bumper-to-bumper gap (m).
        :param v_lead: (N, W) leader speed (m/s).
        :param valid: (N, W) bool, False where there was no leader or bad data.
        :param observed: (N, W) bool, samples that exist (tells a short track from a missing
            leader); None: unknown.
        :param frame: the frame index of this cycle, i.e. of the windows' newest step (scalar
            or (N,)); the one clock of the vehicles' random numbers (with seed and id), their
            refit phase and their change points (``regime_steps``: a vehicle missing frames
            keeps its change point at its step). None: each vehicle's own count of cycles since
            it appeared (a vehicle that joins a frame late in one run then differs from another).
        :return: the estimates of this cycle, aligned with ``vehicle_ids``.
        :raises ValueError: on shapes that do not match (N, window_steps) or repeated ids.
        """
        cfg = self.config
        ids, slots, (v, a, gap, v_lead), mask, count, usable, reason = self._prepare(
            vehicle_ids, v, a, gap, v_lead, valid, observed, reasons=not cfg.regime_steps)
        cluster_used = self._cluster[slots].copy()
        cycle = self._cycles[slots] if frame is None else np.broadcast_to(
            np.asarray(frame, dtype=np.int64), ids.shape)
        self._cycles[slots] += 1
        due = refit_due(ids, cycle, cfg.refit_period) | ~self._known[slots]
        whole = None
        new_regime = np.zeros(ids.shape, dtype=bool)
        if cfg.regime_steps:
            mask, count, usable, reason, whole = self._current_regime(
                slots, cycle, [v, a, gap, v_lead], np.asarray(valid, dtype=bool),
                None if observed is None else np.asarray(observed, dtype=bool), mask)
            # like a vehicle without a fit, one without a fit of its new regime is due
            new_regime = self._regime_pending[slots]
            due |= new_regime
        fit = usable & due
        run = slots[fit]
        windows = terms = None
        if run.size:
            windows = IdmWindows(v[fit], a[fit], gap[fit], v_lead[fit], mask[fit], cfg.fixed)
            rng = CounterRandom(problem_keys(cfg.seed, ids[fit], cycle[fit]))
            population = self._initial_population(run, rng)
            lower, upper = self._lower[run], self._upper[run]
            probe = cfg.use_clustering and cfg.ets_probe
            costs = windows.errors(population) if probe or cfg.settle_steps > 1 else None
            # the hard bounds where the probe's best leaves c*'s, and for a new regime's first
            # fit (not held to the old one's c*)
            widen = new_regime[fit]
            if probe:
                best = population[np.arange(run.size), costs.argmin(axis=1)]
                widen = widen | ((best < lower) | (best > upper)).any(axis=1)
            lower = np.where(widen[:, None], LOWER_BOUNDS, lower)
            upper = np.where(widen[:, None], UPPER_BOUNDS, upper)
            settled = self._settled(run, costs)
            if not settled.any():
                result = evolve(windows.errors, population, lower, upper, self._ga, rng)
            else:
                result = ranked(population, costs)
                if not settled.all():
                    active = evolve(windows.subset(~settled).errors, population[~settled],
                                    lower[~settled], upper[~settled], self._ga,
                                    rng.subset(~settled))
                    for name in ('best', 'best_cost', 'population', 'costs'):
                        getattr(result, name)[~settled] = getattr(active, name)
            self._skipped[run] = np.where(settled, self._skipped[run] + 1, 0)
            if cfg.polish_iterations:
                terms = self._polish(windows, result)
            self._params[run] = result.best
            self._error[run] = result.best_cost
            self._known[run] = True
            self._regime_pending[run] = False
            self._population[run] = result.population
            self._has_population[run] = True
            if cfg.use_clustering:
                chosen = self._ets.update(run, result.best)
                centre = self._ets.centre(run, chosen)
                low, high = cfg.bound_scale
                self._lower[run] = np.clip(low * centre, LOWER_BOUNDS, UPPER_BOUNDS)
                self._upper[run] = np.clip(high * centre, LOWER_BOUNDS, UPPER_BOUNDS)
                self._cluster[run] = chosen
        return self._finish(ids, slots, count, usable, reason, windows,
                            np.where(usable, cluster_used, -1), self._ets.n_centres[slots].copy(),
                            due, terms, whole)
