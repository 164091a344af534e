"""
The LSTM classifier: LSTM (hidden 150) -> dropout -> linear -> softmax over [LCL, LCR, LK].

Dropout (training only, no weights) regularises the last hidden state before the linear layer.
An optional second head (``ttlc_bins > 0``) maps the same hidden state to logits over time-to-
lane-change bins (:mod:`lc_predictor.model.ttlc`); :meth:`LaneChangeLSTM.forward` returns the
class logits only, :meth:`LaneChangeLSTM.forward_heads` both. A model without that head has
exactly the parameters of the classifier alone (older checkpoints load unchanged).

Training minimises the cross-entropy of the logits; :func:`set_deterministic` seeds torch and
switches it to deterministic CPU kernels so that a seeded training run is repeatable.

Windows shorter than the model's 30 steps are *right-aligned*: row ``steps - 1`` is the newest
step and only the last ``history_length`` rows are valid (earlier rows are ignored, whatever
they hold). They are run as packed sequences from a zero state, so a window of ``h`` valid steps
gives exactly what the LSTM gives after its first ``h`` steps.
"""

from __future__ import annotations

from lc_predictor.maneuvers import NUM_CLASSES
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

HIDDEN_SIZE = 150


def set_deterministic(seed: int, threads: int = 1) -> None:
    """
    Seed torch and make its CPU kernels deterministic.

    :param seed: the seed of torch's generator.
    :param threads: intra-op threads (other developers share the machine's two cores).
    """
    torch.manual_seed(seed)
    torch.set_num_threads(max(int(threads), 1))
    torch.use_deterministic_algorithms(True)


class LaneChangeLSTM(nn.Module):
    """One LSTM layer over per-step feature vectors, then a linear layer to three logits."""

    def __init__(self, n_features: int, hidden_size: int = HIDDEN_SIZE,
                 dropout: float = 0.0, ttlc_bins: int = 0) -> None:
        """
        Create the layers.

        :param n_features: length of each step's feature vector.
        :param hidden_size: LSTM hidden and cell state size.
        :param dropout: dropout probability before the linear layers (active in train mode).
        :param ttlc_bins: time-to-lane-change bins of the second head (0: no such head).
        """
        super().__init__()
        self.n_features = int(n_features)
        self.hidden_size = int(hidden_size)
        self.ttlc_bins = int(ttlc_bins)
        self.lstm = nn.LSTM(self.n_features, self.hidden_size, batch_first=True)
        self.dropout = nn.Dropout(float(dropout))
        self.fc = nn.Linear(self.hidden_size, NUM_CLASSES)
        if self.ttlc_bins > 0:
            self.ttlc = nn.Linear(self.hidden_size, self.ttlc_bins)

    def forward(self, x: torch.Tensor, history_length: torch.Tensor | None = None) -> torch.Tensor:
        """
        Return the logits (N, 3) of right-aligned windows.

        :param x: (N, T, F) normalised windows, newest step last.
        :param history_length: (N,) valid steps per window (1..T), ``None`` for all T.
        :return: (N, 3) logits over [LCL, LCR, LK].
        """
        return self.fc(self.dropout(self._last_hidden(x, history_length)))

    def forward_heads(self, x: torch.Tensor, history_length: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """
        Return the class logits (N, 3) and the TTLC bin logits (N, bins), or ``None``.

        :param x: (N, T, F) normalised windows, newest step last.
        :param history_length: (N,) valid steps per window (1..T), ``None`` for all T.
        :return: class logits and time-to-lane-change logits (``None`` without that head).
        """
        h = self.dropout(self._last_hidden(x, history_length))
        return self.fc(h), (self.ttlc(h) if self.ttlc_bins > 0 else None)

    def _last_hidden(self, x: torch.Tensor,
                     history_length: torch.Tensor | None) -> torch.Tensor:
        """Return the LSTM's hidden state (N, hidden) after each window's newest step."""
        if history_length is None:
            _, (h, _) = self.lstm(x)
            return h[-1]
        steps = x.shape[1]
        lengths = torch.as_tensor(history_length, dtype=torch.int64).clamp(1, steps)
        # move the valid (last) steps of each window to the front for packing
        shift = (torch.arange(steps)[None, :] + (steps - lengths)[:, None]) % steps
        front = torch.gather(x, 1, shift[:, :, None].expand(-1, -1, x.shape[2]))
        packed = pack_padded_sequence(front, lengths, batch_first=True, enforce_sorted=False)
        _, (h, _) = self.lstm(packed)
        return h[-1]
