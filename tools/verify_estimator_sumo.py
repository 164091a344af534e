"""
Verify the IDM estimators on SUMO traffic whose drivers have known IDM parameters.

A generated SUMO highway run (:mod:`lc_predictor.traffic.sumo_sim`, every driver its own IDM
vType) is turned into neighbourhoods and estimated as the node does it
(:func:`~lc_predictor.estimation.characteristics.estimate_characteristics`: GA + eTS and GA
without clustering; the Levenberg-Marquardt estimator, which the tracker does not run, is
replayed over the same car-following steps). Scored are the windows with a valid estimate and
a leader closer than ``--max-gap-m`` (50 m): on a free road the interaction term, the only one
that holds T, vanishes, so such windows carry no information on T (printed apart as a
contrast). Per vehicle with at least ``--min-windows`` such windows, the median estimate of T
and of a is compared with the driver's truth: MAE, median absolute error, Pearson correlation,
share within 20 % of the truth, next to a constant guess (the median truth, an oracle constant).

SUMO's IDM (``MSCFModel_IDM``) with the project's 0.1 s step is one explicit Euler step of the
textbook IDM (``idmStepping`` 0.25 s gives one iteration per step), with s0 = minGap (SUMO
subtracts and re-adds it), v0 = min(maxSpeed * speedFactor, lane limit) = maxSpeed here, and
the forward-difference acceleration of the recorded speeds equals the IDM at the start of the
step. So at the true parameters the fitting error is about 1e-4 m/s^2 on most steps; the rest
are steps where SUMO's lane-change model, the leader on the target lane during a continuous
lane change, or speed limits override the IDM. What stops exact recovery is structural: the
drivers' delta is U(2, 6) but the estimator bounds delta to [3.8, 4.2], and the estimator holds
v0, s0 and b fixed at defaults while SUMO drivers differ. The second half of the table
replays every vehicle alone with its own true v0, s0 and b (one estimator per vehicle, as the
configuration takes one fixed set) to show what the fixed set costs.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from lc_predictor.estimation.characteristics import car_following_step, estimate_characteristics
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.idm import IdmFixedParameters
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.replay import OnlineEstimator, replay
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, Neighbourhoods, TARGET
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import simulate
import numpy as np

LANE_COUNT = 6  # mainline lanes of the generated scenario


@dataclass
class Grid:
    """Time-major (K, N) car-following arrays of a neighbourhoods table; column j = vehicle."""

    vehicle_ids: np.ndarray  # (N,)
    frame_index: np.ndarray  # (rows,) row -> k
    vehicle_index: np.ndarray  # (rows,) row -> j
    v: np.ndarray
    gap: np.ndarray
    v_lead: np.ndarray
    valid: np.ndarray
    present: np.ndarray


@dataclass
class Estimates:
    """(K, N) T, a and validity of one estimator run."""

    time_headway: np.ndarray
    max_acceleration: np.ndarray
    valid: np.ndarray


def to_grid(nbh: Neighbourhoods) -> Grid:
    """Lay the targets' car-following steps out as (frame, vehicle) arrays."""
    gap, v_lead, valid = car_following_step(nbh)
    ids = nbh.ids[:, TARGET]
    vehicle_ids, j = np.unique(ids, return_inverse=True)
    k = nbh.frame - nbh.frame.min()
    shape = (int(k.max()) + 1, vehicle_ids.size)
    arrays = []
    for values, fill in ((nbh.v[:, TARGET], 0.0), (gap, 0.0), (v_lead, 0.0), (valid, False),
                         (np.ones(len(nbh), dtype=bool), False)):
        grid = np.full(shape, fill, dtype=np.asarray(values).dtype)
        grid[k, j] = values
        arrays.append(grid)
    return Grid(vehicle_ids, k, j, *arrays)


def truth_columns(ground_truth: dict[str, np.ndarray], vehicle_ids: np.ndarray
                  ) -> dict[str, np.ndarray]:
    """Return the ground-truth columns reordered to ``vehicle_ids``."""
    row = {int(v): i for i, v in enumerate(ground_truth['vehicle_id'].tolist())}
    index = np.array([row[int(v)] for v in vehicle_ids], dtype=np.int64)
    return {name: np.asarray(values)[index] for name, values in ground_truth.items()}


