"""The pooled T and a of a driver (issue 11): joint residuals, the ring of steps, recovery."""

from dataclasses import replace

from lc_predictor.estimation.cost import IdmWindows
from lc_predictor.estimation.driver_pool import DriverPool
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.identifiability import PRIOR_SD, VALIDITY_OK
from lc_predictor.estimation.idm import IdmFixedParameters
from lc_predictor.estimation.replay import replay
from lc_predictor.estimation.synthetic import add_measurement_noise, CarFollowingRun
import numpy as np
import pytest

FIXED = IdmFixedParameters()


def random_windows(n: int = 4, w: int = 30) -> IdmWindows:
    """Return windows of random but plausible car-following data."""
    rng = np.random.default_rng(0)
    v = rng.uniform(5.0, 25.0, (n, w))
    return IdmWindows(v, rng.normal(0.0, 0.5, (n, w)), rng.uniform(8.0, 40.0, (n, w)),
                      v + rng.normal(0.0, 2.0, (n, w)), np.ones((n, w), dtype=bool), FIXED)


def test_joint_residuals_match_fixed_model_and_finite_differences():
    windows = random_windows()
    theta = np.tile([1.2, 1.3, 4.0], (4, 1))
    joint = np.concatenate([theta, np.tile([FIXED.v0_mps, FIXED.s0_m, FIXED.b_mps2], (4, 1))],
                           axis=1)
    residual, jac = windows.joint_residuals(joint)
    residual3, jac3 = windows.residuals(theta)
    assert np.allclose(residual, residual3)
    assert np.allclose(jac[..., :3], jac3)
    assert np.allclose(jac[..., 3:], windows.nuisance_jacobian(theta))
    for k in range(6):
        shifted = joint.copy()
        shifted[:, k] += 1e-6
        numeric = (windows.joint_residuals(shifted)[0] - residual) / 1e-6
        assert np.allclose(numeric, jac[..., k], atol=1e-4)


@pytest.mark.parametrize('fitted, capacity', [
    (lambda k: k % 7 != 0, 50),  # now and then a window that is not OK; the ring overflows
    (lambda k: (k - 29) % 3 == 0, 500),  # fitted every third cycle (refit_period 3)
], ids=['not-ok-windows-full-ring', 'every-third-cycle'])
def test_pool_takes_each_step_once_and_keeps_the_newest(fitted, capacity):
    w = 30
    pool = DriverPool(1, capacity, FIXED)
    slots = np.array([0])
    series = np.arange(300.0)
    added = []
    for k in range(w - 1, 200):
        pool.age(slots)  # every cycle, as the estimator's _finish does
        if not fitted(k):  # no add: its steps come with the next one
            continue
        window = series[None, k - w + 1:k + 1]
        pool.add(slots, window, window, window, window, np.ones((1, w), dtype=bool))
        added.append(k)
    # each step once, up to the second newest of the last window added, the newest of them
    last = added[-1]
    assert pool.count[0] == min(capacity, last)
    assert sorted(pool.data['v'][0, :pool.count[0]].tolist()) == \
        list(np.arange(max(0, last - capacity), last))


def follow(a_true: float, delta: float, v0: float, s0: float, b: float, steps: int = 1200,
           v_lead: np.ndarray | None = None, v_start: float = 14.0, gap_start: float = 40.0,
           time_headway: float = 1.3) -> tuple[np.ndarray, ...]:
    """
    Simulate one IDM driver (explicit Euler, 0.1 s) behind a leader.

    The leader's speed is ``v_lead`` (steps,), by default varying around 14 m/s.
    """
    dt = 0.1
    t = np.arange(steps) * dt
    if v_lead is None:
        v_lead = 14.0 + 6.0 * np.sin(2 * np.pi * t / 40.0) + 2.0 * np.sin(2 * np.pi * t / 9.0)
    x_lead = gap_start + np.cumsum(v_lead) * dt
    v = np.empty(steps)
    x = np.empty(steps)
    v[0], x[0] = v_start, 0.0
    for k in range(steps - 1):
        gap = x_lead[k] - x[k]
        s_star = s0 + max(0.0, v[k] * time_headway
                          + v[k] * (v[k] - v_lead[k]) / (2 * np.sqrt(a_true * b)))
        acc = a_true * (1 - (v[k] / v0) ** delta - (s_star / gap) ** 2)
        v[k + 1] = max(v[k] + acc * dt, 0.0)
        x[k + 1] = x[k] + v[k] * dt
    gap = x_lead - x
    return v[:, None], gap[:, None], v_lead[:, None]


def fitted_pool(runs: list, config: EstimatorConfig, rows: slice = slice(100, 300)
                ) -> tuple[DriverPool, np.ndarray]:
    """
    Return a pool of one slot per run of :func:`follow`, refitted 5 times, and its speeds.

    Each slot holds its run's steps ``rows`` with the forward-difference acceleration.
    """
    v, gap, v_lead = (np.concatenate([run[i][rows].T for run in runs]) for i in range(3))
    acc = np.concatenate([np.diff(run[0][rows.start:rows.stop + 1], axis=0).T / 0.1
                          for run in runs])
    pool = DriverPool(len(runs), config.pool_steps, FIXED)
    slots = np.arange(len(runs))
    pool.add(slots, v, acc, gap, v_lead, np.ones_like(v, dtype=bool))
    for _ in range(5):
        pool.refit(slots, config.pool_iterations, config.polish_noise_mps2,
                   config.polish_robust_mps2, config.noise_floor_mps2)
    return pool, v


