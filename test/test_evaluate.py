"""Smoke test of the evaluation report on a small synthetic data set."""

import json

from lc_predictor.model.evaluate import main


def test_evaluate_writes_report_and_scores_every_predictor(tmp_path, capsys):
    out = tmp_path / 'report'
    assert main(['--synthetic', '40', '--layouts', 'P_B', '--seeds', '0', '--epochs', '2',
                 '--bootstrap', '20', '--lk-stride', '5', '--out', str(out)]) == 0
    results = json.loads((out / 'metrics.json').read_text())
    scores = results['layouts']['P_B'][0]
    assert sum(scores['support']) == scores['windows'] == results['baseline']['windows']
    assert 0.0 <= scores['macro_f1'] <= 1.0
    assert len(scores['by_time_to_lane_change']) == 3
    report = (out / 'report.md').read_text()
    assert 'Autoware-style rule baseline' in report and 'LSTM P_B' in report
    assert (out / 'P_B.png').stat().st_size > 0 and (out / 'baseline.png').exists()
    assert (out / 'model_P_B.pt').stat().st_size < 5e6
    assert 'Ablation' in capsys.readouterr().out
