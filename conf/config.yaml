# aerofdc configuration: the single source of truth. `make params` writes its composition
# (the default profile, cpu) to params.yaml, which DVC stages read.
defaults:
  - aircraft: [Y, B1, B2, D]
  - flights: [Y_lto, B1_cruise, B1_free, B2_lto, D_cruise]
  - augment: all      # augment.methods; augment=NAME picks one (conf/augment/)
  - prune: all        # prune.criteria; prune=NAME picks one (conf/prune/)
  - _self_
  - profile: cpu

profile: ???   # set by the profile file

paths:
  data: data
  models: models
  reports: reports

simulate:
  seed: 0
  workers: 2          # parallel processes, one flight each
  control_hz: 30      # pilot update rate; must divide JSBSim's 120 Hz
  settle_s: 20        # flown before recording starts, so initial transients are not recorded
  envelope:           # leaving it ends the flight with a message (aircraft may override)
    min_agl_m: 3.0
    alpha_max_deg: 18.0
    bank_max_deg: 60.0
    pitch_max_deg: 30.0
    speed_min_mps: 35.0

inject:
  seed: 1
  block_s: 60         # one fault per block of data (paper: every 60 s)
  min_duration_s: 10  # shortest fault

sdi:
  stride_s: 5.0       # between window ends; the paper profile's 0.54 s gives ~112k SDIs
  min_fault_s: 2.0    # label rule: a fault counts when present this long in the window
  segment_s: 300      # flight blocks for leak-free folds

augment:
  image_size: 224     # VGG16's input; smaller sizes keep the paper's rule (whole copies, padding)

model:
  arch: vgg16         # vgg16 (the paper's) | vgg16_bn (torchvision's layout with a BatchNorm2d after every conv)
  width: 1.0          # channel multiplier; 1.0 is the paper's VGG16 (134,300,362 parameters)
  dropout: 0.5        # of both hidden Linears (torchvision's)
  weights: imagenet   # imagenet | random | auto (ImageNet if the file can be had, else random)
  mean: 0.449         # input normalisation: ImageNet's RGB mean and std averaged (grey level)
  std: 0.226

train:                # the paper's recipe (Section 4.2)
  optimizer: sgd      # sgd | adam
  lr: 1.0e-4          # constant
  momentum: 0.9
  weight_decay: 0.0   # SGD: L2; Adam: decoupled (AdamW)
  scheduler: none     # none (constant lr) | onecycle | cosine (linear warm-up, then cosine), per step
  warmup_fraction: 0.0  # share of the steps the lr rises over (onecycle, cosine)
  label_smoothing: 0.0
  batch_size: 100
  epochs: 50          # no early stopping; the last epoch's net is the one kept
  limit_batches: null # training batches per epoch; null: all (the paper's). A cap changes what
                      # is learned: for tests of the full-width paths on a CPU (test_paper_profile)
  seed: 0
  strategy: auto      # auto | ddp (Lightning's DDP, one process per device; auto is ddp on more than one)
  devices: 1          # per node: a number, or auto (every GPU); finetune alone trains on more than one
  num_nodes: 1        # machines, each with `devices` processes (SLURM: docs/scaling.md)
  precision: 32-true  # Lightning precision, or auto: bf16-mixed on a GPU with bf16 units, else fp32
  channels_last: false

runtime:              # how fast and where the nets train and score, never what they learn:
                      # DVC, checkpoint fingerprints and Optuna study names leave it out
  accelerator: auto   # Lightning picks a GPU when there is one
  threads: 0          # torch CPU threads; 0 = one per core
  eval_batch_size: 500

cv:
  splitter: random    # random (the paper's: shuffled windows) | grouped (whole flight segments)
  n_folds: 5
  folds: [0, 1, 2, 3, 4]  # the folds finetune trains (a DVC matrix over augment.methods x cv.folds)
  fold: null          # set to train one fold only (DVC matrix entries; Hydra sweeps cv.fold=0,1)
  seed: 0
  val_fraction: 0.1   # of each fold's training part: the validation split for model selection

