"""The numpy forward pass against torch, the .npz export and its refusals, a torch-free node."""

from pathlib import Path
import shutil
import subprocess
import sys

import lc_predictor
from lc_predictor.model.checkpoint import export_npz, load_checkpoint, LoadedModel, ModelError
from lc_predictor.model.checkpoint import save_checkpoint
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import pad_histories, Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.numpy_lstm import load_npz, NumpyLSTM
from lc_predictor.model.streaming import WindowStreams
from lc_predictor.model.train import synthetic_dataset
from lc_predictor.model.ttlc import bin_edges
import numpy as np
import pytest
import torch

SHIPPED = Path(lc_predictor.__file__).resolve().parent / 'models' / 'lane_change_lstm.pt'
TOLERANCE = 1e-5  # probabilities (1) and expected time / spread (s)


def _untrained(seed: int = 0, layout: str = 'P_C', ttlc: bool = True) -> LoadedModel:
    """Return a random full-size model (hidden 150) with the TTLC head, torch weights."""
    set_deterministic(seed)
    names = layout_features(layout)
    edges = tuple(bin_edges(3.0)) if ttlc else None
    model = LaneChangeLSTM(len(names), ttlc_bins=len(edges) - 1 if ttlc else 0).eval()
    with torch.no_grad():  # larger than the init, so that gates saturate as trained ones do
        for weight in model.parameters():
            weight.mul_(4.0)
    rng = np.random.default_rng(seed)
    norm = Normalisation(rng.normal(size=len(names)).astype(np.float32),
                         rng.uniform(0.5, 3.0, len(names)).astype(np.float32))
    return LoadedModel(model, norm, names, layout, 3.0, 30, {'seed': seed}, {}, edges)


@pytest.fixture(scope='module')
def pair(tmp_path_factory):
    """Return the same random model run by torch and by numpy (through the .npz)."""
    path = tmp_path_factory.mktemp('numpy_lstm') / 'model.pt'
    save_checkpoint(path, _untrained())
    torch_side, numpy_side = Predictor(load_checkpoint(path)), Predictor.from_checkpoint(path)
    assert (torch_side.backend, numpy_side.backend) == ('torch', 'numpy')
    return torch_side, numpy_side


@pytest.fixture(scope='module')
def shipped():
    """Return the shipped model run by torch (the .pt) and by numpy (its .npz)."""
    return Predictor(load_checkpoint(SHIPPED)), Predictor.from_checkpoint(SHIPPED)


def _assert_same(torch_side: Predictor, numpy_side: Predictor, windows: np.ndarray,
                 lengths: np.ndarray | None) -> None:
    expected = torch_side.predict_with_ttlc(windows, lengths)
    actual = numpy_side.predict_with_ttlc(windows, lengths)
    for name, e, a in zip(('probabilities', 'ttlc', 'spread'), expected, actual):
        assert a.shape == e.shape, name
        np.testing.assert_allclose(a, e, rtol=0, atol=TOLERANCE, err_msg=name)
    np.testing.assert_allclose(numpy_side.predict(windows, lengths), expected[0], rtol=0,
                               atol=TOLERANCE)


def test_random_windows_give_torchs_outputs_with_every_history_length(pair):
    torch_side, numpy_side = pair
    norm = torch_side.loaded.normalisation
    rng = np.random.default_rng(1)
    windows = (norm.mean + 2.0 * norm.std * rng.normal(size=(64, 30, len(norm.mean))))
    lengths = np.concatenate([np.arange(1, 31), rng.integers(1, 31, 34)])
    _assert_same(torch_side, numpy_side, windows, lengths)
    _assert_same(torch_side, numpy_side, windows, None)
    # windows shorter than 30 steps, unknown (NaN, inf) features, a single window, none
    windows[3, 5, 2], windows[7, :, 21], windows[9, -1, 0] = np.nan, np.inf, -np.inf
    _assert_same(torch_side, numpy_side, windows[:, -12:], np.minimum(lengths, 12))
    _assert_same(torch_side, numpy_side, windows[:1], lengths[:1])
    _assert_same(torch_side, numpy_side, windows[:0], lengths[:0])
    # the outputs differ between windows: the comparison is not of constants
    assert np.ptp(numpy_side.predict_with_ttlc(windows, lengths)[1]) > 0.1