def test_pooled_fit_recovers_a_driver_whose_v0_s0_b_delta_differ_from_the_fixed_set():
    a_true, t_true = 1.6, 1.3
    v, gap, v_lead = follow(a_true, delta=2.0, v0=28.0, s0=3.0, b=2.5, time_headway=t_true)
    valid = np.ones_like(v, dtype=bool)
    config = EstimatorConfig()
    pooled = replay(OnlineIdmEstimator(config), v, None, gap, v_lead, valid)
    old = replay(OnlineIdmEstimator(replace(config, pool_steps=0)), v, None, gap, v_lead,
                 valid)
    assert (pooled.validity[:, 0] == VALIDITY_OK).sum() > 100  # the windows tell T
    assert pooled.driver_std[-1, 0, 1] < 0.3 < PRIOR_SD[1]  # a published, with a small sd
    assert abs(pooled.driver[-1, 0, 1] - a_true) < 0.1 * a_true
    # the window fits' a, with delta near 4 and the fixed set, is far off for this driver
    assert abs(old.driver[-1, 0, 1] - a_true) > 0.2 * a_true
    # so is their T (s0 3 m read as 2 m: T absorbs 1 m / v); the pooled fit's is not
    assert abs(old.driver[-1, 0, 0] - t_true) > 0.05
    assert abs(pooled.driver[-1, 0, 0] - t_true) < 0.02
    assert pooled.driver_std[-1, 0, 0] <= config.max_time_headway_sd_s


def test_the_pooled_a_of_noisy_input_is_not_told():
    """
    Under tracker-like noise the pooled fit's residuals are mostly noise and its a is not told.

    AR(1) noise of 0.3 m on the gap and 0.1 m/s on the speeds, 1 s correlation
    (:func:`~lc_predictor.estimation.synthetic.add_measurement_noise`, as
    ``tools/verify_estimator_sumo.py --noise``): the residuals' root mean square is about
    0.45 m/s^2, above ``pool_max_residual_mps2``; without the rule the a would be told.
    """
    v, gap, v_lead = follow(1.6, delta=4.0, v0=33.3, s0=2.0, b=1.5)
    exact = CarFollowingRun(s=np.zeros_like(v), s_lead_rear=gap, v=v, a=np.zeros_like(v),
                            gap=gap, v_lead=v_lead, true_parameters=np.zeros(v.shape + (3,)))
    noisy = add_measurement_noise(exact, acc_sd_mps2=0.0)
    valid = np.ones_like(v, dtype=bool)
    config = EstimatorConfig()
    told = {}
    for name, cfg, run in (('exact', config, exact), ('noisy', config, noisy),
                           ('noisy, no rule', replace(config, pool_max_residual_mps2=np.inf),
                            noisy)):
        out = replay(OnlineIdmEstimator(cfg), run.v, None, run.gap, run.v_lead, valid)
        told[name] = bool(out.driver_std[-1, 0, 1] < 0.999 * PRIOR_SD[1])
    assert told == {'exact': True, 'noisy': False, 'noisy, no rule': True}


def test_a_change_of_driver_restarts_the_pool_and_the_new_t_follows():
    """
    Another driver behind the id: the memory restarts, and the pooled fit fails its windows.

    The pool then starts anew, so the published T reaches the new driver's within seconds
    instead of staying with a fit of both drivers' steps until the old ones leave the ring.
    """
    first = follow(1.6, delta=2.0, v0=28.0, s0=3.0, b=2.5, time_headway=1.3, steps=900)
    second = follow(1.0, delta=4.0, v0=32.0, s0=1.5, b=2.0, time_headway=2.2, steps=900,
                    v_start=float(first[0][-1, 0]), gap_start=float(first[1][-1, 0]))
    v, gap, v_lead = (np.concatenate([a, b]) for a, b in zip(first, second))
    result = replay(OnlineIdmEstimator(EstimatorConfig()), v, None, gap, v_lead,
                    np.ones_like(v, dtype=bool))
    assert abs(result.driver[890, 0, 0] - 1.3) < 0.05
    # 5-15 s after the change (a pool of both drivers' steps: about 1.76 s)
    assert np.abs(result.driver[950:1050, 0, 0] - 2.2).max() < 0.05
    assert abs(result.driver[-1, 0, 0] - 2.2) < 0.05
    # the old pooled a goes with the pool (the prior sd) until the new pool tells a
    assert abs(result.driver[890, 0, 1] - 1.6) < 0.1
    assert (result.driver_std[1000:1050, 0, 1] == PRIOR_SD[1]).all()
    assert abs(result.driver[-1, 0, 1] - 1.0) < 0.05


