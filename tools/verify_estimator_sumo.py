"""
Verify the IDM estimator on SUMO traffic whose drivers have known IDM parameters.

Generated SUMO highway runs (:mod:`lc_predictor.traffic.sumo_sim`, every driver its own IDM
vType with T, a, delta, b, s0, v0 drawn per driver) of several scenarios and seeds are turned
into neighbourhoods and estimated as the node does it
(:func:`~lc_predictor.estimation.characteristics.estimate_characteristics`). Scenarios:
``free`` (the default demand, near capacity to free flow) and ``congested`` (the lane-drop
option ``exit_lanes = 4``: stop-and-go backs up through the observed area).

Scored per driver is the published estimate (the pooled joint fit where it has told T or a,
:mod:`lc_predictor.estimation.driver_pool`, else the per-driver memory,
:mod:`lc_predictor.estimation.driver_memory`) at the driver's last frame with a valid T
(``idm_valid``: its sd at most ``max_time_headway_sd_s``), over the drivers with one and at
least ``--min-windows`` windows of validity OK. Printed per scenario and estimator variant:
T and a median absolute error and Pearson r against the truth, next to the constant guess
(every driver the median truth, an oracle constant); the share of the drivers that follow a
leader closer than ``--follow-gap-m`` for at least ``--follow-s`` that get a valid estimate
(any OK window, and scored); and the window reasons. ``a`` is scored over the
drivers whose a is told at the scored frame (its std below the prior's).

Variants: the default (GA + eTS, pooled fit and Kalman memory), GA without clustering, GA +
eTS with the EWMA memory, without the pool (T and a from the memory of the window fits) and
the median of the OK window fits (no memory).
``--refit-periods 2,3`` repeats the default with those ``refit_period`` values
(``--refit-period`` sets the default's own),
``--regime-steps m`` with that ``regime_steps`` (regime-change detection).
``--nuisance`` repeats the default
with other fixed v0 / s0 (the effect of the nuisance defaults on T); ``--true-fixed`` replays
every vehicle alone with its own true v0, s0 and b (what the fixed set costs; slow).

SUMO's IDM (``MSCFModel_IDM``) at the 0.1 s step is one explicit Euler step of the textbook
IDM with s0 = minGap and v0 = maxSpeed; the forward-difference acceleration of the recorded
speeds equals the IDM at the start of the step, so at the true parameters the fitting error is
about 1e-4 m/s^2 except where lane changes or a leader on the target lane override it. The
recorded speeds are exact (a tracker would add noise): ``--noise`` adds NGSIM-like AR(1)
noise to positions and speeds before the neighbourhoods are built.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

from lc_predictor.estimation.characteristics import car_following_step, estimate_characteristics
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.identifiability import PRIOR_SD, VALIDITY_NAMES, VALIDITY_OK
from lc_predictor.estimation.idm import IdmFixedParameters
from lc_predictor.estimation.replay import replay
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, Neighbourhoods, TARGET
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
from lc_predictor.traffic.sumo_sim import simulate
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np

LANE_COUNT = 6  # mainline lanes of the generated scenario
SCENARIOS = {'free': {}, 'congested': {'exit_lanes': 4}}
TRUTH_KEYS = ('T_s', 'a_mps2', 'delta', 'b_mps2', 's0_m', 'v0_mps')


@dataclass
class Drivers:
    """One row per driver of a run: truth, follow time, OK windows and last valid estimates."""

    truth: dict[str, np.ndarray]
    follow_s: np.ndarray
    ok_windows: np.ndarray
    time_headway: np.ndarray
    max_acceleration: np.ndarray
    a_known: np.ndarray
    valid: np.ndarray  # the driver's published T was valid at some frame

    def scored(self, min_windows: int) -> np.ndarray:
        """Return which drivers are scored: a valid T and ``min_windows`` OK windows."""
        return (self.ok_windows >= min_windows) & self.valid

    @staticmethod
    def concatenate(parts: list['Drivers']) -> 'Drivers':
        """Join the drivers of several runs."""
        return Drivers({k: np.concatenate([p.truth[k] for p in parts]) for k in TRUTH_KEYS},
                       *(np.concatenate([getattr(p, name) for p in parts]) for name in (
                           'follow_s', 'ok_windows', 'time_headway', 'max_acceleration',
                           'a_known', 'valid')))


def noisy(traj: Trajectories, seed: int, sd_m: float = 0.3, sd_mps: float = 0.1,
          correlation_steps: float = 10.0) -> Trajectories:
    """Return the trajectories with AR(1) noise on s and v per vehicle (tracker-like input)."""
    rng = np.random.default_rng(seed)
    rho = np.exp(-1.0 / correlation_steps)
    out = {}
    for name, sd in (('s', sd_m), ('v', sd_mps)):
        e = rng.normal(0.0, sd * np.sqrt(1 - rho * rho), len(traj))
        start = np.r_[True, traj.vehicle_id[1:] != traj.vehicle_id[:-1]]
        e[start] = rng.normal(0.0, sd, int(start.sum()))
        for k in range(1, e.size):  # rows are sorted by (vehicle, frame)
            if not start[k]:
                e[k] += rho * e[k - 1]
        out[name] = getattr(traj, name) + e
    return replace(traj, **out)


def follow_seconds(nbh: Neighbourhoods, follow_gap_m: float) -> dict[int, float]:
    """Return each target's time (s) behind a leader closer than ``follow_gap_m``."""
    gap, _, lead = car_following_step(nbh)
    ids = nbh.ids[:, TARGET]
    close = lead & (gap < follow_gap_m)
    unique, inverse = np.unique(ids, return_inverse=True)
    return dict(zip(unique.tolist(), (np.bincount(inverse, weights=close) * 0.1).tolist()))


