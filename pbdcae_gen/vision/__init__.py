"""The PB-DCAE: config, model, binarization, checkpoints, export to a bundle, random models, training, evaluation."""
