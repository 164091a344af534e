"""
The shipped LSTM's forward pass in numpy (float32): what the nodes run, without importing torch.

:class:`NumpyLSTM` computes exactly what :class:`~lc_predictor.model.lstm.LaneChangeLSTM` does in
eval mode (one LSTM layer, gates in torch's order i, f, g, o; dropout is the identity; class and
time-to-lane-change heads on the last hidden state) from the same weights, for right-aligned
windows: a window of ``h`` valid steps starts from the zero state at row ``T - h``. Importing
torch costs a restarted node 2-8 s, this module about nothing; the numbers agree with torch to
float32 rounding (``test_numpy_lstm.py``).

How it is computed, and why:

- each step is one matrix product of the rows ``[x_t, 1, h]`` of all windows with the stacked
  ``[W_ih^T; b; W_hh^T]`` (the bias by a column of ones). Projecting the inputs of all steps in
  one product first was slower: 68 against 51 ms for 400 windows, 13.1 against 12.1 ms for 100
  (minimum of 40 alternating calls, loaded machine), its (30, N, 600) buffer costing more memory
  traffic than the larger per-step product;
- windows are sorted by history length, longest first, so the windows that have started by
  step ``t`` are a prefix of the batch and only those rows are advanced (padding costs nothing
  and cannot leak into the state);
- the i, f and o rows of the weights are halved once at load time, so one ``tanh`` over all
  four gates gives the sigmoids as ``0.5 tanh(x / 2) + 0.5`` (halving is exact in floating
  point, and this form cannot overflow as ``exp`` can); the state is updated in place.

The torch-free weight file (``.npz`` beside the ``.pt``) is written by :func:`save_npz` from a
loaded checkpoint and read by :func:`load_npz`, which refuses a file whose recorded ``.pt``
hash is not that of the ``.pt`` beside it (a stale export).
"""

from __future__ import annotations

import contextlib
from functools import lru_cache
import json
from pathlib import Path
from typing import Any, Mapping
import zipfile

from lc_predictor.maneuvers import CLASS_NAMES
from lc_predictor.model.features import Normalisation
from lc_predictor.model.loaded import (check_metadata, file_sha256, FORMAT, LoadedModel,
                                       ModelError, VERSION)
import numpy as np

try:
    from threadpoolctl import ThreadpoolController
except ImportError:  # it comes with scikit-learn; without it BLAS keeps its own thread count
    ThreadpoolController = None

NPZ_FORMAT = FORMAT + '.npz'
NPZ_VERSION = 1
WEIGHT_NAMES = ('lstm.weight_ih_l0', 'lstm.weight_hh_l0', 'lstm.bias_ih_l0', 'lstm.bias_hh_l0',
                'fc.weight', 'fc.bias')
TTLC_WEIGHT_NAMES = ('ttlc.weight', 'ttlc.bias')


@lru_cache(maxsize=1)
def _blas():
    """Return threadpoolctl's handle of the BLAS libraries loaded (numpy's), or ``None``."""
    return None if ThreadpoolController is None else \
        ThreadpoolController().select(user_api='blas')


def blas_threads(threads: int) -> contextlib.AbstractContextManager:
    """
    Return a context in which BLAS runs on ``threads`` threads.

    BLAS threads spin-wait for each other; on two cores shared with other processes 100
    windows took a median 464 ms with numpy's default of two threads against 13 ms with one.
    The nodes start with one (``lc_predictor.nodes``), so a node's ``torch_threads`` above 1
    raises the count here, and 1 costs one look at the libraries' counts.
    """
    blas = _blas()
    if blas is None or all(lib['num_threads'] == threads for lib in blas.info()):
        return contextlib.nullcontext()  # nothing to change (the nodes start with one thread)
    return blas.limit(limits=int(threads))


