# @package _global_
# Default (`make run`): the whole pipeline on a 2-core CPU in <= 20 minutes.
# Changed from the paper, each for the time budget:
# - flights 48 min each (paper: 67-327 min) at an SDI stride of 4 s: ~3,600 SDIs, ~48 fault
#   episodes per flight (more flight minutes buy more distinct faults, which is what the
#   net lacks; a finer stride only adds near-copies);
# - images 32x32 (2 x 1 copies of the SDI, padded as the paper pads 224x224);
# - VGG16 at 1/8 width (2,104,354 parameters; training ~0.8 ms per image at 32^2, 2 threads,
#   against ~644 ms for the full net at 224^2), from random initialisation: no machine here
#   can download the ImageNet weights, and only the full-width net could take them;
# - Adam at lr 3e-4, batch 32, 20 epochs instead of SGD at 1e-4, batch 100, 50 epochs: from
#   random init, SGD (lr 1e-4 to 1e-2) did not leave the majority-class plateau in 8 epochs;
# - three of the seven methods (conf/augment/operations.yaml) and folds 0 and 1 of the five.
# What it does not reach: macro-F1 0.5. Trained from scratch at this scale the net memorises
# its training windows (train accuracy climbs, validation and test stay near the majority rate);
# see README "Measured here" for what would.
defaults:
  - override /augment: operations
profile: cpu
sdi:
  stride_s: 2.0
augment:
  image_size: 32
model:
  arch: vgg16_bn
  width: 0.125
  weights: random
  dropout: 0.0
train:
  optimizer: adam
  lr: 2.0e-3
  scheduler: onecycle
  warmup_fraction: 0.3
  batch_size: 128
  epochs: 12
cv:
  folds: [0]
prune:
  epochs: 5           # fine-tuning after pruning (a 1%-size net trains in about a second per epoch)
tune:
  trials: 8           # per criterion (paper profile: 20)
  startup_trials: 4   # then 4 TPE trials (with Optuna's 10 the 8 trials would all be random)
evaluate:
  latency_runs: 30
