"""
Every-frame prior correction of a model trained on subsampled lane-keeping windows.

Training keeps one lane-keeping (LK) window in ``lk_stride`` but every lane-change window, so a
model fitted to those windows has the class prior of the sample. The predictor node scores a
vehicle on every frame, where LK windows are ``lk_stride`` times as frequent as in training.
By Bayes' rule the posterior odds of LK against each lane change then grow by the same factor
``lk_stride``, that is the LK logit rises by ``log(lk_stride)`` and the other logits stay. A
constant added to the LK bias of the output layer does this exactly. The offset follows from the
sampling design alone; it is not fitted to any evaluation data.
"""

from __future__ import annotations

import copy
import math

from lc_predictor.maneuvers import LANE_KEEP
from lc_predictor.model.checkpoint import LoadedModel
import torch

PRIOR_KEY = 'prior_correction'


def lk_logit_offset(lk_stride: int) -> float:
    """
    Return the LK logit offset that moves a model from 1-in-``lk_stride`` LK to every frame.

    :param lk_stride: frames between the LK windows kept for training (at least 1).
    :return: ``log(lk_stride)``.
    :raises ValueError: for a stride below 1.
    """
    if not lk_stride >= 1:
        raise ValueError(f'lk_stride must be at least 1, got {lk_stride}')
    return math.log(lk_stride)


def prior_corrected(loaded: LoadedModel, lk_stride: int) -> LoadedModel:
    """
    Return a copy whose LK logit is raised by ``log(lk_stride)``: calibrated for every frame.

    The copy's ``training`` records the correction under ``prior_correction`` (offset, stride),
    so a checkpoint says which prior its probabilities are for; the input is left unchanged.

    :param loaded: a model trained with one LK window in ``lk_stride``.
    :param lk_stride: the dataset's LK stride.
    :return: the corrected copy.
    :raises ValueError: for a stride below 1 or a model that is already corrected.
    """
    offset = lk_logit_offset(lk_stride)
    if PRIOR_KEY in loaded.training:
        raise ValueError(f'the model already has a prior correction: '
                         f'{loaded.training[PRIOR_KEY]}')
    out = copy.deepcopy(loaded)
    with torch.no_grad():
        out.model.fc.bias[LANE_KEEP] += offset
    out.training = dict(out.training, **{PRIOR_KEY: {
        'lk_logit_offset': offset, 'lk_stride': int(lk_stride),
        'meaning': 'probabilities calibrated for windows at every frame'}})
    return out
