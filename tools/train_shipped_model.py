r"""
Train, evaluate and ship the lane-change LSTM in one command (``make train``).

Pipeline (every input in ``--input-mode``, default ``tracker``: raw positions and a causal
lateral speed, as a tracker feeds the nodes; labels may look ahead):

1. Data: ``--sim-seeds`` SUMO runs of ``--minutes`` each (``--lateral-model``; SUMO -> NGSIM
   export -> the NGSIM loader -> the estimator stage), the dev recordings, the urban
   recordings (step 3) and (``--acceptance``) the acceptance recordings, built as tasks of one
   process pool of ``--workers`` (longest first) and cached in ``.cache/model/datasets`` under
   every input that changes them (:func:`lc_predictor.model.sources.sumo_dataset_settings`);
   the pooled simulated vehicles are split 75/25 (one split for every layout).
2. Pre-training: every layout of ``--layouts`` with every seed of ``--seeds`` on the simulated
   training vehicles (independent seeded runs, ``--workers`` at a time), with the
   time-to-lane-change head (:mod:`lc_predictor.model.ttlc`);
   early stopping on held-out training vehicles. Scored with the rule on the simulated test
   vehicles (tables of the report). Per layout the seed with the lowest validation loss is kept
   and moved to the every-frame prior (:mod:`lc_predictor.model.prior`).
3. Real data, cross-validation over recordings: the US-101 dev recordings (dev + dev_extra
   merged per recording, :mod:`lc_predictor.traffic.commonroad_sets`), every frame a window
   (>= 10 steps of history, padded like the node). ``--folds`` groups of recordings; for each,
   every pre-trained layout is fine-tuned on the other groups and predicts the held-out one
   (the layout x fold fits run ``--workers`` at a time). Unless ``--no-urban``, every
   fine-tuning set also holds the NGSIM urban recordings (Lankershim, Peachtree; per-lanelet
   import, :mod:`lc_predictor.traffic.commonroad_urban`), which are never scored or used
   for a choice: CV scores stay on the US-101 dev folds. The
   pooled out-of-fold predictions of "<layout> tuned" are scored beside the same layouts
   without fine-tuning ("<layout> sim"), the model shipped before this run ("old") and the rule,
   on the same windows. "Characteristics or not" is read on the two pairs that differ only by
   them: ``P_A`` vs ``P_B`` and ``P_C`` vs ``P_D`` (the pair with the lateral cue: ``P_A`` and
   ``P_B`` collapsed to lane keeping on real data in earlier runs, ``P_C`` did not), each
   with the paired difference of macro-F1 and its paired cluster-bootstrap interval over
   vehicles. ``--learning-curve F ...`` repeats the ``P_C`` fine-tuning CV on a seeded, nested
   share ``F`` of each fold's training recordings and of the urban vehicles, the test folds
   unchanged (data limitation evidence, dev only).
4. Choice: the candidate with the highest CV macro-F1 (lower Brier breaks ties within 0.005);
   a tuned candidate is then fine-tuned once more on all dev (+ urban) recordings. ``--ship``
   replaces ``lc_predictor/models/lane_change_lstm.pt`` only if the choice beats the old
   model's CV macro-F1 on the same windows.
5. ``--acceptance``: scores the chosen model, its layout's simulation-only model, the old model
   and the rule ONCE on the union of both acceptance archives (never used for a choice).

Writes ``REPORT.md`` (+ ``metrics.json``, checkpoints, PNGs of simulated data and
``dev_predictions.npz``, the dev CV predictions the alarm decision is tuned on with
``tools/tune_alarm.py --oof``) to ``--out``
(default ``reports/train/``); ``--ship`` copies the model, its JSON, the report and the
simulation PNGs into ``lc_predictor/models/``. PNGs of real data stay in ``--out``.

Usage::

    python tools/train_shipped_model.py --acceptance --ship    # what shipped the model
    python tools/train_shipped_model.py --reuse                # reuse the pre-trained models
    python tools/train_shipped_model.py --reuse --learning-curve 0.25 0.5 1
    python tools/train_shipped_model.py --no-real              # simulation only

Run time. The log gives the CPU seconds of every pool task and the wall time of every stage.
The run before the pool (serial pre-training and CV, load 10-15 from other jobs) took 50 min:
data 19, pre-training 21, CV + scoring 10. Estimate of the defaults of three layouts (P_A, P_B,
P_C) on two free cores, from CPU seconds measured with small runs (``--minutes 3 --sim-seeds 0
1`` and one 10-min run) and scaled to the default sizes; a pool keeps both cores busy, so wall =
CPU / 2 per stage:

========================  ==========  =========================================================
stage                     wall (min)  how
========================  ==========  =========================================================
data                      2.5         4 x 10-min SUMO runs 58 s CPU each (SUMO + estimator), dev
                                      15 s, urban 30 s (import cached after the first run),
                                      acceptance about 10 s; 0 on a cache hit
pre-training              2.5         5 s CPU per epoch (12000 + 6000 windows) for every layout;
                                      P_C 12 epochs, P_A/P_B 7-9 (early stopping): 280 s CPU
simulation scoring        0.5         6 models on the test vehicles, serial
dev CV                    1.5         12 fine-tuning fits, 91 s CPU without the urban windows
                                      (3-min run), about 150 s CPU with them
dev scoring, final,       1           8 candidates scored with 200 bootstrap draws (2 s each),
acceptance                            one fine-tuning fit, the acceptance scoring
total                     about 8
========================  ==========  =========================================================

Other jobs on the machine stretch every stage by about (load / 2) once the load passes 2: the
small runs above took 2.5-4.5 times their CPU time at load 5-10 (``--minutes 3 --sim-seeds 0
1``: 13.5 min at load 9). ``--seeds 0`` cuts the pre-training by about 40 %, ``--minutes 5``
the data by about 40 %; for this three-layout estimate the 30-minute budget held up to a load
of about 7.

P_D (a default layout since) and ``--learning-curve 0.25 0.5 1``, measured in the shipped run
(``--acceptance --ship --learning-curve 0.25 0.5 1``, load under 1): 13.8 min, so the budget
now holds up to a load of about 4 (13.8 x load / 2 <= 30), data 105 s,
pre-training of the four layouts 457 s, simulation scoring 43 s, cross-validation with the
curve 141 s, dev scoring 62 s, final fine-tuning 9 s, acceptance 10 s. A curve fit draws the
same windows per epoch whatever its share of the recordings, so a small share is not much
faster; fraction 1 is the CV itself, not fitted again.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
from multiprocessing import get_context
from pathlib import Path
import resource
import shutil
import sys
import time
from typing import Any, Callable, Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the source tree, not install/

from lc_predictor.maneuvers import LANE_KEEP, NUM_CLASSES  # noqa: E402
from lc_predictor.model import metrics  # noqa: E402
from lc_predictor.model.checkpoint import load_checkpoint, LoadedModel  # noqa: E402
from lc_predictor.model.checkpoint import ModelError, save_checkpoint  # noqa: E402
from lc_predictor.model.dataset import cached_dataset, split_vehicles  # noqa: E402
from lc_predictor.model.dataset import WINDOW_RESTART_STEPS  # noqa: E402
from lc_predictor.model.dataset import WindowDataset  # noqa: E402
from lc_predictor.model.evaluate import baseline_prediction, plot_roc_reliability  # noqa: E402
from lc_predictor.model.evaluate import predict_dataset_with_ttlc, score  # noqa: E402
from lc_predictor.model.features import has_lateral, layout_features  # noqa: E402
from lc_predictor.model.inference import Predictor  # noqa: E402
from lc_predictor.model.prior import prior_corrected  # noqa: E402
from lc_predictor.model.selection import nested_subset, recall_at_false_alarm_rate  # noqa: E402
from lc_predictor.model.selection import recording_folds, recording_of  # noqa: E402
from lc_predictor.model.sources import estimator_key  # noqa: E402
from lc_predictor.model.train import train_model, TrainConfig  # noqa: E402
from lc_predictor.model.ttlc import ttlc_errors  # noqa: E402
from lc_predictor.shared_data import PROJECT_ROOT  # noqa: E402
from lc_predictor.traffic.sumo_scenario import ScenarioConfig  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

MODELS_DIR = PROJECT_ROOT / 'lc_predictor' / 'models'
SHIPPED_NAME = 'lane_change_lstm.pt'
SIM_PNGS = ('time_to_lane_change.png', 'roc_reliability_sim_rule.png')
# every setting of the nodes' estimator (what the dataset cache keys hold), as a checkpoint's
# training JSON gives it back (tuples as lists), so a loaded model's entry can compare equal
NODE_ESTIMATOR = json.loads(json.dumps(estimator_key(None), sort_keys=True, default=str))
DEV_PREDICTIONS = 'dev_predictions.npz'  # dev rows + CV predictions, for tools/tune_alarm.py
TUNE_LK_STRIDE = 10  # LK windows kept for fine-tuning (then the every-frame prior correction)
LEARNING_CURVE_LAYOUT = 'P_C'  # the layout --learning-curve repeats the fine-tuning CV of
GOAL = {'macro_f1': 0.80, 'recall_0_1': 0.8, 'recall_1_2': 0.6, 'fa_per_hour': 5.0,
        'ece': 0.05, 'ttlc_rmse': 0.7}


def estimator_summary(key: dict) -> str:
    """Return the report's line of the estimator settings a dataset key holds."""
    config = key['config']
    names = ('population', 'generations', 'use_clustering', 'polish_iterations', 'pool_steps',
             'refit_period', 'regime_steps')
    settings = ', '.join(f'{name} {config[name]}' for name in names)
    return (f"EstimatorConfig() defaults ({settings}), politeness {key['politeness']}, b_safe "
            f"{key['b_safe_mps2']} m/s², stale after {key['forget_after_s']} s")


