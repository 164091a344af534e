r"""
``evaluate``: score a lane-change model (and the lateral rule) on a user's data.

Model + data -> ``report.md``, ``report.json`` and ``predictions.csv`` (one row per scored
vehicle and frame). Data is any of: an NGSIM ``.txt`` or portal ``.csv`` file, a folder of
CommonRoad scenario files or a ``.tar.xz`` of them, or a bag with ground truth (as written by
``traffic_bag``). Every frame of every vehicle with at least ``--min-steps`` frames of history is
predicted, as the predictor node does (padded windows); rows with an undefined label (the last
3 s of a track, the 3 s before a merge) are left out.

Input modes (``--input``, :mod:`lc_predictor.traffic.causal_kinematics`):

- ``tracker`` (default): what a tracker sends: raw positions and reported speed, the lateral
  speed from the adapter's causal filter. For a bag: its positions and speeds, its lateral speed
  ignored. Nothing depends on later samples.
- ``as-recorded``: the loaders' centred 1.5 s smoothing (sees 0.75 s ahead; older figures). For a
  bag: its messages as they are.

Labels come from the lanes (or the bag's ground-truth topic) and may look ahead. Figures, each
with a 95 % interval from a bootstrap over vehicles (whole vehicles resampled): macro-F1, F1 and
one-vs-rest AUC per class, recall of changes (right side) by time to the crossing (0-1, 1-2,
2-3 s), false-alarm onsets per vehicle-hour of lane keeping, ECE of P(change) = 1 - P(LK), and
the time-to-change error on true changes when the model has that head. The rule baseline
(:mod:`lc_predictor.model.baseline`) is scored beside the model on the same rows and input.

The model's classes are the decision the nodes publish as ``maneuver``: by default the argmax;
with ``--decision alarm`` the causal alarm decision stored beside the model
(:mod:`lc_predictor.model.alarm`, ``<model>.alarm.json``; the nodes' ``alarm_decision:=true``),
run over each vehicle's rows in frame order. The false-alarm onsets and recalls are those of
that decision.

::

    evaluate ../shared/commonroad/commonroad_us101_dev.tar.xz --out reports/eval_dev
    evaluate trajectories-0400-0415.txt --lane-count 6 --input as-recorded
    evaluate bags/sumo_i80_demo --model my_model.pt
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
import json
from pathlib import Path
import sys
from typing import Sequence

from lc_predictor.maneuvers import CLASS_NAMES, LANE_KEEP
from lc_predictor.model import metrics
from lc_predictor.model.alarm import AlarmSettingsError, decide, load_alarm_settings
from lc_predictor.model.dataset import WindowDataset
from lc_predictor.model.evaluate import baseline_prediction, predict_dataset_with_ttlc
from lc_predictor.model.inference import Predictor
from lc_predictor.model.loaded import ModelError
from lc_predictor.traffic.causal_kinematics import (apply_input_mode, check_input_mode,
                                                    DEFAULT_INPUT_MODE, INPUT_MODES)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np

DEFAULT_MODEL = Path(__file__).resolve().parent / 'models' / 'lane_change_lstm.pt'
TTC_EDGES = (0.0, 1.0, 2.0, 3.0)
SOURCE_ID_STRIDE = 1_000_000_000  # bootstrap cluster of vehicle v of source k: k * this + v
CSV_COLUMNS = ('source', 'vehicle', 'frame', 'time_s', 'p_lcl', 'p_lcr', 'p_lk', 'label',
               'time_to_change_s', 'predicted_time_to_change_s')


class EvaluationError(Exception):
    """The data or model cannot be evaluated; the message says why."""


@dataclass
class Source:
    """One table of traffic to score (a file, a recording or a bag)."""

    name: str
    trajectories: Trajectories
    lane_count: int
    labels: object | None = None  # per-row label / time_to_change_s; None: from the lanes


def is_bag(path: Path) -> bool:
    """Return whether a path is a rosbag2 folder or an ``.mcap`` file."""
    return path.suffix == '.mcap' or (path.is_dir() and (path / 'metadata.yaml').exists())


def load_sources(path: Path, input_mode: str, *, lane_count: int = 6,
                 location: str | None = None) -> list[Source]:
    """
    Read the data at ``path`` in ``input_mode``.

    :param path: NGSIM ``.txt``/``.csv``, CommonRoad folder or ``.tar.xz``, or a bag.
    :param input_mode: ``'tracker'`` or ``'as-recorded'``.
    :param lane_count: mainline lanes of NGSIM data and bags (CommonRoad has its own).
    :param location: site of a portal CSV holding several.
    :return: the tables to score.
    :raises EvaluationError: for a missing path or an unknown kind of data.
    """
    check_input_mode(input_mode)
    path = Path(path)
    if not path.exists():
        raise EvaluationError(f'{path}: no such file or folder')
    if is_bag(path):
        from lc_predictor.bag.convert import read_traffic_bag
        traj, labels = read_traffic_bag(path.parent if path.suffix == '.mcap' else path)
        if labels is None:
            raise EvaluationError(f'{path}: the bag has no ground-truth labels topic')
        if input_mode == 'tracker':
            traj = apply_input_mode(traj, 'tracker')
        return [Source(path.name, traj, lane_count, labels)]
    if path.suffix == '.txt':
        from lc_predictor.traffic.ngsim import read_txt
        return [Source(path.name, read_txt(path, input_mode=input_mode), lane_count)]
    if path.suffix == '.csv':
        from lc_predictor.traffic.ngsim import read_export_csv
        traj = read_export_csv(path, location=location, input_mode=input_mode)
        return [Source(path.name, traj, lane_count)]
    if path.name.endswith('.tar.xz') or (path.is_dir() and any(path.glob('*.xml'))):
        from lc_predictor.traffic import commonroad_import
        recordings = (commonroad_import.load_tarball(path, input_mode=input_mode)
                      if path.is_file() else
                      commonroad_import.import_recordings(path, input_mode=input_mode))
        return [Source(r.name, r.trajectories, r.lane_count) for r in recordings]
    raise EvaluationError(f'{path}: not an NGSIM .txt/.csv, a CommonRoad folder or .tar.xz, '
                          f'or a bag')


def build_dataset(sources: list[Source], layout: str, min_steps: int, restart_steps: int,
                  progress: bool = False) -> tuple[WindowDataset, np.ndarray]:
    """
    Return every labelled row's window (lk_stride 1) and each window's source index.

    Vehicle ids of source k are offset by ``k * SOURCE_ID_STRIDE`` (the bootstrap clusters);
    the windows follow the model's window rule (``restart_steps``).
    """
    from lc_predictor.model.sources import dataset_from_trajectories
    from tqdm import tqdm
    parts, owner = [], []
    for k, source in enumerate(tqdm(sources, desc='recordings', disable=not progress,
                                    leave=False)):
        data = dataset_from_trajectories(
            source.trajectories, source.lane_count, layout, lk_stride=1, min_steps=min_steps,
            labels=source.labels, progress=progress and len(sources) == 1,
            description={'source': source.name}, restart_steps=restart_steps)
        if len(data):
            data.vehicle_id = data.vehicle_id + k * SOURCE_ID_STRIDE
            parts.append(data)
            owner.append(np.full(len(data), k))
    if not parts:
        raise EvaluationError(f'no vehicle has {min_steps} frames of history and a label')
    return WindowDataset.concatenate(parts), np.concatenate(owner)


def _interval(metric, cluster: np.ndarray, bootstrap: int, seed: int) -> list[float] | None:
    """Return the bootstrap 95 % interval of a metric, ``None`` without resamples."""
    if not bootstrap:
        return None
    return list(metrics.bootstrap_interval(metric, cluster, n_resamples=bootstrap, seed=seed))


def _false_alarms_per_vehicle(data: WindowDataset, predicted: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the vehicles and their false-alarm onsets and lane-keeping hours."""
    vehicles = np.unique(data.vehicle_id)
    onsets = np.zeros(len(vehicles))
    hours = np.zeros(len(vehicles))
    which = np.searchsorted(vehicles, data.vehicle_id)
    order = np.argsort(which, kind='stable')
    bounds = np.flatnonzero(np.diff(which[order])) + 1
    for rows in np.split(order, bounds):
        fa = metrics.false_alarm_rate(data.vehicle_id[rows], data.end_frame[rows],
                                      data.label[rows], predicted[rows],
                                      stride_frames=data.lk_stride, frame_period_s=FRAME_PERIOD_S)
        onsets[which[rows[0]]], hours[which[rows[0]]] = fa['alarms'], fa['lk_hours']
    return vehicles, onsets, hours


