profile: cpu
aircraft:
  'Y':
    description: large 4-engine high-wing cargo airplane
    model: C130
    patches:
    - direct_thrust
    - drop_io
    mass_kg: 41000
    recorder_hz: 20
  B1:
    description: large 4-engine low-wing airliner
    model: B747
    patches:
    - drop_io
    mass_kg: 174000
    recorder_hz: 20
  B2:
    description: 2-engine low-wing airliner
    model: '737'
    patches:
    - drop_io
    mass_kg: 44600
    recorder_hz: 30
  D:
    description: twin high-wing general aviation
    model: DHC6
    patches:
    - drop_io
    mass_kg: 3120
    recorder_hz: 20
flights:
  Y_lto:
    aircraft: 'Y'
    condition: low altitude, LTO, manual
    pilot: lto
    duration_min: 1180
    altitude_m: 300
    start_agl_m: 80
    start_gamma_deg: 3
    speed_mps: 75
    stick_noise: 0.02
    turbulence:
      severity: 3
      wind_20ft_mps: 7.5
  B1_cruise:
    aircraft: B1
    condition: high altitude, cruise, autopilot
    pilot: autopilot
    duration_min: 604
    altitude_m: 10700
    speed_mps: 245
    change_every_s:
    - 120
    - 300
    altitude_step_m: 300
    vs_max_mps: 8
    turbulence:
      severity: 4
      wind_20ft_mps: 15
  B1_free:
    aircraft: B1
    condition: low altitude, free flight, manual
    pilot: manual
    duration_min: 1308
    altitude_m: 2000
    speed_mps: 150
    max_bank_deg: 30
    stick_noise: 0.02
    turbulence:
      severity: 3
      wind_20ft_mps: 10
  B2_lto:
    aircraft: B2
    condition: low altitude, LTO, manual
    pilot: lto
    duration_min: 268
    altitude_m: 450
    start_agl_m: 80
    start_gamma_deg: 3
    speed_mps: 115
    stick_noise: 0.02
    turbulence:
      severity: 3
      wind_20ft_mps: 7.5
  D_cruise:
    aircraft: D
    condition: high altitude, cruise, autopilot
    pilot: autopilot
    duration_min: 648
    altitude_m: 3500
    speed_mps: 70
    change_every_s:
    - 120
    - 300
    altitude_step_m: 300
    vs_max_mps: 4
    turbulence:
      severity: 4
      wind_20ft_mps: 15
paths:
  data: data
  models: models
  reports: reports
simulate:
  seed: 0
  workers: 2
  control_hz: 30
  settle_s: 20.0
  envelope:
    min_agl_m: 3.0
    alpha_max_deg: 18.0
    bank_max_deg: 60.0
    pitch_max_deg: 30.0
    speed_min_mps: 35.0
inject:
  seed: 1
  block_s: 60.0
  min_duration_s: 10.0
sdi:
  stride_s: 8.0
  min_fault_s: 2.0
  segment_s: 300.0
augment:
  methods:
  - all_repeat
  - all_flip
  image_size: 32
model:
  arch: vgg16_bn
  width: 0.125
  dropout: 0.0
  weights: random
  mean: 0.449
  std: 0.226
train:
  optimizer: adam
  lr: 0.002
  momentum: 0.9
  weight_decay: 0.0
  scheduler: onecycle
  warmup_fraction: 0.3
  label_smoothing: 0.0
  batch_size: 128
  epochs: 12
  limit_batches: null
  seed: 0
  strategy: auto
  devices: 1
  num_nodes: 1
  precision: 32-true
  channels_last: false
runtime:
  accelerator: auto
  threads: 0
  eval_batch_size: 500
cv:
  splitter: random
  n_folds: 5
  folds:
  - 0
  fold: null
  seed: 0
  val_fraction: 0.1
prune:
  criteria:
  - random
  - l1
  - l2
  - taylor
  ratio: null
  classifier_ratio: 0.96
  taylor_batches: 10
  epochs: 15
  patience: null
  lr: 0.006
  min_channels: 4
  distill_weight: 0.9
  distill_temperature: 4.0
  near_points: 1.0
  near_share: 0.1
  near_retrains: 1
tune:
  trials: 8
  startup_trials: 4
  epochs: 2
  train_fraction: 1.0
  distill: false
  prefix: true
  ratio_min: 0.5
  ratio_max: 0.93
  param_budget_fraction: 0.01033
  objective: pareto
  budget_net: largest
  storage: sqlite:///optuna.db
  seed: 0
  worker: 0
evaluate:
  latency_runs: 30
  latency_warmup: 10
  latency_sizes:
  - 224
  onnx: true
  threads: 0
  registered_model: aerofdc-vgg16-fdc
  alias: best
  register: near
gradcam:
  layers:
  - 1
  - 2
  - 6
  - 10
  - 13
  method: gradcam
  windows_per_class: 20
  target: label
  seed: 0
generalize:
  models:
  - vgg16
  - shallow_cnn
  - boosting
  vgg16_epochs: null
  shallow_epochs: 8
  shallow_lr: 0.001
  fresh_seed: 1
  clean_seed: 2
  flight_scale: 0.25
  calibrate_minutes: 60.0
ablate:
  splitters:
  - random
  - grouped
  rows: data/ablate/rows
tracking:
  uri: sqlite:///mlflow.db
  experiment: aerofdc
  parent_run: null
