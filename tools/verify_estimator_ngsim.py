"""
Verify the IDM estimators on real I-80 car-following (the paper's Table I).

All pairs of ``../shared/ngsim/i80_0400_0415_car_following_pairs.csv`` are replayed at once, one
estimator cycle per 0.1 s step (pair j is vehicle j). Every cycle whose 3 s window is full and
usable gives one fitting error ``E`` = mean absolute error of IDM vs forward-difference
acceleration over the window (m/s^2). Printed: share of windows per E bin (E < 0.1, 0.1-0.3,
0.3-0.5, >= 0.5), the distribution of the estimated T, a, delta, and GA (with and without
clustering) against the batched Levenberg-Marquardt estimator, with cycle times; then the
window reasons (issue 11) and the per-driver estimates with their standard deviations.
``--acceptance`` runs the same on the acceptance file (evaluation only, nothing tuned on it).
The first rows fit whole windows (``regime_steps`` 0); ``--regime-steps m`` (default: the
configuration's, 3; 0 adds none) adds the GA variants with regime-change detection
(``EstimatorConfig.regime_steps``, the estimator's default): their windows start at a
detected change point, so their Table I rows take the cycles whose uncut window is full (as
the rows without) and E over the steps each fit; "valid" is the share of those cycles the
variant rates valid (a window cut short is not).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.identifiability import PRIOR_SD, VALIDITY_NAMES
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.replay import replay, ReplayResult
from lc_predictor.shared_data import shared_file
from lc_predictor.traffic.car_following_pairs import CarFollowingPairs, read_car_following_pairs
import numpy as np

BINS = (0.1, 0.3, 0.5)
# Published reference values, for orientation (IDM on trajectory data):
REFERENCES = (
    ('Treiber & Kesting 2013, Table 11.2 (highway)', 'T 1.0 s, a 1.0 m/s^2, delta 4'),
    ('Treiber, Hennecke & Helbing 2000', 'T 1.6 s, a 0.73 m/s^2, delta 4'),
    ('Punzo et al. / Kesting & Treiber 2008 (calibrations on trajectories; unverified, '
     'from memory)', 'T about 0.5-2 s, a about 0.5-2.5 m/s^2 (ranges over drivers)'),
)


def time_major(pairs: CarFollowingPairs) -> tuple[np.ndarray, ...]:
    """Return (K, N) arrays v, a, gap, v_lead, valid, present of the pairs (N = pair count)."""
    step = pairs.step_of_row()
    shape = (int(step.max()) + 1, pairs.pair_count)
    out = []
    for values, fill in ((pairs.v, 0.0), (pairs.a, 0.0), (pairs.gap, 0.0),
                         (pairs.v_lead, 0.0), (pairs.valid, False)):
        grid = np.full(shape, fill, dtype=np.asarray(values).dtype)
        grid[step, pairs.pair] = values
        out.append(grid)
    present = np.zeros(shape, dtype=bool)
    present[step, pairs.pair] = True
    return (*out, present)


def full_windows(result: ReplayResult, window_steps: int) -> np.ndarray:
    """Return the (K, N) mask of cycles with a valid estimate from a complete window."""
    return result.valid & (result.window_length >= window_steps - 1)


def bin_shares(errors: np.ndarray) -> list[float]:
    """Return the share of errors in each bin of :data:`BINS` (plus the open last one)."""
    edges = (-np.inf,) + BINS + (np.inf,)
    counts = np.histogram(errors, bins=edges)[0]
    return list(counts / max(errors.size, 1))


def run(path: Path, out: Path | None, config: EstimatorConfig, regime_steps: int) -> int:
    """
    Print Table I, parameter distributions and the estimator comparison for one file.

    The first rows take ``config`` with whole windows (its ``regime_steps`` set to 0);
    ``regime_steps`` (if not 0) adds the GA variants with that detection.
    """
    config = replace(config, regime_steps=0)
    pairs = read_car_following_pairs(path)
    v, a, gap, v_lead, valid, present = time_major(pairs)
    print(f'{path.name}: {pairs.pair_count} pairs, {len(pairs)} rows, '
          f'{valid[present].mean():.3f} of their steps usable')
    w = config.window_steps
    estimators = {
        'GA + eTS': OnlineIdmEstimator(config),
        'GA, no clustering': OnlineIdmEstimator(replace(config, use_clustering=False)),
        'Levenberg-Marquardt': LeastSquaresIdmEstimator(config),
    }
    if regime_steps:
        estimators[f'GA + eTS, cut {regime_steps}'] = OnlineIdmEstimator(
            replace(config, regime_steps=regime_steps))
        estimators[f'GA, no cl., cut {regime_steps}'] = OnlineIdmEstimator(
            replace(config, regime_steps=regime_steps, use_clustering=False))
    results = {}
    print('\nTable I: share of 3 s windows per fitting error E (MAE, m/s^2)')
    print(f'{"estimator":22s} {"windows":>8s} {"E<0.1":>7s} {"0.1-0.3":>8s} {"0.3-0.5":>8s} '
          f'{">=0.5":>7s} {"mean E":>7s} {"valid":>6s} {"cycle ms med/p99":>17s}')
    full = None  # cycles the first row (whole windows) fits in full and rates valid: every row's
    scored = {}
    for name, estimator in estimators.items():
        result = replay(estimator, v, a, gap, v_lead, valid, present, w)
        results[name] = result
        full = full_windows(result, w) if full is None else full
        scored[name] = full & result.valid
        errors = result.fitting_error[scored[name]]
        shares = bin_shares(errors)
        ms = result.cycle_time_s * 1e3
        print(f'{name:22s} {errors.size:8d} ' + ' '.join(f'{s:7.3f}' for s in shares)
              + f' {errors.mean():8.4f} {errors.size / full.sum():6.3f}'
              + f' {np.median(ms):8.2f}/{np.percentile(ms, 99):6.2f}')
    print('\nEstimated parameters over all full windows: 5 / 25 / 50 / 75 / 95 %')
    for name, result in results.items():
        params = result.parameters[scored[name]]
        for j, label in enumerate(('T (s)', 'a (m/s^2)', 'delta')):
            q = np.percentile(params[:, j], (5, 25, 50, 75, 95))
            print(f'{name:22s} {label:10s} ' + ' '.join(f'{x:6.2f}' for x in q))
    print('\nPer-pair median T (s): 25 / 50 / 75 % over pairs')
    for name, result in results.items():
        mask = scored[name]
        medians = [np.median(result.parameters[mask[:, j], j, 0])
                   for j in range(pairs.pair_count) if mask[:, j].any()]
        quartiles = np.percentile(medians, (25, 50, 75))
        print(f'{name:22s} ' + ' '.join(f'{x:6.2f}' for x in quartiles))
    print('\nWithin-pair standard deviation of T (s), mean over pairs (estimate stability)')
    for name, result in results.items():
        mask = scored[name]
        spread = [np.std(result.parameters[mask[:, j], j, 0])
                  for j in range(pairs.pair_count) if mask[:, j].sum() > 1]
        print(f'{name:22s} {np.mean(spread):6.3f}')
    print('\nWindow reasons (share of the cycles of present pairs) and per-driver estimates')
    last = np.array([np.flatnonzero(present[:, j])[-1] for j in range(pairs.pair_count)])
    cols = np.arange(pairs.pair_count)
    for name in [n for n in results if n.startswith('GA')]:
        result = results[name]
        codes, counts = np.unique(result.validity[present], return_counts=True)
        print(f'{name:22s} ' + ', '.join(f'{VALIDITY_NAMES[int(c)]} {n / present.sum():.3f}'
                                         for c, n in zip(codes, counts)))
        known = result.driver_valid[last, cols]
        final = result.driver[last, cols][known]
        std = result.driver_std[last, cols][known]
        t_q, a_q = (np.percentile(final[:, j], (25, 50, 75)) for j in (0, 1))
        ever = result.driver_valid.any(axis=0).sum()
        print(f'{"":22s} {known.sum()} of {pairs.pair_count} drivers with a valid T at their '
              f'last frame ({ever} at some frame); final T '
              '25/50/75 %: ' + ' '.join(f'{x:.2f}' for x in t_q)
              + f' s, its std median {np.median(std[:, 0]):.3f} s; a 25/50/75 %: '
              + ' '.join(f'{x:.2f}' for x in a_q))
        spread = [np.std(result.driver[result.driver_valid[:, j], j, 0])
                  for j in range(pairs.pair_count) if result.driver_valid[:, j].sum() > 1]
        told_a = result.driver_std[last, cols, 1] < 0.999 * PRIOR_SD[1]
        print(f'{"":22s} within-pair sd of the published driver T: {np.mean(spread):.3f} s; '
              f'{told_a.sum()} drivers with a told a at their last frame')
    print('\nPublished references:')
    for source, values in REFERENCES:
        print(f'  {source}: {values}')
    if out is not None:
        plot(results, scored, out, path.stem)
    return 0


def plot(results: dict[str, ReplayResult], scored: dict[str, np.ndarray], out: Path,
         stem: str) -> None:
    """Write histograms of E and of the parameters to ``out``, over the table's windows."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.5))
    for name, result in results.items():
        mask = scored[name]
        axes[0].hist(np.minimum(result.fitting_error[mask], 1.0), bins=50, histtype='step',
                     label=name, density=True)
        for j, label in enumerate(('T (s)', 'a (m/s^2)', 'delta')):
            axes[j + 1].hist(result.parameters[mask][:, j], bins=50, histtype='step',
                             density=True, label=name)
            axes[j + 1].set_xlabel(label)
    axes[0].set_xlabel('E (m/s^2), clipped at 1')
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f'{stem}_estimates.png', dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Parse arguments and run the verification."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--acceptance', action='store_true',
                        help='use the acceptance pairs file (final figures only)')
    parser.add_argument('--csv', type=Path, default=None, help='pairs CSV (overrides)')
    parser.add_argument('--out', type=Path, default=Path('reports/estimator'),
                        help='folder for PNGs')
    parser.add_argument('--no-plots', action='store_true')
    parser.add_argument('--regime-steps', type=int, default=EstimatorConfig.regime_steps,
                        help='also the GA variants with this EstimatorConfig.regime_steps '
                        '(default: as configured; 0: none)')
    args = parser.parse_args(argv)
    if args.csv is not None:
        path = args.csv
    elif args.acceptance:
        path = shared_file('acceptance', 'i80_0400_0415_car_following_pairs_acceptance.csv')
    else:
        path = shared_file('ngsim', 'i80_0400_0415_car_following_pairs.csv')
    if not path.exists():
        print(f'not found: {path}')
        return 1
    return run(path, None if args.no_plots else args.out, EstimatorConfig(),
               args.regime_steps)


if __name__ == '__main__':
    raise SystemExit(main())