prune:                # Section 4.3: prune the fine-tuned net, then fine-tune it again
  ratio: null         # share of channels removed from every conv and hidden Linear; null: tuned
  taylor_batches: 10  # training batches the Taylor scores (Eq. 17) average over
  epochs: 10          # fine-tuning after pruning, on the same fold's training part
  lr: null            # lr of that fine-tuning and of the tuning trials; null: train.lr
  min_channels: 4     # every pruned layer keeps at least this many (binds only in narrow nets)

tune:                 # Optuna: the pruning ratio, once per criterion, on fold 0's train/val split
  trials: 20
  startup_trials: 10  # random trials before TPE (Optuna's default); fewer than trials, or TPE never starts
  epochs: 2           # fine-tuning per trial before it is scored on validation data
  train_fraction: 1.0 # share of fold 0's training windows a trial fine-tunes on (seeded subset)
  ratio_min: 0.80
  ratio_max: 0.97
  param_budget_fraction: 0.01033  # the paper's 1,387,333 of 134,300,362 parameters
  objective: accuracy # accuracy: best validation accuracy within the budget; pareto: vs latency
  storage: sqlite:///optuna.db    # kept outside DVC's outputs; a PostgreSQL URL shares a study
  seed: 0
  worker: 0           # 0: the stage (tunes, waits for the others, prunes); 1, 2, ...: extra workers on the study, trials only

evaluate:
  latency_runs: 50    # batch-1 forward passes per measurement, after latency_warmup; median kept
  latency_warmup: 10
  latency_sizes: [224]  # latency also at these input sizes, besides the trained one
  onnx: true          # also the pruned net in onnxruntime (CPU)
  threads: 0          # torch CPU threads for latency; 0 = one per core (stated in the report)
  registered_model: aerofdc-vgg16-fdc  # MLflow registry name of the best pruned net
  alias: best

gradcam:              # Grad-CAM of the best pruned net and its unpruned parent (paper Section 5)
  layers: [1, 2, 6, 10, 13]  # 1-based conv layers (their counterparts in the pruned net)
  method: gradcam     # gradcam | gradcam++ (pytorch_grad_cam.GradCAMPlusPlus)
  windows_per_class: 20  # fold-0 test windows explained and scored per fault class
  target: label       # the class explained: label (the true fault) | predicted
  seed: 0

generalize:           # `make generalize`: random vs grouped vs leave-one-aircraft-out, baselines, fresh flights
  models: [vgg16, shallow_cnn, boosting]
  vgg16_epochs: null  # the grouped and leave-one-aircraft-out VGG16 nets (null: train.epochs)
  shallow_epochs: 30  # the prior art's shallow CNN on the raw 15x31 SDI (2x2 kernels, valid convs)
  shallow_lr: 1.0e-3
  fresh_seed: 1       # new turbulence, noise and faults for every flight (simulate.seed is the pipeline's)
  clean_seed: 2       # every flight again without faults: false alarms per flight hour
  flight_scale: 1.0   # the fresh and fault-free flights fly this share of each flight's duration

ablate:               # `make ablate` (aerofdc.studies.ablation): one factor at a time on fold 0
  splitters: [random, grouped]  # validation accuracy of fold 0 of each
  rows: data/ablate/rows  # one JSON file per setting done; a rerun skips those

tracking:
  uri: sqlite:///mlflow.db  # MLFLOW_TRACKING_URI in the environment overrides it
  experiment: aerofdc
  parent_run: null    # an MLflow run id the stage's run (or a sweep's parent run) nests under; `make ablate` sets it

hydra:
  callbacks:          # a multirun is one parent MLflow run, each job a member run under it
    sweep_run:
      _target_: aerofdc.stages.sweep.SweepRun
  job_logging:        # as under DVC (aerofdc.progress): `<stage>: ...`, errors on stderr
    formatters:
      simple:
        format: "${hydra:job.name}: %(message)s"
    filters:
      progress:
        "()": aerofdc.progress.BelowWarning
    handlers:
      console:
        filters: [progress]
      errors:
        class: logging.StreamHandler
        formatter: simple
        level: WARNING
        stream: ext://sys.stderr
    root:
      handlers: [console, errors, file]
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