def score_predictions(data: WindowDataset, probabilities: np.ndarray, predicted: np.ndarray,
                      *, predicted_ttc: np.ndarray | None = None, bootstrap: int = 300,
                      seed: int = 0) -> dict:
    """
    Score one predictor's rows, each figure with its vehicle-cluster bootstrap interval.

    :param data: the rows (windows) with truth.
    :param probabilities: (N, 3) [LCL, LCR, LK].
    :param predicted: (N,) predicted classes.
    :param predicted_ttc: (N,) predicted time to change (s), or ``None``.
    :param bootstrap: resamples (0: no intervals).
    :param seed: bootstrap seed (the same resamples for every figure).
    :return: a JSON-ready dict.
    """
    y, cluster = data.label, data.vehicle_id
    ttc = data.time_to_lane_change
    p_change = 1.0 - probabilities[:, LANE_KEEP]
    change = y != LANE_KEEP

    def ci(metric):
        return _interval(metric, cluster, bootstrap, seed)

    scores = metrics.classification_scores(y, predicted)
    out: dict = {'rows': int(len(y)), 'vehicles': int(len(np.unique(cluster))),
                 'support': scores['support'], 'confusion': scores['confusion'],
                 'macro_f1': {'value': scores['macro_f1'], 'ci95': ci(
                     lambda i: metrics.classification_scores(y[i], predicted[i])['macro_f1'])},
                 'classes': {}}
    for c, name in enumerate(CLASS_NAMES):
        out['classes'][name] = {
            'precision': scores['precision'][c], 'recall': scores['recall'][c],
            'f1': {'value': scores['f1'][c], 'ci95': ci(
                lambda i, c=c: metrics.classification_scores(y[i], predicted[i])['f1'][c])},
            'auc': {'value': metrics.roc_auc(probabilities[:, c], y == c), 'ci95': ci(
                lambda i, c=c: metrics.roc_auc(probabilities[i, c], y[i] == c))}}
    out['recall_by_time_to_change'] = []
    for low, high in zip(TTC_EDGES[:-1], TTC_EDGES[1:]):
        inside = change & (ttc > low) & (ttc <= high)
        hit = predicted == y

        def recall(i, inside=inside):
            return float(hit[i][inside[i]].mean()) if inside[i].any() else float('nan')
        out['recall_by_time_to_change'].append({
            'low_s': low, 'high_s': high, 'count': int(inside.sum()),
            'recall': recall(np.arange(len(y))), 'ci95': ci(recall)})
    vehicles, onsets, hours = _false_alarms_per_vehicle(data, predicted)
    per_hour = onsets.sum() / hours.sum() if hours.sum() > 0 else float('nan')
    out['false_alarms'] = {
        'onsets': int(onsets.sum()), 'lane_keeping_hours': float(hours.sum()),
        'per_vehicle_hour': float(per_hour),
        'ci95': _interval(lambda i: onsets[i].sum() / hours[i].sum() if hours[i].sum() > 0
                          else float('nan'), vehicles, bootstrap, seed)}
    out['ece_change'] = {
        'value': metrics.reliability(p_change, change)['ece'],
        'ci95': ci(lambda i: metrics.reliability(p_change[i], change[i])['ece'])}
    if predicted_ttc is not None:
        true = change & (ttc > 0)
        err = predicted_ttc - ttc

        def rmse(i):
            m = true[i]
            return float(np.sqrt(np.mean(err[i][m] ** 2))) if m.any() else float('nan')
        out['time_to_change_rmse_s'] = {'value': rmse(np.arange(len(y))), 'ci95': ci(rmse),
                                        'count': int(true.sum())}
    return out


