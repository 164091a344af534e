"""
Inference: N windows -> N x 3 probabilities (and the time to the change), in one batch.

:class:`Predictor` takes raw feature windows (N, T, F), T at most the model's longest window
(``window_capacity``: 30 steps, plus ``restart_steps - 1`` for the window rule of
:func:`lc_predictor.model.online.window_length`), right-aligned (newest step last);
``history_length[i]`` says how many of the last rows of window ``i`` are real, the rows before
them are padding and ignored (:func:`pad_histories` builds such an array from per-vehicle
histories). Features are normalised with the checkpoint's normalisation, invalid (NaN)
characteristics become the training mean. The node carries the same windows forward one step
per cycle instead (:mod:`lc_predictor.model.streaming`) and turns their hidden states into the
same outputs with :meth:`Predictor.outputs`.

Backends: :meth:`Predictor.from_checkpoint` loads the torch-free ``.npz`` export beside the
``.pt`` when there is one (:mod:`lc_predictor.model.numpy_lstm`, what the nodes run: no torch
import, 2-8 s less start-up) and refuses an export that is not of that ``.pt``; without an
``.npz`` it loads the ``.pt`` with torch. A :class:`Predictor` built from a torch model (training,
evaluation) runs torch. Both give the same numbers to float32 rounding, through the same API.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from lc_predictor.maneuvers import NUM_CLASSES
from lc_predictor.model.loaded import LoadedModel, ModelError
from lc_predictor.model.numpy_lstm import load_npz, NumpyLSTM
from lc_predictor.model.online import window_capacity
import numpy as np


def pad_histories(histories: Sequence[np.ndarray], steps: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Right-align per-vehicle histories into one zero-padded window array.

    :param histories: one (h_i, F) array per vehicle, oldest step first (h_i >= 1).
    :param steps: window length; longer histories keep their last ``steps`` rows.
    :return: windows (N, steps, F) float32 and history_length (N,) int64.
    """
    n_features = histories[0].shape[1] if histories else 0
    windows = np.zeros((len(histories), steps, n_features), dtype=np.float32)
    length = np.zeros(len(histories), dtype=np.int64)
    for i, history in enumerate(histories):
        tail = np.asarray(history, dtype=np.float32)[-steps:]
        if tail.shape[0] == 0:
            raise ValueError(f'history {i} is empty')
        windows[i, steps - tail.shape[0]:] = tail
        length[i] = tail.shape[0]
    return windows, length