def test_the_told_t_stands_while_the_pool_no_longer_tells_it():
    """
    Behind a steady leader the ring loses the steps that spread its speeds: T stays as told.

    Without the keeping, the published T would fall back to the memory of the window fits
    (about 0.1 s off for this driver) at the first refit that does not tell T.
    """
    steps = 1500
    t = np.arange(steps) * 0.1
    v_lead = 14.0 + 6.0 * np.sin(2 * np.pi * t / 40.0) + 2.0 * np.sin(2 * np.pi * t / 9.0)
    v_lead[600:] = v_lead[600]
    v, gap, lead = follow(1.6, delta=2.0, v0=28.0, s0=3.0, b=2.5, steps=steps, v_lead=v_lead)
    result = replay(OnlineIdmEstimator(EstimatorConfig()), v, None, gap, lead,
                    np.ones_like(v, dtype=bool))
    assert (result.validity[900:, 0] == VALIDITY_OK).mean() > 0.5  # OK windows keep coming
    assert np.ptp(result.driver[900:, 0, 0]) == 0.0
    assert abs(result.driver[-1, 0, 0] - 1.3) < 0.2


def test_a_pooled_fit_that_explains_the_window_is_not_failed():
    """
    Where the memory restarts but the pooled fit still explains the window, the pool stays.

    The memory's restart came from its window fits (biased by the fixed v0, s0 and b) moving
    with the traffic; a window fit 0.01 m/s^2 closer than the pooled one (0.005) is no reason.
    """
    run = follow(1.6, delta=2.0, v0=28.0, s0=3.0, b=2.5, steps=400)
    pool, _ = fitted_pool([run, run], EstimatorConfig())
    v, gap, v_lead = run
    acc = np.diff(v, axis=0) / 0.1
    window = slice(330, 360)
    windows = IdmWindows(v[window].T, acc[window].T, gap[window].T, v_lead[window].T,
                         np.ones((1, 30), dtype=bool), FIXED)
    both = windows.subset(np.zeros(2, dtype=int))
    slots = np.arange(2)
    own_error = np.full(2, 0.01)  # the window's own fit (fixed set) errs 0.01 m/s^2
    assert pool.misfits(slots, both, own_error).tolist() == [False, False]
    assert pool.misfits(slots, both, np.full(2, 1e-5)).all()  # a much better own fit
    pool.reset(slots[:1])
    pool.fit[0] = pool.fit[1]  # a fit that explains the window, but not refitted since reset
    assert pool.misfits(slots, both, own_error).tolist() == [True, False]


def test_pooled_a_is_published_only_where_the_pooled_speeds_spread():
    """
    A steady follower's pool fits a far too small a with a small sd; the speed range refuses it.

    Behind a leader at a constant 22.5 m/s the driver (a 1.9 m/s^2, T 1.6 s, delta 5.8, v0
    29.5 m/s) closes in within 1 m/s of speed: ``a`` times IDM's bracket is one number there,
    and the pooled fit splits it into a small a (the free-flow failure on SUMO drivers). The
    driver of the recovery test above, behind a leader of varying speed, is told.
    """
    a_true = 1.9
    steady = follow(a_true, delta=5.8, v0=29.5, s0=2.0, b=1.5, steps=400,
                    v_lead=np.full(400, 22.5), v_start=21.6, gap_start=60.0,
                    time_headway=1.6)
    varied = follow(a_true, delta=2.0, v0=28.0, s0=3.0, b=2.5, steps=400)
    config = EstimatorConfig()
    pool, v = fitted_pool([steady, varied], config)
    slots = np.arange(2)
    assert np.allclose(pool.speed_range, np.ptp(v[:, :-1], axis=1))
    assert pool.speed_range[0] < 1.0 < config.pool_min_speed_range_mps < pool.speed_range[1]
    # both fits look certain, but the steady one is far off
    assert (pool.sd[:, 1] <= config.max_acceleration_sd).all()
    assert abs(pool.fit[0, 1] - a_true) > 1.0
    assert abs(pool.fit[1, 1] - a_true) < 0.2
    limits = (config.max_time_headway_sd_s, config.max_acceleration_sd)
    identified = pool.identified(slots, limits, config.pool_min_speed_range_mps)
    assert identified[:, 1].tolist() == [False, True]
    assert pool.identified(slots, limits, 0.0)[:, 1].tolist() == [True, True]
    assert not identified[0].any()  # nor T, in the narrow band
    # the told T stands through a refit that does not tell it, until a reset
    assert pool.tell(slots, limits, config.pool_min_speed_range_mps)[:, 0].tolist() == [
        False, True]
    kept = pool.told_time_headway.copy()
    assert np.isnan(kept[0]).all() and kept[1, 0] == pool.fit[1, 0]
    assert kept[1, 1] == pool.sd[1, 0] <= config.max_time_headway_sd_s
    assert not pool.tell(slots, limits, 1e3).any()
    assert np.array_equal(pool.told_time_headway, kept, equal_nan=True)
    pool.reset(slots[1:])
    assert np.isnan(pool.told_time_headway).all()