def run_tracker(nbh: Neighbourhoods, grid: Grid, config: EstimatorConfig) -> Estimates:
    """Estimate through the node's path and lay the result out on the grid."""
    ch = estimate_characteristics(nbh, config)
    out = Estimates(np.zeros(grid.v.shape), np.zeros(grid.v.shape),
                    np.zeros(grid.v.shape, dtype=bool))
    at = (grid.frame_index, grid.vehicle_index)
    out.time_headway[at] = ch.time_headway
    out.max_acceleration[at] = ch.max_acceleration
    out.valid[at] = ch.idm_valid
    return out


def run_replay(grid: Grid, make: Callable[[int], OnlineEstimator], per_vehicle: bool,
               window_steps: int) -> Estimates:
    """
    Replay the grid through estimators from ``make(j)``.

    :param grid: the car-following arrays.
    :param make: returns a fresh estimator for vehicle j (per_vehicle) or for all (j = -1).
    :param per_vehicle: one estimator and replay per vehicle over its own frames.
    :param window_steps: W of the history.
    :return: the estimates on the grid.
    """
    shape = grid.v.shape
    out = Estimates(np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool))
    columns = [np.arange(shape[1])] if not per_vehicle else [
        np.array([j]) for j in range(shape[1])]
    for cols in columns:
        rows = np.flatnonzero(grid.present[:, cols].any(axis=1))
        if rows.size == 0:
            continue
        span = slice(rows[0], rows[-1] + 1)
        result = replay(make(int(cols[0]) if per_vehicle else -1), grid.v[span][:, cols], None,
                        grid.gap[span][:, cols], grid.v_lead[span][:, cols],
                        grid.valid[span][:, cols], grid.present[span][:, cols], window_steps)
        out.time_headway[span, cols] = result.parameters[..., 0]
        out.max_acceleration[span, cols] = result.parameters[..., 1]
        out.valid[span, cols] = result.valid
    return out