def test_padding_is_ignored_as_by_torch(pair):
    torch_side, numpy_side = pair
    rng = np.random.default_rng(2)
    histories = [rng.normal(size=(h, 27)) for h in (1, 2, 9, 29, 30, 45)]
    windows, lengths = pad_histories(histories, 30)
    garbage = windows.copy()
    for k, length in enumerate(lengths):
        garbage[k, :30 - length] = 1e6  # what the padding rows hold must not matter
    _assert_same(torch_side, numpy_side, garbage, lengths)
    np.testing.assert_array_equal(numpy_side.predict(garbage, lengths),
                                  numpy_side.predict(windows, lengths))
    for k, history in enumerate(histories):  # a padded window is the short window alone
        np.testing.assert_allclose(numpy_side.predict(windows[k:k + 1], lengths[k:k + 1]),
                                   numpy_side.predict(history[None, -30:]), atol=1e-6)


def test_shipped_model_on_real_shaped_windows(shipped):
    """Windows of the shipped layout built from traffic as training builds them, padded too."""
    torch_side, numpy_side = shipped
    data = synthetic_dataset(40, torch_side.loaded.layout, seed=5, frames=60, lk_stride=3)
    windows = data.windows()[:300].astype(np.float32)
    rng = np.random.default_rng(3)
    lengths = np.where(rng.random(len(windows)) < 0.7, 30, rng.integers(1, 30, len(windows)))
    windows[rng.random(windows.shape[:2]) < 0.1, 21] = np.nan  # estimator: T not valid
    _assert_same(torch_side, numpy_side, windows, lengths)
    p = numpy_side.predict(windows, lengths)
    assert p.argmax(axis=1).min() != p.argmax(axis=1).max()  # not all one class


def test_model_without_ttlc_head_and_streaming(tmp_path):
    path = tmp_path / 'plain.pt'
    save_checkpoint(path, _untrained(seed=4, layout='P_A', ttlc=False))
    torch_side, numpy_side = Predictor(load_checkpoint(path)), Predictor.from_checkpoint(path)
    assert not numpy_side.has_ttlc and numpy_side.model.ttlc_bins == 0
    x = np.random.default_rng(4).normal(size=(5, 30, 25))
    np.testing.assert_allclose(numpy_side.predict(x, [30, 1, 7, 30, 16]),
                               torch_side.predict(x, [30, 1, 7, 30, 16]), atol=TOLERANCE)
    with pytest.raises(ModelError, match='head'):
        numpy_side.predict_with_ttlc(x)
    streams = WindowStreams(torch_side), WindowStreams(numpy_side)
    for t in range(35):
        ids = np.array([3, 1, 2] if t % 5 else [1, 2])
        rows = numpy_side.normalise(x[:len(ids), t % 30] + t)
        for stream in streams:
            stream.push(t, ids, rows)
        (h_torch, l_torch), (h_numpy, l_numpy) = (s.hidden(ids) for s in streams)
        np.testing.assert_allclose(numpy_side.outputs(*streams[1].model.heads(h_numpy))[0],
                                   torch_side.outputs(*streams[0].model.heads(h_torch))[0],
                                   atol=TOLERANCE)
        np.testing.assert_array_equal(l_numpy, l_torch)


def test_numpy_model_saves_back_to_the_same_checkpoint(tmp_path, pair):
    _, numpy_side = pair
    path = tmp_path / 'again.pt'
    save_checkpoint(path, numpy_side.loaded)
    again = load_checkpoint(path)
    for name, weight in again.model.state_dict().items():
        np.testing.assert_array_equal(weight.numpy(), numpy_side.model.state_dict()[name])
    assert again.ttlc_edges == numpy_side.loaded.ttlc_edges and again.training == {'seed': 0}