def _log(message: str) -> None:
    print(f'[{time.strftime("%H:%M:%S")}] {message}', flush=True)


def _ms(values: list[float]) -> str:
    v = np.array(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 'n/a'
    return f'{v.mean():.3f} ± {v.std():.3f}' if v.size > 1 else f'{v[0]:.3f}'


def _f(x: float | None, digits: int = 3) -> str:
    return 'n/a' if x is None or not np.isfinite(x) else f'{x:.{digits}f}'


def _ci(pair: Sequence[float] | None, digits: int = 3) -> str:
    return '' if pair is None else f'[{_f(pair[0], digits)}, {_f(pair[1], digits)}]'


def _f_ci(scores: dict) -> str:
    """Return a candidate's macro-F1 with its 95 % interval, if it was bootstrapped."""
    ci = scores.get('ci95', {}).get('macro_f1')
    return _f(scores['macro_f1']) + (f' {_ci(ci)}' if ci else '')


def _cpu_s() -> float:
    """Return the CPU seconds of this process and its finished children (SUMO runs)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


_SHARED: dict[str, Any] = {}  # read-only inputs of the pool tasks, inherited by forked workers


def run_tasks(task: Callable, jobs: Sequence[tuple], workers: int,
              shared: dict[str, Any] | None = None) -> list:
    """
    Return ``task(*job)`` of every job (in job order), in ``workers`` forked processes.

    ``shared`` (datasets, models) is put in :data:`_SHARED` before the fork, so the workers read
    it without pickling; a result is pickled back. Jobs start in list order: longest first
    keeps both cores busy to the end. ``workers <= 1`` runs them here, one after the other.
    """
    _SHARED.clear()
    _SHARED.update(shared or {})
    if workers <= 1 or len(jobs) <= 1:
        return [task(*job) for job in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)),
                             mp_context=get_context('fork')) as pool:
        futures = [pool.submit(task, *job) for job in jobs]
        return [future.result() for future in futures]


def _data_task(kind: str, input_mode: str, minutes: float = 0.0, seed: int = 0,
               lateral_model: str = '') -> tuple[float, Any]:
    """Build one input of the pipeline (a pool task, one torch thread); return (CPU s, result)."""
    started = _cpu_s()
    torch.set_num_threads(1)
    if kind == 'sumo':
        from lc_predictor.model.sources import dataset_from_sumo
        result: Any = dataset_from_sumo(
            minutes, seed, 'P_C', progress=False, input_mode=input_mode,
            scenario=ScenarioConfig(lateral_model=lateral_model))
    elif kind == 'dev':
        result = build_dev_data(input_mode)
    elif kind == 'urban':
        result = build_urban_data(input_mode)
    elif kind == 'acceptance':
        from lc_predictor.model.sources import dataset_from_recordings
        from lc_predictor.traffic.commonroad_sets import load_acceptance_union
        result = dataset_from_recordings(load_acceptance_union(input_mode=input_mode), 'P_C',
                                         lk_stride=1, min_steps=10, progress=False)
    else:
        raise ValueError(f'unknown data task {kind!r}')
    return _cpu_s() - started, result


def build_data(args: argparse.Namespace) -> tuple[WindowDataset, Any, Any, Any]:
    """
    Build the simulated, dev and (with ``--acceptance``) acceptance data on ``--workers`` cores.

    The SUMO runs go first (the longest tasks), then the two real sets, so that both cores stay
    busy. With ``--ngsim-txt`` that file replaces the SUMO runs (built here, cached).

    :return: the pooled ``P_C`` simulated dataset, the dev ``(dataset, recording names)`` or
        ``None`` (``--no-real``; a missing dev archive exits with a clear message), the
        acceptance dataset or ``None``, the urban dataset (fine-tuning only) or ``None``
        (``--no-real``, ``--no-urban``).
    """
    from lc_predictor.model.sources import dataset_from_ngsim_txt
    started = time.monotonic()
    jobs: list[tuple] = []
    if args.ngsim_txt is None:
        jobs += [('sumo', args.input_mode, args.minutes, seed, args.lateral_model)
                 for seed in args.sim_seeds]
    if not args.no_real:
        jobs.append(('dev', args.input_mode))
        if not args.no_urban:
            jobs.append(('urban', args.input_mode))
    if args.acceptance:
        jobs.append(('acceptance', args.input_mode))
    try:
        results = run_tasks(_data_task, jobs, args.workers)
    except FileNotFoundError as error:
        raise SystemExit(f'{error}; --no-real trains on simulation only') from None
    built = {(job[0], job[3] if job[0] == 'sumo' else None): r for job, r in zip(jobs, results)}
    for (kind, seed), (seconds, result) in built.items():
        data = result[0] if kind == 'dev' else result
        _log(f'{kind}{"" if seed is None else f" seed {seed}"}: {len(data)} windows (LCL, LCR, '
             f'LK = {data.class_counts().tolist()}), {seconds:.0f} s CPU')
    if args.ngsim_txt is not None:
        sim = dataset_from_ngsim_txt(args.ngsim_txt, args.lane_count, 'P_C', progress=True,
                                     input_mode=args.input_mode)
        _log(f'{args.ngsim_txt}: {len(sim)} windows (LCL, LCR, LK = '
             f'{sim.class_counts().tolist()})')
    else:
        sim = WindowDataset.concatenate([built[('sumo', seed)][1] for seed in args.sim_seeds])
    _log(f'data ready in {time.monotonic() - started:.0f} s')
    dev = built[('dev', None)][1] if ('dev', None) in built else None
    acceptance = built[('acceptance', None)][1] if ('acceptance', None) in built else None
    urban = built[('urban', None)][1] if ('urban', None) in built else None
    return sim, dev, acceptance, urban


def build_dev_data(input_mode: str) -> tuple[WindowDataset, list[str]]:
    """Return the every-frame ``P_C`` dataset of the US-101 dev recordings and their names."""
    from lc_predictor.model.sources import data_code_version, dataset_from_recordings
    from lc_predictor.traffic.commonroad_sets import DEV_ARCHIVES, load_dev_union
    from lc_predictor.shared_data import shared_file
    recordings = load_dev_union(input_mode=input_mode)
    names = [rec.name for rec in recordings]
    stamps = [f'{p.stat().st_size}_{p.stat().st_mtime_ns}'
              for p in (shared_file(*a) for a in DEV_ARCHIVES)]
    from lc_predictor.traffic.commonroad_import import _CACHE_VERSION as importer_version
    settings = {'kind': 'commonroad_dev_union', 'stamps': stamps, 'input_mode': input_mode,
                'importer': importer_version, 'estimator': estimator_key(None),
                'code': data_code_version(),
                'layout': 'P_C', 'features': list(layout_features('P_C')), 'lk_stride': 1,
                'min_steps': 10, 'restart_steps': WINDOW_RESTART_STEPS, 'recordings': names}
    data = cached_dataset(None, settings, lambda: dataset_from_recordings(
        recordings, 'P_C', lk_stride=1, min_steps=10, progress=False,
        restart_steps=settings['restart_steps']))
    return data, names


URBAN_VEHICLE_ID_OFFSET = 10 ** 12  # urban vehicle ids: above every dev vehicle id


def build_urban_data(input_mode: str) -> WindowDataset:
    """
    Return the every-frame ``P_C`` dataset of the NGSIM urban sets (extra fine-tuning data).

    Per-lanelet import (:mod:`lc_predictor.traffic.commonroad_urban`), one recording per road
    section; vehicle ids offset by :data:`URBAN_VEHICLE_ID_OFFSET`, so they never meet a dev id.
    """
    from lc_predictor.model.sources import data_code_version, dataset_from_recordings
    from lc_predictor.shared_data import shared_file
    from lc_predictor.traffic import commonroad_urban
    recordings = commonroad_urban.load_urban(input_mode=input_mode)
    stamps = [f'{p.stat().st_size}_{p.stat().st_mtime_ns}'
              for p in (shared_file(*a) for a in commonroad_urban.URBAN_TARBALLS)]
    settings = {'kind': 'commonroad_urban', 'stamps': stamps, 'input_mode': input_mode,
                'estimator': estimator_key(None), 'code': data_code_version(), 'layout': 'P_C',
                'features': list(layout_features('P_C')), 'lk_stride': 1, 'min_steps': 10,
                'restart_steps': WINDOW_RESTART_STEPS,
                'recordings': [rec.name for rec in recordings]}
    data = cached_dataset(None, settings, lambda: dataset_from_recordings(
        recordings, 'P_C', lk_stride=1, min_steps=10, progress=False,
        restart_steps=settings['restart_steps']))
    data.vehicle_id = data.vehicle_id + URBAN_VEHICLE_ID_OFFSET
    return data


def with_extra(data: WindowDataset, extra: WindowDataset | None) -> WindowDataset:
    """Return the fine-tuning windows plus the extra (urban) ones in the same layout."""
    if extra is None or len(extra) == 0:
        return data
    return WindowDataset.concatenate([data, extra.project(data.feature_names)])


def check_split(train: WindowDataset, test: WindowDataset) -> dict:
    """Check that no vehicle is on both sides and that labels are not features."""
    shared = set(np.unique(train.vehicle_id).tolist()) & set(np.unique(test.vehicle_id).tolist())
    if shared:
        raise SystemExit(f'{len(shared)} vehicles are in both train and test')
    leaking = [n for n in train.feature_names if 'label' in n or 'lane_change' in n]
    if leaking:
        raise SystemExit(f'label-derived features {leaking}')
    return {'train_vehicles': int(len(np.unique(train.vehicle_id))),
            'test_vehicles': int(len(np.unique(test.vehicle_id))), 'shared_vehicles': 0,
            'train_windows': train.class_counts().tolist(),
            'test_windows': test.class_counts().tolist()}


def ablation_table(results: dict, baseline: dict | None, counts: str) -> list[str]:
    """Return the Markdown lines of the ablation (mean ± std over the seeds)."""
    lines = [f'Windows scored (LCL, LCR, LK): {counts}.', '',
             '| model | seeds | acc | macro-F1 | F1 LCL | F1 LCR | F1 LK | AUC LCL | AUC LCR '
             '| AUC LK | Brier | ECE | FA/veh-h |', '|---' * 13 + '|']
    rows = list(results.items()) + ([('rule', [baseline])] if baseline else [])
    for name, per_seed in rows:
        lines.append(
            f'| {name} | {len(per_seed)} | {_ms([s["accuracy"] for s in per_seed])} '
            f'| {_ms([s["macro_f1"] for s in per_seed])} | '
            + ' | '.join(_ms([s['f1'][c] for s in per_seed]) for c in range(NUM_CLASSES)) + ' | '
            + ' | '.join(_ms([s['auc'][c] for s in per_seed]) for c in range(NUM_CLASSES))
            + f' | {_ms([s["brier"] for s in per_seed])} '
            f'| {_ms([s["reliability_lane_change"]["ece"] for s in per_seed])} '
            f'| {_ms([s["false_alarms"]["per_hour"] for s in per_seed])} |')
    return lines


def ttlc_table(results: dict, baseline: dict | None) -> list[str]:
    """Return recall and AUC(change vs LK) per time-to-lane-change bin."""
    first = next(iter(results.values()))[0]['by_time_to_lane_change']
    head = ' | '.join(f'{b["low"]:.0f}-{b["high"]:.0f} s recall | AUC' for b in first)
    lines = ['| model | ' + head + ' |', '|---' * (1 + 2 * len(first)) + '|']
    rows = list(results.items()) + ([('rule', [baseline])] if baseline else [])
    for name, per_seed in rows:
        cells = []
        for k in range(len(first)):
            cells.append(_ms([s['by_time_to_lane_change'][k]['recall'] for s in per_seed]))
            cells.append(_ms([s['by_time_to_lane_change'][k]['auc_change'] for s in per_seed]))
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Lane-change windows per bin: ' + ', '.join(
        f'{b["low"]:.0f}-{b["high"]:.0f} s n={b["count"]}' for b in first) + '.']
    return lines


def plot_ttlc(path: Path, results: dict, baseline: dict | None) -> None:
    """Write recall and AUC per time-to-lane-change bin of every model (mean over seeds)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    fig, (ax_r, ax_a) = plt.subplots(1, 2, figsize=(8, 3.2))
    rows = list(results.items()) + ([('rule', [baseline])] if baseline else [])
    for name, per_seed in rows:
        bins = per_seed[0]['by_time_to_lane_change']
        x = [(b['low'] + b['high']) / 2 for b in bins]
        for ax, key in ((ax_r, 'recall'), (ax_a, 'auc_change')):
            y = [np.nanmean([s['by_time_to_lane_change'][k][key] for s in per_seed])
                 for k in range(len(bins))]
            ax.plot(x, y, 'o-', label=name)
    ax_r.set(xlabel='time to lane change (s)', ylabel='recall', ylim=(0, 1))
    ax_a.set(xlabel='time to lane change (s)', ylabel='AUC change vs LK', ylim=(0.4, 1))
    ax_r.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def predict_windows(loaded: LoadedModel, data: WindowDataset, batch: int = 4096
                    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Return probabilities (N, 3) and, with a TTLC head, expected TTLC and spread (N,)."""
    return predict_dataset_with_ttlc(Predictor(loaded), data.project(loaded.feature_names),
                                     batch)


def score_real(p: np.ndarray, ttlc: tuple | None, data: WindowDataset, bootstrap: int,
               rule_rate: float | None = None, predicted: np.ndarray | None = None) -> dict:
    """Score one candidate on real windows: classes, calibration, TTLC, recall at rule FA."""
    predicted = p.argmax(axis=1) if predicted is None else predicted
    out = score(p, predicted, data, bootstrap=bootstrap, seed=0)
    if ttlc is not None and ttlc[0] is not None:
        out['ttlc'] = ttlc_errors(ttlc[0], data.time_to_lane_change, data.label, ttlc[1])
    if rule_rate is not None:
        out['at_rule_fa'] = recall_at_false_alarm_rate(p, data, rule_rate)
    return out


def subsample_lane_keeping(data: WindowDataset, stride: int) -> WindowDataset:
    """Return the windows with LK kept every ``stride`` end frames (as in pre-training)."""
    keep = (data.label != LANE_KEEP) | (data.end_frame % stride == 0)
    out = data.select(keep)
    out.lk_stride = int(stride) * int(data.lk_stride)
    return out


def fine_tune(data: WindowDataset, layout: str, initial: LoadedModel,
              config: TrainConfig) -> LoadedModel:
    """
    Fine-tune on every-frame windows: LK subsampled like pre-training, then the prior moved back.

    The initial model is the pre-trained one as trained (one LK window in ``TUNE_LK_STRIDE``);
    fine-tuning keeps that sampling, so the every-frame prior correction of the result is the
    same analytic log(stride) shift (:mod:`lc_predictor.model.prior`).
    """
    tuned, _ = train_model(subsample_lane_keeping(data, TUNE_LK_STRIDE), layout, config,
                           progress=False, initial=initial)
    return prior_corrected(tuned, TUNE_LK_STRIDE)


def fine_tune_config(args: argparse.Namespace, seed: int) -> TrainConfig:
    """Return the fine-tuning settings: real lateral motion, so no lateral-noise augmentation."""
    return TrainConfig(seed=seed, epochs=args.tune_epochs, learning_rate=args.tune_lr,
                       patience=2, max_epoch_windows=args.tune_epoch_windows,
                       lateral_bias_m=0.0, lateral_wobble_m=0.0, lateral_speed_noise_mps=0.0,
                       threads=args.threads)


def training_fraction(data: WindowDataset, fraction: float, seed: int,
                      by_vehicle: bool = False) -> WindowDataset:
    """
    Return the windows of a seeded, nested ``fraction`` of the recordings (all for 1.0).

    ``by_vehicle`` draws vehicles instead: for the urban windows, which are never scored, so a
    recording may be split, and whose few recordings differ too much in lane changes for a
    draw of recordings to keep about ``fraction`` of them.
    """
    if fraction >= 1.0:
        return data
    groups = data.vehicle_id if by_vehicle else recording_of(data.vehicle_id)
    return data.select(nested_subset(groups, fraction, seed))


def _tune_task(layout: str, k: int, fraction: float = 1.0
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, int, float, dict]:
    """
    Fine-tune ``layout`` on all folds but ``k``; predict fold ``k`` (a pool task).

    With ``fraction < 1`` (the learning curve) only a seeded draw of that share of the training
    folds' dev recordings and of the urban vehicles is fine-tuned on
    (:func:`training_fraction`, seed ``--learning-curve-seed``); the held-out fold is unchanged.
    """
    started = _cpu_s()
    dev, fold, args = _SHARED['dev'], _SHARED['fold'], _SHARED['args']
    data = dev.project(layout_features(layout))
    held = fold == k
    seed = args.learning_curve_seed
    train = training_fraction(data.select(~held), fraction, seed)
    urban = _SHARED['urban']
    if urban is not None:
        urban = training_fraction(urban, fraction, seed + 1, by_vehicle=True)
    tuned = fine_tune(with_extra(train, urban), layout, _SHARED['initial'][layout],
                      fine_tune_config(args, k))
    p, mean, spread = predict_windows(tuned, data.select(held))
    used = {'dev_recordings': recording_count(train), 'dev_changes': change_windows(train),
            'urban_changes': change_windows(urban) if urban is not None else 0}
    return p, mean, spread, int(tuned.training['best_epoch']), _cpu_s() - started, used


def recording_count(data: WindowDataset) -> int:
    """Return the number of recordings a dataset's windows come from."""
    return int(len(np.unique(recording_of(data.vehicle_id))))


def change_windows(data: WindowDataset) -> int:
    """Return the number of lane-change (LCL or LCR) windows."""
    return int(np.count_nonzero(data.label != LANE_KEEP))


def cross_validate(dev: WindowDataset, initial: dict, args: argparse.Namespace,
                   urban: WindowDataset | None = None,
                   curve: dict[str, Sequence[float]] | None = None
                   ) -> tuple[dict, dict, dict]:
    """
    Fine-tune every initial model on all folds but one (+ ``urban``) and predict the held-out one.

    The (layout, fraction, fold) fits are independent and seeded: they run on ``--workers``
    cores, with the same results as one after the other. Every layout is fitted on all training
    recordings (fraction 1); ``curve`` adds, per layout, fits on fractions below 1 of them
    (:func:`_tune_task`: the learning curve), the test folds unchanged.

    :return: per (layout, fraction) the pooled out-of-fold (p, ttlc mean, ttlc spread), the best
        epochs of the folds, and the training data each fold used (recordings, change windows).
    """
    fold = recording_folds(dev.vehicle_id, args.folds)
    jobs = [(layout, k, 1.0) for layout in initial for k in range(args.folds)]
    jobs += [(layout, k, float(fraction)) for layout, fractions in (curve or {}).items()
             for fraction in sorted(set(fractions)) if fraction < 1.0
             for k in range(args.folds)]
    results = run_tasks(_tune_task, jobs, args.workers,
                        {'dev': dev, 'fold': fold, 'args': args, 'initial': initial,
                         'urban': urban})
    out, epochs, used = {}, {}, {}
    for (layout, k, fraction), (p_k, mean_k, spread_k, best_epoch, seconds, used_k) in zip(
            jobs, results):
        held = fold == k
        key = (layout, fraction)
        if key not in out:
            out[key] = (np.zeros((len(dev), NUM_CLASSES)), np.zeros(len(dev)),
                        np.zeros(len(dev)))
            epochs[key], used[key] = [], []
        p, mean, spread = out[key]
        p[held] = p_k
        if mean_k is not None:
            mean[held], spread[held] = mean_k, spread_k
        epochs[key].append(best_epoch)
        used[key].append(used_k)
        _log(f'CV {layout}{"" if fraction >= 1.0 else f" fraction {fraction:g}"} fold {k}: '
             f'{int(held.sum())} held-out windows, trained on {used_k}, best epoch '
             f'{best_epoch}, {seconds:.0f} s CPU')
    return out, epochs, used


def write_report(out: Path, args: argparse.Namespace, data: WindowDataset, split: dict,
                 results: dict, sim_rule: dict, dev_scores: dict, dev_counts: str,
                 cv_epochs: dict, chosen: str, acceptance: dict, acc_counts: str,
                 beats_old: bool, unfair: str = '', urban_counts: str = '',
                 comparisons: dict | None = None, curve: list[dict] | None = None) -> str:
    """Write ``REPORT.md`` and ``metrics.json`` to ``out``; return the report."""
    lateral = [lay for lay in args.layouts if has_lateral(layout_features(lay))]
    source = (f'{args.ngsim_txt.name} (lane count {args.lane_count})' if args.ngsim_txt else
              f'{len(args.sim_seeds)} SUMO runs (seeds {args.sim_seeds}) x {args.minutes:g} min')
    lines = [
        '# Shipped lane-change model: training, cross-validation on real traffic, acceptance',
        '', 'Generated by `tools/train_shipped_model.py` '
        f'(`{" ".join(sys.argv[1:]) or "make train"}`). Input mode **{args.input_mode}**'
        + (' (raw positions, reported speed, causal lateral speed: what a tracker gives the '
           'node; labels look ahead)' if args.input_mode == 'tracker' else '') + '. '
        'Real-data figures are numbers only; the data and plots of it stay in `reports/`.', '',
        f'**Shipped: {chosen}** (`{SHIPPED_NAME}`, LSTM 150 with the time-to-lane-change head '
        'over 0.5 s bins). ' + (
            f'Chosen by the highest macro-F1 of the {args.folds}-fold cross-validation over the '
            'US-101 dev recordings' + (
                f'; the previously shipped model ("old") is no bar there: {unfair}.' if unfair
                else '; it beats the previously shipped model there.' if beats_old else
                '; it does NOT beat the previously shipped model there (not shipped by --ship).')
            if dev_scores else 'Simulation only (`--no-real`).'), '']
    if acceptance:
        shipped_name = next(n for n in acceptance if n.endswith('(shipped)'))
        lines += ['## Goal of issue 12 on the acceptance union (scored once)', '']
        lines += goal_lines(acceptance[shipped_name], acceptance['rule'], shipped_name)
        lines += ['', '## Acceptance union (both archives, scored once, never used to choose)',
                  ''] + real_table(acceptance, acc_counts) + ['']
    if dev_scores:
        lines += [f'## Dev cross-validation over recordings ({args.folds} folds)', '',
                  'US-101 dev + dev_extra merged per recording; every frame with >= 10 steps '
                  'of history is a window (padded like the node). "tuned": pre-trained on '
                  f'simulation, fine-tuned on the other folds (LK windows every '
                  f'{TUNE_LK_STRIDE} frames like pre-training, then the every-frame prior '
                  f'correction) '
                  + (f'with the NGSIM urban recordings (Lankershim, Peachtree; per-lanelet '
                     f'import, windows {urban_counts}) added to every fine-tuning set, never '
                     f'scored ' if urban_counts else '')
                  + f'(AdamW lr {args.tune_lr}, up to {args.tune_epochs} epochs of '
                  f'{args.tune_epoch_windows} windows, early stopping on '
                  '20 % of the training-fold vehicles; best epochs '
                  + ', '.join(f'{k} {v}' for k, v in cv_epochs.items()) + '), pooled '
                  'out-of-fold predictions. "sim": the same pre-trained models without '
                  'fine-tuning. "old": the model shipped before this run. 95 % CIs: cluster '
                  'bootstrap over vehicles.', '']
        lines += real_table(dev_scores, dev_counts)
        lines += ['', 'Recall 0-1 / 1-2 / 2-3 s: right-side recall of the lane-change windows '
                  'by time to the crossing. FA/veh-h: onsets of a predicted change during true '
                  'lane keeping per vehicle-hour. ECE: of P(change) = 1 - P(LK), 10 bins. '
                  'TTLC RMSE: expected time of the TTLC head against the true time, on true '
                  'changes. "recall at the rule FA": change recall of the model with its '
                  'P(change) threshold set so that its false-alarm rate is that of the rule.',
                  '']
        lines += characteristics_lines(dev_scores, comparisons or {})
    if curve:
        lines += learning_curve_lines(curve, LEARNING_CURVE_LAYOUT, args)
    lines += [
        '## What limits it', '',
        '- Few real lane changes: the dev recordings hold about 50 events (windows '
        f'{dev_counts or "n/a"}), so fine-tuning moves the model a little and every real-data '
        'figure has a wide interval; cross-validation folds hold 4-5 recordings each.',
        '- Short recordings (mostly 8 s) that start all vehicles at t = 0: most windows have '
        'fewer than 30 steps of history and the neighbourhoods miss vehicles that enter later.',
        '- Tracker input: the lateral speed is a causal filter of raw positions, so the lateral '
        'cue of a change arrives later and noisier than with the centred smoothing of earlier '
        'reports; the 0-1 s recall carries most of the signal, 1-3 s before the crossing the '
        'signal is weak for every model and the rule.',
        '- Decisions are the argmax of probabilities calibrated for every frame (changes are '
        'about 5 % of the frames), which keeps false alarms and ECE low at the price of recall; '
        'a lower P(change) threshold buys recall with false alarms (see the column "recall at '
        'the rule FA").',
        ('- The NGSIM urban arterial sets (Lankershim, Peachtree) only add fine-tuning '
         f'windows ({urban_counts}): a vehicle is seen for a few seconds per multi-lane road '
         'section, so few of their lane changes have the 1 s in both lanes the labels need '
         'and 10 steps of history; arterial traffic (signals, turning lanes), scored nowhere.'
         if urban_counts else '- The NGSIM urban arterial sets (Lankershim, Peachtree) are '
         'not used in this run (`--no-urban`).'),
        '']
    lines += [
        '## Simulation (pre-training)', '',
        f'- Data: {source}, input mode {args.input_mode}; label horizon {data.horizon_s} s; LK '
        f'windows every {data.lk_stride} frames, every lane-change window kept.',
        f'- Split by vehicle 75/25 (seed {args.split_seed}): {split["train_vehicles"]} training '
        f'vehicles {split["train_windows"]}, {split["test_vehicles"]} test vehicles '
        f'{split["test_windows"]} (LCL, LCR, LK); no vehicle on both sides (checked).',
        f'- Estimator: {estimator_summary(NODE_ESTIMATOR)} (the settings of the estimator '
        f'node).',
        f'- Training: LSTM hidden 150 + TTLC head (loss weight {TrainConfig.ttlc_weight}), '
        f'dropout 0.3, AdamW lr 0.001, up to {args.epochs} epochs of {args.epoch_windows} '
        f'windows, early stopping on 20 % held-out training vehicles; '
        + (' and '.join(lateral) + ' with lateral-noise augmentation '
           '(`lc_predictor/model/train.py`)' if lateral else 'no lateral-noise augmentation')
        + f'. Seeds {args.seeds}.', '',
        'As trained (stride-sampled test windows, no prior correction), mean ± std over seeds:',
        '']
    lines += ablation_table(results, sim_rule, str(split['test_windows']))
    lines += ['', '| model | TTLC RMSE (s) | MAE | within ± 1 sd |', '|---|---|---|---|']
    for name, per_seed in results.items():
        lines.append(f'| {name} | {_ms([s["ttlc"]["rmse"] for s in per_seed])} '
                     f'| {_ms([s["ttlc"]["mae"] for s in per_seed])} '
                     f'| {_ms([s["ttlc"].get("within_1sd", np.nan) for s in per_seed])} |')
    lines += ['', '### By time to lane change (simulation)', ''] + ttlc_table(results, sim_rule)
    lines += ['', '![time to lane change](time_to_lane_change.png)', '']
    plot_ttlc(out / 'time_to_lane_change.png', results, sim_rule)
    report = '\n'.join(lines) + '\n'
    (out / 'REPORT.md').write_text(report)
    (out / 'metrics.json').write_text(json.dumps(
        {'simulation': results, 'simulation_rule': sim_rule, 'dev_cv': dev_scores,
         'characteristics': comparisons or {}, 'learning_curve': curve or [],
         'acceptance': acceptance, 'chosen': chosen, 'split': split}, default=float))
    return report


def real_table(scores: dict, counts: str) -> list[str]:
    """Return the Markdown table of candidates scored on real windows."""
    lines = [f'Windows (LCL, LCR, LK): {counts}.', '',
             '| model | macro-F1 [95 % CI] | recall LCL | recall LCR | recall 0-1 s | 1-2 s '
             '| 2-3 s | FA/veh-h | ECE | Brier | TTLC RMSE (s) | recall at the rule FA |',
             '|---' * 12 + '|']
    for name, s in scores.items():
        bins = s['by_time_to_lane_change']
        ttlc = s.get('ttlc')
        at = s.get('at_rule_fa')
        lines.append(
            f'| {name} | {_f_ci(s)} | {_f(s["recall"][0])} | {_f(s["recall"][1])} | '
            + ' | '.join(_f(b['recall']) for b in bins)
            + f' | {_f(s["false_alarms"]["per_hour"], 1)} '
            f'| {_f(s["reliability_lane_change"]["ece"])} | {_f(s["brier"])} '
            f'| {_f(ttlc["rmse"]) if ttlc else "n/a"} '
            f'| {_f(at["recall"]) + " at " + _f(at["fa_per_hour"], 1) if at else "n/a"} |')
    return lines


def goal_lines(s: dict, rule: dict, name: str) -> list[str]:
    """Return the goal of issue 12 against one scored candidate, with the gap to each goal."""
    bins = s['by_time_to_lane_change']
    ttlc = s.get('ttlc', {})
    at = s.get('at_rule_fa', {})
    ci = s.get('ci95', {}).get('macro_f1')
    rows = [  # label, goal, measured, True if higher is better
        ('macro-F1' + (f' (95 % CI {_ci(ci)})' if ci else ''), GOAL['macro_f1'],
         s['macro_f1'], True),
        ('recall of changes 0-1 s before the crossing', GOAL['recall_0_1'], bins[0]['recall'],
         True),
        ('recall of changes 1-2 s before the crossing', GOAL['recall_1_2'], bins[1]['recall'],
         True),
        ('false-alarm onsets per vehicle-hour', GOAL['fa_per_hour'],
         s['false_alarms']['per_hour'], False),
        ('ECE of P(change)', GOAL['ece'], s['reliability_lane_change']['ece'], False),
        ('TTLC RMSE on true changes (s)', GOAL['ttlc_rmse'], ttlc.get('rmse', float('nan')),
         False),
        ('change recall at the rule FA rate '
         f'({_f(rule["false_alarms"]["per_hour"], 1)}/h; rule itself)', rule['change_recall'],
         at.get('recall', float('nan')), True),
    ]
    lines = [f'| {name} | goal | measured | met | short by |', '|---|---|---|---|---|']
    for label, goal, value, higher in rows:
        met = bool(np.isfinite(value)) and (value >= goal if higher else value <= goal)
        gap = abs(value - goal) if np.isfinite(value) and not met else float('nan')
        lines.append(f'| {label} | {"≥" if higher else "≤"} {_f(goal)} | {_f(value)} '
                     f'| {"yes" if met else "no"} | {_f(gap) if not met else ""} |')
    return lines


def change_recall(data: WindowDataset, predicted: np.ndarray) -> float:
    """Return the share of lane-change windows predicted with the right side."""
    lc = data.label != LANE_KEEP
    return float(np.mean(predicted[lc] == data.label[lc])) if lc.any() else float('nan')


# (with, without the characteristics, what both layouts share): pairs of the ablation on real data
CHARACTERISTIC_PAIRS = (('P_A', 'P_B', 'relative sensing'),
                        ('P_C', 'P_D', 'relative sensing + the lateral offset and speed'))


def macro_f1_difference(y: np.ndarray, predicted_a: np.ndarray, predicted_b: np.ndarray,
                        cluster: np.ndarray, bootstrap: int, seed: int = 0) -> dict:
    """
    Return macro-F1 of a minus that of b on the same windows, with a paired bootstrap interval.

    Paired: each resample draws whole vehicles (``cluster``) once and scores both predictions
    on them, so what the two share (which vehicles are in the set) cancels in the difference;
    seed 0 gives the resamples of the candidates' own intervals (:func:`score_real`).

    :return: ``difference`` and, with ``bootstrap`` resamples, its 95 % ``ci95``.
    """
    y, predicted_a, predicted_b = (np.asarray(v) for v in (y, predicted_a, predicted_b))

    def difference(idx: np.ndarray) -> float:
        return (metrics.classification_scores(y[idx], predicted_a[idx])['macro_f1']
                - metrics.classification_scores(y[idx], predicted_b[idx])['macro_f1'])
    out: dict = {'difference': difference(np.arange(len(y)))}
    if bootstrap:
        out['ci95'] = list(metrics.bootstrap_interval(difference, cluster,
                                                      n_resamples=bootstrap, seed=seed))
    return out


def characteristics_comparisons(candidates: dict, data: WindowDataset, bootstrap: int) -> dict:
    """Return the paired macro-F1 difference of each tuned pair of :data:`CHARACTERISTIC_PAIRS`."""
    out = {}
    for with_, without, _ in CHARACTERISTIC_PAIRS:
        a, b = f'{with_} tuned', f'{without} tuned'
        if a in candidates and b in candidates:
            out[f'{with_} vs {without}'] = macro_f1_difference(
                data.label, candidates[a][0].argmax(axis=1), candidates[b][0].argmax(axis=1),
                data.vehicle_id, bootstrap)
    return out


def collapsed(s: dict) -> bool:
    """Return whether a scored candidate predicts (almost) only lane keeping."""
    return max(s['recall'][c] for c in range(NUM_CLASSES) if c != LANE_KEEP) < 0.01


def characteristics_lines(dev_scores: dict, comparisons: dict) -> list[str]:
    """Return the report's "characteristics or not" paragraph of every compared pair."""
    lines = []
    for with_, without, shared in CHARACTERISTIC_PAIRS:
        a, b = dev_scores.get(f'{with_} tuned'), dev_scores.get(f'{without} tuned')
        if not (a and b):
            continue
        text = (f'**{with_} vs {without} on real data** (characteristics or not, both '
                f'{shared}, tuned, out of fold): macro-F1 {_f_ci(a)} vs {_f_ci(b)}')
        gone = [n for n, sc in ((with_, a), (without, b)) if collapsed(sc)]
        diff = comparisons.get(f'{with_} vs {without}')
        if diff:
            text += f'; paired difference {diff["difference"]:+.3f}'
            ci = diff.get('ci95')
            if ci:
                text += (f' {_ci(ci)} (paired cluster bootstrap over vehicles: both scored on '
                         'the same resamples)')
                # an interval of no finite resample (NaN bounds) holds 0 too
                holds_zero = not (ci[0] > 0 or ci[1] < 0)
                # a collapsed layout's difference says nothing of the characteristics (below)
                if holds_zero:
                    text += ': the interval holds 0' + (
                        '' if gone else ', no measurable effect of the characteristics')
                elif not gone:
                    text += (': the characteristics help' if ci[0] > 0
                             else ': the characteristics hurt')
        text += ('; AUC LCL/LCR/LK ' + '/'.join(_f(x) for x in a['auc']) + ' vs '
                 + '/'.join(_f(x) for x in b['auc']) + '.')
        if gone:
            text += (f' {" and ".join(gone)} {"collapse" if len(gone) > 1 else "collapses"} to '
                     'lane keeping (change recall < 0.01): this pair cannot show whether the '
                     'characteristics help.')
        lines += [text, '']
    return lines


def learning_curve_scores(oof: dict, used: dict, layout: str, fractions: Sequence[float],
                          data: WindowDataset, bootstrap: int) -> list[dict]:
    """
    Score the out-of-fold predictions of every training fraction of ``layout``.

    :param oof: per (layout, fraction) the pooled out-of-fold predictions.
    :param used: per (layout, fraction) what each fold trained on (:func:`_tune_task`).
    :return: per fraction (ascending) the training data per fold (mean over folds) and
        :func:`lc_predictor.evaluation_cli.score_predictions` of its predictions.
    """
    from lc_predictor.evaluation_cli import score_predictions
    rows = []
    for fraction in sorted(set(fractions) | {1.0}):
        p = oof[(layout, fraction)][0]
        per_fold = used[(layout, fraction)]
        rows.append({
            'fraction': fraction,
            'per_fold': {key: float(np.mean([u[key] for u in per_fold]))
                         for key in per_fold[0]},
            'scores': score_predictions(data, p, p.argmax(axis=1), bootstrap=bootstrap,
                                        seed=0)})
    return rows


def learning_curve_lines(curve: list[dict], layout: str, args: argparse.Namespace) -> list[str]:
    """Return the report's learning-curve section."""
    lines = [
        f'## Learning curve ({layout} tuned, dev cross-validation)', '',
        f'The {args.folds}-fold cross-validation of "{layout} tuned" repeated with a fraction of '
        "each fold's training recordings: a seeded draw (seed "
        f"{args.learning_curve_seed}) of the training folds' dev recordings and, the same "
        'fraction, of the urban vehicles (never scored, so a recording may be split), nested '
        "(a smaller fraction keeps a subset of a larger one's); the test folds are unchanged, "
        'so every row scores the same out-of-fold windows. Fraction 1 is the cross-validation '
        'above. Dev data only. 95 % CIs: cluster bootstrap over vehicles.', '',
        '| fraction | dev recordings per fold | dev change windows per fold '
        '| urban change windows | macro-F1 [95 % CI] | recall 0-1 s | recall 1-2 s | FA/veh-h |',
        '|---' * 8 + '|']
    for row in curve:
        s, used = row['scores'], row['per_fold']
        bins = s['recall_by_time_to_change']
        lines.append(
            f'| {row["fraction"]:g} | {used["dev_recordings"]:.1f} | {used["dev_changes"]:.0f} '
            f'| {used["urban_changes"]:.0f} '
            f'| {_f(s["macro_f1"]["value"])} {_ci(s["macro_f1"]["ci95"])} '
            f'| {_f(bins[0]["recall"])} {_ci(bins[0]["ci95"])} '
            f'| {_f(bins[1]["recall"])} {_ci(bins[1]["ci95"])} '
            f'| {_f(s["false_alarms"]["per_vehicle_hour"], 1)} '
            f'{_ci(s["false_alarms"]["ci95"], 1)} |')
    return lines + ['']


def score_candidates(candidates: dict, data: WindowDataset, bootstrap: int) -> dict:
    """Score the rule first (its FA rate is the operating point), then every candidate."""
    rule_predicted, rule_p = baseline_prediction(data)
    rule = score_real(rule_p, None, data, bootstrap, predicted=rule_predicted)
    rule['change_recall'] = change_recall(data, rule_predicted)
    scores = {}
    for name, (p, mean, spread) in candidates.items():
        scores[name] = score_real(p, (mean, spread) if mean is not None else None, data,
                                  bootstrap, rule_rate=rule['false_alarms']['per_hour'])
    scores['rule'] = rule
    return scores


def save_dev_predictions(path: Path, dev: WindowDataset, candidates: dict, chosen: str) -> None:
    """
    Write the dev rows and every candidate's dev probabilities (``tools/tune_alarm.py --oof``).

    ``probabilities`` are the chosen candidate's: out-of-fold for a tuned one, never trained on
    dev for a simulation-only one; ``p_<candidate>`` all of them, ``p_rule`` / ``rule_class``
    the lateral rule's. Derived from the dev data: it stays in ``--out`` (not committed).
    """
    rule_class, rule_p = baseline_prediction(dev)
    np.savez_compressed(
        path, vehicle_id=dev.vehicle_id, end_frame=dev.end_frame, label=dev.label,
        time_to_lane_change=dev.time_to_lane_change, lk_stride=dev.lk_stride,
        probabilities=candidates[chosen][0], chosen=chosen, p_rule=rule_p,
        rule_class=rule_class,
        **{f'p_{name.replace(" ", "_")}': c[0] for name, c in candidates.items()})


def _pretrain_task(layout: str, seed: int, config: TrainConfig, path: Path,
                   training: dict) -> tuple[Path, str]:
    """Train one layout x seed on the shared simulated training vehicles; save it (pool task)."""
    t0, cpu = time.monotonic(), _cpu_s()
    loaded, log = train_model(_SHARED['train'].project(layout_features(layout)), layout,
                              TrainConfig(**dict(vars(config), seed=seed)), progress=False)
    loaded.training.update(training, seconds=round(time.monotonic() - t0, 1))
    loaded.metrics = {'epochs': log}
    save_checkpoint(path, loaded)
    return path, (f'pre-trained {layout} seed {seed}: best epoch '
                  f'{loaded.training["best_epoch"]} of {len(log)}, val loss '
                  f'{loaded.training["best_val_loss"]:.4f}, {_cpu_s() - cpu:.0f} s CPU')


def reuse_mismatch(path: Path, training: dict) -> str:
    """
    Return why a pre-trained checkpoint cannot be reused for this run ('' when it can).

    ``--reuse`` keeps a checkpoint of ``--out`` only if it was trained on this run's simulated
    split (the same vehicles and window counts), input mode and estimator settings; the
    training settings (epochs, windows per epoch) are not compared.
    """
    try:
        stored = load_checkpoint(path).training
    except ModelError as error:
        return 'missing' if not Path(path).exists() else f'unreadable: {error}'
    wanted = json.loads(json.dumps(training, sort_keys=True, default=str))
    differ = [key for key in ('split', 'input_mode', 'estimator')
              if stored.get(key) != wanted[key]]
    return f'other {", ".join(differ)}' if differ else ''


def pretrain(args: argparse.Namespace, train: WindowDataset, split: dict, out: Path) -> dict:
    """
    Train (or with ``--reuse`` load) every layout x seed on the simulated training vehicles.

    ``--reuse`` loads a layout x seed from ``--out`` (``model_<layout>_s<seed>.pt``) when
    :func:`reuse_mismatch` finds nothing against it; the data are built (or read from the
    dataset cache) either way, and the fine-tuning CV always runs.

    The runs are independent and seeded: they run on ``--workers`` cores (the layouts with the
    lateral features, the longest, first), with the same results as one after the other.
    """
    config = TrainConfig(epochs=args.epochs, max_epoch_windows=args.epoch_windows,
                         max_val_windows=args.val_windows, threads=args.threads)
    training = {'split': split, 'estimator': NODE_ESTIMATOR, 'input_mode': args.input_mode}
    order = sorted(args.layouts, key=lambda lay: not has_lateral(layout_features(lay)))
    jobs = [(layout, seed, config, out / f'model_{layout}_s{seed}.pt', training)
            for layout in order for seed in args.seeds]
    if args.reuse:
        stale = {job[3]: reuse_mismatch(job[3], training) for job in jobs}
        for path, why in stale.items():
            if why:
                _log(f'--reuse: training {path.name} again ({why})')
        jobs = [job for job in jobs if stale[job[3]]]
    for path, line in run_tasks(_pretrain_task, jobs, args.workers, {'train': train}):
        _log(line)
    return {(layout, seed): load_checkpoint(out / f'model_{layout}_s{seed}.pt')
            for layout in args.layouts for seed in args.seeds}


def sim_scores(models: dict, test: WindowDataset, bootstrap: int) -> tuple[dict, dict]:
    """Score every pre-trained model (as trained, on stride-sampled windows) and the rule."""
    results: dict = {}
    for (layout, seed), loaded in models.items():
        p, mean, spread = predict_windows(loaded, test)
        first = seed == min(s for (lay, s) in models if lay == layout)
        s = score(p, p.argmax(axis=1), test, bootstrap=bootstrap if first else 0, seed=seed)
        if mean is not None:
            s['ttlc'] = ttlc_errors(mean, test.time_to_lane_change, test.label, spread)
        results.setdefault(layout, []).append(s)
    predicted, p = baseline_prediction(test)
    return results, score(p, predicted, test, bootstrap=bootstrap)


def load_old_model() -> LoadedModel | None:
    """Return the model shipped before this run, or ``None`` when it cannot be read."""
    try:
        return load_checkpoint(MODELS_DIR / SHIPPED_NAME)
    except ModelError as error:
        _log(f'old model not scored: {error}')
        return None


def old_model_unfair(old: LoadedModel | None) -> str:
    """
    Return why the old model's dev CV figures are no bar for shipping ('' if they are one).

    A model fine-tuned on all dev recordings is scored in-sample there, and one trained on
    other estimator settings sees other characteristics than the nodes now publish.
    """
    if old is None:
        return ''
    training = old.training or {}
    if str(training.get('selection', '')).endswith('tuned'):
        return 'it was fine-tuned on all dev recordings, so its dev figures are in-sample'
    if training.get('estimator') != NODE_ESTIMATOR:
        return 'it was trained with other estimator settings than the nodes now use'
    return ''


def old_candidate(old: LoadedModel | None, data: WindowDataset) -> dict:
    """Return the old model's predictions of ``data`` (empty if its layout does not fit)."""
    if old is None:
        return {}
    try:
        p, mean, spread = predict_windows(old, data)
    except ValueError as error:  # the old model's features are not in the dataset
        _log(f'old model not scored: {error}')
        return {}
    return {'old': (p, mean, spread)}


def _stage_timer() -> Callable[[str], None]:
    """Return a function that logs the time since its last call (or creation) under a name."""
    last = [time.monotonic()]

    def stage(name: str) -> None:
        now = time.monotonic()
        _log(f'stage {name}: {now - last[0]:.0f} s')
        last[0] = now
    return stage


def main(argv: Sequence[str] | None = None) -> int:
    """Run the whole pipeline; print the report; optionally ship the chosen model."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--input-mode', default='tracker', choices=['tracker', 'as-recorded'])
    parser.add_argument('--minutes', type=float, default=10.0, help='minutes per SUMO run')
    parser.add_argument('--sim-seeds', nargs='+', type=int, default=[0, 1, 2, 3])
    parser.add_argument('--workers', type=int, default=2,
                        help='processes for data building, pre-training and the CV fits')
    parser.add_argument('--lateral-model', default=ScenarioConfig.lateral_model,
                        choices=['lc2013', 'sublane'],
                        help='ScenarioConfig.lateral_model of the SUMO runs')
    parser.add_argument('--layouts', nargs='+', default=['P_A', 'P_B', 'P_C', 'P_D'])
    parser.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    parser.add_argument('--ngsim-txt', type=Path,
                        help='pre-train on this NGSIM-format .txt (feet, e.g. I-80 '
                             'trajectories-0400-0415.txt) instead of SUMO')
    parser.add_argument('--lane-count', type=int, default=6,
                        help='mainline lanes of --ngsim-txt (I-80: 6)')
    parser.add_argument('--split-seed', type=int, default=0)
    parser.add_argument('--epochs', type=int, default=12)
    parser.add_argument('--epoch-windows', type=int, default=12000,
                        help='training windows drawn per epoch (time budget)')
    parser.add_argument('--val-windows', type=int, default=6000)
    parser.add_argument('--folds', type=int, default=4, help='CV groups of dev recordings')
    parser.add_argument('--tune-epochs', type=int, default=8)
    parser.add_argument('--tune-epoch-windows', type=int, default=4000,
                        help='dev windows drawn per fine-tuning epoch (time budget)')
    parser.add_argument('--tune-lr', type=float, default=3e-4)
    parser.add_argument('--no-real', action='store_true',
                        help='simulation only: no dev cross-validation, no fine-tuning')
    parser.add_argument('--no-urban', action='store_true',
                        help='fine-tune without the NGSIM urban recordings')
    parser.add_argument('--learning-curve', nargs='+', type=float, metavar='FRACTION',
                        help=f'also repeat the {LEARNING_CURVE_LAYOUT} fine-tuning CV with these '
                             "fractions of each fold's training recordings (e.g. 0.25 0.5 1; "
                             '1 is the CV itself), test folds unchanged')
    parser.add_argument('--learning-curve-seed', type=int, default=0,
                        help="seed of the draw of the learning curve's training recordings")
    parser.add_argument('--bootstrap', type=int, default=200)
    parser.add_argument('--threads', type=int, default=1)
    parser.add_argument('--acceptance', action='store_true',
                        help='also score ONCE on the acceptance set (final figures)')
    parser.add_argument('--reuse', action='store_true',
                        help="load the pre-trained checkpoints of --out (of this run's "
                             'split, input mode and estimator) instead of training them')
    parser.add_argument('--ship', action='store_true',
                        help=f'copy the chosen model and report into {MODELS_DIR} if it beats '
                             f'the old model on the dev CV')
    parser.add_argument('--out', type=Path, default=PROJECT_ROOT / 'reports' / 'train')
    args = parser.parse_args(argv)
    if args.learning_curve:
        if args.no_real or LEARNING_CURVE_LAYOUT not in args.layouts:
            parser.error(f'--learning-curve needs the dev data and {LEARNING_CURVE_LAYOUT} in '
                         '--layouts')
        if not all(0.0 < f <= 1.0 for f in args.learning_curve):
            parser.error('--learning-curve fractions must be in (0, 1]')
    torch.set_num_threads(args.threads)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    old = load_old_model()  # before anything can replace it
    _log(f'input mode {args.input_mode}; data: '
         f'{args.ngsim_txt or f"{len(args.sim_seeds)} SUMO runs x {args.minutes:g} min"}')
    stage = _stage_timer()
    data, dev_built, acc, urban = build_data(args)
    stage('data')
    train_mask, test_mask = split_vehicles(data.vehicle_id, 0.75, seed=args.split_seed)
    train, test = data.select(train_mask), data.select(test_mask)
    split = check_split(train, test)
    _log(f'split: {split}')
    models = pretrain(args, train, split, out)
    stage('pre-training')
    results, sim_rule = sim_scores(models, test, args.bootstrap)
    best_seed = {lay: min((s for (la, s) in models if la == lay),
                          key=lambda s: models[(lay, s)].training['best_val_loss'])
                 for lay in args.layouts}
    every_frame = {lay: prior_corrected(models[(lay, best_seed[lay])], data.lk_stride)
                   for lay in args.layouts}
    _log('simulation scored; best seeds ' + str(best_seed))
    stage('simulation scoring')

    dev_scores, dev_counts, cv_epochs, chosen_name = {}, '', {}, None
    comparisons, curve = {}, []
    if dev_built is not None:
        dev, rec_names = dev_built
        dev_counts = str(dev.class_counts().tolist())
        _log(f'dev: {len(rec_names)} recordings, {len(dev)} windows {dev_counts}')
        as_trained = {lay: models[(lay, best_seed[lay])] for lay in args.layouts}
        folds_out, folds_epochs, folds_used = cross_validate(
            dev, as_trained, args, urban,
            {LEARNING_CURVE_LAYOUT: args.learning_curve} if args.learning_curve else None)
        cv_epochs = {lay: folds_epochs[(lay, 1.0)] for lay in args.layouts}
        stage('dev cross-validation')
        candidates = {f'{lay} tuned': folds_out[(lay, 1.0)] for lay in args.layouts}
        candidates.update({f'{lay} sim': predict_windows(m, dev)
                           for lay, m in every_frame.items()})
        candidates.update(old_candidate(old, dev))
        dev_scores = score_candidates(candidates, dev, args.bootstrap)
        comparisons = characteristics_comparisons(candidates, dev, args.bootstrap)
        if args.learning_curve:
            curve = learning_curve_scores(folds_out, folds_used, LEARNING_CURVE_LAYOUT,
                                          args.learning_curve, dev, args.bootstrap)
            _log('learning curve: ' + ', '.join(
                f'{row["fraction"]:g} {row["scores"]["macro_f1"]["value"]:.3f}'
                for row in curve))
        ranked = [n for n in dev_scores if n not in ('rule', 'old')]
        top = max(dev_scores[n]['macro_f1'] for n in ranked)
        chosen_name = min((n for n in ranked if dev_scores[n]['macro_f1'] >= top - 0.005),
                          key=lambda n: dev_scores[n]['brier'])
        _log('dev CV: ' + ', '.join(f'{n} {dev_scores[n]["macro_f1"]:.3f}' for n in dev_scores)
             + f'; chosen {chosen_name}')
        save_dev_predictions(out / DEV_PREDICTIONS, dev, candidates, chosen_name)
        stage('dev scoring')
        layout, kind = chosen_name.split(' ')
        if kind == 'tuned':
            config = fine_tune_config(args, 0)
            config.epochs = max(1, int(np.median(cv_epochs[layout])) + 1)
            shipped = fine_tune(with_extra(dev.project(layout_features(layout)), urban),
                                layout, models[(layout, best_seed[layout])], config)
        else:
            shipped = every_frame[layout]
    else:
        layout = max(args.layouts, key=lambda lay: np.mean([s['macro_f1']
                                                            for s in results[lay]]))
        chosen_name, shipped = f'{layout} sim', every_frame[layout]
    shipped.training.update(input_mode=args.input_mode, selection=chosen_name,
                            estimator=NODE_ESTIMATOR, split=split,
                            dev_cv=({k: dev_scores[chosen_name][k] for k in (
                                'macro_f1', 'brier', 'false_alarms', 'ttlc')
                                if k in dev_scores[chosen_name]} if dev_scores else None))
    save_checkpoint(out / SHIPPED_NAME, shipped)
    stage('final fine-tuning')

    acceptance_scores, acc_counts = {}, ''
    if acc is not None:
        acc_counts = str(acc.class_counts().tolist())
        candidates = {f'{chosen_name} (shipped)': predict_windows(shipped, acc)}
        if chosen_name != f'{layout} sim':
            candidates[f'{layout} sim'] = predict_windows(every_frame[layout], acc)
        candidates.update(old_candidate(old, acc))
        acceptance_scores = score_candidates(candidates, acc, args.bootstrap)
        p_acc = candidates[f'{chosen_name} (shipped)'][0]
        plot_roc_reliability(out / 'acceptance_roc_reliability.png', chosen_name, p_acc, acc)
        _log('acceptance scored once')
        stage('acceptance scoring')

    unfair = old_model_unfair(old)
    beats_old = bool(dev_scores) and 'old' in dev_scores and \
        dev_scores[chosen_name]['macro_f1'] > dev_scores['old']['macro_f1']
    if unfair and not beats_old:
        _log(f'the old model is no bar: {unfair}')
    report = write_report(out, args, data, split, results, sim_rule, dev_scores, dev_counts,
                          cv_epochs, chosen_name, acceptance_scores, acc_counts, beats_old,
                          unfair,
                          str(urban.class_counts().tolist()) if urban is not None else '',
                          comparisons, curve)
    print(report)
    if args.ship:
        if dev_scores and 'old' in dev_scores and not beats_old and not unfair:
            _log(f'NOT shipped: {chosen_name} does not beat the old model on the dev CV '
                 f'({dev_scores[chosen_name]["macro_f1"]:.3f} vs '
                 f'{dev_scores["old"]["macro_f1"]:.3f})')
        else:
            for name in (SHIPPED_NAME, Path(SHIPPED_NAME).with_suffix('.json').name,
                         Path(SHIPPED_NAME).with_suffix('.npz').name, 'REPORT.md') + SIM_PNGS:
                if (out / name).exists():
                    shutil.copy2(out / name, MODELS_DIR / name)
            for png in MODELS_DIR.glob('*.png'):  # plots of an earlier report
                if f'({png.name})' not in report:
                    png.unlink()
            _log(f'shipped {chosen_name} to {MODELS_DIR}')
    _log(f'done in {(time.monotonic() - started) / 60:.1f} min; outputs in {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