def per_vehicle_medians(est: Estimates, scored: np.ndarray, min_windows: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (vehicle mask, median T, median a) over each vehicle's scored windows."""
    mask = scored & est.valid
    keep = mask.sum(axis=0) >= min_windows
    t = np.where(mask, est.time_headway, np.nan)
    a = np.where(mask, est.max_acceleration, np.nan)
    with np.errstate(all='ignore'):
        return keep, np.nanmedian(t[:, keep], axis=0), np.nanmedian(a[:, keep], axis=0)


def recovery_figures(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, ...]:
    """Return MAE, median absolute error, correlation and share within 20 % of the truth."""
    error = np.abs(estimate - truth)
    corr = float(np.corrcoef(estimate, truth)[0, 1]) if estimate.size > 2 and np.std(
        estimate) > 0 else 0.0
    return (float(error.mean()), float(np.median(error)), corr,
            float(np.mean(error <= 0.2 * truth)))


def print_table(title: str, runs: dict[str, Estimates], scored: np.ndarray,
                truth: dict[str, np.ndarray], min_windows: int) -> dict[str, tuple]:
    """Print one recovery table and return its rows (name -> (n, T figures, a figures))."""
    print(f'\n{title}')
    print(f'{"estimator":34s} {"veh":>4s} | {"T MAE":>6s} {"medAE":>6s} {"corr":>6s} '
          f'{"<=20%":>6s} | {"a MAE":>6s} {"medAE":>6s} {"corr":>6s} {"<=20%":>6s}')
    rows = {}
    keep_any = None
    for name, est in runs.items():
        keep, t_med, a_med = per_vehicle_medians(est, scored, min_windows)
        keep_any = keep if keep_any is None else keep_any
        t_fig = recovery_figures(t_med, truth['T_s'][keep])
        a_fig = recovery_figures(a_med, truth['a_mps2'][keep])
        rows[name] = (int(keep.sum()), t_fig, a_fig)
        print(f'{name:34s} {keep.sum():4d} | ' + ' '.join(f'{x:6.3f}' for x in t_fig) + ' | '
              + ' '.join(f'{x:6.3f}' for x in a_fig))
    if keep_any is not None and keep_any.any():
        t_true, a_true = truth['T_s'][keep_any], truth['a_mps2'][keep_any]
        t_fig = recovery_figures(np.full(t_true.shape, np.median(t_true)), t_true)
        a_fig = recovery_figures(np.full(a_true.shape, np.median(a_true)), a_true)
        print(f'{"constant guess (median truth)":34s} {keep_any.sum():4d} | '
              + ' '.join(f'{x:6.3f}' for x in t_fig) + ' | '
              + ' '.join(f'{x:6.3f}' for x in a_fig))
    return rows


def plot(runs: dict[str, Estimates], scored: np.ndarray, truth: dict[str, np.ndarray],
         min_windows: int, out: Path) -> None:
    """Scatter per-vehicle median estimates of T and a against the truth."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, est in runs.items():
        keep, t_med, a_med = per_vehicle_medians(est, scored, min_windows)
        axes[0].scatter(truth['T_s'][keep], t_med, s=8, label=name)
        axes[1].scatter(truth['a_mps2'][keep], a_med, s=8, label=name)
    for ax, label in zip(axes, ('T (s)', 'a (m/s^2)')):
        lim = ax.get_xlim()
        ax.plot(lim, lim, 'k', lw=0.8)
        ax.set_xlabel(f'true {label}')
        ax.set_ylabel(f'per-vehicle median estimate {label}')
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / 'sumo_recovery.png', dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Simulate, estimate and print the recovery tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, default=3.0, help='SUMO demand duration')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--max-gap-m', type=float, default=50.0)
    parser.add_argument('--min-windows', type=int, default=10)
    parser.add_argument('--out', type=Path, default=Path('reports/estimator'))
    parser.add_argument('--no-plots', action='store_true')
    parser.add_argument('--skip-true-fixed', action='store_true',
                        help='leave out the per-vehicle runs with the true v0, s0, b')
    args = parser.parse_args(argv)
    sim = simulate(ScenarioConfig(minutes=args.minutes, seed=args.seed))
    nbh = build_neighbourhoods(sim.trajectories, LANE_COUNT)
    grid = to_grid(nbh)
    truth = truth_columns(sim.ground_truth, grid.vehicle_ids)
    config = EstimatorConfig(seed=args.seed)
    no_clustering = replace(config, use_clustering=False)
    w = config.window_steps
    print(f'SUMO {args.minutes:g} min, seed {args.seed}: {grid.vehicle_ids.size} vehicles, '
          f'{len(nbh)} rows; true delta range {truth["delta"].min():.2f}-'
          f'{truth["delta"].max():.2f} (estimator bounds 3.8-4.2)')
    runs = {
        'GA + eTS': run_tracker(nbh, grid, config),
        'GA, no clustering': run_tracker(nbh, grid, no_clustering),
        'Levenberg-Marquardt': run_replay(
            grid, lambda _: LeastSquaresIdmEstimator(config), False, w),
    }
    close = grid.present & grid.valid & (grid.gap < args.max_gap_m)
    free = grid.present & ~close
    print(f'valid estimates (GA + eTS): {runs["GA + eTS"].valid.sum()} windows, of which '
          f'{(runs["GA + eTS"].valid & close).sum()} with a leader < {args.max_gap_m:g} m')
    print_table(f'Per-vehicle median over windows with a leader < {args.max_gap_m:g} m, '
                f'estimator fixed v0/s0/b = defaults', runs, close, truth, args.min_windows)
    print_table(f'Contrast: windows without a leader < {args.max_gap_m:g} m (no T information)',
                {'GA + eTS': runs['GA + eTS']}, free, truth, args.min_windows)
    if not args.skip_true_fixed:
        def fixed_of(j: int) -> EstimatorConfig:
            fixed = IdmFixedParameters(v0_mps=float(truth['v0_mps'][j]),
                                       s0_m=float(truth['s0_m'][j]),
                                       b_mps2=float(truth['b_mps2'][j]))
            return replace(config, fixed=fixed)

        true_fixed = {
            'GA + eTS, true v0/s0/b': run_replay(
                grid, lambda j: OnlineIdmEstimator(fixed_of(j)), True, w),
            'GA, no clustering, true v0/s0/b': run_replay(
                grid, lambda j: OnlineIdmEstimator(replace(fixed_of(j), use_clustering=False)),
                True, w),
            'Levenberg-Marquardt, true v0/s0/b': run_replay(
                grid, lambda j: LeastSquaresIdmEstimator(fixed_of(j)), True, w),
        }
        print_table(f'Per-vehicle median over windows with a leader < {args.max_gap_m:g} m, '
                    'each vehicle with its true v0/s0/b (replayed alone)', true_fixed, close,
                    truth, args.min_windows)
        runs.update(true_fixed)
    if not args.no_plots:
        plot(runs, close, truth, args.min_windows, args.out)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
