r"""
Evaluate the LSTM predictor and the rule baseline on held-out vehicles: Markdown, PNG, JSON.

For each feature layout (the ablation ``P_A`` vs ``P_B`` vs ``P_C``) the dataset is split by
vehicle 75/25 with one split seed shared by all layouts, a model is trained on the training
vehicles for every training seed, and all models are scored on the same test vehicles. The
first seed's model of each layout gets the full report: confusion matrix, accuracy,
precision / recall / F1, macro-F1 with cluster-bootstrap (by vehicle) 95 % intervals, one-vs-rest
ROC curves and AUC, recall per time-to-lane-change bin (0-1, 1-2, 2-3 s), false alarms per
vehicle-hour of lane keeping, Brier score and a reliability plot. The ablation table gives mean
and standard deviation over the seeds. The Autoware-style rule (:mod:`lc_predictor.model.baseline`)
is scored the same way on the same test windows. Metric definitions: :mod:`.metrics`.

CLI::

    python -m lc_predictor.model.evaluate --ngsim-txt sim/trajectories.txt --lane-count 6 \\
        --out reports/evaluation
    python -m lc_predictor.model.evaluate --synthetic 300 --seeds 0 1 --epochs 10
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time
from typing import Sequence

from lc_predictor.maneuvers import CLASS_NAMES, LANE_KEEP, NUM_CLASSES
from lc_predictor.model import metrics
from lc_predictor.model.baseline import baseline_probabilities
from lc_predictor.model.checkpoint import save_checkpoint
from lc_predictor.model.dataset import split_vehicles, WindowDataset
from lc_predictor.model.features import layout_features
from lc_predictor.model.inference import Predictor
from lc_predictor.model.train import synthetic_dataset, train_model, TrainConfig
from lc_predictor.shared_data import PROJECT_ROOT
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np


def score(probabilities: np.ndarray, predicted: np.ndarray, data: WindowDataset, *,
          bootstrap: int = 300, seed: int = 0) -> dict:
    """
    Score predictions of the windows of a dataset.

    :param probabilities: (N, 3) predicted probabilities.
    :param predicted: (N,) predicted classes.
    :param data: the windows with their truth.
    :param bootstrap: cluster-bootstrap resamples (0 for none).
    :param seed: bootstrap seed.
    :return: a JSON-ready dict of all figures.
    """
    y = data.label
    out = metrics.classification_scores(y, predicted)
    out['auc'] = [metrics.roc_auc(probabilities[:, c], y == c) for c in range(NUM_CLASSES)]
    out['brier'] = metrics.brier_score(probabilities, y)
    out['by_time_to_lane_change'] = metrics.recall_by_time_to_lane_change(
        data.time_to_lane_change, y, predicted)
    for entry, auc_bin in zip(out['by_time_to_lane_change'], metrics.auc_by_time_to_lane_change(
            1.0 - probabilities[:, LANE_KEEP], data.time_to_lane_change, y)):
        entry['auc_change'] = auc_bin['auc']
    out['false_alarms'] = metrics.false_alarm_rate(
        data.vehicle_id, data.end_frame, y, predicted, stride_frames=data.lk_stride,
        frame_period_s=FRAME_PERIOD_S)
    lc = y != LANE_KEEP
    out['reliability_lane_change'] = metrics.reliability(1.0 - probabilities[:, LANE_KEEP], lc)
    out['windows'] = int(len(y))
    out['vehicles'] = int(len(np.unique(data.vehicle_id)))
    if bootstrap:
        def macro_f1(idx: np.ndarray) -> float:
            return metrics.classification_scores(y[idx], predicted[idx])['macro_f1']

        def recall_of(c: int):
            def value(idx: np.ndarray) -> float:
                mask = y[idx] == c
                return float(np.mean(predicted[idx][mask] == c)) if mask.any() else np.nan
            return value

        out['ci95'] = {'macro_f1': metrics.bootstrap_interval(
            macro_f1, data.vehicle_id, n_resamples=bootstrap, seed=seed)}
        for c in range(NUM_CLASSES):
            out['ci95'][f'recall_{CLASS_NAMES[c]}'] = metrics.bootstrap_interval(
                recall_of(c), data.vehicle_id, n_resamples=bootstrap, seed=seed)
    return out


def predict_dataset(predictor: Predictor, data: WindowDataset,
                    batch: int = 4096) -> np.ndarray:
    """
    Return the (N, 3) probabilities of every window, short (padded) windows included.

    :param predictor: the model.
    :param data: windows of the model's layout; ``data.lengths()`` gives their real steps.
    :param batch: windows per forward pass.
    :return: probabilities.
    """
    return predict_dataset_with_ttlc(predictor, data, batch)[0]


def predict_dataset_with_ttlc(predictor: Predictor, data: WindowDataset, batch: int = 4096
                              ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """
    Return the probabilities (N, 3) and, with a TTLC head, expected time and spread (N,).

    Windows are re-cut for the model's window rule (:meth:`WindowDataset.for_rule`) and
    materialised ``batch`` at a time (15 min of NGSIM are a million windows).
    """
    data = data.for_rule(predictor.steps, predictor.restart_steps)
    lengths = data.lengths()
    p = np.zeros((len(data), NUM_CLASSES))
    mean = spread = None
    if predictor.has_ttlc:
        mean, spread = np.zeros(len(data)), np.zeros(len(data))
    for start in range(0, len(data), batch):
        part = slice(start, start + batch)
        full = bool((lengths[part] == data.steps).all())
        length = None if full else lengths[part]
        if mean is None:
            p[part] = predictor.predict(data.windows(part), length)
        else:
            p[part], mean[part], spread[part] = predictor.predict_with_ttlc(
                data.windows(part), length)
    return p, mean, spread


def baseline_prediction(data: WindowDataset) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the rule baseline's classes and probabilities of every window.

    Padded windows repeat their first real row, so the rule's low-pass starts there.
    """
    rows = data.window_rows
    return baseline_probabilities(
        data.row_lateral_offset[rows], data.row_vd[rows],
        data.row_left_lane_exists[rows[:, -1]], data.row_right_lane_exists[rows[:, -1]])


