# TensorBoard event files beside metrics.csv (needs the tensorboard package).
backend: tensorboard
