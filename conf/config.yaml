# aerofdc configuration: the single source of truth. `make params` writes its composition
# (the default profile, cpu) to params.yaml, which DVC stages read.
defaults:
  - aircraft: [Y, B1, B2, D]
  - flights: [Y_lto, B1_cruise, B1_free, B2_lto, D_cruise]
  - _self_
  - profile: cpu

profile: ???   # set by the profile file

paths:
  data: data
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
  window_s: 30        # paper: Delta T = 30 s
  stride_s: 5.0       # between window ends; the paper profile's 0.54 s gives ~112k SDIs
  min_fault_s: 2.0    # label rule: a fault counts when present this long in the window
  segment_s: 300      # flight blocks for leak-free folds

augment:
  # the seven inflation methods of the paper's Section 4.1 (see src/aerofdc/augment.py)
  methods: [all_tile, all_repeat, all_flip, lr_flip_tile, lr_flip_repeat, ud_flip_tile, ud_flip_repeat]
  image_size: 224     # VGG16's input; smaller sizes keep the paper's rule (whole copies, padding)

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
