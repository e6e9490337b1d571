# @package _global_
# Default (`make run`): the whole pipeline on a 2-core CPU in <= 30 minutes, with a net that
# learns. Each change from the paper is backed by a row of reports/ablation.md (`make ablate`:
# fold 0, validation accuracy, random / grouped folds) or says what it is for:
# - flights of 4x the paper's Table 1 durations (~4,000 min; simulated in ~4 min) at an SDI
#   stride of 8 s (~30,000 SDIs, as many as Table 1 at 2 s): the net needs distinct fault
#   episodes to generalise. Same windows, same training time: table1_stride2 66.7 % grouped,
#   table1x4_stride8 76.5 %; twice the windows of 2x the flights (table1x2_stride2) 77.1 % at
#   2.6x the time; a finer stride mostly buys leakage (table1_stride1: 92.4 % random but
#   72.6 % grouped, train 99 %). The old cpu data (48min_stride4) stays at 16-24 %;
# - images 32x32 (2 x 1 copies of the SDI, padded as the paper pads 224x224);
# - VGG16 at 1/8 width (2.1 M parameters), from random initialisation: no machine here can
#   download the ImageNet weights, and only the full-width net could take them;
# - vgg16_bn (a BatchNorm2d after every conv), no dropout, AdamW with a OneCycle schedule to
#   lr 2e-3 over 30 % of the steps, batch 128, 12 epochs. Ablation rows (grouped / random):
#   plain vgg16 63.6 / 72.4 against BN's 66.7 / 80.8; dropout 0.5 61.4 / 78.4; constant lr
#   65.8 / 81.6 (OneCycle is kept from issue 11's exploratory rows, where Adam 3e-4 at a
#   constant lr stayed at 18-19 %); width 1/16 64.7 / 69.7, 1/4 76.1 grouped at 2.6x the time;
#   6 epochs 64.4 / 74.7, 24 epochs 70.7 grouped (train 99.8 %: over-fitting). Batch 128
#   trains 1.6x the images per second of batch 32 here (make bench);
# - two of the seven methods, All_Repeat and All_Flip (conf/augment/repeat_flip.yaml: at 32x32
#   there is one copy across, so the LR_Flip methods equal their unflipped twins, and All_Tile
#   trailed; ablation: All_Repeat 85.5 / 92.5 against All_Tile's 66.7 / 80.8), on fold 0 only
#   of the five: Table 4 compares the methods on one fold, without an STD;
# - tuning and pruning as the paper's, with 8 Optuna trials per criterion (4 of them TPE) on
#   a quarter of the training windows, and a longer, faster re-training (prune: below;
#   measured with benchmarks/prune_recipe.py). The budget stays the paper's 1.033 %: with this recipe l1 at
#   ratio 0.80 / 0.85 / 0.90 (80,392 / 45,329 / 21,145 parameters) reaches 89.1 / 87.4 / 88.2 %
#   validation accuracy, flat within a point, against the parent's 90.6 %.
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
prune:               # measured one at a time on fold 0 (l1 at ratio 0.9, validation accuracy)
  epochs: 15          # 5 epochs: 58.3 %, 15: 71.3 %, 25: 76.2 % (still rising)
  lr: 6.0e-3          # 15 epochs at 2e-3: 71.3 %, at 6e-3: 77.0 %
  # min_channels: 4 (conf/config.yaml): 88.2 % (15 epochs, 6e-3), where Torch-Pruning's plain
  # uniform ratio leaves the 16-channel convs 1 channel each: 77.0 %; then 25 epochs: 88.4 %
tune:
  trials: 8           # per criterion (paper profile: 20)
  startup_trials: 4   # then 4 TPE trials (with Optuna's 10 the 8 trials would all be random)
  train_fraction: 0.25  # 2 epochs on a quarter of the windows (~7 s a trial). Trials score 23-41 %:
  # noise more than a ranking, but within the budget size matters little (below), and 4 epochs
  # on half the windows cost 45 s a trial and still scored 29-33 %
  ratio_min: 0.89     # the 1.033 % budget (21,749 parameters) is met from ratio 0.90 on
  ratio_max: 0.95
evaluate:
  latency_runs: 30
generalize:
  shallow_epochs: 8   # the shallow CNN costs about what the 1/8-width VGG16 does per window
  flight_scale: 0.25  # fresh and fault-free flights of Table 1's durations (~1,000 min each; the
                      # full 4,000 min would take ~9 of make generalize's 30 minutes to fly twice)
