r"""
Train, evaluate and ship the lane-change LSTM in one command (``make train``).

Pipeline: simulate ``--sim-seeds`` SUMO runs of ``--minutes`` each (SUMO -> NGSIM export ->
``ngsim.read_txt``), build their window datasets once for the widest layout ``P_C`` with the
node's estimator settings (``EstimatorConfig()``, politeness 0.35, b_safe 4.0, stale after 1 s;
cached in ``.cache/model/datasets``), split the pooled vehicles 75/25 (one split for every
layout), check the split (no vehicle on both sides), train every layout of ``--layouts`` with
every seed of ``--seeds`` on the training vehicles (early stopping on held-out training
vehicles), score all of them and the rule baseline on the test vehicles, compare the
calibration of inverse-frequency class weights with none (``P_A``, first seed), choose the model
to ship, write ``REPORT.md`` + PNGs + checkpoints to ``--out``. Optionally score every model on
the CommonRoad US-101 dev set (``--commonroad-dev``, checks only) and, once for final figures,
on the acceptance set (``--acceptance``); those figures go to ``--out`` only, never to the
shipped report. ``--ship`` copies the chosen checkpoint, its JSON, ``REPORT.md`` and the PNGs
into ``lc_predictor/models/``.

Choice rule: the layout with the highest mean macro-F1 over the seeds on the SUMO test vehicles
(lower mean Brier breaks ties within 0.005); of its seeds, the one with the lowest validation
loss (training vehicles only, so the test set does not pick the seed).

Usage::

    python tools/train_shipped_model.py                     # ~15 min on 2 cores
    python tools/train_shipped_model.py --ship --commonroad-dev
    python tools/train_shipped_model.py --reuse --acceptance   # score saved models once
"""

from __future__ import annotations

import argparse
import copy
import json
import math
from pathlib import Path
import shutil
import sys
import time
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the source tree, not install/

from lc_predictor.maneuvers import CLASS_NAMES, LANE_KEEP, NUM_CLASSES  # noqa: E402
from lc_predictor.model.checkpoint import load_checkpoint, LoadedModel  # noqa: E402
from lc_predictor.model.checkpoint import save_checkpoint  # noqa: E402
from lc_predictor.model.dataset import split_vehicles, WindowDataset  # noqa: E402
from lc_predictor.model.evaluate import baseline_prediction, plot_roc_reliability  # noqa: E402
from lc_predictor.model.evaluate import predict_dataset  # noqa: E402
from lc_predictor.model.evaluate import score  # noqa: E402
from lc_predictor.model.features import layout_features  # noqa: E402
from lc_predictor.model.inference import Predictor  # noqa: E402
from lc_predictor.model.train import train_model, TrainConfig  # noqa: E402
from lc_predictor.shared_data import PROJECT_ROOT  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

MODELS_DIR = PROJECT_ROOT / 'lc_predictor' / 'models'
SHIPPED_NAME = 'lane_change_lstm.pt'
NODE_ESTIMATOR = {'config': 'EstimatorConfig() defaults (population 24, generations 6, '
                            'use_clustering True)',
                  'politeness': 0.35, 'b_safe': 4.0, 'stale_after_s': 1.0}


def _log(message: str) -> None:
    print(f'[{time.strftime("%H:%M:%S")}] {message}', flush=True)


