"""VGG16-FDC: the net, its model files, training, scoring, latency, and the baselines."""
