# aerofdc configuration. Every setting, its default and its meaning are written once, in the
# schema (src/aerofdc/config.py, registered with Hydra as `schema`); conf/ holds what changes
# them: a profile (conf/profile/, cpu by default), the groups below and Hydra's own settings.
# `make params` writes the composition (the default profile) to params.yaml, which DVC stages
# read; `python pipelines/NAME.py --cfg job` prints it for any overrides.
defaults:
  - schema
  - aircraft: [Y, B1, B2, D]
  - flights: [Y_lto, B1_cruise, B1_free, B2_lto, D_cruise]
  - augment: all      # augment.methods; augment=NAME picks one (conf/augment/)
  - prune: all        # prune.criteria; prune=NAME picks one (conf/prune/)
  - _self_
  - profile: cpu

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