def _ms(values: list[float]) -> str:
    v = np.array(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 'n/a'
    return f'{v.mean():.3f} ± {v.std():.3f}' if v.size > 1 else f'{v[0]:.3f}'


def _f(x: float | None) -> str:
    return 'n/a' if x is None or not np.isfinite(x) else f'{x:.3f}'


def _ci(pair: Sequence[float]) -> str:
    return f'[{_f(pair[0])}, {_f(pair[1])}]'


def build_data(minutes: float, sim_seeds: Sequence[int], ngsim_txt: Path | None = None,
               lane_count: int = 6) -> WindowDataset:
    """Return the pooled ``P_C`` dataset of the SUMO runs, or of an NGSIM file (cached)."""
    from lc_predictor.model.sources import dataset_from_ngsim_txt, dataset_from_sumo
    if ngsim_txt is not None:
        data = dataset_from_ngsim_txt(ngsim_txt, lane_count, 'P_C', progress=True)
        _log(f'{ngsim_txt}: {len(data)} windows (LCL, LCR, LK = {data.class_counts().tolist()})')
        return data
    parts = []
    for seed in sim_seeds:
        started = time.monotonic()
        parts.append(dataset_from_sumo(minutes, seed, 'P_C', progress=False))
        _log(f'SUMO seed {seed}: {len(parts[-1])} windows (LCL, LCR, LK = '
             f'{parts[-1].class_counts().tolist()}), {time.monotonic() - started:.0f} s')
    return WindowDataset.concatenate(parts)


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


def detail_lines(name: str, s: dict) -> list[str]:
    """Return the confusion matrix and bootstrap intervals of one scored model."""
    lines = [f'**{name}**: {s["windows"]} windows of {s["vehicles"]} vehicles.', '',
             '| true \\ predicted | ' + ' | '.join(CLASS_NAMES) + ' |', '|---' * 4 + '|']
    for c in range(NUM_CLASSES):
        lines.append(f'| {CLASS_NAMES[c]} | ' + ' | '.join(str(v) for v in s['confusion'][c])
                     + ' |')
    ci = s.get('ci95')
    if ci:
        lines += ['', f'macro-F1 {_f(s["macro_f1"])} 95 % CI {_ci(ci["macro_f1"])}; recall '
                  + ', '.join(f'{CLASS_NAMES[c]} {_f(s["recall"][c])} '
                              f'{_ci(ci["recall_" + CLASS_NAMES[c]])}' for c in range(3))
                  + ' (cluster bootstrap over vehicles).']
    fa = s['false_alarms']
    lines += ['', f'False alarms: {fa["alarms"]} onsets in {fa["lk_hours"]:.2f} vehicle-hours '
              f'of lane keeping.', '']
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


def prior_corrected(loaded: LoadedModel, lk_stride: int) -> LoadedModel:
    """
    Return a copy whose LK logit is raised by log(lk_stride): calibrated for every frame.

    Training keeps one LK window in ``lk_stride`` but every lane-change window, so the model's
    class prior is that of the sampled windows. The node predicts on every frame, where LK is
    ``lk_stride`` times as frequent; Bayes' rule moves the LK log-odds by log(lk_stride),
    which a constant added to the output bias does exactly (derived from the sampling design,
    not fitted to any evaluation data).
    """
    out = copy.deepcopy(loaded)
    with torch.no_grad():
        out.model.fc.bias[LANE_KEEP] += math.log(lk_stride)
    out.training = dict(out.training, prior_correction={
        'lk_logit_offset': math.log(lk_stride), 'lk_stride': lk_stride,
        'meaning': 'probabilities calibrated for windows at every frame'})
    return out


def score_models(models: dict, data: WindowDataset, bootstrap: int,
                 progress_name: str) -> tuple[dict, dict]:
    """Score every (layout, seed) model and the rule on one dataset."""
    results: dict = {}
    for (layout, seed), loaded in models.items():
        started = time.monotonic()
        p = predict_dataset(Predictor(loaded), data.project(loaded.feature_names))
        first = seed == min(s for (lay, s) in models if lay == layout)
        results.setdefault(layout, []).append(
            score(p, p.argmax(axis=1), data, bootstrap=bootstrap if first else 0, seed=seed))
        _log(f'{progress_name}: scored {layout} seed {seed} '
             f'({time.monotonic() - started:.0f} s)')
    predicted, p = baseline_prediction(data)
    return results, score(p, predicted, data, bootstrap=bootstrap)


def commonroad_report(name: str, recordings: list, models: dict, chosen: tuple[str, int],
                      out: Path, bootstrap: int) -> str:
    """Score every model on CommonRoad recordings; write ``<name>.md`` to ``out`` only."""
    from lc_predictor.model.sources import dataset_from_recordings
    data = dataset_from_recordings(recordings, 'P_C', lk_stride=1, min_steps=10,
                                   progress=False)
    results, baseline = score_models(models, data, bootstrap, name)
    lengths = data.lengths()
    chosen_loaded = models[chosen]
    p = predict_dataset(Predictor(chosen_loaded), data.project(chosen_loaded.feature_names))
    chosen_score = score(p, p.argmax(axis=1), data, bootstrap=bootstrap, seed=0)
    events = sum(int(np.sum(np.asarray(part.get('events', 0))))
                 for part in data.description.get('parts', []))
    lines = [f'# {name} (models trained on SUMO only)', '',
             f'{len(recordings)} recordings, {events} lane-change events, '
             f'{len(np.unique(data.vehicle_id))} vehicles; windows (LCL, LCR, LK) '
             f'{data.class_counts().tolist()}; every LK window kept (stride 1). Windows need '
             f'>= 10 steps of history (the node min_history_steps) and are padded like the '
             f'node does: {int(np.sum(lengths == 30))} of {len(data)} have the full 30 steps, '
             f'median history {int(np.median(lengths))} steps.', '']
    lines += ablation_table(results, baseline, str(data.class_counts().tolist()))
    lines += ['', '### By time to lane change', ''] + ttlc_table(results, baseline) + ['']
    lines += ['### Chosen model and rule, with 95 % bootstrap intervals', '']
    lines += detail_lines(f'LSTM {chosen[0]} seed {chosen[1]}', chosen_score)
    lines += detail_lines('rule', baseline)
    out.mkdir(parents=True, exist_ok=True)
    text = '\n'.join(lines) + '\n'
    (out / f'{name}.md').write_text(text)
    (out / f'{name}.json').write_text(json.dumps(
        {'layouts': results, 'baseline': baseline, 'chosen': chosen_score}, default=float))
    plot_roc_reliability(out / f'{name}_{chosen[0]}.png', f'{chosen[0]} {name}', p, data)
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Run the whole pipeline; print the tables; optionally ship the chosen model."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--minutes', type=float, default=25.0, help='minutes per SUMO run')
    parser.add_argument('--sim-seeds', nargs='+', type=int, default=[0, 1, 2, 3])
    parser.add_argument('--layouts', nargs='+', default=['P_A', 'P_B', 'P_C'])
    parser.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    parser.add_argument('--ngsim-txt', type=Path,
                        help='train on this NGSIM-format .txt (feet, e.g. I-80 '
                             'trajectories-0400-0415.txt) instead of SUMO')
    parser.add_argument('--lane-count', type=int, default=6,
                        help='mainline lanes of --ngsim-txt (I-80: 6)')
    parser.add_argument('--split-seed', type=int, default=0)
    parser.add_argument('--epochs', type=int, default=14)
    parser.add_argument('--epoch-windows', type=int, default=12000,
                        help='training windows drawn per epoch (time budget)')
    parser.add_argument('--val-windows', type=int, default=6000)
    parser.add_argument('--bootstrap', type=int, default=200)
    parser.add_argument('--threads', type=int, default=1)
    parser.add_argument('--no-calibration', action='store_true',
                        help='skip the inverse-class-weight comparison run')
    parser.add_argument('--commonroad-dev', action='store_true',
                        help='also score on the CommonRoad dev set (checks, to --out only)')
    parser.add_argument('--acceptance', action='store_true',
                        help='also score ONCE on the acceptance set (final figures, --out only)')
    parser.add_argument('--reuse', action='store_true',
                        help='load the checkpoints of --out instead of training')
    parser.add_argument('--ship', action='store_true',
                        help=f'copy the chosen model and report into {MODELS_DIR}')
    parser.add_argument('--out', type=Path, default=PROJECT_ROOT / 'reports' / 'train')
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    _log(f'data: {args.ngsim_txt or f"{len(args.sim_seeds)} SUMO runs x {args.minutes:g} min"}')
    data = build_data(args.minutes, args.sim_seeds, args.ngsim_txt, args.lane_count)
    train_mask, test_mask = split_vehicles(data.vehicle_id, 0.75, seed=args.split_seed)
    train, test = data.select(train_mask), data.select(test_mask)
    split = check_split(train, test)
    _log(f'split: {split}')
    config = TrainConfig(epochs=args.epochs, max_epoch_windows=args.epoch_windows,
                         max_val_windows=args.val_windows, threads=args.threads)
    models: dict = {}
    for layout in args.layouts:
        for seed in args.seeds:
            path = out / f'model_{layout}_s{seed}.pt'
            if args.reuse and path.exists():
                models[(layout, seed)] = load_checkpoint(path)
                continue
            t0 = time.monotonic()
            loaded, log = train_model(train.project(layout_features(layout)), layout,
                                      TrainConfig(**dict(vars(config), seed=seed)),
                                      progress=False)
            loaded.training.update(split=split, split_seed=args.split_seed,
                                   estimator=NODE_ESTIMATOR,
                                   seconds=round(time.monotonic() - t0, 1))
            loaded.metrics = {'epochs': log}
            save_checkpoint(path, loaded)
            models[(layout, seed)] = loaded
            _log(f'trained {layout} seed {seed}: best epoch {loaded.training["best_epoch"]} of '
                 f'{len(log)}, val loss {loaded.training["best_val_loss"]:.4f}, '
                 f'{time.monotonic() - t0:.0f} s')
    # choose on the SUMO test vehicles (see the module docstring), then add the
    # every-frame prior-corrected copies of the chosen layout
    results, baseline = score_models(models, test, args.bootstrap, 'SUMO test')
    mean_f1 = {lay: float(np.mean([s['macro_f1'] for s in results[lay]])) for lay in results}
    mean_brier = {lay: float(np.mean([s['brier'] for s in results[lay]])) for lay in results}
    top = max(mean_f1.values())
    near = [lay for lay in results if mean_f1[lay] >= top - 0.005]
    layout = min(near, key=lambda lay: mean_brier[lay])
    seed = min((s for (lay, s) in models if lay == layout),
               key=lambda s: models[(layout, s)].training['best_val_loss'])
    prior_name = f'{layout}+prior'
    prior_models = {(prior_name, s): prior_corrected(models[(layout, s)], data.lk_stride)
                    for s in args.seeds}
    prior_results, _ = score_models(prior_models, test, args.bootstrap, 'SUMO test')
    results.update(prior_results)
    models.update(prior_models)
    for (name, s), loaded in models.items():
        loaded.metrics['sumo_test'] = {key: results[name][args.seeds.index(s)][key] for key in (
            'accuracy', 'macro_f1', 'f1', 'auc', 'brier', 'false_alarms')}

    calibration_lines: list[str] = []
    if not args.no_calibration and 'P_A' in args.layouts:
        path = out / 'model_P_A_inverse_weights.pt'
        cal_seed = args.seeds[0]
        if args.reuse and path.exists():
            weighted = load_checkpoint(path)
        else:
            weighted, _ = train_model(train.project(layout_features('P_A')), 'P_A', TrainConfig(
                **dict(vars(config), seed=cal_seed, class_weighting='inverse')), progress=False)
            save_checkpoint(path, weighted)
        pa_test = test.project(layout_features('P_A'))
        p_w = predict_dataset(Predictor(weighted), pa_test)
        s_w = score(p_w, p_w.argmax(axis=1), test, bootstrap=0)
        s_n = results['P_A'][0]
        p_n = predict_dataset(Predictor(models[('P_A', cal_seed)]), pa_test)
        plot_roc_reliability(out / 'calibration_P_A.png', 'P_A no weights', p_n, test,
                             {'P_A inverse weights': p_w})
        calibration_lines = [
            '| P_A seed %d | Brier | ECE P(change) | macro-F1 | recall LCL | recall LCR '
            '| FA/veh-h |' % cal_seed, '|---' * 7 + '|']
        for name, s in (('inverse class weights (before)', s_w), ('no weights (after)', s_n)):
            calibration_lines.append(
                f'| {name} | {_f(s["brier"])} | {_f(s["reliability_lane_change"]["ece"])} '
                f'| {_f(s["macro_f1"])} | {_f(s["recall"][0])} | {_f(s["recall"][1])} '
                f'| {_f(s["false_alarms"]["per_hour"])} |')
        _log('calibration comparison done')

    chosen = (prior_name, seed)
    reason = (f'{layout}: highest mean macro-F1 on the SUMO test vehicles '
              f'({mean_f1[layout]:.3f}; ' + ', '.join(
                  f'{lay} {mean_f1[lay]:.3f}' for lay in mean_f1 if lay != layout)
              + f'), mean Brier {mean_brier[layout]:.3f}; seed {seed} has the lowest validation '
              f'loss of its seeds (training vehicles only); shipped with the every-frame prior '
              f'correction (LK logit + log {data.lk_stride}) because the node predicts on every '
              f'frame, not on one LK window in {data.lk_stride}.')
    _log(f'chosen: {reason}')

    test_counts = str(test.class_counts().tolist())
    p_chosen = predict_dataset(Predictor(models[chosen]),
                               test.project(models[chosen].feature_names))
    plot_roc_reliability(out / f'roc_reliability_{layout}.png', f'{prior_name} s{seed}',
                         p_chosen, test)
    plot_ttlc(out / 'time_to_lane_change.png', results, baseline)
    plot_roc_reliability(out / 'roc_reliability_rule.png', 'rule', baseline_prediction(test)[1],
                         test)
    source = (f'{args.ngsim_txt.name} (lane count {args.lane_count})' if args.ngsim_txt else
              f'{len(args.sim_seeds)} SUMO runs (seeds {args.sim_seeds}) x {args.minutes:g} min = '
              f'{len(args.sim_seeds) * args.minutes:g} simulated minutes')
    lines = [
        '# Shipped lane-change model: training and SUMO held-out evaluation', '',
        'Generated by `tools/train_shipped_model.py`; every figure is from simulated traffic '
        '(the SUMO I-80-like scenario of the project, read back through the NGSIM loader). '
        'Figures on real data are not kept in the repository.', '',
        f'- Data: {source}; label horizon '
        f'{data.horizon_s} s; LK windows every {data.lk_stride} frames, every lane-change '
        f'window kept.',
        f'- Split by vehicle 75/25 (seed {args.split_seed}), the same for every layout: '
        f'{split["train_vehicles"]} training vehicles {split["train_windows"]}, '
        f'{split["test_vehicles"]} test vehicles {split["test_windows"]} (LCL, LCR, LK); '
        f'no vehicle on both sides (checked); SUMO vehicle ids are offset per run.',
        f'- Estimator: {NODE_ESTIMATOR["config"]}, politeness 0.35, b_safe 4.0 m/s², stale '
        f'after 1.0 s (the settings of the estimator node).',
        f'- Training: LSTM hidden 150, dropout {config.dropout} before the FC layer, AdamW lr '
        f'{config.learning_rate} weight decay {config.weight_decay}, gradient clip '
        f'{config.clip_norm}, batch {config.batch_size}, {config.short_fraction:.0%} of the '
        f'batches cut to a random history of {config.min_history}-30 steps, no class weights, '
        f'up to {args.epochs} epochs of {args.epoch_windows} windows, early stopping (patience '
        f'{config.patience}) on the loss of {int(config.val_fraction * 100)} % held-out training '
        f'vehicles ({args.val_windows} windows). P_C (lateral features) is trained and '
        f'validated with lateral-noise augmentation (offset bias sd {config.lateral_bias_m} m, '
        f'wobble up to {config.lateral_wobble_m} m, lateral-speed noise sd '
        f'{config.lateral_speed_noise_mps} m/s; see `lc_predictor/model/train.py`): SUMO '
        f'vehicles keep their lane exactly on its centre line, real ones do not.', '',
        f'**Shipped: `{SHIPPED_NAME}` = {prior_name} seed {seed}.** {reason}', '',
        '## Ablation on the SUMO test vehicles (mean ± std over training seeds '
        f'{args.seeds})', '']
    lines += ablation_table(results, baseline, test_counts)
    lines += ['', 'FA/veh-h: onsets of a predicted change during true lane keeping per '
              'vehicle-hour of lane keeping. ECE: expected calibration error of '
              'P(change) = 1 - P(LK), 10 bins.', '',
              '## By time to lane change', ''] + ttlc_table(results, baseline)
    lines += ['', '![time to lane change](time_to_lane_change.png)', '']
    if calibration_lines:
        lines += ['## Calibration: class weights before / after', ''] + calibration_lines
        lines += ['', 'Without weights the probabilities are calibrated for windows sampled as '
                  f'in the data (LK every {data.lk_stride} frames); the shipped `+prior` model '
                  'moves them to the every-frame prior of the node.', '',
                  '![calibration](calibration_P_A.png)', '']
    lines += ['`+prior`: the same models with the LK logit raised by log(LK stride) '
              '(calibrated for every frame, as the node runs; on these stride-sampled test '
              'windows it trades change recall for fewer false alarms).', '']
    lines += [
        '## Caveats', '',
        '- Trajectories come through the NGSIM loader, which smooths positions with a centred '
        '1.5 s Savitzky-Golay window: the features of a step see up to 0.75 s of its future. '
        'A causal tracker gives the node its lateral cues later, so the lateral figures (P_C, '
        'rule), above all in the 0-1 s bin, are optimistic.',
        '- In SUMO a lane change is a fixed lateral manoeuvre of the LC2013 model, so within '
        '1 s of the crossing the lateral offset gives it away (P_C 0-1 s recall 1.000); the '
        'useful differences are at 1-3 s.',
        '- P_A and P_B are within their seed spread of each other: on this simulation the '
        'IDM / MOBIL characteristics add little to the relative sensing (SUMO drivers change '
        'lanes by LC2013, not MOBIL).',
        '- The test windows keep one LK window in 10; FA/veh-h counts each such window for 10 '
        'frames. Bootstrap intervals are computed for the first training seed of each layout.',
        '']
    lines += ['## Shipped model in detail', ''] + detail_lines(
        f'LSTM {prior_name} seed {seed}', results[prior_name][args.seeds.index(seed)])
    lines += [f'![ROC and reliability](roc_reliability_{layout}.png)', '', '## Rule baseline',
              ''] + detail_lines('rule', baseline) + [
        '![ROC and reliability rule](roc_reliability_rule.png)', '']
    report = '\n'.join(lines) + '\n'
    (out / 'REPORT.md').write_text(report)
    (out / 'metrics.json').write_text(json.dumps(
        {'layouts': results, 'baseline': baseline, 'chosen': list(chosen), 'reason': reason,
         'split': split}, default=float))
    shipped = models[chosen]
    shipped.training['selection'] = reason
    save_checkpoint(out / SHIPPED_NAME, shipped)
    print(report)

    if args.commonroad_dev:
        from lc_predictor.traffic.commonroad_import import load_dev_set
        print(commonroad_report('commonroad_dev', load_dev_set(), models, chosen, out,
                                args.bootstrap))
    if args.acceptance:
        from lc_predictor.traffic.commonroad_import import load_acceptance_set
        print(commonroad_report('commonroad_acceptance', load_acceptance_set(), models, chosen,
                                out, args.bootstrap))
    if args.ship:
        MODELS_DIR.mkdir(parents=True, exist_ok=True)
        for name in (SHIPPED_NAME, Path(SHIPPED_NAME).with_suffix('.json').name, 'REPORT.md',
                     f'roc_reliability_{layout}.png', 'time_to_lane_change.png',
                     'roc_reliability_rule.png', 'calibration_P_A.png'):
            if (out / name).exists():
                shutil.copy2(out / name, MODELS_DIR / name)
        _log(f'shipped {prior_name} seed {seed} to {MODELS_DIR}')
    _log(f'done in {(time.monotonic() - started) / 60:.1f} min; outputs in {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
