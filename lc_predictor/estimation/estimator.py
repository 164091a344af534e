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

So the default closes most of the gap, but clustering still does not beat the plain GA (the
paper reports 0.0015 with against 0.0032 without). The old variant's steadier estimates on I-80
(within-pair spread of T 0.269 s against 0.898 s without clustering) were the trap itself; the
default's spread is 0.844 s.

Defined behaviour on bad input: steps that are marked invalid, are not finite, have a gap
below ``MIN_GAP_M``, a speed below ``min_speed_mps`` (stopped traffic, where IDM says nothing
about T and a) or implausible values (:func:`usable_steps`) are left out of the error. A
window with fewer than ``min_valid_steps`` usable steps (free road, standstill, no data) keeps
the vehicle's last estimate (defaults if it has none) and reports ``valid = False``. No input
makes an output NaN; only wrong shapes or repeated ids raise ValueError.

The GA's random numbers come from one generator seeded with ``seed``; the results of a run are
reproducible for the same sequence of calls (they depend on which vehicles share a call).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.ets_clustering import EtsClusters
from lc_predictor.estimation.ga import evolve, GaSettings, random_population
from lc_predictor.estimation.idm import (DEFAULT_PARAMETERS, IdmFixedParameters, LOWER_BOUNDS,
                                         MIN_GAP_M, UPPER_BOUNDS)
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
    :param seed: seed of the random generator.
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
    :param fixed: fixed IDM parameters.
    """

    window_steps: int = 30
    # the GA's settings, flat so that nodes and tools set them by name; defaults from GaSettings
    population: int = GaSettings.population
    generations: int = GaSettings.generations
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
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        self.fixed.validate()

    def ga_settings(self) -> GaSettings:
        """Return the GA part of the configuration."""
        return GaSettings(population=self.population, generations=self.generations,
                          elite=self.elite, tournament_size=self.tournament_size,
                          crossover_alpha=self.crossover_alpha,
                          mutation_rate=self.mutation_rate, mutation_scale=self.mutation_scale)


@dataclass
class IdmEstimate:
    """Estimates of one cycle, one entry per vehicle of the call; all values finite."""

    vehicle_id: np.ndarray  # (N,) int64
    time_headway: np.ndarray  # (N,) T, s
    max_acceleration: np.ndarray  # (N,) a, m/s^2
    exponent: np.ndarray  # (N,) delta
    fitting_error: np.ndarray  # (N,) MAE over the window, m/s^2 (last one if not valid)
    window_length: np.ndarray  # (N,) int64, usable steps in this cycle's window
    valid: np.ndarray  # (N,) bool, estimated in this cycle from a usable window
    cluster_index: np.ndarray  # (N,) int64, eTS centre that set this cycle's bounds, -1 none
    cluster_count: np.ndarray  # (N,) int64, eTS centres of the vehicle

    def parameters(self) -> np.ndarray:
        """Return the (N, 3) [T, a, delta] array."""
        return np.stack([self.time_headway, self.max_acceleration, self.exponent], axis=1)


# Plausibility limits: steps outside them are bad data (and would overflow the IDM terms).
MAX_SPEED_MPS = 100.0
MAX_ABS_ACCELERATION_MPS2 = 30.0
MAX_GAP_M = 1000.0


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


class EstimatorBase:
    """Per-vehicle state shared by the online estimators: last estimate and its flags."""

    def __init__(self, config: EstimatorConfig) -> None:
        """Validate the configuration and allocate empty state."""
        config.validate()
        self.config = config
        self._slots = SlotMap()
        cap = self._slots.capacity
        self._params = np.tile(DEFAULT_PARAMETERS, (cap, 1))
        self._known = np.zeros(cap, dtype=bool)
        self._error = np.zeros(cap)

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

    def _reset(self, slots: np.ndarray) -> None:
        self._params[slots] = DEFAULT_PARAMETERS
        self._known[slots] = False
        self._error[slots] = 0.0

    def forget(self, vehicle_ids: np.ndarray) -> None:
        """Drop the state of the given vehicles (unknown ids are ignored)."""
        self._reset(self._slots.release(vehicle_ids))

    def parameters(self, vehicle_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the current [T, a, delta] (N, 3) and whether each vehicle has an estimate.

        Vehicles without an estimate get :data:`~lc_predictor.estimation.idm.DEFAULT_PARAMETERS`.
        """
        ids = np.asarray(vehicle_ids, dtype=np.int64)
        slots = self._slots.lookup(ids)
        have = slots >= 0
        params = np.where(have[:, None], self._params[np.maximum(slots, 0)], DEFAULT_PARAMETERS)
        known = have & self._known[np.maximum(slots, 0)]
        return params.reshape(ids.shape + (3,)), known.reshape(ids.shape)

    def _prepare(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
                 v_lead: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, ...]:
        ids = np.asarray(vehicle_ids, dtype=np.int64).reshape(-1)
        arrays = [np.asarray(x, dtype=np.float64) for x in (v, a, gap, v_lead)]
        valid = np.asarray(valid, dtype=bool)
        expected = (ids.shape[0], self.config.window_steps)
        for name, x in zip(('v', 'a', 'gap', 'v_lead', 'valid'), arrays + [valid]):
            if x.shape != expected:
                raise ValueError(f'{name} has shape {x.shape}, expected {expected}')
        if np.unique(ids).shape[0] != ids.shape[0]:
            raise ValueError('vehicle_ids must be distinct')
        mask = usable_steps(*arrays, valid, self.config.min_speed_mps)
        slots, _ = self._acquire(ids)
        count = mask.sum(axis=1)
        usable = count >= self.config.min_valid_steps
        return ids, slots, arrays, mask, count, usable


