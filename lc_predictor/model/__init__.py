"""LSTM lane-change predictor: features, dataset, training, evaluation, checkpoints (torch)."""
