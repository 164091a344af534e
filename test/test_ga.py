"""Tests of the batched real-coded GA and its counter-based random numbers."""

from lc_predictor.estimation.counter_rng import CounterRandom, mix64, problem_keys
from lc_predictor.estimation.ga import evolve, GaSettings, random_population
import numpy as np
import pytest


def source(seed, rows):
    """Return a counter-based random source with one row per problem."""
    return CounterRandom(problem_keys(seed, np.arange(rows)))


def sphere(targets):
    """Return a batched squared-distance cost to per-problem targets."""
    def cost(pop):
        return ((pop - targets[:, None, :]) ** 2).sum(axis=2)
    return cost


def test_finds_the_minimum_of_each_problem_within_bounds():
    """Find each problem's minimum and keep the population in its box."""
    rng = source(0, 2)
    lower = np.array([[0.0, 0.0, 0.0], [-5.0, 1.0, 2.0]])
    upper = np.array([[1.0, 1.0, 1.0], [5.0, 3.0, 6.0]])
    targets = np.array([[0.2, 0.7, 0.5], [4.0, 1.5, 5.5]])
    settings = GaSettings(population=30, generations=60)
    result = evolve(sphere(targets), random_population(lower, upper, 30, rng), lower, upper,
                    settings, rng)
    np.testing.assert_allclose(result.best, targets, atol=0.02)
    assert (result.population >= lower[:, None]).all()
    assert (result.population <= upper[:, None]).all()
    assert (np.diff(result.costs, axis=1) >= 0).all()  # sorted best first


def test_minimum_outside_the_box_ends_on_the_bound():
    """Converge to the bound when the minimum lies outside the box."""
    rng = source(1, 1)
    lower, upper = np.zeros((1, 2)), np.ones((1, 2))
    result = evolve(sphere(np.array([[2.0, 0.5]])), random_population(lower, upper, 20, rng),
                    lower, upper, GaSettings(population=20, generations=40), rng)
    np.testing.assert_allclose(result.best, [[1.0, 0.5]], atol=0.02)


def test_elitism_never_loses_the_best_and_seed_reproduces():
    """Never worsen the best cost, and repeat exactly with the same seed."""
    lower, upper = np.zeros((3, 3)), np.ones((3, 3))
    targets = np.full((3, 3), 0.3)
    runs = []
    for _ in range(2):
        rng = source(7, 3)
        pop = random_population(lower, upper, 10, rng)
        start = sphere(targets)(pop).min(axis=1)
        result = evolve(sphere(targets), pop, lower, upper,
                        GaSettings(population=10, generations=3), rng)
        assert (result.best_cost <= start).all()
        runs.append(result.best)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_zero_generations_returns_the_best_of_the_initial_population():
    """Return the best initial individual when no generation runs."""
    rng = source(2, 1)
    lower, upper = np.zeros((1, 1)), np.ones((1, 1))
    pop = np.array([[[0.9], [0.4], [0.1]]])
    result = evolve(sphere(np.array([[0.5]])), pop, lower, upper,
                    GaSettings(population=3, generations=0, elite=1), rng)
    assert result.best[0, 0] == 0.4


def test_each_problem_evolves_the_same_whatever_the_other_problems():
    """A problem's result is bit-identical alone, among others, reordered or in a subset."""
    lower, upper = np.zeros((4, 3)), np.ones((4, 3))
    targets = np.array([[0.2, 0.7, 0.5], [0.9, 0.1, 0.4], [0.3, 0.3, 0.3], [0.6, 0.8, 0.1]])
    keys = problem_keys(5, np.array([11, 12, 13, 14]), 3)
    settings = GaSettings(population=12, generations=4)

    def run(rows):
        rng = CounterRandom(keys[rows])
        pop = random_population(lower[rows], upper[rows], 12, rng)
        return evolve(sphere(targets[rows]), pop, lower[rows], upper[rows], settings, rng)

    together = run(np.arange(4))
    for rows in ([1], [3, 1], [1, 0, 2]):
        part = run(np.array(rows))
        np.testing.assert_array_equal(part.population, together.population[rows])
        np.testing.assert_array_equal(part.best_cost, together.best_cost[rows])


def test_counter_random_rows_depend_on_their_key_and_draw_count_only():
    """Rows keep their numbers in any company; draws and keys differ; sizes are checked."""
    keys = problem_keys(3, np.array([5, -7, 2 ** 40]), np.array([0, 1, 1]))
    assert np.unique(keys).size == 3
    assert problem_keys(3, 5, 0)[0] == keys[0] and problem_keys(4, 5, 0)[0] != keys[0]
    full, alone = CounterRandom(keys), CounterRandom(keys[[2]])
    first = full.random((3, 50))
    np.testing.assert_array_equal(alone.random((1, 50)), first[[2]])
    assert not np.isin(full.random((3, 50)), first).any()  # the next draw is new
    subset = full.subset(np.array([False, True, True]))
    np.testing.assert_array_equal(subset.normal(size=(2, 5)), full.normal(size=(3, 5))[1:])
    with pytest.raises(ValueError, match='row count'):
        full.random((2, 5))
    with pytest.raises(ValueError, match='high must be > low'):
        full.integers(3, 3, (3, 1))
    assert np.unique(mix64(np.arange(10000, dtype=np.uint64))).size == 10000  # a bijection


def test_counter_random_distributions():
    """Uniform, integer and normal draws have the moments and ranges of their laws."""
    rng = CounterRandom(problem_keys(0, np.arange(2000)))
    u = rng.random((2000, 100))
    assert u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.002 and abs(u.var() - 1 / 12) < 0.001
    # neighbouring elements and rows are uncorrelated
    assert abs(np.corrcoef(u[:, :-1].ravel(), u[:, 1:].ravel())[0, 1]) < 0.01
    assert abs(np.corrcoef(u[:-1].ravel(), u[1:].ravel())[0, 1]) < 0.01
    counts = np.bincount(rng.integers(0, 24, (2000, 100)).ravel(), minlength=24)
    expected = 2000 * 100 / 24
    assert counts.size == 24 and ((counts - expected) ** 2 / expected).sum() < 60  # chi2, 23 dof
    w = rng.uniform(-0.3, 1.3, (2000, 100))
    assert w.min() >= -0.3 and w.max() < 1.3 and abs(w.mean() - 0.5) < 0.005
    z = rng.normal(1.0, 2.0, (2000, 100))
    assert abs(z.mean() - 1.0) < 0.02 and abs(z.std() - 2.0) < 0.02
    standard = (z - 1.0) / 2.0
    assert abs((standard ** 4).mean() - 3.0) < 0.06  # kurtosis of a normal
    assert abs(np.mean(np.abs(standard) < 1.0) - 0.6827) < 0.005
