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
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path

from lc_predictor.maneuvers import CLASS_NAMES
from lc_predictor.model.features import Normalisation
from lc_predictor.model.lstm import LaneChangeLSTM
import torch

FORMAT = 'lc_predictor.lane_change_lstm'
VERSION = 2
READABLE_VERSIONS = (1, 2)


class ModelError(Exception):
    """A checkpoint that cannot be used: wrong format, version or feature layout."""


@dataclass
class LoadedModel:
    """A model ready for inference, with everything it needs to prepare its input."""

    model: LaneChangeLSTM
    normalisation: Normalisation
    feature_names: tuple[str, ...]
    layout: str
    horizon_s: float
    steps: int
    training: dict
    metrics: dict
    ttlc_edges: tuple[float, ...] | None = None  # bin edges (s) of the TTLC head, if any


def save_checkpoint(path: Path, loaded: LoadedModel) -> Path:
    """
    Write the checkpoint and a JSON description beside it.

    :param path: the ``.pt`` file to write.
    :param loaded: model and metadata.
    :return: the path of the JSON description.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        'format': FORMAT,
        'version': VERSION,
        'state_dict': {k: v.detach().clone() for k, v in loaded.model.state_dict().items()},
        'n_features': loaded.model.n_features,
        'hidden_size': loaded.model.hidden_size,
        'feature_names': list(loaded.feature_names),
        'layout': loaded.layout,
        'class_names': list(CLASS_NAMES),
        'norm_mean': torch.as_tensor(loaded.normalisation.mean, dtype=torch.float32),
        'norm_std': torch.as_tensor(loaded.normalisation.std, dtype=torch.float32),
        'horizon_s': float(loaded.horizon_s),
        'steps': int(loaded.steps),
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
    stored = tuple(payload['feature_names'])
    if feature_names is not None and tuple(feature_names) != stored:
        missing = [n for n in stored if n not in feature_names]
        extra = [n for n in feature_names if n not in stored]
        raise ModelError(
            f'{path} was trained on layout {payload["layout"]!r} ({len(stored)} features); '
            f'the input has {len(feature_names)} features (missing {missing}, extra {extra}'
            f'{", different order" if not missing and not extra else ""})')
    if list(payload['class_names']) != list(CLASS_NAMES):
        raise ModelError(f'{path} predicts classes {payload["class_names"]}, not {CLASS_NAMES}')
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
        feature_names=stored,
        layout=str(payload['layout']),
        horizon_s=float(payload['horizon_s']),
        steps=int(payload['steps']),
        training=json.loads(payload['training_json']),
        metrics=json.loads(payload['metrics_json']),
        ttlc_edges=tuple(float(e) for e in edges) if edges else None,
    )
