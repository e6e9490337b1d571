# The aerofdc pipeline. Each stage runs its pipelines/ script on params.yaml (the composition
# of conf/, see README) and declares its script, its src modules and only its own params.
stages:
  simulate:
    cmd: python pipelines/simulate.py --params params.yaml
    deps:
      - pipelines/simulate.py
      - src/aerofdc/simulate.py
      - src/aerofdc/pilots.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/signals.py
      - src/aerofdc/figures.py
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/augment.py
      - src/aerofdc/faults.py
      - src/aerofdc/folds.py
      - src/aerofdc/model.py
      - src/aerofdc/sdi.py
    params:
      - aircraft
      - flights
      - simulate
    outs:
      - data/flights
      - reports/flights:
          cache: false

  inject:
    cmd: python pipelines/inject.py --params params.yaml
    deps:
      - pipelines/inject.py
      - src/aerofdc/faults.py
      - src/aerofdc/simulate.py  # flight_seed
      - src/aerofdc/signals.py
      - src/aerofdc/figures.py
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/augment.py
      - src/aerofdc/folds.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/model.py
      - src/aerofdc/pilots.py
      - src/aerofdc/sdi.py
      - data/flights
    params:
      - inject
    outs:
      - data/injected
      - reports/injection.png:
          cache: false

  stack:
    cmd: python pipelines/stack.py --params params.yaml
    deps:
      - pipelines/stack.py
      - src/aerofdc/sdi.py
      - src/aerofdc/faults.py  # class names
      - src/aerofdc/signals.py
      - src/aerofdc/figures.py
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/augment.py
      - src/aerofdc/folds.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/model.py
      - src/aerofdc/pilots.py
      - data/injected
    params:
      - sdi
    outs:
      - data/sdi
      - reports/sdi_examples.png:
          cache: false
      - reports/sdi_classes.csv:
          cache: false

  augment:
    foreach: ${augment.methods}
    do:
      cmd: python pipelines/augment.py --params params.yaml 'augment.methods=[${item}]'
      deps:
        - pipelines/augment.py
        - src/aerofdc/augment.py
        - src/aerofdc/sdi.py  # augment imports the SDI's shape
        - src/aerofdc/faults.py  # class names, fault sensors
        - src/aerofdc/signals.py
        - src/aerofdc/figures.py
        - src/aerofdc/io.py
        - src/aerofdc/config.py
        - src/aerofdc/stage.py
        - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
        - src/aerofdc/folds.py
        - src/aerofdc/jsbsim_models.py
        - src/aerofdc/model.py
        - src/aerofdc/pilots.py
        - data/sdi
      params:
        - augment.image_size
      outs:
        - data/augment/${item}.npy
        - reports/augment/${item}.png:
            cache: false
        - reports/augment/${item}.json:
            cache: false

  folds:
    cmd: python pipelines/folds.py --params params.yaml
    deps:
      - pipelines/folds.py
      - src/aerofdc/folds.py
      - src/aerofdc/faults.py  # folds: majority_rate
      - src/aerofdc/io.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/augment.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/model.py
      - src/aerofdc/pilots.py
      - src/aerofdc/sdi.py
      - src/aerofdc/signals.py
      - data/sdi
    params:
      - cv.n_folds
      - cv.seed
      - cv.val_fraction
    outs:
      - data/folds
      - reports/folds.csv:
          cache: false

  finetune:
    matrix:
      method: ${augment.methods}
      fold: ${cv.folds}
    cmd: python pipelines/finetune.py --params params.yaml 'augment.methods=[${item.method}]' cv.fold=${item.fold}
    deps:
      - pipelines/finetune.py
      - src/aerofdc/finetune.py
      - src/aerofdc/io.py  # atomic writes
      - src/aerofdc/train.py
      - src/aerofdc/data.py
      - src/aerofdc/model.py
      - src/aerofdc/modelfile.py
      - src/aerofdc/augment.py
      - src/aerofdc/sdi.py  # augment imports the SDI's shape
      - src/aerofdc/folds.py
      - src/aerofdc/tracking.py
      - src/aerofdc/faults.py  # class names
      - src/aerofdc/figures.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/pilots.py
      - src/aerofdc/signals.py
      - data/sdi
      - data/folds
      - data/augment/${item.method}.npy
    params:
      - augment.image_size
      - model
      - train
      - cv.splitter
    outs:
      # persist: an interrupted fold resumes from its last.ckpt (if its config still matches)
      - models/finetune/${item.method}/fold${item.fold}:
          persist: true

  compare:
    cmd: python pipelines/compare.py --params params.yaml
    deps:
      - pipelines/compare.py
      - src/aerofdc/compare.py
      - src/aerofdc/io.py  # atomic writes
      - src/aerofdc/figures.py
      - src/aerofdc/tracking.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/augment.py
      - src/aerofdc/data.py
      - src/aerofdc/faults.py
      - src/aerofdc/finetune.py
      - src/aerofdc/folds.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/model.py
      - src/aerofdc/modelfile.py
      - src/aerofdc/pilots.py
      - src/aerofdc/sdi.py
      - src/aerofdc/signals.py
      - src/aerofdc/train.py
      - models/finetune
    params:
      - augment.methods
      - cv.folds
      - cv.splitter
    outs:
      - reports/augment_comparison.csv:
          cache: false
      - reports/augment_comparison.md:
          cache: false
      - reports/augment_pick.json:
          cache: false
      - reports/finetune_curves.png:
          cache: false

  prune:
    foreach: ${prune.criteria}
    do:
      cmd: python pipelines/prune.py --params params.yaml 'prune.criteria=[${item}]'
      deps:
        - pipelines/prune.py
        - src/aerofdc/prune_folds.py
        - src/aerofdc/prune.py
        - src/aerofdc/detect.py  # the persistence rule, chosen on validation segments
        - src/aerofdc/persistence.py
        - src/aerofdc/flightlog.py
        - src/aerofdc/evaluate.py
        - src/aerofdc/sdi.py
        - src/aerofdc/signals.py
        - src/aerofdc/faults.py
        - src/aerofdc/latency.py
        - src/aerofdc/train.py
        - src/aerofdc/data.py
        - src/aerofdc/model.py
        - src/aerofdc/modelfile.py
        - src/aerofdc/augment.py
        - src/aerofdc/folds.py
        - src/aerofdc/finetune.py  # fold_dir, resolve_precision
        - src/aerofdc/tracking.py
        - src/aerofdc/figures.py
        - src/aerofdc/io.py
        - src/aerofdc/config.py
        - src/aerofdc/stage.py
        - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
        - src/aerofdc/jsbsim_models.py
        - src/aerofdc/pilots.py
        - reports/augment_pick.json
        - models/finetune
        - data/injected
        - data/sdi
        - data/folds
        - data/augment
      params:
        - sdi.min_fault_s
        - prune.ratio
        - prune.taylor_batches
        - prune.epochs
        - tune
        - train
        - cv.folds
        - cv.splitter
        - augment.image_size
        - model.mean
        - model.std
      outs:
        - models/pruned/${item}
        - reports/prune/${item}_tuning.csv:
            cache: false
        - reports/prune/${item}_tuning.png:
            cache: false

  evaluate:
    cmd: python pipelines/evaluate.py --params params.yaml
    deps:
      - pipelines/evaluate.py
      - src/aerofdc/evaluate_folds.py
      - src/aerofdc/io.py  # atomic writes
      - src/aerofdc/evaluate.py
      - src/aerofdc/registry.py
      - src/aerofdc/latency.py
      - src/aerofdc/modelfile.py
      - src/aerofdc/model.py
      - src/aerofdc/augment.py
      - src/aerofdc/sdi.py  # augment imports the SDI's shape
      - src/aerofdc/folds.py
      - src/aerofdc/faults.py  # folds: majority_rate
      - src/aerofdc/data.py
      - src/aerofdc/prune_folds.py  # parent_file, picked_method
      - src/aerofdc/tracking.py
      - src/aerofdc/figures.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/detect.py
      - src/aerofdc/finetune.py
      - src/aerofdc/flightlog.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/persistence.py
      - src/aerofdc/pilots.py
      - src/aerofdc/prune.py
      - src/aerofdc/signals.py
      - src/aerofdc/train.py
      - reports/augment_pick.json
      - models/finetune
      - models/pruned
      - data/sdi
      - data/folds
    params:
      - evaluate
      - prune.criteria
      - cv.folds
      - cv.splitter
      - augment.image_size
    outs:
      - reports/pruning.csv:
          cache: false
      - reports/pruning.md:
          cache: false
      - reports/pruning_folds.csv:
          cache: false
      - reports/per_class.csv:
          cache: false
      - reports/best_model.json:
          cache: false
      - reports/confusion:
          cache: false
      - reports/feature_maps.png:
          cache: false
    metrics:
      - reports/metrics.json:
          cache: false
  gradcam:
    cmd: python pipelines/gradcam.py --params params.yaml
    deps:
      - pipelines/gradcam.py
      - src/aerofdc/gradcam.py
      - src/aerofdc/io.py  # atomic writes
      - src/aerofdc/gradcam_report.py
      - src/aerofdc/modelfile.py
      - src/aerofdc/model.py
      - src/aerofdc/augment.py
      - src/aerofdc/sdi.py  # fault_region
      - src/aerofdc/folds.py
      - src/aerofdc/faults.py  # folds: majority_rate
      - src/aerofdc/data.py
      - src/aerofdc/tracking.py
      - src/aerofdc/figures.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/pilots.py
      - src/aerofdc/signals.py
      - reports/best_model.json
      - models/finetune
      - models/pruned
      - data/sdi
      - data/folds
    params:
      - gradcam
    outs:
      - reports/gradcam:
          cache: false
      - reports/gradcam_scores.csv:
          cache: false
      - reports/gradcam_scores.md:
          cache: false
      - reports/gradcam_sensors.csv:
          cache: false
    metrics:
      - reports/gradcam_metrics.json:
          cache: false
  generalize:  # not reached by `make run` (dvc repro gradcam); `make generalize` or a bare `dvc repro`
    cmd: python pipelines/generalize.py --params params.yaml
    deps:
      - pipelines/generalize.py
      - src/aerofdc/generalize.py
      - src/aerofdc/io.py  # atomic writes
      - src/aerofdc/baselines.py
      - src/aerofdc/detect.py
      - src/aerofdc/persistence.py
      - src/aerofdc/flightlog.py
      - src/aerofdc/evaluate.py
      - src/aerofdc/simulate.py
      - src/aerofdc/pilots.py
      - src/aerofdc/jsbsim_models.py
      - src/aerofdc/faults.py
      - src/aerofdc/sdi.py
      - src/aerofdc/train.py
      - src/aerofdc/data.py
      - src/aerofdc/model.py
      - src/aerofdc/modelfile.py
      - src/aerofdc/augment.py
      - src/aerofdc/folds.py
      - src/aerofdc/tracking.py
      - src/aerofdc/config.py
      - src/aerofdc/stage.py
      - src/aerofdc/__init__.py  # imported through the modules above (tests/test_dvc_deps.py)
      - src/aerofdc/figures.py
      - src/aerofdc/finetune.py
      - src/aerofdc/latency.py
      - src/aerofdc/prune.py
      - src/aerofdc/prune_folds.py
      - src/aerofdc/signals.py
      - reports/augment_pick.json
      - reports/best_model.json
      - models/finetune
      - models/pruned
      - data/sdi
      - data/folds
      - data/augment
    params:
      - generalize
      - simulate
      - inject
      - sdi
      - train
      - model
      - cv
      - augment.image_size
      - aircraft
      - flights
    outs:
      - data/generalize
      - reports/generalization.csv:
          cache: false
      - reports/generalization_fresh.csv:
          cache: false
      - reports/generalization_detector.csv:
          cache: false
      - reports/generalization_clean.csv:
          cache: false
      - reports/generalization.md:
          cache: false
    metrics:
      - reports/generalization_metrics.json:
          cache: false