def write_predictions_csv(path: Path, data: WindowDataset, owner: np.ndarray,
                          sources: list[Source], probabilities: np.ndarray,
                          predicted_ttc: np.ndarray | None) -> None:
    """Write one CSV row per scored (vehicle, frame) (predicted time empty without the head)."""
    vehicle = data.vehicle_id - owner * SOURCE_ID_STRIDE
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        for i in range(len(data)):
            ttc = data.time_to_lane_change[i]
            writer.writerow([
                sources[owner[i]].name, int(vehicle[i]), int(data.end_frame[i]),
                f'{data.end_frame[i] * FRAME_PERIOD_S:.1f}',
                *(f'{p:.5f}' for p in probabilities[i]), CLASS_NAMES[data.label[i]],
                f'{ttc:.1f}' if ttc >= 0 else '',
                '' if predicted_ttc is None else f'{predicted_ttc[i]:.3f}'])


def _fmt(value: float | None) -> str:
    return 'n/a' if value is None or not np.isfinite(value) else f'{value:.3f}'


def _with_ci(entry: dict) -> str:
    ci = entry.get('ci95')
    text = _fmt(entry['value'])
    return text if not ci else f'{text} [{_fmt(ci[0])}-{_fmt(ci[1])}]'


def report_markdown(results: dict) -> str:
    """Return the Markdown report: one column per predictor, 95 % intervals in brackets."""
    names = list(results['predictors'])
    scored = [results['predictors'][n] for n in names]
    lines = ['# Lane-change prediction: evaluation', '',
             f'Data: {results["data"]} ({results["sources"]} recording(s)); model '
             f'{results["model"]}; input mode **{results["input_mode"]}**; model decision: '
             f'{results.get("decision", "argmax")}; '
             f'{scored[0]["rows"]} rows of {scored[0]["vehicles"]} vehicles (support LCL/LCR/LK '
             f'{scored[0]["support"]}), every frame with >= {results["min_steps"]} frames of '
             f'history. Brackets: 95 % bootstrap over vehicles ({results["bootstrap"]} '
             f'resamples).', '',
             '| figure | ' + ' | '.join(names) + ' |', '|---|' + '---|' * len(names)]

    def row(label: str, get) -> None:
        lines.append(f'| {label} | ' + ' | '.join(get(s) for s in scored) + ' |')

    row('macro-F1', lambda s: _with_ci(s['macro_f1']))
    for name in CLASS_NAMES:
        row(f'F1 {name}', lambda s, n=name: _with_ci(s['classes'][n]['f1']))
    for name in CLASS_NAMES:
        row(f'AUC {name}', lambda s, n=name: _with_ci(s['classes'][n]['auc']))
    for k, (low, high) in enumerate(zip(TTC_EDGES[:-1], TTC_EDGES[1:])):
        row(f'recall of changes {low:.0f}-{high:.0f} s before crossing',
            lambda s, k=k: _with_ci({'value': s['recall_by_time_to_change'][k]['recall'],
                                     'ci95': s['recall_by_time_to_change'][k]['ci95']})
            + f' (n={s["recall_by_time_to_change"][k]["count"]})')
    row('false-alarm onsets / vehicle-hour of lane keeping', lambda s: _with_ci(
        {'value': s['false_alarms']['per_vehicle_hour'], 'ci95': s['false_alarms']['ci95']}))
    row('ECE of P(change)', lambda s: _with_ci(s['ece_change']))
    row('time-to-change RMSE on true changes (s)', lambda s: _with_ci(
        s['time_to_change_rmse_s']) if 'time_to_change_rmse_s' in s else 'n/a')
    lines += ['', f'Lane keeping observed: {scored[0]["false_alarms"]["lane_keeping_hours"]:.3f} '
              'vehicle-hours. Per-row predictions: `predictions.csv`.', '']
    return '\n'.join(lines)