def plot_roc_reliability(path: Path, title: str, p: np.ndarray, data: WindowDataset,
                         extra: dict[str, np.ndarray] | None = None) -> None:
    """Write ROC curves and the reliability of P(change) (optionally of other models)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    fig, (ax_roc, ax_rel) = plt.subplots(1, 2, figsize=(8, 3.6))
    for c in range(NUM_CLASSES):
        positive = data.label == c
        if positive.any() and not positive.all():
            fpr, tpr, _ = metrics.roc_curve(p[:, c], positive)
            ax_roc.plot(fpr, tpr, label=f'{CLASS_NAMES[c]} AUC {metrics.auc(fpr, tpr):.3f}')
    ax_roc.plot([0, 1], [0, 1], 'k:', lw=0.8)
    ax_roc.set(xlabel='false-positive rate', ylabel='true-positive rate', title=f'ROC {title}')
    ax_roc.legend(loc='lower right', fontsize=8)
    ax_rel.plot([0, 1], [0, 1], 'k:', lw=0.8)
    for label, probs in {title: p, **(extra or {})}.items():
        rel = metrics.reliability(1.0 - probs[:, LANE_KEEP], data.label != LANE_KEEP)
        ax_rel.plot(rel['mean_predicted'], rel['observed'], 'o-', ms=3,
                    label=f'{label} ECE {rel["ece"]:.3f}')
    ax_rel.set(xlabel='predicted P(lane change)', ylabel='observed frequency',
               title='reliability', xlim=(0, 1), ylim=(0, 1))
    ax_rel.legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def _plots(out_dir: Path, name: str, probabilities: np.ndarray, data: WindowDataset) -> None:
    """Write the ROC and reliability plots of one predictor to ``out_dir/name.png``."""
    plot_roc_reliability(out_dir / f'{name}.png', name, probabilities, data)


def _fmt(x: float) -> str:
    return 'n/a' if x is None or not np.isfinite(x) else f'{x:.3f}'


def _section(name: str, s: dict) -> list[str]:
    """Return the Markdown lines of one predictor's full report."""
    lines = [f'### {name}', '', f'{s["windows"]} test windows of {s["vehicles"]} vehicles.', '',
             '| true \\ predicted | ' + ' | '.join(CLASS_NAMES) + ' |',
             '|---|' + '---|' * NUM_CLASSES]
    for c in range(NUM_CLASSES):
        lines.append(f'| {CLASS_NAMES[c]} | ' + ' | '.join(str(v) for v in s['confusion'][c])
                     + ' |')
    lines += ['', '| class | precision | recall | F1 | AUC | support |',
              '|---|---|---|---|---|---|']
    for c in range(NUM_CLASSES):
        lines.append(f'| {CLASS_NAMES[c]} | {_fmt(s["precision"][c])} | {_fmt(s["recall"][c])} '
                     f'| {_fmt(s["f1"][c])} | {_fmt(s["auc"][c])} | {s["support"][c]} |')
    ci = s.get('ci95', {})
    lines += ['', f'accuracy {_fmt(s["accuracy"])}, macro-F1 {_fmt(s["macro_f1"])}'
              + (f' (95 % CI {_fmt(ci["macro_f1"][0])}-{_fmt(ci["macro_f1"][1])})' if ci else '')
              + f', Brier {_fmt(s["brier"])}, ECE(lane change) '
              f'{_fmt(s["reliability_lane_change"]["ece"])}', '']
    if ci:
        lines.append('recall 95 % CI (bootstrap over vehicles): ' + ', '.join(
            f'{CLASS_NAMES[c]} {_fmt(ci[f"recall_{CLASS_NAMES[c]}"][0])}-'
            f'{_fmt(ci[f"recall_{CLASS_NAMES[c]}"][1])}' for c in range(NUM_CLASSES)))
        lines.append('')
    lines.append('recall by time to lane change: ' + ', '.join(
        f'{b["low"]:.0f}-{b["high"]:.0f} s {_fmt(b["recall"])} (n={b["count"]})'
        for b in s['by_time_to_lane_change']))
    fa = s['false_alarms']
    lines += ['', f'false alarms: {fa["alarms"]} onsets in {fa["lk_hours"]:.3f} vehicle-hours of '
              f'lane keeping = {_fmt(fa["per_hour"])} per vehicle-hour', '',
              f'![{name}]({name}.png)', '']
    return lines


