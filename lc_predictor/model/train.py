"""
Train the LSTM lane-change predictor and write a checkpoint (library function and CLI).

Training uses the training vehicles of a :class:`WindowDataset` only: a seeded share of those
vehicles (``val_fraction``) is held out for early stopping on the validation loss (the training
objective on the held-out vehicles), the normalisation is fitted on the rows of the remaining
fit windows. Regularisation: dropout before the linear layer, decoupled weight decay (AdamW),
gradient-norm clipping, and history-length augmentation: a share ``short_fraction`` of the
training batches is cut to a random history of ``min_history``..30 steps (the LSTM from a zero
state over the last h steps, as the node runs a vehicle seen for less than 3 s), so that short
histories are in-distribution.

Lateral-noise augmentation (layouts with ``target.lateral_offset`` and ``target.vd``: P_C, P_D):
SUMO vehicles keep their lane exactly on its centre line (offset and lateral speed 0 in over 90 %
of lane-keeping rows), real vehicles do not (CommonRoad US-101 dev: per-vehicle mean offset
spread 0.5 m, median |v_d| 0.12 m/s), so a model trained on raw SUMO reads any offset as a
change. Each training and validation window therefore gets, in SI units before normalisation, a
constant offset bias ~ N(0, ``lateral_bias_m``), a sinusoidal wobble of amplitude
U(0, ``lateral_wobble_m``) and period U(4, 12) s with its consistent lateral speed, plus white
lateral-speed noise ~ N(0, ``lateral_speed_noise_mps``).

Time to lane change (``ttlc_weight > 0``, the default): a second head over 0.5 s bins of the
time to the crossing (:mod:`lc_predictor.model.ttlc`) is trained jointly; its cross-entropy,
over the windows of a batch that have a true change only, is added to the class loss with weight
``ttlc_weight`` (and to the validation loss that early stopping watches).

Fine-tuning (``initial``): training starts from the weights of a loaded model and keeps its
normalisation, e.g. a model pre-trained on simulation tuned on real recordings.

Class balance: ``class_weighting='none'`` (default) trains on the windows as sampled (LK
subsampled with the dataset's stride, every lane-change window kept), so the probabilities are
calibrated for windows sampled that way; ``'inverse'`` weighs the loss by inverse class
frequency (higher recall of changes, probabilities pushed towards a change, more false alarms).
Everything is seeded and runs on deterministic CPU kernels.

CLI::

    python -m lc_predictor.model.train --synthetic 300 --layout P_A --out reports/model/p_a.pt
    python -m lc_predictor.model.train --dataset windows.npz --out model.pt

``--dataset`` takes a dataset saved with :meth:`WindowDataset.save` (built from real or SUMO
data by the dataset tools); ``--synthetic N`` trains on N synthetic vehicles (smoke runs only).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
import time
from typing import Sequence

from lc_predictor.maneuvers import NUM_CLASSES
from lc_predictor.model.checkpoint import LoadedModel, save_checkpoint
from lc_predictor.model.dataset import build_windows, class_weights, split_vehicles
from lc_predictor.model.dataset import WindowDataset
from lc_predictor.model.features import has_lateral, LATERAL, layout_features, LAYOUTS
from lc_predictor.model.features import Normalisation
from lc_predictor.model.lstm import HIDDEN_SIZE, LaneChangeLSTM, set_deterministic
from lc_predictor.model.synthetic import synthetic_scene
from lc_predictor.model.ttlc import bin_edges, bin_targets, TTLC_BIN_S
from lc_predictor.shared_data import PROJECT_ROOT
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np
import torch
from torch import nn
from tqdm import tqdm


@dataclass
class TrainConfig:
    """Hyper-parameters of one training run."""

    seed: int = 0
    epochs: int = 40
    batch_size: int = 128
    learning_rate: float = 1e-3
    weight_decay: float = 1e-3
    dropout: float = 0.3
    clip_norm: float = 1.0
    patience: int = 4
    val_fraction: float = 0.2
    hidden_size: int = HIDDEN_SIZE
    class_weighting: str = 'none'  # 'none' or 'inverse'
    short_fraction: float = 0.3
    min_history: int = 10
    max_epoch_windows: int = 0  # > 0: each epoch draws this many fit windows (time budget)
    max_val_windows: int = 0  # > 0: a fixed seeded sample of this many validation windows
    lateral_bias_m: float = 0.45
    lateral_wobble_m: float = 0.3
    lateral_speed_noise_mps: float = 0.1
    threads: int = 1
    ttlc_weight: float = 0.5  # 0: no time-to-lane-change head
    ttlc_bin_s: float = TTLC_BIN_S


def lateral_noise(rng: np.random.Generator, n: int, steps: int,
                  config: TrainConfig) -> np.ndarray:
    """
    Return lateral-offset and lateral-speed perturbations of ``n`` windows (SI units).

    :param rng: random generator.
    :param n: windows.
    :param steps: steps per window.
    :param config: the noise magnitudes.
    :return: float32 (n, steps, 2): offset (m) and lateral speed (m/s), oldest step first.
    """
    t = np.arange(steps) * FRAME_PERIOD_S
    bias = rng.normal(0.0, config.lateral_bias_m, n)[:, None]
    amplitude = rng.uniform(0.0, config.lateral_wobble_m, n)[:, None]
    omega = (2.0 * np.pi / rng.uniform(4.0, 12.0, n))[:, None]
    phase = rng.uniform(0.0, 2.0 * np.pi, n)[:, None] + omega * t[None, :]
    offset = bias + amplitude * np.sin(phase)
    speed = amplitude * omega * np.cos(phase) + rng.normal(
        0.0, config.lateral_speed_noise_mps, (n, steps))
    return np.stack([offset, speed], axis=2).astype(np.float32)


def _perturb(x: torch.Tensor, noise: np.ndarray | None, columns: list[int],
             std: np.ndarray) -> torch.Tensor:
    """Add SI lateral noise (n, steps, 2) to the normalised lateral columns of windows."""
    if noise is None or not columns:
        return x
    x = x.clone()
    x[:, :, columns] += torch.from_numpy(noise[:, -x.shape[1]:] / std[columns])
    return x


def _ttlc_loss(ttlc_logits: torch.Tensor | None, target: torch.Tensor,
               reduction: str = 'mean') -> torch.Tensor:
    """Return the cross-entropy of the TTLC bins over the windows with a target (>= 0)."""
    valid = target >= 0
    if ttlc_logits is None or not bool(valid.any()):
        return torch.zeros(())
    return nn.functional.cross_entropy(ttlc_logits[valid], target[valid], reduction=reduction)


def _loss(model: LaneChangeLSTM, rows: torch.Tensor, windows: torch.Tensor,
          labels: torch.Tensor, lengths: torch.Tensor, weights: torch.Tensor,
          noise: np.ndarray | None = None, columns: list[int] | None = None,
          std: np.ndarray | None = None, ttlc_target: torch.Tensor | None = None,
          ttlc_weight: float = 0.0) -> float:
    """
    Return the validation objective, no gradients.

    The (class-weighted) mean cross-entropy over the windows plus ``ttlc_weight`` times the
    mean TTLC cross-entropy over the windows with a true change.
    """
    if len(labels) == 0:
        return float('nan')
    total, norm, ttlc_total = 0.0, 0.0, 0.0
    criterion = nn.CrossEntropyLoss(weight=weights, reduction='sum')
    with torch.no_grad():
        for start in range(0, len(labels), 2048):
            batch = slice(start, start + 2048)
            short = bool((lengths[batch] < windows.shape[1]).any())
            x = rows[windows[batch]]
            if noise is not None:
                x = _perturb(x, noise[batch], columns, std)
            logits, ttlc_logits = model.forward_heads(x, lengths[batch] if short else None)
            total += float(criterion(logits, labels[batch]))
            norm += float(weights[labels[batch]].sum())
            if ttlc_target is not None:
                ttlc_total += float(_ttlc_loss(ttlc_logits, ttlc_target[batch], 'sum'))
    loss = total / max(norm, 1e-12)
    if ttlc_target is not None and ttlc_weight > 0 and bool((ttlc_target >= 0).any()):
        loss += ttlc_weight * ttlc_total / float((ttlc_target >= 0).sum())
    return loss


def _history_length(rng: np.random.Generator, steps: int, config: TrainConfig) -> int:
    """Return the history length of a training batch: random for a share of the batches."""
    if config.short_fraction <= 0 or config.min_history >= steps:
        return steps
    if rng.random() >= config.short_fraction:
        return steps
    return int(rng.integers(config.min_history, steps, endpoint=True))


def train_model(data: WindowDataset, layout: str, config: TrainConfig | None = None, *,
                progress: bool = True,
                initial: LoadedModel | None = None) -> tuple[LoadedModel, list[dict]]:
    """
    Fit an LSTM on the training windows.

    :param data: the training split (every window of it may be used).
    :param layout: name of the feature layout of ``data`` (checked against its features).
    :param config: hyper-parameters.
    :param progress: show a tqdm bar over the epochs.
    :param initial: start from this model's weights and normalisation (fine-tuning); its
        layout must be ``layout``; a TTLC head is added (freshly initialised) if it has none.
    :return: the best model (lowest validation loss) with its metadata, and the per-epoch log.
    """
    config = config or TrainConfig()
    if tuple(layout_features(layout)) != tuple(data.feature_names):
        raise ValueError(f'dataset features are not layout {layout!r}')
    set_deterministic(config.seed, config.threads)
    fit_mask, val_mask = split_vehicles(data.vehicle_id, 1.0 - config.val_fraction,
                                        seed=config.seed + 1)
    fit, val = data.select(fit_mask), data.select(val_mask)
    if 0 < config.max_val_windows < len(val):
        pick = np.random.default_rng(config.seed + 2).choice(len(val), config.max_val_windows,
                                                             replace=False)
        val = val.select(np.sort(pick))
    if initial is not None:
        if tuple(initial.feature_names) != tuple(data.feature_names):
            raise ValueError(f'the initial model is not layout {layout!r}')
        norm = initial.normalisation
    else:
        norm = Normalisation.fit(data.features[np.unique(fit.window_rows)])
    rows = torch.from_numpy(norm.apply(data.features))
    fit_windows = torch.from_numpy(fit.window_rows)
    val_windows = torch.from_numpy(val.window_rows)
    fit_labels = torch.from_numpy(fit.label)
    val_labels = torch.from_numpy(val.label)
    val_lengths = torch.from_numpy(val.lengths())
    fit_lengths = torch.from_numpy(fit.lengths())
    if config.class_weighting == 'inverse':
        weights = torch.from_numpy(class_weights(fit.label))
    elif config.class_weighting == 'none':
        weights = torch.ones(NUM_CLASSES)
    else:
        raise ValueError(f'unknown class weighting {config.class_weighting!r}')
    criterion = nn.CrossEntropyLoss(weight=weights)
    edges = bin_edges(data.horizon_s, config.ttlc_bin_s) if config.ttlc_weight > 0 else None
    ttlc_bins = len(edges) - 1 if edges is not None else 0
    hidden = initial.model.hidden_size if initial is not None else config.hidden_size
    model = LaneChangeLSTM(len(data.feature_names), hidden, config.dropout, ttlc_bins)
    if initial is not None:
        state = {k: v for k, v in initial.model.state_dict().items()
                 if ttlc_bins > 0 or not k.startswith('ttlc.')}
        model.load_state_dict(state, strict=False)
    fit_ttlc = val_ttlc = None
    if edges is not None:
        fit_ttlc = torch.from_numpy(bin_targets(fit.time_to_lane_change, fit.label, edges))
        val_ttlc = torch.from_numpy(bin_targets(val.time_to_lane_change, val.label, edges))
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.learning_rate,
                                  weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    noisy = has_lateral(data.feature_names) and config.lateral_bias_m + \
        config.lateral_wobble_m + config.lateral_speed_noise_mps > 0
    columns = [data.feature_names.index(n) for n in LATERAL] if noisy else []
    val_noise = lateral_noise(np.random.default_rng(config.seed + 3), len(val), data.steps,
                              config) if noisy else None
    best_loss, best_state, best_epoch, stale = float('inf'), None, -1, 0
    log = []
    epochs = tqdm(range(config.epochs), desc=f'train {layout}', disable=not progress,
                  leave=False)
    for epoch in epochs:
        model.train()
        order = rng.permutation(len(fit_labels))
        if config.max_epoch_windows > 0:
            order = order[:config.max_epoch_windows]
        order = torch.from_numpy(order)
        running = 0.0
        for start in range(0, len(order), config.batch_size):
            batch = order[start:start + config.batch_size]
            optimiser.zero_grad()
            # one length per batch: the last h steps from a zero state, as packing would give
            h = _history_length(rng, data.steps, config)
            x = rows[fit_windows[batch][:, -h:]]
            lengths = fit_lengths[batch].clamp(max=h)
            if noisy:
                x = _perturb(x, lateral_noise(rng, len(batch), data.steps, config), columns,
                             norm.std)
            short = bool((lengths < h).any())  # padded windows of short tracks (real data)
            logits, ttlc_logits = model.forward_heads(x, lengths if short else None)
            loss = criterion(logits, fit_labels[batch])
            if fit_ttlc is not None:
                loss = loss + config.ttlc_weight * _ttlc_loss(ttlc_logits, fit_ttlc[batch])
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), config.clip_norm)
            optimiser.step()
            running += float(loss.detach()) * len(batch)
        model.eval()
        train_loss = running / max(len(order), 1)
        val_loss = _loss(model, rows, val_windows, val_labels, val_lengths, weights,
                         val_noise, columns, norm.std, val_ttlc, config.ttlc_weight)
        monitored = val_loss if np.isfinite(val_loss) else train_loss
        log.append({'epoch': epoch, 'train_loss': train_loss, 'val_loss': val_loss})
        epochs.set_postfix(train=f'{train_loss:.3f}', val=f'{val_loss:.3f}')
        if monitored < best_loss - 1e-4:
            best_loss, best_epoch, stale = monitored, epoch, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            stale += 1
            if stale >= config.patience:
                break
    model.load_state_dict(best_state)
    model.eval()
    training = {
        'layout': layout, 'config': vars(config), 'best_epoch': best_epoch,
        'best_val_loss': best_loss, 'epochs_run': len(log),
        'fit_windows': fit.class_counts().tolist(), 'val_windows': val.class_counts().tolist(),
        'fit_vehicles': int(len(np.unique(fit.vehicle_id))),
        'val_vehicles': int(len(np.unique(val.vehicle_id))),
        'class_weights': weights.tolist(), 'lk_stride': data.lk_stride,
        'data': data.description,
    }
    if initial is not None:
        training['initial'] = {'layout': initial.layout, 'training': initial.training}
    loaded = LoadedModel(model=model, normalisation=norm, feature_names=data.feature_names,
                         layout=layout, horizon_s=data.horizon_s, steps=data.window_steps,
                         training=training, metrics={},
                         ttlc_edges=tuple(edges.tolist()) if edges is not None else None,
                         restart_steps=data.restart_steps)
    return loaded, log


def synthetic_dataset(n_vehicles: int, layout: str, seed: int, *, frames: int = 100,
                      lk_stride: int = 5) -> WindowDataset:
    """Build a dataset of synthetic vehicles (see :mod:`lc_predictor.model.synthetic`)."""
    scene = synthetic_scene(n_vehicles, frames, seed=seed)
    return build_windows(scene.nbh, scene.characteristics, scene.label,
                         scene.time_to_lane_change, layout_features(layout),
                         lk_stride=lk_stride, horizon_s=3.0,
                         description={'source': 'synthetic', 'vehicles': n_vehicles,
                                      'seed': seed})


def load_training_data(args: argparse.Namespace) -> WindowDataset:
    """Return the dataset named on the command line."""
    if args.dataset:
        data = WindowDataset.load(Path(args.dataset))
        if tuple(data.feature_names) != layout_features(args.layout):
            raise SystemExit(f'{args.dataset} does not hold layout {args.layout}')
        return data
    return synthetic_dataset(args.synthetic, args.layout, args.data_seed)


def main(argv: Sequence[str] | None = None) -> int:
    """Train on the training vehicles of a dataset and write the checkpoint."""
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--dataset', help='WindowDataset .npz file')
    source.add_argument('--synthetic', type=int, metavar='N', help='N synthetic vehicles')
    parser.add_argument('--layout', default='P_A', choices=sorted(LAYOUTS))
    parser.add_argument('--out', default=str(PROJECT_ROOT / 'reports' / 'model' / 'model.pt'))
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--data-seed', type=int, default=0)
    parser.add_argument('--split-seed', type=int, default=0)
    parser.add_argument('--epochs', type=int, default=TrainConfig.epochs)
    parser.add_argument('--threads', type=int, default=1)
    args = parser.parse_args(argv)
    started = time.monotonic()
    data = load_training_data(args)
    train_mask, test_mask = split_vehicles(data.vehicle_id, 0.75, seed=args.split_seed)
    train = data.select(train_mask)
    print(f'{len(data)} windows, {len(np.unique(data.vehicle_id))} vehicles; training on '
          f'{len(train)} windows of {len(np.unique(train.vehicle_id))} vehicles '
          f'(LCL, LCR, LK = {train.class_counts().tolist()})')
    loaded, log = train_model(
        train, args.layout, TrainConfig(seed=args.seed, epochs=args.epochs, threads=args.threads))
    loaded.training['split'] = {'fraction': 0.75, 'seed': args.split_seed,
                                'test_vehicles': np.unique(data.vehicle_id[test_mask]).tolist()}
    loaded.training['seconds'] = round(time.monotonic() - started, 1)
    loaded.metrics = {'epochs': log}
    json_path = save_checkpoint(Path(args.out), loaded)
    print(f'best epoch {loaded.training["best_epoch"]} of {len(log)}, validation loss '
          f'{loaded.training["best_val_loss"]:.4f}; wrote {args.out} and {json_path} '
          f'({Path(args.out).stat().st_size / 1e6:.2f} MB)')
    print(json.dumps(log[-1]))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
