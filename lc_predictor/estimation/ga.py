"""
Real-coded genetic algorithm, batched: one array holds the populations of all vehicles.

Populations are (N, P, D) arrays (N problems, P individuals, D genes) with per-problem box
bounds (N, D). One generation is: elitism (the ``elite`` best survive unchanged), tournament
selection of parents, BLX-alpha blend crossover (Eshelman & Schaffer 1993) and Gaussian
mutation scaled by the bound width, then clipping to the bounds. Every step is an array
operation over all problems at once; there is no loop over vehicles. Randomness comes only
from the source passed in: a :class:`~lc_predictor.estimation.counter_rng.CounterRandom` (one
key per problem, so each problem's numbers do not depend on the other problems, as the online
estimator needs) or a ``numpy.random.Generator``; either way a seeded run is reproducible.
The number and shapes of the draws per call depend only on the settings and on N.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np


class RandomSource(Protocol):
    """The calls of ``numpy.random.Generator`` the GA uses; ``size[0]`` is the problem count."""

    def random(self, size: Sequence[int]) -> np.ndarray:
        """Return uniform values in [0, 1)."""

    def uniform(self, low: float, high: float, size: Sequence[int]) -> np.ndarray:
        """Return uniform values in [low, high)."""

    def integers(self, low: int, high: int, size: Sequence[int]) -> np.ndarray:
        """Return integers uniform in [low, high)."""

    def normal(self, loc: float, scale: float, size: Sequence[int]) -> np.ndarray:
        """Return normal values."""


@dataclass(frozen=True)
class GaSettings:
    """
    Operators and sizes of the genetic algorithm.

    :param population: individuals per problem.
    :param generations: generations per call of :func:`evolve`.
    :param elite: best individuals copied unchanged into the next generation.
    :param tournament_size: contestants per parent selection.
    :param crossover_alpha: BLX-alpha extension of the parents' interval.
    :param mutation_rate: probability that a gene is mutated.
    :param mutation_scale: standard deviation of a mutation, as a fraction of the bound width.
    """

    population: int = 24
    generations: int = 6
    elite: int = 2
    tournament_size: int = 2
    crossover_alpha: float = 0.3
    mutation_rate: float = 0.2
    mutation_scale: float = 0.1


@dataclass
class GaResult:
    """Outcome of :func:`evolve` for N problems."""

    best: np.ndarray  # (N, D)
    best_cost: np.ndarray  # (N,)
    population: np.ndarray  # (N, P, D), sorted best first
    costs: np.ndarray  # (N, P)


def _sorted(population: np.ndarray, costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(costs, axis=1, kind='stable')
    return (np.take_along_axis(population, order[..., None], axis=1),
            np.take_along_axis(costs, order, axis=1))


def evolve(cost: Callable[[np.ndarray], np.ndarray], population: np.ndarray,
           lower: np.ndarray, upper: np.ndarray, settings: GaSettings,
           rng: RandomSource) -> GaResult:
    """
    Run ``settings.generations`` generations on N problems at once.

    :param cost: maps an (N, P, D) population to (N, P) costs (lower is better, finite).
    :param population: initial (N, P, D) population; clipped to the bounds.
    :param lower: (N, D) lower bounds.
    :param upper: (N, D) upper bounds (>= lower).
    :param settings: GA sizes and operators.
    :param rng: the random source (seeded by the caller), with rows for the N problems.
    :return: best individual and cost per problem, and the final sorted population.
    """
    lower = lower[:, None, :]
    upper = upper[:, None, :]
    width = upper - lower
    pop = np.clip(population, lower, upper)
    n, p, d = pop.shape
    costs = cost(pop)
    pop, costs = _sorted(pop, costs)
    n_children = p - settings.elite
    rows = np.arange(n)[:, None]
    for _ in range(settings.generations):
        contestants = rng.integers(0, p, size=(n, 2 * n_children, settings.tournament_size))
        # the population is sorted, so the lowest index wins the tournament
        parents = pop[rows, contestants.min(axis=2)]
        first, second = parents[:, :n_children], parents[:, n_children:]
        u = rng.uniform(-settings.crossover_alpha, 1.0 + settings.crossover_alpha,
                        size=(n, n_children, d))
        children = first + u * (second - first)
        mutate = rng.random((n, n_children, d)) < settings.mutation_rate
        children += mutate * rng.normal(0.0, settings.mutation_scale,
                                        size=(n, n_children, d)) * width
        children = np.clip(children, lower, upper)
        child_costs = cost(children)
        pop = np.concatenate([pop[:, :settings.elite], children], axis=1)
        costs = np.concatenate([costs[:, :settings.elite], child_costs], axis=1)
        pop, costs = _sorted(pop, costs)
    return GaResult(best=pop[:, 0].copy(), best_cost=costs[:, 0].copy(), population=pop,
                    costs=costs)


def ranked(population: np.ndarray, costs: np.ndarray) -> GaResult:
    """Return an already evaluated (N, P, D) population as a result, without evolving it."""
    pop, costs = _sorted(population, costs)
    return GaResult(best=pop[:, 0].copy(), best_cost=costs[:, 0].copy(), population=pop,
                    costs=costs)


def random_population(lower: np.ndarray, upper: np.ndarray, size: int,
                      rng: RandomSource) -> np.ndarray:
    """Return an (N, size, D) population drawn uniformly inside (N, D) bounds."""
    u = rng.random((lower.shape[0], size, lower.shape[1]))
    return lower[:, None, :] + u * (upper - lower)[:, None, :]
