"""Tests of the batched real-coded GA."""

from lc_predictor.estimation.ga import evolve, GaSettings, random_population
import numpy as np


def sphere(targets):
    """Return a batched squared-distance cost to per-problem targets."""
    def cost(pop):
        return ((pop - targets[:, None, :]) ** 2).sum(axis=2)
    return cost


def test_finds_the_minimum_of_each_problem_within_bounds():
    """Find each problem's minimum and keep the population in its box."""
    rng = np.random.default_rng(0)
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
    rng = np.random.default_rng(1)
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
        rng = np.random.default_rng(7)
        pop = random_population(lower, upper, 10, rng)
        start = sphere(targets)(pop).min(axis=1)
        result = evolve(sphere(targets), pop, lower, upper,
                        GaSettings(population=10, generations=3), rng)
        assert (result.best_cost <= start).all()
        runs.append(result.best)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_zero_generations_returns_the_best_of_the_initial_population():
    """Return the best initial individual when no generation runs."""
    rng = np.random.default_rng(2)
    lower, upper = np.zeros((1, 1)), np.ones((1, 1))
    pop = np.array([[[0.9], [0.4], [0.1]]])
    result = evolve(sphere(np.array([[0.5]])), pop, lower, upper,
                    GaSettings(population=3, generations=0, elite=1), rng)
    assert result.best[0, 0] == 0.4