class Predictor:
    """Batch inference of a loaded model (numpy or torch)."""

    def __init__(self, loaded: LoadedModel) -> None:
        """Wrap a loaded model."""
        self.loaded = loaded
        self.model = loaded.model if isinstance(loaded.model, NumpyLSTM) else loaded.model.eval()

    @classmethod
    def from_checkpoint(cls, path: Path,
                        feature_names: Sequence[str] | None = None) -> Predictor:
        """
        Load a checkpoint: its ``.npz`` export when there is one (no torch), else the ``.pt``.

        :param path: the ``.pt`` (an ``.npz`` path loads that export, checked against the
            ``.pt`` beside it if there is one).
        :param feature_names: the layout the caller will feed (see :func:`load_checkpoint`).
        :raises ModelError: for an unreadable file, another layout or a stale ``.npz``.
        """
        path = Path(path)
        if path.suffix == '.npz':
            checkpoint = path.with_suffix('.pt')
            return cls(load_npz(path, checkpoint if checkpoint.exists() else None,
                                feature_names))
        export = path.with_suffix('.npz')
        if export.exists() and path.exists():
            return cls(load_npz(export, path, feature_names))
        from lc_predictor.model.checkpoint import load_checkpoint  # imports torch
        return cls(load_checkpoint(path, feature_names))

    def set_threads(self, threads: int) -> None:
        """Set the threads of the LSTM's matrix products (BLAS for numpy, intra-op for torch)."""
        if isinstance(self.model, NumpyLSTM):
            self.model.threads = max(int(threads), 1)
        else:
            import torch
            torch.set_num_threads(max(int(threads), 1))

    @property
    def backend(self) -> str:
        """Return what runs the model: ``'numpy'`` or ``'torch'``."""
        return 'numpy' if isinstance(self.model, NumpyLSTM) else 'torch'

    @property
    def steps(self) -> int:
        """Return the window rule's full window the model was trained on (30)."""
        return self.loaded.steps

    @property
    def restart_steps(self) -> int:
        """Return the window rule's restart period (1: sliding windows)."""
        return self.loaded.restart_steps

    @property
    def window_capacity(self) -> int:
        """Return the longest window the model sees (``steps + restart_steps - 1``)."""
        return window_capacity(self.steps, self.restart_steps)

    def numpy_model(self) -> NumpyLSTM:
        """Return the model as a :class:`NumpyLSTM` (the torch weights converted if need be)."""
        if isinstance(self.model, NumpyLSTM):
            return self.model
        return NumpyLSTM({k: v.detach().cpu().numpy() for k, v in self.model.state_dict().items()})

    @property
    def feature_names(self) -> tuple[str, ...]:
        """Return the feature layout the model expects."""
        return self.loaded.feature_names

    def _check(self, n_features: int) -> None:
        if n_features != len(self.feature_names):
            raise ModelError(f'input has {n_features} features, the model expects '
                             f'{len(self.feature_names)} ({self.loaded.layout})')

    def normalise(self, rows: np.ndarray) -> np.ndarray:
        """
        Return raw feature rows normalised as the model expects (NaN becomes the training mean).

        A caller that keeps per-vehicle histories can store rows normalised once, when they
        arrive, and call :meth:`predict_normalised`, instead of normalising all 30 rows of every
        window every cycle.

        :param rows: raw features (..., F).
        :return: float32 array of the same shape.
        """
        return self.loaded.normalisation.apply(rows)

    def predict(self, windows: np.ndarray,
                history_length: np.ndarray | None = None) -> np.ndarray:
        """
        Return P(LCL), P(LCR), P(LK) of each window.

        :param windows: raw features (N, T, F), T <= steps, newest step last.
        :param history_length: (N,) valid trailing steps per window; ``None`` means all T.
        :return: float64 (N, 3), finite, rows sum to 1.
        """
        windows, lengths = self._validated(windows, history_length)
        return self._probabilities(self._logits(self.normalise(windows), lengths)[0])

    def predict_normalised(self, windows: np.ndarray,
                           history_length: np.ndarray | None = None) -> np.ndarray:
        """
        Return :meth:`predict` of windows whose rows went through :meth:`normalise` already.

        :param windows: normalised features (N, T, F), T <= steps, newest step last.
        :param history_length: (N,) valid trailing steps per window; ``None`` means all T.
        :return: float64 (N, 3), finite, rows sum to 1.
        """
        windows, lengths = self._validated(windows, history_length)
        return self._probabilities(self._logits(windows, lengths)[0])

    def _validated(self, windows: np.ndarray, history_length: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        """Return windows as float32 (N, T, F) and lengths as int64, or raise ValueError."""
        windows = np.asarray(windows, dtype=np.float32)
        if windows.ndim != 3:
            raise ValueError(f'windows must be (N, T, F), got shape {windows.shape}')
        self._check(windows.shape[2])
        if windows.shape[1] > self.window_capacity:
            raise ValueError(f'windows have {windows.shape[1]} steps, at most '
                             f'{self.window_capacity}')
        if history_length is None:
            return windows, None
        lengths = np.asarray(history_length, dtype=np.int64).reshape(-1)
        if lengths.shape[0] != windows.shape[0]:
            raise ValueError(f'{lengths.shape[0]} history lengths for {windows.shape[0]} windows')
        if windows.shape[0] and (lengths.min() < 1 or lengths.max() > windows.shape[1]):
            raise ValueError('history_length must be within 1..T')
        return windows, lengths

    def _logits(self, x: np.ndarray, lengths: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """Run the LSTM once over normalised windows: class logits and TTLC logits (or None)."""
        if x.shape[0] == 0:
            return np.zeros((0, NUM_CLASSES), dtype=np.float32), None
        if isinstance(self.model, NumpyLSTM):
            return self.model.forward_heads(x, lengths)
        return _torch_logits(self.model, x, lengths)

    @staticmethod
    def _probabilities(logits: np.ndarray) -> np.ndarray:
        """Return the softmax of each row, in float64."""
        z = np.asarray(logits, dtype=np.float64)
        z = np.exp(z - z.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)

    @property
    def has_ttlc(self) -> bool:
        """Return whether the model has a time-to-lane-change head."""
        return self.loaded.ttlc_edges is not None

    def predict_with_ttlc(self, windows: np.ndarray, history_length: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return :meth:`predict`'s probabilities and the expected time to lane change with spread.

        One LSTM pass gives both heads.

        :param windows: raw features (N, T, F), T <= steps, newest step last.
        :param history_length: (N,) valid trailing steps per window; ``None`` means all T.
        :return: probabilities (N, 3), expected time (N,) and its standard deviation (N,) in s
            (the time if a change happens within the horizon, see :mod:`.ttlc`).
        :raises ModelError: when the checkpoint has no time-to-lane-change head.
        """
        if not self.has_ttlc:
            raise ModelError(f'model {self.loaded.layout} has no time-to-lane-change head')
        windows, lengths = self._validated(windows, history_length)
        return self.outputs(*self._logits(self.normalise(windows), lengths))

    def outputs(self, logits: np.ndarray, ttlc_logits: np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """
        Return probabilities (N, 3) and, with a TTLC head, the expected time and its spread.

        :param logits: (N, 3) class logits.
        :param ttlc_logits: (N, bins) TTLC logits; ignored (may be ``None``) without a TTLC head,
            where time and spread are ``None``.
        """
        from lc_predictor.model.ttlc import expected_time
        p = self._probabilities(logits)
        if not self.has_ttlc:
            return p, None, None
        if len(p) == 0:
            return p, np.zeros(0), np.zeros(0)
        return (p, *expected_time(self._probabilities(ttlc_logits),
                                  np.asarray(self.loaded.ttlc_edges)))


def _torch_logits(model, x: np.ndarray, lengths: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """
    Run a torch ``LaneChangeLSTM`` over normalised windows; return numpy logits of both heads.

    Windows with a full history run as one plain batch (no gather and packing); only the
    shorter ones are packed. Both give the same numbers up to float rounding.
    """
    import torch
    heads = model.forward_heads
    with torch.inference_mode():
        if lengths is None or bool(np.all(lengths == x.shape[1])):
            outputs = heads(torch.from_numpy(x), None)
        else:
            full = np.flatnonzero(lengths == x.shape[1])
            if full.size == 0:
                outputs = heads(torch.from_numpy(x), torch.from_numpy(lengths))
            else:
                part = np.flatnonzero(lengths != x.shape[1])
                pieces = [heads(torch.from_numpy(x[full]), None),
                          heads(torch.from_numpy(x[part]), torch.from_numpy(lengths[part]))]
                order = torch.from_numpy(np.argsort(np.concatenate([full, part])))
                outputs = tuple(None if out[0] is None else torch.cat(out)[order]
                                for out in zip(*pieces))
    return tuple(None if out is None else out.numpy() for out in outputs)
