"""The paper's data: the 15 signals, Table 3's faults, SDIs, augmentation maps, folds and
the datamodule."""
