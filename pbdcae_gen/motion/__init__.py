"""The motion generator: LSTM model, the paper's losses, checkpoints, feature extraction, training, evaluation."""
