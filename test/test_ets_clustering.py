"""Tests of the batched eTS clustering: recursive potentials and the centre rules."""

from lc_predictor.estimation.ets_clustering import (EtsClusters, scale_parameters,
                                                    unscale_parameters)
import numpy as np
import pytest


def batch_potential(point, history):
    """Return the Cauchy potential 1 / (1 + sum ||x - z_l||^2 / (t - 1)) over all t points."""
    d2 = ((history - point) ** 2).sum(axis=1)
    return 1.0 / (1.0 + d2.sum() / (len(history) - 1))


def test_scaling_round_trip():
    """Map the hard bounds to the unit cube and back."""
    theta = np.array([[1.0, 2.0, 4.0], [0.1, 9.0, 3.8]])
    np.testing.assert_allclose(unscale_parameters(scale_parameters(theta)), theta)
    np.testing.assert_allclose(scale_parameters(theta)[1], [0.0, 1.0, 0.0])


def test_recursive_potentials_equal_the_batch_definition():
    """Keep recursive centre potentials equal to the batch definition."""
    rng = np.random.default_rng(3)
    theta = scale_parameters(np.array([1.0, 1.0, 4.0])) + rng.normal(0, 0.05, (40, 3))
    theta = np.clip(theta, 0, 1)
    clusters = EtsClusters(capacity=1, max_centres=7, epsilon=0.45)
    for t in range(len(theta)):
        clusters.update(np.array([0]), unscale_parameters(theta[t:t + 1]))
        if t >= 1:
            history = theta[:t + 1]
            for i in range(clusters.n_centres[0]):
                centre = clusters.centres[0, i]
                assert clusters.potential[0, i] == pytest.approx(
                    batch_potential(centre, history), rel=1e-9)


def test_far_point_with_high_potential_adds_a_centre_near_one_replaces():
    """Keep, then replace, the centre by the potential and distance rules."""
    clusters = EtsClusters(capacity=1, max_centres=3, epsilon=0.3)
    z = np.array([[0.5, 0.5, 0.5]])
    assert clusters.update([0], unscale_parameters(z))[0] == 0
    assert clusters.n_centres[0] == 1
    # the second point always has the same potential as the first centre: not higher -> keep
    assert clusters.update([0], unscale_parameters(z + 0.3))[0] == 0
    assert clusters.n_centres[0] == 1
    # a point between the two is more central than the centre, 0.26 < eps away: replace
    chosen = clusters.update([0], unscale_parameters(z + 0.15))
    assert clusters.n_centres[0] == 1 and chosen[0] == 0
    np.testing.assert_allclose(clusters.centres[0, 0], (z + 0.15)[0])


def test_new_centre_and_capacity():
    """Add a far central point as a new centre and never exceed q centres."""
    clusters = EtsClusters(capacity=1, max_centres=2, epsilon=0.05)
    points = np.array([[0.5, 0.5, 0.5], [0.6, 0.6, 0.6], [0.55, 0.55, 0.55]])
    for p in points:
        chosen = clusters.update([0], unscale_parameters(p[None]))
    # third point is the most central, farther than eps from the centre: added as centre 1
    assert clusters.n_centres[0] == 2 and chosen[0] == 1
    for _ in range(5):
        clusters.update([0], unscale_parameters(np.array([[0.9, 0.1, 0.9]])))
    assert clusters.n_centres[0] <= 2


def test_slots_are_independent_and_reset():
    """Keep slots independent across update, reset and resize."""
    clusters = EtsClusters(capacity=2)
    clusters.update([0, 1], np.array([[1.0, 1.0, 4.0], [2.0, 2.0, 4.1]]))
    clusters.update([1], np.array([[2.1, 2.0, 4.1]]))
    assert clusters.t.tolist() == [1, 2]
    clusters.reset(np.array([1]))
    assert clusters.t.tolist() == [1, 0] and clusters.n_centres.tolist() == [1, 0]
    clusters.resize(5)
    assert clusters.capacity == 5 and clusters.t[0] == 1
    np.testing.assert_allclose(clusters.centre(np.array([0]), np.array([0]))[0],
                               [1.0, 1.0, 4.0])


def test_window_potentials_equal_the_batch_definition_over_the_last_points():
    """Take potentials over the newest ``memory`` estimates only (the new one included)."""
    rng = np.random.default_rng(5)
    theta = np.clip(0.5 + rng.normal(0, 0.1, (25, 3)), 0, 1)
    m = 6
    clusters = EtsClusters(capacity=1, max_centres=7, epsilon=0.45, memory=m)
    for t in range(len(theta)):
        clusters.update(np.array([0]), unscale_parameters(theta[t:t + 1]))
        if t >= 1:
            window = theta[max(0, t + 1 - m):t + 1]
            for i in range(clusters.n_centres[0]):
                assert clusters.potential[0, i] == pytest.approx(
                    batch_potential(clusters.centres[0, i], window), rel=1e-9)


def test_window_lets_a_new_regime_take_over_all_points_do_not():
    """Choose a centre in the new regime after a long old one only with a window."""
    old = np.array([0.2, 0.2, 0.5])
    new = np.array([0.8, 0.8, 0.5])
    chosen_centre = {}
    for memory in (0, 7):
        clusters = EtsClusters(capacity=1, max_centres=7, epsilon=0.3, memory=memory)
        for z in [old] * 100 + [new] * 10:
            chosen = clusters.update([0], unscale_parameters(z[None]))
        chosen_centre[memory] = clusters.centres[0, chosen[0]]
    np.testing.assert_allclose(chosen_centre[0], old)
    np.testing.assert_allclose(chosen_centre[7], new)
    with pytest.raises(ValueError, match='memory'):
        EtsClusters(capacity=1, memory=-1)
