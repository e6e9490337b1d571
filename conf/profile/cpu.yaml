# @package _global_
# Default (`make run`): the whole pipeline on a 2-core CPU in <= 30 minutes, with a net that
# learns. Each change from the paper names the row of reports/ablation.md (`make ablate`: fold
# 0, validation accuracy, grouped and random folds) that chose it, or what it is for; the
# numbers are in reports/, the reasoning in docs/results.md ("Which settings make the net learn?").
# - flights of 4x Table 1's durations at an SDI stride of 8 s (as many SDIs as Table 1 at 2 s):
#   more distinct fault episodes, not more overlapping windows (rows data=table1x4_stride8
#   against data=table1_stride2; data=table1_stride1 buys leakage: random up, grouped not);
# - images 32x32 (2 x 1 copies of the SDI, padded as the paper pads 224x224);
# - VGG16 at 1/8 width from random initialisation: no machine here can download the ImageNet
#   weights, and only the full-width net could take them (rows model.width=*);
# - vgg16_bn, no dropout, Adam with a OneCycle schedule, batch 128 (the fastest per image,
#   make bench), 12 epochs (rows model.arch=vgg16, model.dropout=0.5, train.scheduler=none,
#   train.epochs=6 and =24);
# - two of the seven methods, All_Repeat and All_Flip (conf/augment/repeat_flip.yaml: at 32x32
#   there is one copy across, so the LR_Flip methods equal their unflipped twins; row
#   method=all_repeat against the base's All_Tile), on fold 0 only of the five;
# - tuning and pruning as the paper's, with 8 Optuna trials per criterion (4 epochs on a quarter
#   of the training windows: make fidelity chose it) searching the size-accuracy front, and a
#   longer, faster re-training (prune: below; chosen with benchmarks/prune_recipe.py, one
#   setting at a time, l1 at ratio 0.9).
defaults:
  - override /augment: repeat_flip
profile: cpu
flights:
  Y_lto: {duration_min: 1180}
  B1_cruise: {duration_min: 604}
  B1_free: {duration_min: 1308}
  B2_lto: {duration_min: 268}
  D_cruise: {duration_min: 648}
sdi:
  stride_s: 8.0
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
prune:               # chosen on fold 0's validation part (benchmarks/prune_recipe.py)
  epochs: 15          # 5 epochs fall far short; 25 still gain, at 5/3 of the time
  lr: 6.0e-3          # 3x train.lr: better than 2e-3 at 15 epochs
  distill_weight: 0.9       # under one ratio for every layer distilling helped every criterion
  distill_temperature: 4.0  # at ratio 0.9; under this allocation three of four (validation,
  # distilled / not, at 0.8: random 89.1 / 88.1, l1 89.0 / 87.5, l2 88.8 / 87.6, taylor 87.4 /
  # 87.9; docs/results.md); 10 distilled epochs fell short of 15 undistilled
  near_retrains: 1     # the near net's search checks only the net at near_share (10 %) of the
  # parent's parameters: each re-training costs about 2 minutes of make run's 30 (schema: 3)
  # min_channels: 4 (the schema's default): Torch-Pruning's plain uniform ratio would leave the
  # 16-channel convs of this 1/8-width net 1 channel each
  classifier_ratio: 0.96  # at 32x32 the first hidden Linear reads the last conv's 1x1 map
  # copied 7x7 times: at one ratio of 0.9 it holds 86 % of the budget net, whose convs keep 4-6
  # channels. Convs at 0.80 and the classifier at 0.96, the same size (21,188 against 21,145),
  # re-trained to validation accuracy random 85.8 -> 89.1 %, l1 85.4 -> 89.0, l2 86.6 -> 88.8,
  # taylor 86.3 -> 87.4 (parent 89.7; prune_recipe.py --criterion C --ratio 0.8 against
  # prune_recipe.py prune.classifier_ratio=null --criterion C --ratio 0.9); the budget is met
  # from ratio 0.80 on
tune:
  trials: 8           # per criterion (paper profile: 20)
  startup_trials: 4   # then 4 TPE trials (with Optuna's 10 the 8 trials would all be random)
  prefix: true        # a trial is the first tune.epochs of prune's own re-training of its net
  epochs: 2           # (make fidelity: rank correlation with the full re-training, random / l1 /
  # l2 / taylor, 0.94 / 0.94 / 1.00 / 0.94, about 20 s a trial). Short trials of their own
  # ranked worse: 4 epochs on a quarter of the windows 0.77 / 0.77 / 1.00 / 1.00 (6 s), the same
  # distilled 0.66 / 0.83 / 0.83 / 0.94, 8 epochs (random, l1) 0.71 / 1.00, half the windows
  # 0.60 / 0.54
  budget_net: largest # inside the budget the trials cannot tell neighbours apart: l2's put
  # 12,786 parameters 0.2 point above 21,188 after 2 epochs, which re-trained in full reach 86.1
  # and 88.8 %; the epoch-2 scores of two ratios disagree with their finished order by up to 16
  # points (make fidelity's curves), while the finished re-trainings gain with size at every
  # criterion (one pair of neighbours within 0.3 point)
  ratio_max: 0.93     # the Pareto search spans ratio 0.5-0.93, 90,294 to 6,490 parameters: past
  # 0.93 every conv is at min_channels and every ratio the same net (the schema's 0.97 spent 4
  # of random's 8 trials there)
evaluate:
  latency_runs: 30
generalize:
  shallow_epochs: 8   # the shallow CNN costs about what the 1/8-width VGG16 does per window
  flight_scale: 0.25  # fresh and fault-free flights of Table 1's durations (~1,000 min each; the
                      # full 4,000 min would take ~9 of make generalize's 30 minutes to fly twice)
