# @package _global_
# Minutes: what the tests and CI run end to end. Each flight long enough for one circuit.
# Two augmentation methods x two folds, a VGG16 at 1/8 width on 32x32 images, 30 epochs; the
# cpu profile's recipe (vgg16_bn, OneCycle), so the tests take batch norm through every stage.
# The smallest settings measured at which every net beats its test part's majority class
# (tests/test_quality.py; 1/16 width, 3 epochs or a 5 s stride answer one class).
defaults:
  - override /augment: pair
profile: smoke
flights:
  Y_lto: {duration_min: 6}
  B1_cruise: {duration_min: 2}
  B1_free: {duration_min: 2}
  B2_lto: {duration_min: 6}
  D_cruise: {duration_min: 2}
sdi:
  stride_s: 2.0
augment:
  image_size: 32
model:
  arch: vgg16_bn
  width: 0.125
  weights: random     # no machine here can download ImageNet weights; width < 1 cannot take them
train:
  optimizer: adam
  lr: 1.0e-3
  scheduler: onecycle
  warmup_fraction: 0.3
  batch_size: 32
  epochs: 30
cv:
  folds: [0, 1]
prune:
  taylor_batches: 2
  epochs: 10
  # measured at ratio 0.5 on two machines' nets (tests/test_quality.py): 1e-3 left l1 and l2
  # answering one class on one of them; 3e-3 kept 0.48-0.91 of every parent there
  lr: 3.0e-3
  # the near net's search as on the cpu profile: only the net at near_share is re-trained (fold
  # 0), so that the smoke run takes that path (and DVC's record of what prune reads holds it)
  near_retrains: 1
tune:
  prefix: true        # as the cpu profile: a trial is the start of prune's re-training
  trials: 2
  startup_trials: 1   # then one TPE trial, so the smoke run exercises TPE
  epochs: 1
  # at 1/16 width with BN the paper's 1 % budget (5,457) is met only near ratio 0.91-0.93 (layers
  # that would round to no channel stay whole, so counts are not monotonic in the ratio); 2 % and
  # [0.90, 0.96] make every trial feasible (measured 3,618-8,377 parameters)
  ratio_min: 0.90
  ratio_max: 0.96
  param_budget_fraction: 0.02
evaluate:
  latency_runs: 3
  latency_warmup: 1
  latency_sizes: [64]
gradcam:
  windows_per_class: 3
generalize:
  vgg16_epochs: 3     # its nets are checked for their reports, not their accuracy
  shallow_epochs: 2
