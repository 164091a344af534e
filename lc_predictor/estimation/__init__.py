"""Driving characteristics: IDM parameters by GA with eTS-guided bounds, MOBIL incentives."""

from lc_predictor.estimation.characteristics import (Characteristics, CharacteristicsTracker,
                                                     estimate_characteristics)
from lc_predictor.estimation.estimator import EstimatorConfig, IdmEstimate, OnlineIdmEstimator
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.idm import idm_acceleration, IdmFixedParameters
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.mobil import mobil_incentives, MobilIncentives

__all__ = [
    'Characteristics', 'CharacteristicsTracker', 'EstimatorConfig', 'IdmEstimate',
    'IdmFixedParameters', 'LeastSquaresIdmEstimator', 'MobilIncentives', 'OnlineIdmEstimator',
    'VehicleHistory', 'estimate_characteristics', 'idm_acceleration', 'mobil_incentives',
]
