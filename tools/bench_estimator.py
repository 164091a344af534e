"""
Benchmark one online estimation cycle (history push + windows + estimator) on one core.

Synthetic IDM car-following (:mod:`lc_predictor.estimation.synthetic`) is replayed through the
estimators; after the windows have filled, each cycle's wall time is recorded. Printed: median
and p99 per cycle for 100 vehicles with the default GA settings, as a ratio to the 100 ms
real-time budget (target: median <= 25 ms, p99 < 100 ms), the same against ``refit_period``
(each vehicle fitted every k-th cycle) and with regime-change detection off (``--refit-only``
stops there), then the cost against the number of vehicles and against GA population and
generations, settling (``settle_steps``) and the least-squares estimator. ``--profile`` prints
a cProfile summary of the default 100-vehicle run instead. The process is pinned to one CPU.
Nothing here reads the real data.
"""

from __future__ import annotations

import argparse
import cProfile
from dataclasses import replace
import os
import pstats

from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.replay import replay
from lc_predictor.estimation.synthetic import simulate, square_wave_parameters
import numpy as np

BUDGET_MS = 100.0  # one cycle of the 10 Hz pipeline


def time_cycles(estimator: object, vehicles: int, cycles: int, seed: int = 0
                ) -> tuple[float, float, float]:
    """Return median, p99 cycle time (ms) and mean fitting error for a synthetic replay."""
    warmup = 40
    truth = square_wave_parameters(warmup + cycles, vehicles, seed=seed)
    run = simulate(truth, seed=seed)
    result = replay(estimator, run.v, None, run.gap, run.v_lead, np.ones_like(run.v, bool))
    ms = result.cycle_time_s[warmup:] * 1e3
    error = result.fitting_error[warmup:][result.valid[warmup:]].mean()
    return float(np.median(ms)), float(np.percentile(ms, 99)), float(error)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--cycles', type=int, default=300)
    parser.add_argument('--cpu', type=int, default=None, help='CPU to pin to (default: first)')
    parser.add_argument('--profile', action='store_true', help='cProfile the default run')
    parser.add_argument('--refit-only', action='store_true',
                        help='only the default, refit_period and regime_steps rows')
    args = parser.parse_args(argv)
    if hasattr(os, 'sched_setaffinity'):
        cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        print(f'pinned to CPU {cpu}')
    base = EstimatorConfig()
    if args.profile:
        profile = cProfile.Profile()
        profile.enable()
        time_cycles(OnlineIdmEstimator(base), 100, args.cycles)
        profile.disable()
        pstats.Stats(profile).sort_stats('tottime').print_stats(12)
        return 0
    print(f'default GA: population {base.population}, generations {base.generations}, '
          f'window {base.window_steps}, clustering {base.use_clustering}')
    default = median, p99, error = time_cycles(OnlineIdmEstimator(base), 100, args.cycles)
    print(f'100 vehicles: median {median:.2f} ms ({median / BUDGET_MS:.3f} of budget), '
          f'p99 {p99:.2f} ms ({p99 / BUDGET_MS:.3f} of budget), mean E {error:.4f} m/s^2')
    print(f'  target median <= 25 ms: {"met" if median <= 25 else "MISSED"}; '
          f'p99 < 100 ms: {"met" if p99 < 100 else "MISSED"}')

    def sweep(field: str, values, note: str = '') -> None:
        """Print a row per value of one setting, the default's figures reused."""
        print(f'\n100 vehicles: {field} -> median ms, p99 ms, mean E (m/s^2); default '
              f'{getattr(base, field)}{note}')
        for value in values:
            median, p99, error = default if value == getattr(base, field) else time_cycles(
                OnlineIdmEstimator(replace(base, **{field: value})), 100, args.cycles)
            print(f'  {value:3d}: {median:7.2f} {p99:7.2f} {error:8.4f}')

    sweep('refit_period', (1, 2, 3, 4))
    sweep('regime_steps', sorted({0, base.regime_steps}), ' (0: whole windows)')
    if args.refit_only:
        return 0
    no_clustering = EstimatorConfig(use_clustering=False)
    median, p99, error = time_cycles(OnlineIdmEstimator(no_clustering), 100, args.cycles)
    print(f'100 vehicles, no clustering: median {median:.2f} ms, p99 {p99:.2f} ms, '
          f'mean E {error:.4f} m/s^2')
    sweep('settle_steps', (4, 8))
    print('\nvehicles   median ms   p99 ms   ratio(median)')
    for n in (10, 50, 100, 200):
        median, p99, _ = time_cycles(OnlineIdmEstimator(base), n, args.cycles // 2)
        print(f'{n:8d} {median:11.2f} {p99:8.2f} {median / BUDGET_MS:12.3f}')
    print('\n100 vehicles: population x generations -> median ms, p99 ms, mean E (m/s^2)')
    for population in (12, 24, 48):
        for generations in (3, 6, 12):
            config = EstimatorConfig(population=population, generations=generations)
            median, p99, error = time_cycles(OnlineIdmEstimator(config), 100, args.cycles // 2)
            print(f'  P {population:3d} G {generations:3d}: {median:7.2f} {p99:7.2f} '
                  f'{error:8.4f}')
    print('\n100 vehicles, Levenberg-Marquardt: iterations -> median ms, p99 ms, mean E')
    for iterations in (4, 8, 16):
        config = EstimatorConfig(lm_iterations=iterations)
        median, p99, error = time_cycles(LeastSquaresIdmEstimator(config), 100,
                                         args.cycles // 2)
        print(f'  {iterations:3d}: {median:7.2f} {p99:7.2f} {error:8.4f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
