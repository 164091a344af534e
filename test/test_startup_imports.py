"""Start-up: road-frame nodes import and run without scipy; a lane map still loads it."""

from pathlib import Path
import subprocess
import sys

import lc_predictor

_RUN_ROAD_FRAME = (
    'import sys\n'
    'import lc_predictor.nodes.pipeline, lc_predictor.nodes.predictor\n'
    'import lc_predictor.nodes.estimator, lc_predictor.nodes.tracker_adapter\n'
    'from lc_predictor.model.inference import Predictor\n'
    'from lc_predictor.stages import PipelineStage\n'
    'from lc_predictor.stages.defaults import DEFAULT_MODEL\n'
    'from lc_predictor.traffic.tracked_objects import ObjectFrame\n'
    'stage = PipelineStage(Predictor.from_checkpoint(DEFAULT_MODEL))\n'
    'for k in range(12):\n'
    '    two = [0.0, 0.0]\n'
    '    s = [10.0 + 2.5 * k, 40.0 + 2.5 * k]\n'
    '    objects = ObjectFrame(ids=[1, 2], is_host=[False, False], s=s,\n'
    '                          d=[5.5, 5.5], v=[25.0, 25.0], vd=two, has_vd=[True, True], a=two,\n'
    '                          has_a=[False, False], length=[4.5, 4.5], width=[1.8, 1.8],\n'
    '                          lane=[0, 0])\n'
    '    result = stage.step(objects, 100.0 + 0.1 * k)\n'
    'print(sum(len(out.predictor.vehicle_ids) for out in result.outputs))\n'
    'print(sorted(m for m in sys.modules if m.split(".")[0] in ("scipy", "torch"))[:3])\n')


def _run(code: str) -> list[str]:
    """Run code in a fresh interpreter on this checkout's lc_predictor; return its stdout lines."""
    run = subprocess.run([sys.executable, '-c', 'import lc_predictor\n' + code],
                         capture_output=True, text=True, timeout=120,
                         cwd=Path(lc_predictor.__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
    return run.stdout.splitlines()


def test_node_modules_and_road_frame_predictions_do_not_import_scipy():
    """scipy.signal alone took about 1 s of a node's 1.5 s of imports (only lane maps use it)."""
    predicted, heavy = _run(_RUN_ROAD_FRAME)
    assert int(predicted) == 2  # both vehicles predicted: the whole per-frame path ran
    assert heavy == '[]', heavy


def test_a_lane_map_still_smooths_its_reference_with_scipy():
    """The lazy import is taken on the map path: the reference equals scipy's own filter."""
    code = (
        'import sys\n'
        'import numpy as np\n'
        'from lc_predictor.road.projection import Polyline, smooth_reference\n'
        'x = np.linspace(0.0, 300.0, 61)\n'
        'line = np.column_stack((x, 0.002 * x ** 2 + 0.03 * np.sin(x)))\n'
        'smoothed = smooth_reference(line)\n'
        'Polyline(smoothed)\n'
        'from scipy.signal import savgol_filter\n'
        'from lc_predictor.road.projection import _densify\n'
        'dense = _densify(line, 1.0)\n'
        'arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))))\n'
        'at = np.linspace(0.0, arc[-1], int(np.ceil(arc[-1])) + 1)\n'
        'resampled = np.column_stack((np.interp(at, arc, dense[:, 0]),\n'
        '                             np.interp(at, arc, dense[:, 1])))\n'
        'print(np.array_equal(smoothed, savgol_filter(resampled, 21, 2, axis=0, mode="interp")))\n'
        'print("scipy.signal" in sys.modules, "scipy.spatial" in sys.modules)\n')
    equal, loaded = _run(code)
    assert equal == 'True'
    assert loaded == 'True True'