def evaluate_data(data_path: Path, out_dir: Path, *, model_path: Path = DEFAULT_MODEL,
                  input_mode: str = DEFAULT_INPUT_MODE, lane_count: int = 6,
                  location: str | None = None, min_steps: int = 10, bootstrap: int = 300,
                  seed: int = 0, progress: bool = False, use_alarm: bool = False) -> dict:
    """
    Score the model and the rule on the data and write report.md, report.json, predictions.csv.

    :param use_alarm: score the model's alarm decision (its ``.alarm.json``) when it has one;
        false: the argmax.

    :return: the figures (what ``report.json`` holds).
    """
    try:
        predictor = Predictor.from_checkpoint(Path(model_path))
    except (ModelError, OSError) as err:
        raise EvaluationError(f'{model_path}: cannot load the model: {err}') from err
    predictor.set_threads(1)
    alarm, decision = None, 'argmax'
    if use_alarm:
        try:
            alarm, decision = load_alarm_settings(Path(model_path))
        except AlarmSettingsError as err:
            raise EvaluationError(str(err)) from err
    sources = load_sources(Path(data_path), input_mode, lane_count=lane_count,
                           location=location)
    data, owner = build_dataset(sources, predictor.loaded.layout, min_steps,
                                predictor.restart_steps, progress)
    data = data.project(predictor.feature_names)
    probabilities, predicted_ttc, _ = predict_dataset_with_ttlc(predictor, data)
    rule_class, rule_p = baseline_prediction(data)
    model_class = decide(data.vehicle_id, data.end_frame, probabilities, alarm)
    results = {'data': str(data_path), 'model': str(model_path), 'input_mode': input_mode,
               'decision': decision, 'alarm': None if alarm is None else alarm.to_dict(),
               'min_steps': min_steps, 'bootstrap': bootstrap, 'sources': len(sources),
               'predictors': {
                   'model': score_predictions(data, probabilities, model_class,
                                              predicted_ttc=predicted_ttc,
                                              bootstrap=bootstrap, seed=seed),
                   'lateral rule': score_predictions(data, rule_p, rule_class,
                                                     bootstrap=bootstrap, seed=seed)}}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'report.md').write_text(report_markdown(results))
    (out_dir / 'report.json').write_text(json.dumps(results, indent=1, default=float) + '\n')
    write_predictions_csv(out_dir / 'predictions.csv', data, owner, sources, probabilities,
                          predicted_ttc)
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Run the evaluation; print the report; exit 1 with one line on bad data or model."""
    parser = argparse.ArgumentParser(
        prog='evaluate', description='Score a lane-change model and the lateral rule on data.')
    parser.add_argument('data', type=Path, help='NGSIM .txt/.csv, CommonRoad folder or .tar.xz, '
                                                'or a bag with ground truth')
    parser.add_argument('--model', type=Path, default=DEFAULT_MODEL)
    parser.add_argument('--input', choices=INPUT_MODES, default=DEFAULT_INPUT_MODE,
                        help='tracker: raw positions, causal lateral speed (default); '
                             'as-recorded: the centred smoothing')
    parser.add_argument('--lane-count', type=int, default=6,
                        help='mainline lanes of NGSIM data or a bag (default 6, I-80)')
    parser.add_argument('--location', help='site of a portal CSV holding several')
    parser.add_argument('--min-steps', type=int, default=10,
                        help='frames of history before a vehicle is predicted (node default)')
    parser.add_argument('--bootstrap', type=int, default=300)
    parser.add_argument('--decision', choices=('argmax', 'alarm'), default='argmax',
                        help="argmax: the nodes' default maneuver; alarm: the causal alarm "
                             'decision stored beside the model (the nodes with '
                             'alarm_decision:=true; the argmax when it has none)')
    parser.add_argument('--out', type=Path, default=Path('reports') / 'evaluate')
    args = parser.parse_args(argv)
    if args.min_steps < 1 or args.bootstrap < 0:
        parser.error('--min-steps must be >= 1 and --bootstrap >= 0')
    try:
        evaluate_data(args.data, args.out, model_path=args.model, input_mode=args.input,
                      lane_count=args.lane_count, location=args.location,
                      min_steps=args.min_steps, bootstrap=args.bootstrap, progress=True,
                      use_alarm=args.decision == 'alarm')
    except (EvaluationError, ValueError) as err:
        print(f'evaluate: {" ".join(str(err).split())}', file=sys.stderr)
        return 1
    print((args.out / 'report.md').read_text())
    print(f'wrote {args.out / "report.md"}, report.json and predictions.csv')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