def drivers_of(nbh: Neighbourhoods, ground_truth: dict[str, np.ndarray], time_headway,
               max_acceleration, a_known, validity, follow: dict[int, float],
               driver_valid) -> Drivers:
    """
    Reduce per-row results to one row per driver.

    The estimate of a driver is the one at its last frame with a valid T (``driver_valid``,
    the published ``idm_valid``), or at its last frame if it never had one.
    """
    ids = nbh.ids[:, TARGET]
    driver_valid = np.asarray(driver_valid, dtype=bool)
    order = np.lexsort((nbh.frame, driver_valid, ids))  # per driver: invalid rows first
    ids_sorted = ids[order]
    last = order[np.r_[ids_sorted[1:] != ids_sorted[:-1], True]]
    vehicles = ids[last]
    ok = np.bincount(np.unique(ids, return_inverse=True)[1], weights=validity == VALIDITY_OK)
    row = {int(v): i for i, v in enumerate(ground_truth['vehicle_id'].tolist())}
    index = np.array([row[int(v)] for v in vehicles])
    return Drivers({k: np.asarray(ground_truth[k], dtype=float)[index] for k in TRUTH_KEYS},
                   np.array([follow[int(v)] for v in vehicles]), ok.astype(int),
                   np.asarray(time_headway)[last], np.asarray(max_acceleration)[last],
                   np.asarray(a_known)[last], driver_valid[last])


def run_tracker(nbh, ground_truth, config, follow) -> tuple[Drivers, np.ndarray]:
    """Estimate through the node's path; return the drivers and the per-row reasons."""
    ch = estimate_characteristics(nbh, config)
    a_known = ch.max_acceleration_std < 0.999 * PRIOR_SD[1]
    return drivers_of(nbh, ground_truth, ch.time_headway, ch.max_acceleration, a_known,
                      ch.validity, follow, ch.idm_valid), ch.validity


def run_window_median(nbh, ground_truth, config, follow, fixed_of=None) -> Drivers:
    """
    Replay per vehicle and take the median of its OK window fits (no memory).

    With ``fixed_of`` (vehicle id -> IdmFixedParameters) each vehicle is estimated with its own
    fixed set and scored by its published driver estimate (pooled fit and memory) instead.
    """
    gap, v_lead, valid = car_following_step(nbh)
    ids = nbh.ids[:, TARGET]
    frames = nbh.frame - nbh.frame.min()
    t = np.zeros(len(nbh))
    a = np.zeros(len(nbh))
    a_known = np.zeros(len(nbh), dtype=bool)
    t_valid = np.zeros(len(nbh), dtype=bool)
    validity = np.zeros(len(nbh), dtype=np.int64)
    per_vehicle = fixed_of is not None
    groups = [np.flatnonzero(ids == v) for v in np.unique(ids)] if per_vehicle else [
        np.arange(len(nbh))]
    for rows in groups:
        vehicles, j = np.unique(ids[rows], return_inverse=True)
        k0 = frames[rows].min()
        k = frames[rows] - k0
        shape = (int(k.max()) + 1, vehicles.size)
        grids = []
        for values in (nbh.v[rows, TARGET], gap[rows], v_lead[rows], valid[rows]):
            grid = np.zeros(shape, dtype=np.asarray(values).dtype)
            grid[k, j] = values
            grids.append(grid)
        present = np.zeros(shape, dtype=bool)
        present[k, j] = True
        cfg = replace(config, fixed=fixed_of(int(vehicles[0]))) if per_vehicle else config
        result = replay(OnlineIdmEstimator(cfg), grids[0], None, grids[1], grids[2], grids[3],
                        present, cfg.window_steps)
        validity[rows] = result.validity[k, j]
        if per_vehicle:
            t[rows] = result.driver[k, j, 0]
            a[rows] = result.driver[k, j, 1]
            a_known[rows] = result.driver_std[k, j, 1] < 0.999 * PRIOR_SD[1]
            t_valid[rows] = result.driver_valid[k, j]
            continue
        ok = result.validity == VALIDITY_OK
        with np.errstate(all='ignore'):
            t_med = np.nanmedian(np.where(ok, result.parameters[..., 0], np.nan), axis=0)
            a_med = np.nanmedian(np.where(ok, result.parameters[..., 1], np.nan), axis=0)
        t[rows] = np.nan_to_num(t_med)[j]
        a[rows] = np.nan_to_num(a_med)[j]
        a_known[rows] = t_valid[rows] = ok.any(axis=0)[j]
    return drivers_of(nbh, ground_truth, t, a, a_known, validity, follow, t_valid)


