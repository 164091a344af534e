"""
Inference for the node: N windows -> N x 3 probabilities, batched or streaming per vehicle.

Batch form (:class:`Predictor`): raw feature windows (N, T, F) with T <= the model's 30 steps,
right-aligned (newest step last); ``history_length[i]`` says how many of the last rows of window
``i`` are real, the rows before them are padding and ignored (:func:`pad_histories` builds such
an array from per-vehicle histories). Features are normalised with the checkpoint's
normalisation, invalid (NaN) characteristics become the training mean.

Streaming form (:class:`StreamingPredictor`): keeps each vehicle's LSTM state and advances it by
one step per cycle. From the start of a vehicle's history up to 30 steps it gives the same result
as the batch form on that history. Beyond 30 steps it does not: its state keeps (decaying)
memory of all steps since the start, whereas the model was trained on, and the node runs,
30-step sliding windows from a zero state. The node therefore re-runs the batch form on each
vehicle's last 30 steps every cycle; the streaming form is for the start-up phase and for
cheap approximations.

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
        """Return the window length the model was trained on."""
        return self.loaded.steps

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
        if windows.shape[1] > self.steps:
            raise ValueError(f'windows have {windows.shape[1]} steps, at most {self.steps}')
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

    def _step(self, x: np.ndarray, state: tuple[np.ndarray, np.ndarray]
              ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Advance the LSTM by one step from (h, c), each (N, H): logits and the new state."""
        if isinstance(self.model, NumpyLSTM):
            return self.model.step(x, state)
        import torch
        with torch.no_grad():
            logits, (h, c) = self.model.step(
                torch.from_numpy(x), tuple(torch.from_numpy(s)[None] for s in state))
        return logits.numpy(), (h[0].numpy(), c[0].numpy())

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
        from lc_predictor.model.ttlc import expected_time
        if not self.has_ttlc:
            raise ModelError(f'model {self.loaded.layout} has no time-to-lane-change head')
        windows, lengths = self._validated(windows, history_length)
        logits, ttlc_logits = self._logits(self.normalise(windows), lengths)
        p = self._probabilities(logits)
        if len(p) == 0:
            return p, np.zeros(0), np.zeros(0)
        bins = self._probabilities(ttlc_logits)
        mean, spread = expected_time(bins, np.asarray(self.loaded.ttlc_edges))
        return p, mean, spread


class StreamingPredictor:
    """Per-vehicle LSTM state advanced by one step per cycle (see the module docstring)."""

    def __init__(self, predictor: Predictor) -> None:
        """Start with no vehicles."""
        self.predictor = predictor
        self._state: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._length: dict[int, int] = {}

    def step(self, vehicle_ids: Sequence[int],
             features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Advance the given vehicles by one step.

        :param vehicle_ids: (M,) distinct vehicle ids; unknown ids start from the zero state.
        :param features: (M, F) raw features of this step.
        :return: probabilities (M, 3) and the history length (M,) of each vehicle.
        """
        features = np.asarray(features, dtype=np.float32)
        self.predictor._check(features.shape[1])
        ids = [int(i) for i in vehicle_ids]
        if len(set(ids)) != len(ids):
            raise ValueError('vehicle ids of one step must be distinct')
        if not ids:
            return np.zeros((0, NUM_CLASSES)), np.zeros(0, dtype=np.int64)
        zero = np.zeros(self.predictor.model.hidden_size, dtype=np.float32)
        h = np.stack([self._state.get(i, (zero, zero))[0] for i in ids])
        c = np.stack([self._state.get(i, (zero, zero))[1] for i in ids])
        x = self.predictor.loaded.normalisation.apply(features)
        logits, (h, c) = self.predictor._step(x, (h, c))
        for k, i in enumerate(ids):
            self._state[i] = (h[k].copy(), c[k].copy())
            self._length[i] = self._length.get(i, 0) + 1
        length = np.array([self._length[i] for i in ids], dtype=np.int64)
        return self.predictor._probabilities(logits), length

    def forget(self, vehicle_ids: Sequence[int]) -> None:
        """Drop the state of vehicles that left the scene."""
        for i in vehicle_ids:
            self._state.pop(int(i), None)
            self._length.pop(int(i), None)

    def vehicles(self) -> list[int]:
        """Return the ids of the vehicles with a state."""
        return sorted(self._state)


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
