"""
Model checkpoints: one ``torch.save`` of a plain dict, loadable with ``weights_only=True``.

The dict holds the weights, the feature layout (names, in order), the normalisation fitted on
the training split, the label horizon, the window length and, as JSON strings, the training
data description and the metrics; a ``.json`` file beside the checkpoint repeats everything but
the tensors for people. Loading needs no training code state. A checkpoint whose layout is not
the one the caller feeds is refused with :class:`ModelError`.

Version 2 adds the optional time-to-lane-change head: ``ttlc_edges`` (bin edges, s) and its
weights in the state dict. Version 1 checkpoints (no such head) still load, with
``ttlc_edges = None``.

:func:`save_checkpoint` also writes the ``.npz`` export that the nodes run without torch
(:mod:`lc_predictor.model.numpy_lstm`), with the ``.pt``'s hash; :func:`export_npz` (or
``python -m lc_predictor.model.checkpoint model.pt``) writes it for an existing checkpoint.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from lc_predictor.maneuvers import CLASS_NAMES
from lc_predictor.model.features import Normalisation
from lc_predictor.model.loaded import (check_metadata, file_sha256, FORMAT, LoadedModel,
                                       ModelError, READABLE_VERSIONS, VERSION)
from lc_predictor.model.lstm import LaneChangeLSTM
from lc_predictor.model.numpy_lstm import save_npz
import torch

__all__ = ['export_npz', 'FORMAT', 'load_checkpoint', 'LoadedModel', 'ModelError',
           'READABLE_VERSIONS', 'save_checkpoint', 'VERSION']


def save_checkpoint(path: Path, loaded: LoadedModel) -> Path:
    """
    Write the checkpoint, a JSON description and the torch-free ``.npz`` export beside it.

    :param path: the ``.pt`` file to write.
    :param loaded: model and metadata.
    :return: the path of the JSON description.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        'format': FORMAT,
        'version': VERSION,
        'state_dict': {k: torch.as_tensor(v).detach().clone()  # torch or numpy weights
                       for k, v in loaded.model.state_dict().items()},
        'n_features': loaded.model.n_features,
        'hidden_size': loaded.model.hidden_size,
        'feature_names': list(loaded.feature_names),
        'layout': loaded.layout,
        'class_names': list(CLASS_NAMES),
        'norm_mean': torch.as_tensor(loaded.normalisation.mean, dtype=torch.float32),
        'norm_std': torch.as_tensor(loaded.normalisation.std, dtype=torch.float32),
        'horizon_s': float(loaded.horizon_s),
        'steps': int(loaded.steps),
        'restart_steps': int(loaded.restart_steps),
        'training_json': json.dumps(loaded.training, sort_keys=True, default=str),
        'metrics_json': json.dumps(loaded.metrics, sort_keys=True, default=str),
    }
    if loaded.ttlc_edges is not None:
        if len(loaded.ttlc_edges) - 1 != loaded.model.ttlc_bins:
            raise ModelError(f'{len(loaded.ttlc_edges)} TTLC edges for a head of '
                             f'{loaded.model.ttlc_bins} bins')
        payload['ttlc_edges'] = [float(e) for e in loaded.ttlc_edges]
    torch.save(payload, path)
    description = {k: v for k, v in payload.items()
                   if k not in ('state_dict', 'norm_mean', 'norm_std', 'training_json',
                                'metrics_json')}
    description.update(training=loaded.training, metrics=loaded.metrics)
    json_path = path.with_suffix('.json')
    json_path.write_text(json.dumps(description, indent=2, sort_keys=True, default=str) + '\n')
    save_npz(path.with_suffix('.npz'), loaded, file_sha256(path))
    return json_path


def load_checkpoint(path: Path,
                    feature_names: tuple[str, ...] | list[str] | None = None) -> LoadedModel:
    """
    Read a checkpoint, refusing one of another format or feature layout.

    :param path: the ``.pt`` file.
    :param feature_names: the layout the caller will feed; ``None`` accepts the stored one.
    :return: the model in eval mode with its metadata.
    :raises ModelError: when the file is not such a checkpoint or its layout differs.
    """
    try:
        payload = torch.load(Path(path), map_location='cpu', weights_only=True)
    except FileNotFoundError:
        raise ModelError(f'cannot read checkpoint {path}: no such file') from None
    except Exception as error:  # noqa: B902 - torch raises many types for a bad file
        detail = ' '.join(str(error).split())[:160]  # torch's texts span many lines
        raise ModelError(f'cannot read checkpoint {path}: corrupt, truncated or not a torch '
                         f'checkpoint ({type(error).__name__}: {detail})') from error
    if not isinstance(payload, dict) or payload.get('format') != FORMAT:
        raise ModelError(f'{path} is not a {FORMAT} checkpoint')
    if payload.get('version') not in READABLE_VERSIONS:
        raise ModelError(f'{path} has checkpoint version {payload.get("version")}, '
                         f'this code reads versions {READABLE_VERSIONS}')
    check_metadata(path, payload, feature_names)
    edges = payload.get('ttlc_edges')
    model = LaneChangeLSTM(payload['n_features'], payload['hidden_size'],
                           ttlc_bins=len(edges) - 1 if edges else 0)
    try:
        model.load_state_dict(payload['state_dict'])
    except RuntimeError as error:
        detail = ' '.join(str(error).split())[:160]
        raise ModelError(f'{path}: weights do not fit the stored model ({detail})') from error
    model.eval()
    return LoadedModel(
        model=model,
        normalisation=Normalisation(payload['norm_mean'].numpy(), payload['norm_std'].numpy()),
        feature_names=tuple(payload['feature_names']),
        layout=str(payload['layout']),
        horizon_s=float(payload['horizon_s']),
        steps=int(payload['steps']),
        training=json.loads(payload['training_json']),
        metrics=json.loads(payload['metrics_json']),
        ttlc_edges=tuple(float(e) for e in edges) if edges else None,
        restart_steps=int(payload.get('restart_steps', 1)),
    )


def export_npz(path: Path) -> Path:
    """
    Write (again) the ``.npz`` export of an existing checkpoint, beside it.

    :param path: the ``.pt`` file.
    :return: the path of the ``.npz``.
    :raises ModelError: when the checkpoint cannot be read.
    """
    path = Path(path)
    return save_npz(path.with_suffix('.npz'), load_checkpoint(path), file_sha256(path))


def main(argv: list[str] | None = None) -> int:
    """Export the checkpoints named on the command line to their torch-free ``.npz``."""
    parser = argparse.ArgumentParser(description='Write the torch-free .npz beside each .pt '
                                     '(what the nodes load without importing torch).')
    parser.add_argument('checkpoints', type=Path, nargs='+', help='.pt files')
    args = parser.parse_args(argv)
    for path in args.checkpoints:
        try:
            print(export_npz(path))
        except ModelError as error:
            print(f'error: {error}', file=sys.stderr)
            return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
