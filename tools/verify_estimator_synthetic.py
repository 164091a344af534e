"""
Verify the IDM estimators on synthetic car-following with square-wave parameters.

N pure-IDM followers (:mod:`lc_predictor.estimation.synthetic`) whose T, a and delta follow
square waves as in the paper's Fig. 3 are replayed through the online estimators, noiseless and
with NGSIM-like noise. Printed per estimator: the fitting error E (MAE, m/s^2) over all cycles
and over "clean" cycles whose 3 s window lies inside one parameter regime, and the parameter
recovery error (mean absolute error against the truth of the window's last step) on clean
cycles. The paper reports a fitting MAE of 0.0015 with and 0.0032 without clustering.
Also printed: the share of scored cycles whose window straddles a parameter switch and their
mean E (no single parameter set fits them: they set "E all"), and the mean |dT| of the
per-driver memory on clean cycles. ``--refit-period k`` fits each vehicle every k-th cycle
(``EstimatorConfig.refit_period``; held cycles report the last fit's error and parameters).
Each GA variant runs twice: with the configured regime-change detection
(``EstimatorConfig.regime_steps``) and with ``--regime-steps`` (default 0: whole windows), rows
marked ``whole`` (windows span the last W steps) and
``cut m`` (windows start at a detected change point). "scored" is the share of cycles after the
warm-up with a valid estimate (those E is taken over; a window cut short is not valid).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.replay import replay, ReplayResult
from lc_predictor.estimation.synthetic import (add_measurement_noise, CarFollowingRun, simulate,
                                               square_wave_parameters)
import numpy as np


def clean_cycles(truth: np.ndarray, window_steps: int) -> np.ndarray:
    """Return the (K, N) mask of cycles whose window has constant true parameters."""
    steps = truth.shape[0]
    clean = np.zeros(truth.shape[:2], dtype=bool)
    for k in range(window_steps, steps):
        clean[k] = (truth[k - window_steps:k] == truth[k - 1]).all(axis=(0, 2))
    return clean


def summarise(name: str, result: ReplayResult, truth: np.ndarray, window_steps: int,
              warmup: int) -> None:
    """Print one table row for an estimator run."""
    clean = clean_cycles(truth, window_steps)
    scored = result.valid.copy()
    scored[:warmup] = False
    error = result.fitting_error
    # the cycle-k estimate fits the window ending at step k - 1 (the newest step has no a yet)
    lagged_truth = np.concatenate([truth[:1], truth[:-1]])
    recovery = np.abs(result.parameters - lagged_truth)[scored & clean]
    time_ms = np.median(result.cycle_time_s) * 1e3
    straddle = scored & ~clean
    share = scored[warmup:].mean()
    driver_t = np.abs(result.driver[..., 0] - lagged_truth[..., 0])[scored & clean]
    print(f'{name:30s} {error[scored].mean():9.4f} {error[scored & clean].mean():9.4f} '
          f'{share:6.3f} {straddle.sum() / scored.sum():6.3f} {error[straddle].mean():8.4f} '
          + ' '.join(f'{x:7.3f}' for x in recovery.mean(axis=0))
          + f' {np.median(recovery[:, 0]):8.3f} {driver_t.mean():8.3f} {time_ms:8.2f}')


def variants(config: EstimatorConfig, other_regime_steps: int) -> dict[str, EstimatorConfig]:
    """Return the GA configurations of the table: clustering on / off, both regime settings."""
    out = {}
    for clustering, label in ((True, 'GA + eTS'), (False, 'GA, no clustering')):
        for regime in (config.regime_steps, other_regime_steps):
            cut = f'cut {regime}' if regime else 'whole'
            out[f'{label}, {cut}'] = replace(config, use_clustering=clustering,
                                             regime_steps=regime)
    return out


def run_case(label: str, run: CarFollowingRun, config: EstimatorConfig, warmup: int,
             other_regime_steps: int) -> dict[str, ReplayResult]:
    """Replay one data set through all estimators and print the table."""
    print(f'\n{label}: {run.v.shape[1]} followers x {run.v.shape[0]} steps')
    print(f'{"estimator":30s} {"E all":>9s} {"E clean":>9s} {"scored":>6s} {"strad.":>6s} '
          f'{"E strad":>8s} '
          f'{"|dT|":>7s} {"|da|":>7s} {"|ddelta|":>7s} {"med|dT|":>8s} {"drv|dT|":>8s} '
          f'{"ms/cycle":>8s}')
    estimators = {name: OnlineIdmEstimator(cfg)
                  for name, cfg in variants(config, other_regime_steps).items()}
    estimators['Levenberg-Marquardt'] = LeastSquaresIdmEstimator(config)
    results = {}
    ones = np.ones_like(run.v, dtype=bool)
    for name, estimator in estimators.items():
        results[name] = replay(estimator, run.v, None, run.gap, run.v_lead, ones,
                               window_steps=config.window_steps)
        summarise(name, results[name], run.true_parameters, config.window_steps, warmup)
    return results


def plot(results: dict[str, ReplayResult], truth: np.ndarray, out: Path, stem: str) -> None:
    """Plot the estimates of follower 0 against the truth (as the paper's Fig. 3)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    t = np.arange(truth.shape[0]) * 0.1
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for j, label in enumerate(('T (s)', 'a (m/s^2)', 'delta')):
        axes[j].plot(t, truth[:, 0, j], 'k', label='truth')
        for name, result in results.items():
            axes[j].plot(t, result.parameters[:, 0, j], lw=0.8, label=name)
        axes[j].set_ylabel(label)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel('time (s)')
    fig.tight_layout()
    fig.savefig(out / f'{stem}.png', dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the noiseless and the noisy case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--followers', type=int, default=20)
    parser.add_argument('--duration-s', type=float, default=180.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', type=Path, default=Path('reports/estimator'))
    parser.add_argument('--no-plots', action='store_true')
    parser.add_argument('--refit-period', type=int, default=EstimatorConfig.refit_period,
                        help='cycles between fits of a vehicle (EstimatorConfig.refit_period)')
    parser.add_argument('--regime-steps', type=int, default=0,
                        help='regime_steps of the rows beside the configured ones (default 0: '
                        'whole windows)')
    parser.add_argument('--regime-sigma', type=float, default=EstimatorConfig.regime_sigma)
    parser.add_argument('--regime-floor', type=float, default=EstimatorConfig.regime_floor_mps2)
    args = parser.parse_args(argv)
    config = EstimatorConfig(seed=args.seed, refit_period=args.refit_period,
                             regime_sigma=args.regime_sigma,
                             regime_floor_mps2=args.regime_floor)
    steps = int(round(args.duration_s / 0.1))
    truth = square_wave_parameters(steps, args.followers, seed=args.seed)
    clean_run = simulate(truth, config.fixed, seed=args.seed)
    warmup = 2 * config.window_steps
    print('paper (Fig. 3 case): fitting MAE 0.0015 with clustering, 0.0032 without; '
          f'refit_period {config.refit_period}, regime_sigma {config.regime_sigma}, '
          f'regime_floor_mps2 {config.regime_floor_mps2}')
    noiseless = run_case('noiseless', clean_run, config, warmup, args.regime_steps)
    noisy = run_case('NGSIM-like noise (AR(1), sd gap 0.3 m, v 0.1 m/s, a 0.15 m/s^2)',
                     add_measurement_noise(clean_run, seed=args.seed), config, warmup,
                     args.regime_steps)
    if not args.no_plots:
        plot(noiseless, truth, args.out, 'synthetic_noiseless')
        plot(noisy, truth, args.out, 'synthetic_noisy')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