def figures(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Return median absolute error, Pearson r and the constant guess's median error."""
    if estimate.size < 3:
        return np.nan, np.nan, np.nan
    r = float(np.corrcoef(estimate, truth)[0, 1]) if np.std(estimate) > 0 else 0.0
    return (float(np.median(np.abs(estimate - truth))), r,
            float(np.median(np.abs(np.median(truth) - truth))))


def table_row(name: str, d: Drivers, min_windows: int, follow_s: float) -> str:
    """Format one row: drivers scored, T and a figures, valid shares of the followers."""
    scored = d.scored(min_windows)
    t_fig = figures(d.time_headway[scored], d.truth['T_s'][scored])
    a_sel = scored & d.a_known
    a_fig = figures(d.max_acceleration[a_sel], d.truth['a_mps2'][a_sel])
    followers = d.follow_s >= follow_s
    any_ok = (d.ok_windows[followers] > 0).mean() if followers.any() else np.nan
    share = scored[followers].mean() if followers.any() else np.nan
    return (f'{name:30s} {scored.sum():4d} | {t_fig[0]:6.3f} {t_fig[1]:6.3f} {t_fig[2]:6.3f} | '
            f'{a_sel.sum():4d} {a_fig[0]:6.3f} {a_fig[1]:6.3f} {a_fig[2]:6.3f} | '
            f'{followers.sum():5d} {any_ok:5.2f} {share:6.2f}')


HEADER = (f'{"variant":30s} {"drv":>4s} | {"T medAE":>6s} {"r":>6s} {"const":>6s} | '
          f'{"drv":>4s} {"a medAE":>6s} {"r":>6s} {"const":>6s} | {"foll.":>5s} {"any":>5s} '
          f'{"scored":>6s}')


def plot(d: Drivers, min_windows: int, out: Path, name: str) -> None:
    """Scatter the per-driver T and a estimates against the truth."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    scored = d.scored(min_windows)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, key, est, sel in ((axes[0], 'T_s', d.time_headway, scored),
                              (axes[1], 'a_mps2', d.max_acceleration, scored & d.a_known)):
        ax.scatter(d.truth[key][sel], est[sel], s=8)
        lim = [min(d.truth[key][sel].min(), est[sel].min()),
               max(d.truth[key][sel].max(), est[sel].max())]
        ax.plot(lim, lim, 'k', lw=0.8)
        ax.set_xlabel(f'true {key}')
        ax.set_ylabel(f'estimate {key}')
    fig.tight_layout()
    fig.savefig(out / f'sumo_recovery_{name}.png', dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Simulate the scenarios and seeds, estimate, print the recovery tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--scenarios', default='free,congested')
    parser.add_argument('--seeds', default='11,12')
    parser.add_argument('--minutes', type=float, default=3.0, help='SUMO demand duration')
    parser.add_argument('--min-windows', type=int, default=10)
    parser.add_argument('--follow-s', type=float, default=10.0)
    parser.add_argument('--follow-gap-m', type=float, default=50.0)
    parser.add_argument('--noise', action='store_true', help='AR(1) noise on s and v')
    parser.add_argument('--variants', action='store_true',
                        help='also no clustering, EWMA memory, no pool and window medians')
    parser.add_argument('--refit-period', type=int, default=EstimatorConfig.refit_period,
                        help='refit_period of the default variant')
    parser.add_argument('--refit-periods', default='',
                        help='comma-separated refit_period values to repeat the default with')
    parser.add_argument('--regime-steps', default='',
                        help='comma-separated regime_steps values to repeat the default with')
    parser.add_argument('--nuisance', action='store_true', help='other fixed v0 / s0')
    parser.add_argument('--true-fixed', action='store_true',
                        help='each vehicle alone with its true v0, s0, b (slow)')
    parser.add_argument('--out', type=Path, default=Path('reports/estimator'))
    parser.add_argument('--no-plots', action='store_true')
    args = parser.parse_args(argv)
    base = EstimatorConfig(refit_period=args.refit_period)
    variants = {'GA + eTS, pool + Kalman (default)': base}
    for period in (int(k) for k in args.refit_periods.split(',') if k):
        variants[f'default, refit_period {period}'] = replace(base, refit_period=period)
    for steps in (int(k) for k in args.regime_steps.split(',') if k):
        variants[f'default, regime_steps {steps}'] = replace(base, regime_steps=steps)
    if args.variants:
        variants.update({'GA, no clustering': replace(base, use_clustering=False),
                         'GA + eTS, EWMA memory': replace(base, memory_kind='ewma'),
                         'no pool (pool_steps 0)': replace(base, pool_steps=0)})
    if args.nuisance:
        for v0, s0 in ((25.0, 2.0), (40.0, 2.0), (33.3, 1.0), (33.3, 3.0)):
            variants[f'fixed v0 {v0:g}, s0 {s0:g}'] = replace(
                base, fixed=IdmFixedParameters(v0_mps=v0, s0_m=s0))
    results: dict[str, dict[str, list[Drivers]]] = {}
    for scenario in args.scenarios.split(','):
        for seed in (int(s) for s in args.seeds.split(',')):
            sim = simulate(ScenarioConfig(minutes=args.minutes, seed=seed,
                                          **SCENARIOS[scenario]))
            traj = noisy(sim.trajectories, seed) if args.noise else sim.trajectories
            nbh = build_neighbourhoods(traj, LANE_COUNT)
            follow = follow_seconds(nbh, args.follow_gap_m)
            speed = float(np.median(nbh.v[:, TARGET]))
            print(f'{scenario} seed {seed}: {np.unique(nbh.ids[:, TARGET]).size} vehicles, '
                  f'{len(nbh)} rows, median speed {speed:.1f} m/s', flush=True)
            runs = results.setdefault(scenario, {})
            for name, config in variants.items():
                drivers, validity = run_tracker(nbh, sim.ground_truth, config, follow)
                runs.setdefault(name, []).append(drivers)
                if config is base:
                    codes, counts = np.unique(validity, return_counts=True)
                    print('  window reasons: ' + ', '.join(
                        f'{VALIDITY_NAMES[int(c)]} {n / len(nbh):.2f}'
                        for c, n in zip(codes, counts)))
            if args.variants:
                runs.setdefault('window median (no memory)', []).append(
                    run_window_median(nbh, sim.ground_truth, base, follow))
            if args.true_fixed:
                gt = sim.ground_truth
                row = {int(v): i for i, v in enumerate(gt['vehicle_id'].tolist())}

                def fixed_of(vehicle: int) -> IdmFixedParameters:
                    i = row[vehicle]
                    return IdmFixedParameters(v0_mps=float(gt['v0_mps'][i]),
                                              s0_m=float(gt['s0_m'][i]),
                                              b_mps2=float(gt['b_mps2'][i]))

                runs.setdefault('true v0/s0/b per vehicle', []).append(
                    run_window_median(nbh, gt, base, follow, fixed_of))
    print(f'\nPer driver: estimate at its last frame with a valid T (idm_valid), drivers with '
          f'one and >= {args.min_windows} OK windows; followers: >= {args.follow_s:g} s '
          f'behind a leader < {args.follow_gap_m:g} m, share with any OK window / scored; '
          f'input {"with AR(1) noise" if args.noise else "exact SUMO speeds and positions"}; '
          f'default refit_period {base.refit_period}')
    everything: dict[str, list[Drivers]] = {}
    for scenario, runs in results.items():
        print(f'\n{scenario} (seeds {args.seeds}, {args.minutes:g} min each)\n{HEADER}')
        for name, parts in runs.items():
            joined = Drivers.concatenate(parts)
            everything.setdefault(name, []).append(joined)
            print(table_row(name, joined, args.min_windows, args.follow_s))
            if not args.no_plots and name.endswith('(default)'):
                plot(joined, args.min_windows, args.out, scenario)
    if len(results) > 1:
        print(f'\nall scenarios\n{HEADER}')
        for name, parts in everything.items():
            print(table_row(name, Drivers.concatenate(parts), args.min_windows, args.follow_s))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