class NumpyLSTM:
    """Eval-mode forward pass of a ``LaneChangeLSTM`` from its state dict, batched over windows."""

    threads = 1  # BLAS threads of a forward pass (see :func:`blas_threads`)

    def __init__(self, state_dict: Mapping[str, np.ndarray]) -> None:
        """
        Take the weights (torch's state dict names, as numpy arrays).

        :param state_dict: ``lstm.*_l0``, ``fc.*`` and, for the TTLC head, ``ttlc.*``.
        :raises ModelError: when a weight is missing or the shapes do not fit together.
        """
        missing = [k for k in WEIGHT_NAMES if k not in state_dict]
        if missing:
            raise ModelError(f'weights {missing} missing')
        names = WEIGHT_NAMES + tuple(k for k in TTLC_WEIGHT_NAMES if k in state_dict)
        self._state = {k: np.array(state_dict[k], dtype=np.float32) for k in names}
        w_ih = np.asarray(state_dict['lstm.weight_ih_l0'], dtype=np.float32)
        w_hh = np.asarray(state_dict['lstm.weight_hh_l0'], dtype=np.float32)
        bias = (np.asarray(state_dict['lstm.bias_ih_l0'], dtype=np.float32)
                + np.asarray(state_dict['lstm.bias_hh_l0'], dtype=np.float32))
        self.hidden_size = w_hh.shape[1]
        self.n_features = w_ih.shape[1]
        h = self.hidden_size
        if w_ih.shape[0] != 4 * h or w_hh.shape != (4 * h, h) or bias.shape != (4 * h,):
            raise ModelError(f'LSTM weights of shapes {w_ih.shape}, {w_hh.shape}, '
                             f'{bias.shape} do not fit hidden size {h}')
        # torch's gate order i, f, g, o -> i, f, o, g: the three sigmoids side by side, halved
        order = np.concatenate([np.arange(0, 2 * h), np.arange(3 * h, 4 * h),
                                np.arange(2 * h, 3 * h)])
        scale = np.concatenate([np.full(3 * h, 0.5, np.float32), np.ones(h, np.float32)])
        # one matrix (F + 1 + H, 4H) for the step's row [x_t, 1, h]: input weights, bias, recurrent
        self._weights = np.ascontiguousarray(
            np.vstack([w_ih[order].T, bias[order], w_hh[order].T]) * scale)
        self._fc_w, self._fc_b = self._head(state_dict, 'fc')
        self.ttlc_bins = 0
        self._ttlc_w = self._ttlc_b = None
        if all(k in state_dict for k in TTLC_WEIGHT_NAMES):
            self._ttlc_w, self._ttlc_b = self._head(state_dict, 'ttlc')
            self.ttlc_bins = self._ttlc_b.shape[0]

    def state_dict(self) -> dict[str, np.ndarray]:
        """Return copies of the weights under torch's names (what ``save_checkpoint`` saves)."""
        return {k: v.copy() for k, v in self._state.items()}

    def _head(self, state_dict: Mapping[str, np.ndarray], name: str
              ) -> tuple[np.ndarray, np.ndarray]:
        """Return a linear head's transposed weight (H, out) and bias (out,)."""
        weight = np.asarray(state_dict[f'{name}.weight'], dtype=np.float32)
        bias = np.asarray(state_dict[f'{name}.bias'], dtype=np.float32)
        if weight.ndim != 2 or weight.shape[1] != self.hidden_size or \
                bias.shape != (weight.shape[0],):
            raise ModelError(f'{name} weights of shapes {weight.shape}, {bias.shape} do not '
                             f'fit hidden size {self.hidden_size}')
        return np.ascontiguousarray(weight.T), bias

    def _advance(self, gates: np.ndarray, h: np.ndarray, c: np.ndarray) -> None:
        """
        Overwrite the state h, c (k, H) with the next one, from the pre-activations (k, 4H).

        ``gates`` holds the halved i, f, o and then g pre-activations and is overwritten too
        (in place: at 400 windows the element-wise work is a third of the step otherwise).
        """
        size = self.hidden_size
        np.tanh(gates, out=gates)
        sigmoids = gates[:, :3 * size]
        sigmoids *= 0.5
        sigmoids += 0.5
        i, f = gates[:, :size], gates[:, size:2 * size]
        o, g = gates[:, 2 * size:3 * size], gates[:, 3 * size:]
        c *= f
        i *= g
        c += i
        np.tanh(c, out=h)
        h *= o

    def last_hidden(self, x: np.ndarray, history_length: np.ndarray | None = None
                    ) -> np.ndarray:
        """
        Return the hidden state (N, H) after each window's newest step.

        :param x: (N, T, F) normalised windows, newest step last.
        :param history_length: (N,) valid trailing steps (clipped to 1..T); ``None``: all T.
        :return: float32 (N, H).
        """
        x = np.asarray(x, dtype=np.float32)
        n, steps, n_features = x.shape
        h_size = self.hidden_size
        if n_features != self.n_features:
            raise ModelError(f'input has {n_features} features, the LSTM takes {self.n_features}')
        if n == 0 or steps == 0:
            return np.zeros((n, h_size), dtype=np.float32)
        if history_length is None:
            order, start = np.arange(n), np.zeros(n, dtype=np.int64)
        else:
            lengths = np.clip(np.asarray(history_length, dtype=np.int64).reshape(n), 1, steps)
            order = np.argsort(-lengths, kind='stable')
            start = steps - lengths[order]  # ascending: started windows are a prefix
        steps_major = x.transpose(1, 0, 2)[:, order]  # (T, N, F), each step's rows contiguous
        # row k: window k's input at this step, 1 (the bias) and its hidden state h (a view)
        inputs = np.zeros((n, n_features + 1 + h_size), dtype=np.float32)
        inputs[:, n_features] = 1.0
        h = inputs[:, n_features + 1:]
        c = np.zeros((n, h_size), dtype=np.float32)
        started = np.searchsorted(start, np.arange(steps), side='right')
        buffer = np.empty((n, 4 * h_size), dtype=np.float32)
        for t in range(int(start[0]), steps):
            k = int(started[t])
            inputs[:k, :n_features] = steps_major[t, :k]
            gates = np.matmul(inputs[:k], self._weights, out=buffer[:k])
            self._advance(gates, h[:k], c[:k])
        out = np.empty_like(h)
        out[order] = h
        return out

    def forward_heads(self, x: np.ndarray, history_length: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray | None]:
        """
        Return the class logits (N, 3) and the TTLC bin logits (N, bins), or ``None``.

        :param x: (N, T, F) normalised windows, newest step last.
        :param history_length: (N,) valid trailing steps per window; ``None`` for all T.
        :return: float32 logits of both heads (``None`` without a TTLC head).
        """
        with blas_threads(self.threads):
            hidden = self.last_hidden(x, history_length)
        return self.heads(hidden)

    def heads(self, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Return the class logits (N, 3) and TTLC logits (N, bins) or ``None`` of (N, H)."""
        ttlc = None if self._ttlc_w is None else hidden @ self._ttlc_w + self._ttlc_b
        return hidden @ self._fc_w + self._fc_b, ttlc

    def advance(self, x_t: np.ndarray, h: np.ndarray, c: np.ndarray) -> None:
        """
        Advance N states by one step each, in place: the streaming form of the windows.

        :param x_t: (N, F) normalised feature rows, one per state.
        :param h: (N, H) float32 hidden states, overwritten with the next ones.
        :param c: (N, H) float32 cell states, overwritten with the next ones.
        """
        n = x_t.shape[0]
        inputs = np.empty((n, self.n_features + 1 + self.hidden_size), dtype=np.float32)
        inputs[:, :self.n_features] = x_t
        inputs[:, self.n_features] = 1.0
        inputs[:, self.n_features + 1:] = h
        with blas_threads(self.threads):
            gates = inputs @ self._weights
        self._advance(gates, h, c)


def save_npz(path: Path, loaded: LoadedModel, pt_sha256: str) -> Path:
    """
    Write the torch-free weight file of a loaded checkpoint: weights, metadata, the .pt's hash.

    :param path: the ``.npz`` file to write.
    :param loaded: the model (torch or numpy) with its metadata.
    :param pt_sha256: hash of the ``.pt`` these weights are exported from (:func:`file_sha256`).
    :return: the path written.
    """
    path = Path(path)
    state = {k: _as_numpy(v) for k, v in loaded.model.state_dict().items()}
    meta = {'format': NPZ_FORMAT, 'version': NPZ_VERSION, 'checkpoint_version': VERSION,
            'pt_sha256': str(pt_sha256), 'feature_names': list(loaded.feature_names),
            'layout': loaded.layout, 'horizon_s': float(loaded.horizon_s),
            'steps': int(loaded.steps), 'restart_steps': int(loaded.restart_steps),
            'class_names': list(CLASS_NAMES),
            'ttlc_edges': None if loaded.ttlc_edges is None else list(loaded.ttlc_edges),
            'training': loaded.training, 'metrics': loaded.metrics}
    arrays = {f'weight/{k}': v for k, v in state.items()}
    arrays.update(norm_mean=np.asarray(loaded.normalisation.mean, dtype=np.float32),
                  norm_std=np.asarray(loaded.normalisation.std, dtype=np.float32),
                  meta_json=np.array(json.dumps(meta, sort_keys=True, default=str)))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'wb') as stream:  # np.savez would append .npz to other suffixes
        np.savez(stream, **arrays)
    return path


def _as_numpy(weight: Any) -> np.ndarray:
    """Return a torch tensor's or an array's values as a float32 array."""
    if hasattr(weight, 'detach'):
        weight = weight.detach().cpu().numpy()
    return np.array(weight, dtype=np.float32)


def load_npz(path: Path, checkpoint: Path | None = None,
             feature_names: tuple[str, ...] | list[str] | None = None) -> LoadedModel:
    """
    Read a torch-free weight file, refusing one that is not the export of ``checkpoint``.

    :param path: the ``.npz`` file.
    :param checkpoint: the ``.pt`` it must have been exported from (its SHA-256 is compared);
        ``None`` skips that check (an ``.npz`` deployed on its own).
    :param feature_names: the layout the caller will feed; ``None`` accepts the stored one.
    :return: the model (a :class:`NumpyLSTM`) with its metadata.
    :raises ModelError: for an unreadable, stale or mismatching file.
    """
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta: dict[str, Any] = json.loads(str(arrays.pop('meta_json')))
    except FileNotFoundError:
        raise ModelError(f'cannot read weight file {path}: no such file') from None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
        raise ModelError(f'cannot read weight file {path}: corrupt, truncated or not an '
                         f'lc_predictor export ({type(error).__name__}: {error})') from error
    if meta.get('format') != NPZ_FORMAT or meta.get('version') != NPZ_VERSION:
        raise ModelError(f'{path} is not a {NPZ_FORMAT} file of version {NPZ_VERSION} '
                         f'(format {meta.get("format")!r}, version {meta.get("version")!r})')
    if checkpoint is not None:
        actual = file_sha256(checkpoint)
        if actual != meta.get('pt_sha256'):
            raise ModelError(
                f'{path} is stale: it was exported from a .pt with SHA-256 '
                f'{str(meta.get("pt_sha256"))[:12]}..., {checkpoint} has {actual[:12]}...; '
                f'export it again (python -m lc_predictor.model.checkpoint {checkpoint}) '
                f'or delete it to run the .pt with torch')
    check_metadata(path, meta, feature_names)
    state = {k.removeprefix('weight/'): v for k, v in arrays.items() if k.startswith('weight/')}
    model = NumpyLSTM(state)
    edges = meta.get('ttlc_edges')
    if model.n_features != len(meta['feature_names']) or \
            model.ttlc_bins != (len(edges) - 1 if edges else 0):
        raise ModelError(f'{path}: weights do not fit the stored model ({model.n_features} '
                         f'inputs, {model.ttlc_bins} TTLC bins)')
    return LoadedModel(
        model=model,
        normalisation=Normalisation(arrays['norm_mean'], arrays['norm_std']),
        feature_names=tuple(meta['feature_names']),
        layout=str(meta['layout']),
        horizon_s=float(meta['horizon_s']),
        steps=int(meta['steps']),
        training=meta['training'],
        metrics=meta['metrics'],
        ttlc_edges=tuple(float(e) for e in edges) if edges else None,
        restart_steps=int(meta.get('restart_steps', 1)),
    )
