r"""
Tune the causal alarm decision (:mod:`lc_predictor.model.alarm`) on the US-101 dev recordings.

Grid over the smoothing time constant and the on / off thresholds of P(change); for each
setting the false-alarm onsets per vehicle-hour of lane keeping and the recall of changes 0-1 and
1-2 s before the crossing (:mod:`lc_predictor.model.metrics`, as ``evaluate`` scores them).
Chosen: the highest recall over 0-2 s with FA/veh-h <= ``--max-fa`` (lowest FA/veh-h when no
setting gets there; ties: higher recall 0-1 s, then fewer onsets). The lateral rule gets the same
decision layer and grid on its probabilities, as the comparison at the same false-alarm rate.

Predictions to tune on, in order of preference:

- ``--oof PATH``: out-of-fold dev CV predictions (an ``.npz`` with ``vehicle_id``,
  ``end_frame``, ``label``, ``time_to_lane_change``, ``lk_stride`` and ``probabilities``);
- ``--model PATH`` (default: the shipped model) run on every dev frame. Caveat: the shipped
  model was fine-tuned on all dev recordings, so its dev figures are in-sample (optimistic);
  ``--also PATH`` adds other models as curves (e.g. a simulation-only model, which never saw
  dev, with ``--also-prior-stride 10``).

Never reads the acceptance archives. Writes ``report.md``, ``grid.json`` and ``tradeoff.png``
to ``--out``; ``--write`` stores the chosen settings beside ``--model``
(``<model>.alarm.json``, with the model's SHA-256)::

    python tools/tune_alarm.py --out reports/alarm_dev --write
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path
import sys
import time
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the source tree, not install/

from lc_predictor.maneuvers import LANE_KEEP  # noqa: E402
from lc_predictor.model import metrics  # noqa: E402
from lc_predictor.model.alarm import AlarmSettings, decide, save_alarm_settings  # noqa: E402
from lc_predictor.shared_data import PROJECT_ROOT  # noqa: E402
from lc_predictor.stages.defaults import DEFAULT_MODEL  # noqa: E402
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S  # noqa: E402
import numpy as np  # noqa: E402

SHIPPED = DEFAULT_MODEL
SMOOTHING_S = (0.0, 0.1, 0.2, 0.3, 0.5, 0.8)
ON_THRESHOLDS = tuple(np.round(np.arange(0.30, 0.951, 0.05), 2)) + (0.97, 0.98, 0.99)
HYSTERESIS = (0.0, 0.05, 0.1, 0.2, 0.3)  # on - off
CONFIRM_FRAMES = (1, 2, 3, 5)


def grid() -> list[AlarmSettings]:
    """Return the settings to try (those whose off threshold is not above 0 left out)."""
    return [AlarmSettings(on_threshold=float(on), off_threshold=float(round(on - gap, 2)),
                          smoothing_s=tau, confirm_frames=k)
            for tau in SMOOTHING_S for on in ON_THRESHOLDS for gap in HYSTERESIS
            for k in CONFIRM_FRAMES if on - gap > 0.0]


def score_decision(table: dict, predicted: np.ndarray) -> dict:
    """Return FA/veh-h, onsets and recall of changes 0-1, 1-2 and 0-2 s of one decision."""
    y, ttc = table['label'], table['time_to_lane_change']
    fa = metrics.false_alarm_rate(table['vehicle_id'], table['end_frame'], y, predicted,
                                  stride_frames=int(table['lk_stride']),
                                  frame_period_s=FRAME_PERIOD_S)
    bins = metrics.recall_by_time_to_lane_change(ttc, y, predicted, edges=(0.0, 1.0, 2.0))
    both = metrics.recall_by_time_to_lane_change(ttc, y, predicted, edges=(0.0, 2.0))[0]
    return {'fa_per_hour': fa['per_hour'], 'onsets': fa['alarms'],
            'lk_hours': fa['lk_hours'], 'recall_0_1': bins[0]['recall'],
            'recall_1_2': bins[1]['recall'], 'recall_0_2': both['recall']}


def sweep(table: dict, probabilities: np.ndarray, settings: list[AlarmSettings],
          own: np.ndarray | None = None) -> list[dict]:
    """
    Score the predictor's own decision and every setting of the grid on its probabilities.

    :param own: (N,) the predictor's own classes (the rule's); None: the argmax.
    """
    own = probabilities.argmax(axis=1) if own is None else own
    rows = [dict(score_decision(table, own), settings=None)]
    for s in settings:
        predicted = decide(table['vehicle_id'], table['end_frame'], probabilities, s)
        rows.append(dict(score_decision(table, predicted), settings=s.to_dict()))
    return rows


def choose(rows: list[dict], max_fa: float) -> dict:
    """Return the best row: max recall 0-2 s within ``max_fa``, else the fewest false alarms."""
    tuned = [r for r in rows if r['settings'] is not None]
    within = [r for r in tuned if r['fa_per_hour'] <= max_fa]
    if within:
        return max(within, key=lambda r: (r['recall_0_2'], r['recall_0_1'], -r['onsets']))
    return min(tuned, key=lambda r: (r['fa_per_hour'], -r['recall_0_2']))


def frontier(rows: list[dict]) -> list[dict]:
    """Return the settings no other beats on both FA/veh-h and recall 0-2 s, by FA rate."""
    tuned = sorted((r for r in rows if r['settings'] is not None),
                   key=lambda r: (r['fa_per_hour'], -r['recall_0_2']))
    out, best = [], -1.0
    for r in tuned:
        if r['recall_0_2'] > best:
            out.append(r)
            best = r['recall_0_2']
    return out


def recall_at(rows: list[dict], fa: float) -> dict | None:
    """Return the best setting of a sweep within ``fa`` FA/veh-h (None: none)."""
    within = [r for r in rows if r['settings'] is not None and r['fa_per_hour'] <= fa]
    return max(within, key=lambda r: r['recall_0_2']) if within else None


def _load_train_tool():
    """Import the training tool (its dev data builder and windowed prediction)."""
    path = PROJECT_ROOT / 'tools' / 'train_shipped_model.py'
    spec = importlib.util.spec_from_file_location('train_shipped_model', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _relative(path: Path) -> str:
    """Return a path relative to the project when it is inside it (no machine paths stored)."""
    try:
        return str(Path(path).resolve().relative_to(PROJECT_ROOT))
    except ValueError:
        return str(path)


def dev_table(args: argparse.Namespace) -> tuple[dict, dict[str, tuple], str]:
    """Return the dev rows, each predictor's (probabilities, own classes) and their source."""
    if args.oof is not None:
        z = np.load(args.oof)
        table = {k: z[k] for k in ('vehicle_id', 'end_frame', 'label', 'time_to_lane_change')}
        table['lk_stride'] = int(z['lk_stride'])
        found = {'model (OOF)': (z['probabilities'], None)}
        if 'p_rule' in z:
            found['lateral rule'] = (z['p_rule'], z['rule_class'] if 'rule_class' in z else None)
        return table, found, f'out-of-fold dev CV predictions {_relative(args.oof)}'
    import torch
    from lc_predictor.model.checkpoint import load_checkpoint
    from lc_predictor.model.evaluate import baseline_prediction
    from lc_predictor.model.prior import prior_corrected
    torch.set_num_threads(1)
    tool = _load_train_tool()
    data, _ = tool.build_dev_data(args.input_mode)
    table = {'vehicle_id': data.vehicle_id, 'end_frame': data.end_frame, 'label': data.label,
             'time_to_lane_change': data.time_to_lane_change, 'lk_stride': data.lk_stride}
    found = {'model': (tool.predict_windows(load_checkpoint(args.model), data)[0], None)}
    for path in args.also:
        extra = load_checkpoint(path)
        if args.also_prior_stride > 1:
            extra = prior_corrected(extra, args.also_prior_stride)
        found[f'{Path(path).stem}'] = (tool.predict_windows(extra, data)[0], None)
    rule_class, rule_p = baseline_prediction(data)
    found['lateral rule'] = (rule_p, rule_class)
    source = (f'{_relative(args.model)} run on every dev frame (in-sample when the model was '
              f'fine-tuned on dev, as the shipped one)')
    return table, found, source