class OnlineIdmEstimator(EstimatorBase):
    """Batched online GA estimation of [T, a, delta] with eTS-clustering-guided bounds."""

    def __init__(self, config: EstimatorConfig) -> None:
        """
        Create an estimator with no vehicles.

        :param config: estimator settings; validated here (ValueError).
        """
        super().__init__(config)
        self._ga = config.ga_settings()
        self._rng = np.random.default_rng(config.seed)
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
        self._ets.resize(capacity)

    def _reset(self, slots: np.ndarray) -> None:
        super()._reset(slots)
        if not hasattr(self, '_population'):
            return
        self._has_population[slots] = False
        self._lower[slots] = LOWER_BOUNDS
        self._upper[slots] = UPPER_BOUNDS
        self._cluster[slots] = -1
        self._ets.reset(slots)

    def _initial_population(self, slots: np.ndarray) -> np.ndarray:
        cfg = self.config
        lower, upper = self._lower[slots], self._upper[slots]
        fresh = random_population(lower, upper, cfg.population, self._rng)
        fresh[:, 0] = np.clip(DEFAULT_PARAMETERS, lower, upper)
        carried = self._has_population[slots]
        pop = np.where(carried[:, None, None], self._population[slots], fresh)
        n_seed = int(round(cfg.seed_fraction * cfg.population))
        if n_seed and cfg.use_clustering:
            clustered = carried & (self._cluster[slots] >= 0)
            centre = self._ets.centre(slots, self._cluster[slots])
            spread = cfg.mutation_scale * (upper - lower)
            seeds = centre[:, None, :] + self._rng.normal(size=(len(slots), n_seed, 3)) * (
                spread[:, None, :])
            seeds[:, 0] = centre
            pop[:, -n_seed:] = np.where(clustered[:, None, None], seeds, pop[:, -n_seed:])
            if cfg.ets_probe:
                probe = random_population(np.tile(LOWER_BOUNDS, (len(slots), 1)),
                                          np.tile(UPPER_BOUNDS, (len(slots), 1)), n_seed,
                                          self._rng)
                part = slice(-2 * n_seed, -n_seed)
                pop[:, part] = np.where(clustered[:, None, None], probe, pop[:, part])
        elif n_seed:
            pop[:, -n_seed:] = np.where(carried[:, None, None], fresh[:, -n_seed:],
                                        pop[:, -n_seed:])
        return pop

    def update(self, vehicle_ids: np.ndarray, v: np.ndarray, a: np.ndarray, gap: np.ndarray,
               v_lead: np.ndarray, valid: np.ndarray) -> IdmEstimate:
        """
        Run one estimation cycle for the given vehicles.

        :param vehicle_ids: (N,) distinct ids.
        :param v: (N, W) own speed (m/s), oldest step first.
        :param a: (N, W) measured acceleration (m/s^2).
        :param gap: (N, W) bumper-to-bumper gap (m).
        :param v_lead: (N, W) leader speed (m/s).
        :param valid: (N, W) bool, False where there was no leader or bad data.
        :return: the estimates of this cycle, aligned with ``vehicle_ids``.
        :raises ValueError: on shapes that do not match (N, window_steps) or repeated ids.
        """
        cfg = self.config
        ids, slots, (v, a, gap, v_lead), mask, count, usable = self._prepare(
            vehicle_ids, v, a, gap, v_lead, valid)
        cluster_used = self._cluster[slots].copy()
        run = slots[usable]
        if run.size:
            windows = IdmWindows(v[usable], a[usable], gap[usable], v_lead[usable],
                                 mask[usable], cfg.fixed)
            population = self._initial_population(run)
            lower, upper = self._lower[run], self._upper[run]
            if cfg.use_clustering and cfg.ets_probe:
                costs = windows.errors(population)
                best = population[np.arange(run.size), costs.argmin(axis=1)]
                outside = ((best < lower) | (best > upper)).any(axis=1)
                lower = np.where(outside[:, None], LOWER_BOUNDS, lower)
                upper = np.where(outside[:, None], UPPER_BOUNDS, upper)
            result = evolve(windows.errors, population, lower, upper, self._ga, self._rng)
            self._params[run] = result.best
            self._error[run] = result.best_cost
            self._known[run] = True
            self._population[run] = result.population
            self._has_population[run] = True
            if cfg.use_clustering:
                chosen = self._ets.update(run, result.best)
                centre = self._ets.centre(run, chosen)
                low, high = cfg.bound_scale
                self._lower[run] = np.clip(low * centre, LOWER_BOUNDS, UPPER_BOUNDS)
                self._upper[run] = np.clip(high * centre, LOWER_BOUNDS, UPPER_BOUNDS)
                self._cluster[run] = chosen
        params = self._params[slots]
        return IdmEstimate(
            vehicle_id=ids, time_headway=params[:, 0].copy(),
            max_acceleration=params[:, 1].copy(), exponent=params[:, 2].copy(),
            fitting_error=self._error[slots].copy(), window_length=count.astype(np.int64),
            valid=usable, cluster_index=np.where(usable, cluster_used, -1),
            cluster_count=self._ets.n_centres[slots].copy())