def evaluate(datasets: dict[str, WindowDataset], seeds: Sequence[int], out_dir: Path, *,
             config: TrainConfig, split_seed: int = 0, bootstrap: int = 300,
             progress: bool = True) -> dict:
    """
    Train and score every layout over the seeds and write report.md, metrics.json and PNGs.

    :param datasets: one dataset per layout name, built from the same source.
    :param seeds: training seeds.
    :param out_dir: output folder.
    :param config: training settings (its seed is replaced by each of ``seeds``).
    :param split_seed: seed of the 75/25 vehicle split shared by all layouts.
    :param bootstrap: bootstrap resamples for the intervals.
    :param progress: show training progress.
    :return: all figures.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict = {'layouts': {}, 'split_seed': split_seed, 'seeds': list(seeds)}
    lines = ['# Lane-change prediction: evaluation', '']
    baseline_data = None
    for layout, data in datasets.items():
        train_mask, test_mask = split_vehicles(data.vehicle_id, 0.75, seed=split_seed)
        train, test = data.select(train_mask), data.select(test_mask)
        if baseline_data is None:
            baseline_data = test
            lines += [f'Training data: {train.class_counts().tolist()} windows (LCL, LCR, LK) of '
                      f'{len(np.unique(train.vehicle_id))} vehicles; test '
                      f'{test.class_counts().tolist()} of {len(np.unique(test.vehicle_id))} '
                      f'vehicles; LK stride {data.lk_stride} frames; horizon {data.horizon_s} s. '
                      f'Source: {data.description}.', '']
        per_seed = []
        for k, seed in enumerate(seeds):
            started = time.monotonic()
            loaded, log = train_model(train, layout, TrainConfig(**dict(
                vars(config), seed=seed)), progress=progress)
            p = Predictor(loaded).predict(test.windows())
            s = score(p, p.argmax(axis=1), test, bootstrap=bootstrap if k == 0 else 0,
                      seed=seed)
            s['train_seconds'] = round(time.monotonic() - started, 1)
            s['best_epoch'] = loaded.training['best_epoch']
            per_seed.append(s)
            if k == 0:
                loaded.metrics = {'test': s, 'epochs': log}
                save_checkpoint(out_dir / f'model_{layout}.pt', loaded)
                _plots(out_dir, layout, p, test)
                lines += _section(f'LSTM {layout} (seed {seed})', per_seed[0])
        results['layouts'][layout] = per_seed
    if baseline_data is not None:
        rows = baseline_data.window_rows
        predicted, p = baseline_probabilities(
            baseline_data.row_lateral_offset[rows], baseline_data.row_vd[rows],
            baseline_data.row_left_lane_exists[rows[:, -1]],
            baseline_data.row_right_lane_exists[rows[:, -1]])
        results['baseline'] = score(p, predicted, baseline_data, bootstrap=bootstrap)
        _plots(out_dir, 'baseline', p, baseline_data)
        lines += _section('Autoware-style rule baseline', results['baseline'])
    lines += ['## Ablation over seeds (mean ± standard deviation)', '',
              '| predictor | seeds | accuracy | macro-F1 | AUC LCL | AUC LCR | AUC LK | Brier '
              '| false alarms / veh-h |', '|---|---|---|---|---|---|---|---|---|']
    for layout, per_seed in results['layouts'].items():
        def ms(values: list[float]) -> str:
            v = np.array(values, dtype=float)
            return f'{np.nanmean(v):.3f} ± {np.nanstd(v):.3f}'
        lines.append(
            f'| LSTM {layout} | {len(per_seed)} | {ms([s["accuracy"] for s in per_seed])} '
            f'| {ms([s["macro_f1"] for s in per_seed])} | '
            + ' | '.join(ms([s['auc'][c] for s in per_seed]) for c in range(NUM_CLASSES))
            + f' | {ms([s["brier"] for s in per_seed])} '
            f'| {ms([s["false_alarms"]["per_hour"] for s in per_seed])} |')
    if 'baseline' in results:
        b = results['baseline']
        lines.append(f'| rule baseline | - | {_fmt(b["accuracy"])} | {_fmt(b["macro_f1"])} | '
                     + ' | '.join(_fmt(b['auc'][c]) for c in range(NUM_CLASSES))
                     + f' | {_fmt(b["brier"])} | {_fmt(b["false_alarms"]["per_hour"])} |')
    (out_dir / 'report.md').write_text('\n'.join(lines) + '\n')
    (out_dir / 'metrics.json').write_text(json.dumps(results, indent=1, default=float) + '\n')
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Build the datasets, train, score and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--ngsim-txt', type=Path, help='NGSIM-format .txt (real or SUMO)')
    source.add_argument('--synthetic', type=int, metavar='N', help='N synthetic vehicles')
    parser.add_argument('--lane-count', type=int, default=6)
    parser.add_argument('--layouts', nargs='+', default=['P_A', 'P_B', 'P_C'])
    parser.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    parser.add_argument('--split-seed', type=int, default=0)
    parser.add_argument('--epochs', type=int, default=TrainConfig.epochs)
    parser.add_argument('--horizon', type=float, default=3.0)
    parser.add_argument('--lk-stride', type=int, default=10)
    parser.add_argument('--bootstrap', type=int, default=300)
    parser.add_argument('--threads', type=int, default=1)
    parser.add_argument('--out', type=Path, default=PROJECT_ROOT / 'reports' / 'evaluation')
    args = parser.parse_args(argv)
    # build the widest layout once (one estimator run) and project the others from it
    superset = 'P_C' if all(set(layout_features(x)) <= set(layout_features('P_C'))
                            for x in args.layouts) else None
    built = {}
    for layout in ([superset] if superset else args.layouts):
        if args.ngsim_txt:
            from lc_predictor.model.sources import dataset_from_ngsim_txt
            built[layout] = dataset_from_ngsim_txt(
                args.ngsim_txt, args.lane_count, layout, horizon_s=args.horizon,
                lk_stride=args.lk_stride)
        else:
            built[layout] = synthetic_dataset(args.synthetic, layout, seed=0,
                                              lk_stride=args.lk_stride)
    datasets = {layout: built[superset].project(layout_features(layout)) if superset
                else built[layout] for layout in args.layouts}
    results = evaluate(datasets, args.seeds, args.out,
                       config=TrainConfig(epochs=args.epochs, threads=args.threads),
                       split_seed=args.split_seed, bootstrap=args.bootstrap)
    report = (args.out / 'report.md').read_text()
    print(report[report.index('## Ablation'):])
    for layout, per_seed in results['layouts'].items():
        s = per_seed[0]
        print(f'{layout} seed {args.seeds[0]}: by time to lane change ' + ', '.join(
            f'{b["low"]:.0f}-{b["high"]:.0f} s {_fmt(b["recall"])} (n={b["count"]})'
            for b in s['by_time_to_lane_change']))
    print(f'wrote {args.out / "report.md"}, metrics.json and PNGs')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