def _fmt(x: float | None) -> str:
    return 'n/a' if x is None or not np.isfinite(x) else f'{x:.3f}'


def _setting(s: dict | None) -> str:
    if s is None:
        return 'as is'
    return (f'EMA {s["smoothing_s"]:g} s, on {s["on_threshold"]:.2f}, '
            f'off {s["off_threshold"]:.2f}, {s["confirm_frames"]} frame(s)')


def _row(name: str, r: dict) -> str:
    return (f'| {name} | {_setting(r["settings"])} | {_fmt(r["fa_per_hour"])} ({r["onsets"]}) '
            f'| {_fmt(r["recall_0_1"])} | {_fmt(r["recall_1_2"])} | {_fmt(r["recall_0_2"])} |')


def report(results: dict, source: str, max_fa: float, counts: dict) -> str:
    """Return the Markdown report: chosen settings, argmax, frontier of every predictor."""
    head = ['| predictor | decision | FA/veh-h (onsets) | recall 0-1 s | recall 1-2 s '
            '| recall 0-2 s |', '|---|---|---|---|---|---|']
    lines = ['# Alarm decision tuned on the US-101 dev recordings', '',
             f'Predictions: {source}. Input mode tracker. {counts["rows"]} rows of '
             f'{counts["vehicles"]} vehicles, {counts["lk_hours"]:.3f} vehicle-hours of lane '
             f'keeping (one onset = {1 / counts["lk_hours"]:.1f} FA/veh-h), '
             f'{counts["change_0_1"]} / {counts["change_1_2"]} change rows 0-1 / 1-2 s before '
             f'the crossing. Target FA/veh-h <= {max_fa:g}; chosen: the highest recall 0-2 s '
             'within it. "As is": the argmax (the rule: its own classes).', '',
             '## Chosen and as is', ''] + head
    for name, r in results.items():
        lines.append(_row(f'{name} as is', r['rows'][0]))
        lines.append(_row(f'{name} chosen', r['chosen']))
    lines += ['', '## Recall at the same false-alarm rate', '', '| FA/veh-h <= | '
              + ' | '.join(f'{n} recall 0-1 / 1-2 s' for n in results) + ' |',
              '|---|' + '---|' * len(results)]
    for fa in (2.0, 5.0, 10.0, 20.0, 40.0, 80.0):
        cells = []
        for r in results.values():
            best = recall_at(r['rows'], fa)
            cells.append('none' if best is None else
                         f'{_fmt(best["recall_0_1"])} / {_fmt(best["recall_1_2"])}')
        lines.append(f'| {fa:g} | ' + ' | '.join(cells) + ' |')
    for name, r in results.items():
        lines += ['', f'## Trade-off curve: {name} (settings no other beats on both)', ''] + head
        lines += [_row(name, f) for f in r['frontier']]
    lines += ['', '![trade-off](tradeoff.png)', '']
    return '\n'.join(lines)


