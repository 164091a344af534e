"""Tests of the Levenberg-Marquardt solver with a prior and of the GA estimator's polish."""

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.identifiability import PRIOR_SD
from lc_predictor.estimation.idm import DEFAULT_PARAMETERS, IdmFixedParameters
from lc_predictor.estimation.levenberg_marquardt import fit
from lc_predictor.estimation.replay import replay
from lc_predictor.estimation.synthetic import simulate, square_wave_parameters
import numpy as np
import pytest

TRUTH = np.array([1.6, 1.4, 4.0])


def windows_of(run, step: int, eps_m: float = 0.0) -> IdmWindows:
    """Return the 30-step windows ending at ``step`` of a synthetic run (forward-difference a)."""
    part = slice(step - 30, step)
    a = (run.v[step - 29:step + 1] - run.v[part]) / 0.1
    gap = run.gap[part] + eps_m
    return IdmWindows(run.v[part].T, a.T, gap.T, run.v_lead[part].T,
                      np.ones((run.v.shape[1], 30), bool), IdmFixedParameters())


@pytest.fixture(scope='module')
def run():
    """Three followers with the same constant parameters."""
    return simulate(np.broadcast_to(TRUTH, (120, 3, 3)).copy(), seed=3)


def test_refines_a_nearby_start_to_the_truth(run):
    """From starts 30 % off (where a GA leaves it), land on the simulated parameters."""
    for step in (60, 100):
        windows = windows_of(run, step)
        start = TRUTH * np.array([[1.3, 0.7, 1.0], [0.7, 1.3, 1.0], [1.3, 1.3, 1.0]])
        theta = fit(windows, start, 40)[0]
        assert theta[:, :2] == pytest.approx(np.tile(TRUTH[:2], (3, 1)), abs=0.01)


def test_prior_decides_what_the_window_cannot_tell():
    """A free road (no interaction at all) leaves T where the prior is, from any start."""
    v = np.full((2, 30), 15.0)
    gap = np.full((2, 30), 1e5)
    fixed = IdmFixedParameters()
    a_meas = 1.2 * (1.0 - (v / fixed.v0_mps) ** 4)
    windows = IdmWindows(v, a_meas, gap, v, np.ones((2, 30), bool), fixed)
    start = np.array([[0.3, 1.0, 4.0], [4.5, 1.0, 4.0]])
    with_prior = fit(windows, start, 20, DEFAULT_PARAMETERS, PRIOR_SD, 0.03)[0]
    assert with_prior[:, 0] == pytest.approx([DEFAULT_PARAMETERS[0]] * 2, abs=1e-3)
    assert with_prior[:, 1] == pytest.approx([1.2, 1.2], abs=0.02)  # a is told by the data


def test_robust_loss_ignores_a_few_outlier_steps(run):
    """A pseudo-Huber polish keeps T where squared residuals are pulled by three bad steps."""
    windows = windows_of(run, 100)
    bad = windows_of(run, 100)
    bad._a_meas = bad._a_meas.copy()
    bad._a_meas[:, 10:13] += 3.0
    start = np.tile(DEFAULT_PARAMETERS, (3, 1))
    clean = fit(windows, start, 30)[0]
    squares = fit(bad, start, 30)[0]
    robust = fit(bad, start, 30, robust_scale_mps2=0.02)[0]
    assert np.abs(robust - clean)[:, :2].max() < 0.5 * np.abs(squares - clean)[:, :2].max()


def test_polish_makes_the_estimate_continuous_in_its_input():
    """1 mm more gap moves the polished estimates by little; the plain GA's jump more often."""
    truth = square_wave_parameters(100, 30, seed=1)
    sim = simulate(truth, seed=1)
    ones = np.ones_like(sim.v, dtype=bool)
    jumps = {}
    for iterations in (0, 8):
        config = EstimatorConfig(polish_iterations=iterations)
        base = replay(OnlineIdmEstimator(config), sim.v, None, sim.gap, sim.v_lead, ones)
        moved = replay(OnlineIdmEstimator(config), sim.v, None, sim.gap + 1e-3, sim.v_lead,
                       ones)
        jumps[iterations] = np.mean(np.abs(base.parameters[40:, :, 0]
                                           - moved.parameters[40:, :, 0]) > 0.05)
    assert jumps[8] < 0.01 and jumps[8] < 0.5 * jumps[0]


def test_polish_settings_are_validated():
    """Refuse a negative iteration count or a non-positive noise scale."""
    with pytest.raises(ValueError, match='polish_iterations'):
        EstimatorConfig(polish_iterations=-1).validate()
    with pytest.raises(ValueError, match='polish_noise_mps2'):
        EstimatorConfig(polish_noise_mps2=0.0).validate()
    with pytest.raises(ValueError, match='polish_robust_mps2'):
        EstimatorConfig(polish_robust_mps2=-0.1).validate()