def test_stale_foreign_and_broken_exports_are_refused(tmp_path):
    path = tmp_path / 'model.pt'
    save_checkpoint(path, _untrained(seed=1))
    export = path.with_suffix('.npz')
    old = tmp_path / 'old.npz'
    shutil.copy(export, old)
    save_checkpoint(path, _untrained(seed=2))  # a new model: .pt and .npz replaced together
    assert Predictor.from_checkpoint(path).loaded.training == {'seed': 2}
    shutil.copy(old, export)  # the .npz of the model before: stale
    with pytest.raises(ModelError, match='stale.*export it again'):
        Predictor.from_checkpoint(path)
    assert export_npz(path) == export  # the command's function repairs it
    assert load_npz(export, path).training == {'seed': 2}
    # the layout check applies to the export as to the .pt
    with pytest.raises(ModelError, match='layout'):
        Predictor.from_checkpoint(path, layout_features('P_A'))
    # an export named directly loads on its own, and is checked against a .pt beside it
    alone = tmp_path / 'alone' / 'model.npz'
    alone.parent.mkdir()
    shutil.copy(old, alone)
    assert Predictor.from_checkpoint(alone).loaded.training == {'seed': 1}
    with pytest.raises(ModelError, match='stale'):
        Predictor.from_checkpoint(_stale_beside(tmp_path, old, path))
    export.write_bytes(export.read_bytes()[:3000])
    with pytest.raises(ModelError, match='corrupt'):
        Predictor.from_checkpoint(path)
    np.savez(export, something=np.zeros(3))
    with pytest.raises(ModelError, match=str(export)):
        Predictor.from_checkpoint(path)


def _stale_beside(tmp_path: Path, old_export: Path, checkpoint: Path) -> Path:
    """Return an .npz path of an old export placed beside a newer .pt of the same name."""
    folder = tmp_path / 'beside'
    folder.mkdir()
    shutil.copy(checkpoint, folder / 'model.pt')
    shutil.copy(old_export, folder / 'model.npz')
    return folder / 'model.npz'


def test_shipped_export_is_current_and_matches_the_checkpoint(shipped):
    torch_side, numpy_side = shipped
    assert numpy_side.backend == 'numpy'
    loaded = load_npz(SHIPPED.with_suffix('.npz'), SHIPPED)  # raises when stale
    weights = torch_side.model.state_dict()
    assert sorted(loaded.model.state_dict()) == sorted(weights)
    for name, weight in loaded.model.state_dict().items():
        np.testing.assert_array_equal(weight, weights[name].numpy())
    for field in ('feature_names', 'layout', 'horizon_s', 'steps', 'training', 'ttlc_edges'):
        assert getattr(loaded, field) == getattr(torch_side.loaded, field), field
    np.testing.assert_array_equal(loaded.normalisation.std, torch_side.loaded.normalisation.std)
    assert SHIPPED.with_suffix('.npz').stat().st_size < 2e6


def test_node_modules_and_a_prediction_do_not_import_torch():
    """The nodes import and run the shipped model with numpy only (2-8 s less start-up)."""
    code = (
        'import sys\n'
        'import lc_predictor.nodes.pipeline, lc_predictor.nodes.predictor\n'
        'from lc_predictor.model.inference import Predictor\n'
        'from lc_predictor.stages.defaults import DEFAULT_MODEL\n'
        'import numpy as np\n'
        'p = Predictor.from_checkpoint(DEFAULT_MODEL)\n'
        'p.predict_with_ttlc(np.zeros((3, 30, len(p.feature_names))), [30, 10, 1])\n'
        'print(p.backend, lc_predictor.__file__)\n'
        'print(sorted(m for m in sys.modules if m.split(".")[0] == "torch")[:3])\n')
    run = subprocess.run([sys.executable, '-c', 'import lc_predictor\n' + code],
                         capture_output=True, text=True, timeout=120,
                         cwd=Path(lc_predictor.__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
    backend, torch_modules = run.stdout.splitlines()
    assert backend.split()[0] == 'numpy'
    assert Path(backend.split()[1]).resolve() == Path(lc_predictor.__file__).resolve()
    assert torch_modules == '[]', torch_modules
    assert isinstance(Predictor.from_checkpoint(SHIPPED).model, NumpyLSTM)