def plot(path: Path, results: dict) -> None:
    """Write FA/veh-h against recall 0-1 and 1-2 s of every predictor's frontier."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for name, r in results.items():
        fa = [max(f['fa_per_hour'], 0.5) for f in r['frontier']]
        for ax, key in zip(axes, ('recall_0_1', 'recall_1_2')):
            line, = ax.plot(fa, [f[key] for f in r['frontier']], '.-', label=name)
            argmax = r['rows'][0]
            ax.plot([max(argmax['fa_per_hour'], 0.5)], [argmax[key]], 'x',
                    color=line.get_color())
    for ax, title in zip(axes, ('0-1 s before the crossing', '1-2 s before the crossing')):
        ax.set(xscale='log', xlabel='false-alarm onsets / vehicle-hour (dev)', title=title,
               ylim=(0, 1))
        ax.axvline(5.0, color='k', lw=0.6, ls=':')
    axes[0].set_ylabel('recall of changes')
    axes[0].legend(fontsize=8, title='x: as is', title_fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Sweep, choose, report; optionally store the chosen settings beside the model."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--oof', type=Path, help='out-of-fold dev predictions (.npz)')
    parser.add_argument('--model', type=Path, default=SHIPPED)
    parser.add_argument('--also', type=Path, nargs='*', default=[],
                        help='more models scored on dev as curves (never chosen from)')
    parser.add_argument('--also-prior-stride', type=int, default=1,
                        help='every-frame prior correction of --also models (a pre-trained '
                             'model: its LK stride, 10)')
    parser.add_argument('--input-mode', default='tracker', choices=['tracker', 'as-recorded'])
    parser.add_argument('--max-fa', type=float, default=5.0,
                        help='false-alarm onsets per vehicle-hour allowed')
    parser.add_argument('--out', type=Path, default=PROJECT_ROOT / 'reports' / 'alarm_dev')
    parser.add_argument('--write', action='store_true',
                        help='store the chosen settings beside --model')
    args = parser.parse_args(argv)
    started = time.monotonic()
    table, found, source = dev_table(args)
    settings = grid()
    results = {}
    for name, (p, own) in found.items():
        rows = sweep(table, p, settings, own)
        results[name] = {'rows': rows, 'chosen': choose(rows, args.max_fa),
                         'frontier': frontier(rows)}
        print(f'{name}: {len(rows)} decisions scored, {time.monotonic() - started:.0f} s',
              flush=True)
    y, ttc = table['label'], table['time_to_lane_change']
    change = y != LANE_KEEP
    counts = {'rows': int(len(y)), 'vehicles': int(len(np.unique(table['vehicle_id']))),
              'lk_hours': results[next(iter(results))]['rows'][0]['lk_hours'],
              'change_0_1': int(np.sum(change & (ttc > 0) & (ttc <= 1))),
              'change_1_2': int(np.sum(change & (ttc > 1) & (ttc <= 2)))}
    args.out.mkdir(parents=True, exist_ok=True)
    text = report(results, source, args.max_fa, counts)
    (args.out / 'report.md').write_text(text)
    (args.out / 'grid.json').write_text(json.dumps(
        {'source': source, 'max_fa': args.max_fa, 'counts': counts, 'results': results},
        indent=1, default=float) + '\n')
    plot(args.out / 'tradeoff.png', results)
    print(text)
    if args.write:
        model_name = next(iter(found))
        chosen = results[model_name]['chosen']
        path = save_alarm_settings(args.model, AlarmSettings.from_dict(chosen['settings']), {
            'tuned_on': source, 'max_fa_per_hour': args.max_fa,
            'dev': {k: chosen[k] for k in ('fa_per_hour', 'onsets', 'recall_0_1',
                                           'recall_1_2', 'recall_0_2')},
            'tool': 'tools/tune_alarm.py'})
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
