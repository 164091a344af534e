"""
Train the LSTM lane-change predictor and write a checkpoint (library function and CLI).

Training uses the training vehicles of a :class:`WindowDataset` only: a seeded share of those
vehicles (``val_fraction``) is held out for early stopping on the class-weighted cross-entropy,
the normalisation is fitted on the rows of the remaining fit windows, and the loss weighs the
classes by inverse frequency (LK windows are already subsampled with a stride when the dataset
is built). Everything is seeded and runs on deterministic CPU kernels.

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

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from lc_predictor.model.checkpoint import LoadedModel, save_checkpoint
from lc_predictor.model.dataset import build_windows, class_weights, split_vehicles
from lc_predictor.model.dataset import WindowDataset
from lc_predictor.model.features import layout_features, LAYOUTS, Normalisation
from lc_predictor.model.lstm import HIDDEN_SIZE, LaneChangeLSTM, set_deterministic
from lc_predictor.model.synthetic import synthetic_scene
from lc_predictor.shared_data import PROJECT_ROOT


@dataclass
class TrainConfig:
    """Hyper-parameters of one training run."""

    seed: int = 0
    epochs: int = 40
    batch_size: int = 64
    learning_rate: float = 1e-3
    patience: int = 6
    val_fraction: float = 0.2
    hidden_size: int = HIDDEN_SIZE
    threads: int = 1


def _loss(model: LaneChangeLSTM, rows: torch.Tensor, windows: torch.Tensor,
          labels: torch.Tensor, criterion: nn.Module, batch_size: int) -> float:
    """Return the mean loss over a set of windows without gradients."""
    if len(labels) == 0:
        return float('nan')
    total = 0.0
    with torch.no_grad():
        for start in range(0, len(labels), 1024):
            batch = slice(start, start + 1024)
            logits = model(rows[windows[batch]])
            total += float(criterion(logits, labels[batch])) * len(labels[batch])
    return total / len(labels)


def train_model(data: WindowDataset, layout: str, config: TrainConfig | None = None, *,
                progress: bool = True) -> tuple[LoadedModel, list[dict]]:
    """
    Fit an LSTM on the training windows.

    :param data: the training split (every window of it may be used).
    :param layout: name of the feature layout of ``data`` (checked against its features).
    :param config: hyper-parameters.
    :param progress: show a tqdm bar over the epochs.
    :return: the best model (lowest validation loss) with its metadata, and the per-epoch log.
    """
    config = config or TrainConfig()
    if tuple(layout_features(layout)) != tuple(data.feature_names):
        raise ValueError(f'dataset features are not layout {layout!r}')
    set_deterministic(config.seed, config.threads)
    fit_mask, val_mask = split_vehicles(data.vehicle_id, 1.0 - config.val_fraction,
                                        seed=config.seed + 1)
    fit, val = data.select(fit_mask), data.select(val_mask)
    fit_rows = np.unique(fit.window_rows)
    norm = Normalisation.fit(data.features[fit_rows])
    rows = torch.from_numpy(norm.apply(data.features))
    fit_windows = torch.from_numpy(fit.window_rows)
    val_windows = torch.from_numpy(val.window_rows)
    fit_labels = torch.from_numpy(fit.label)
    val_labels = torch.from_numpy(val.label)
    weights = torch.from_numpy(class_weights(fit.label))
    criterion = nn.CrossEntropyLoss(weight=weights)
    model = LaneChangeLSTM(len(data.feature_names), config.hidden_size)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    rng = np.random.default_rng(config.seed)
    best_loss, best_state, best_epoch, stale = float('inf'), None, -1, 0
    log = []
    epochs = tqdm(range(config.epochs), desc=f'train {layout}', disable=not progress,
                  leave=False)
    for epoch in epochs:
        model.train()
        order = torch.from_numpy(rng.permutation(len(fit_labels)))
        running = 0.0
        for start in range(0, len(order), config.batch_size):
            batch = order[start:start + config.batch_size]
            optimiser.zero_grad()
            loss = criterion(model(rows[fit_windows[batch]]), fit_labels[batch])
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            optimiser.step()
            running += float(loss.detach()) * len(batch)
        model.eval()
        train_loss = running / max(len(order), 1)
        val_loss = _loss(model, rows, val_windows, val_labels, criterion, config.batch_size)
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
    loaded = LoadedModel(model=model, normalisation=norm, feature_names=data.feature_names,
                         layout=layout, horizon_s=data.horizon_s, steps=data.steps,
                         training=training, metrics={})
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
