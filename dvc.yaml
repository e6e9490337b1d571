# The aerofdc pipeline. Each stage runs its pipelines/ script on params.yaml (the composition
# of conf/, see README) and declares its script, its src modules and only its own params.
stages:
  simulate:
    cmd: python pipelines/simulate.py --params params.yaml
    deps:
      - pipelines/simulate.py
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/flight_figures.py
      - src/aerofdc/sim/__init__.py
      - src/aerofdc/sim/jsbsim_models.py
      - src/aerofdc/sim/pilots.py
      - src/aerofdc/sim/simulate.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/stages/simulate.py
    params:  # each stage lists exactly the settings it reads (tests/test_dvc_params.py)
      - aircraft
      - flights
      - simulate.seed
      - simulate.control_hz
      - simulate.settle_s
      - simulate.envelope
    outs:
      - data/flights
      - reports/flights:
          cache: false

  inject:
    cmd: python pipelines/inject.py --params params.yaml
    deps:
      - pipelines/inject.py
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/flight_figures.py
      - src/aerofdc/sim/__init__.py
      - src/aerofdc/sim/jsbsim_models.py
      - src/aerofdc/sim/pilots.py
      - src/aerofdc/sim/simulate.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/inject.py
      - src/aerofdc/stages/runner.py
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
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/sdi.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/sdi_figures.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/stages/stack.py
      - data/injected
    params:
      - sdi
      - flights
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
        - src/aerofdc/__init__.py
        - src/aerofdc/artifacts.py
        - src/aerofdc/config.py
        - src/aerofdc/data/__init__.py
        - src/aerofdc/data/augment.py
        - src/aerofdc/data/faults.py
        - src/aerofdc/data/sdi.py
        - src/aerofdc/data/signals.py
        - src/aerofdc/errors.py
        - src/aerofdc/io.py
        - src/aerofdc/killpoints.py
        - src/aerofdc/progress.py
        - src/aerofdc/report/__init__.py
        - src/aerofdc/report/figure.py
        - src/aerofdc/report/sdi_figures.py
        - src/aerofdc/stages/__init__.py
        - src/aerofdc/stages/augment.py
        - src/aerofdc/stages/runner.py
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
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/folds.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/progress.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/folds.py
      - src/aerofdc/stages/runner.py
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
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/augment.py
      - src/aerofdc/data/datamodule.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/folds.py
      - src/aerofdc/data/sdi.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/nets/__init__.py
      - src/aerofdc/nets/checkpoint.py
      - src/aerofdc/nets/model.py
      - src/aerofdc/nets/modelfile.py
      - src/aerofdc/nets/train.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/training_figures.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/finetune.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/tracking.py
      - data/sdi
      - data/folds
      - data/augment/${item.method}.npy
    params:
      - profile
      - augment.image_size
      - model
      - train
      - cv.splitter
      - cv.n_folds
      - cv.seed
      - cv.val_fraction
    outs:
      # persist: an interrupted fold resumes from its last.ckpt (if its config still matches)
      - models/finetune/${item.method}/fold${item.fold}:
          persist: true

  compare:
    cmd: python pipelines/compare.py --params params.yaml
    deps:
      - pipelines/compare.py
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/augment.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/sdi.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/compare.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/training_figures.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/compare.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/tracking.py
      - models/finetune
    params:
      - profile
      - augment.methods
      - augment.image_size
      - model.width
      - cv.folds
      - cv.fold
      - cv.n_folds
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
      - reports/curves:  # each method x fold's history.csv, for the plots below
          cache: false

  prune:
    foreach: ${prune.criteria}
    do:
      cmd: python pipelines/prune.py --params params.yaml 'prune.criteria=[${item}]'
      deps:
        - pipelines/prune.py
        - src/aerofdc/__init__.py
        - src/aerofdc/artifacts.py
        - src/aerofdc/config.py
        - src/aerofdc/data/__init__.py
        - src/aerofdc/data/augment.py
        - src/aerofdc/data/datamodule.py
        - src/aerofdc/data/faults.py
        - src/aerofdc/data/folds.py
        - src/aerofdc/data/sdi.py
        - src/aerofdc/data/signals.py
        - src/aerofdc/errors.py
        - src/aerofdc/io.py
        - src/aerofdc/killpoints.py
        - src/aerofdc/logs/__init__.py
        - src/aerofdc/logs/detect.py
        - src/aerofdc/logs/flightlog.py
        - src/aerofdc/logs/persistence.py
        - src/aerofdc/nets/__init__.py
        - src/aerofdc/nets/evaluate.py
        - src/aerofdc/nets/latency.py
        - src/aerofdc/nets/model.py
        - src/aerofdc/nets/modelfile.py
        - src/aerofdc/nets/onnxgraph.py
        - src/aerofdc/nets/train.py
        - src/aerofdc/progress.py
        - src/aerofdc/pruning/__init__.py
        - src/aerofdc/pruning/front.py
        - src/aerofdc/pruning/prune.py
        - src/aerofdc/pruning/retrain.py
        - src/aerofdc/pruning/study.py
        - src/aerofdc/report/__init__.py
        - src/aerofdc/report/figure.py
        - src/aerofdc/report/training_figures.py
        - src/aerofdc/stages/__init__.py
        - src/aerofdc/stages/prune.py
        - src/aerofdc/stages/runner.py
        - src/aerofdc/tracking.py
        - reports/augment_pick.json
        - models/finetune
        - data/flights
        - data/injected
        - data/sdi
        - data/folds
        - data/augment
      params:
        - profile
        - sdi.min_fault_s
        - prune.ratio
        - prune.classifier_ratio
        - prune.taylor_batches
        - prune.epochs
        - prune.patience
        - prune.lr
        - prune.min_channels
        - prune.distill_weight
        - prune.distill_temperature
        - prune.near_points
        - prune.near_share
        - prune.near_retrains
        - tune.trials
        - tune.startup_trials
        - tune.epochs
        - tune.train_fraction
        - tune.distill
        - tune.prefix
        - tune.ratio_min
        - tune.ratio_max
        - tune.param_budget_fraction
        - tune.objective
        - tune.budget_net
        - tune.seed
        - train
        - cv.folds
        - cv.fold
        - cv.splitter
        - augment.image_size
        - model.mean
        - model.std
      outs:
        - models/pruned/${item}
        - reports/prune/${item}_tuning.png:
            cache: false
      plots:
        # the Optuna trials: validation accuracy against the pruning ratio
        - reports/prune/${item}_tuning.csv:
            cache: false
            template: scatter
            x: ratio
            y: val_acc

  evaluate:
    cmd: python pipelines/evaluate.py --params params.yaml
    deps:
      - pipelines/evaluate.py
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/augment.py
      - src/aerofdc/data/datamodule.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/folds.py
      - src/aerofdc/data/sdi.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/nets/__init__.py
      - src/aerofdc/nets/evaluate.py
      - src/aerofdc/nets/latency.py
      - src/aerofdc/nets/model.py
      - src/aerofdc/nets/modelfile.py
      - src/aerofdc/nets/onnxgraph.py
      - src/aerofdc/nets/table5.py
      - src/aerofdc/progress.py
      - src/aerofdc/pruning/__init__.py
      - src/aerofdc/pruning/prune.py
      - src/aerofdc/registry.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/evaluation_figures.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/pareto.py
      - src/aerofdc/report/pruning.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/evaluate.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/tracking.py
      - reports/augment_pick.json
      - models/finetune
      - models/pruned
      - data/sdi
      - data/folds
    params:
      - profile
      - evaluate
      - prune.criteria
      - cv.folds
      - cv.fold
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
      - reports/prune/pareto.png:
          cache: false
    metrics:
      - reports/metrics.json:
          cache: false
    plots:
      # the first fold's confusion matrix of each net, from its test windows' class names
      - reports/predictions:
          cache: false
          template: confusion
          x: actual
          y: predicted
      # every criterion's Pareto front of its Optuna trials: accuracy against parameters
      - reports/prune/pareto.csv:
          cache: false
          template: scatter
          x: parameters
          y: val_acc
  gradcam:
    cmd: python pipelines/gradcam.py --params params.yaml
    deps:
      - pipelines/gradcam.py
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/augment.py
      - src/aerofdc/data/datamodule.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/folds.py
      - src/aerofdc/data/sdi.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/explain/__init__.py
      - src/aerofdc/explain/gradcam.py
      - src/aerofdc/explain/relevance.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/nets/__init__.py
      - src/aerofdc/nets/model.py
      - src/aerofdc/nets/modelfile.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/figure.py
      - src/aerofdc/report/gradcam.py
      - src/aerofdc/report/gradcam_figures.py
      - src/aerofdc/report/markdown.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/gradcam.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/tracking.py
      - reports/best_model.json
      - models/finetune
      - models/pruned
      - data/sdi
      - data/folds
    params:
      - profile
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
      - src/aerofdc/__init__.py
      - src/aerofdc/artifacts.py
      - src/aerofdc/config.py
      - src/aerofdc/data/__init__.py
      - src/aerofdc/data/augment.py
      - src/aerofdc/data/datamodule.py
      - src/aerofdc/data/faults.py
      - src/aerofdc/data/folds.py
      - src/aerofdc/data/sdi.py
      - src/aerofdc/data/signals.py
      - src/aerofdc/errors.py
      - src/aerofdc/io.py
      - src/aerofdc/killpoints.py
      - src/aerofdc/logs/__init__.py
      - src/aerofdc/logs/calibrate.py
      - src/aerofdc/logs/detect.py
      - src/aerofdc/logs/flightlog.py
      - src/aerofdc/logs/flown.py
      - src/aerofdc/logs/persistence.py
      - src/aerofdc/nets/__init__.py
      - src/aerofdc/nets/baselines.py
      - src/aerofdc/nets/evaluate.py
      - src/aerofdc/nets/kinds.py
      - src/aerofdc/nets/latency.py
      - src/aerofdc/nets/model.py
      - src/aerofdc/nets/modelfile.py
      - src/aerofdc/nets/onnxgraph.py
      - src/aerofdc/nets/train.py
      - src/aerofdc/progress.py
      - src/aerofdc/report/__init__.py
      - src/aerofdc/report/generalization.py
      - src/aerofdc/report/markdown.py
      - src/aerofdc/sim/__init__.py
      - src/aerofdc/sim/fresh.py
      - src/aerofdc/sim/jsbsim_models.py
      - src/aerofdc/sim/pilots.py
      - src/aerofdc/sim/simulate.py
      - src/aerofdc/stages/__init__.py
      - src/aerofdc/stages/generalize.py
      - src/aerofdc/stages/runner.py
      - src/aerofdc/tracking.py
      - reports/augment_pick.json
      - reports/best_model.json
      - models/finetune
      - models/pruned
      - data/sdi
      - data/folds
      - data/augment
    params:  # it flies new flights with generalize's seeds, not simulate's or inject's
      - profile
      - generalize
      - simulate.control_hz
      - simulate.settle_s
      - simulate.envelope
      - inject.block_s
      - inject.min_duration_s
      - sdi
      - train
      - model
      - cv.splitter
      - cv.seed
      - cv.val_fraction
      - augment.methods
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
      - reports/generalization_unseen.csv:
          cache: false
      - reports/generalization.md:
          cache: false
    metrics:
      - reports/generalization_metrics.json:
          cache: false

# Plots with more than one field (a stage's own plots take one) or of files no stage writes
plots:
  - reports/curves:  # training curves per method x fold (compare copies each history.csv)
      x: epoch
      y: [train_acc, val_acc, test_acc]
      y_label: accuracy
  - reports/ablation.csv:
      template: bar_horizontal
      title: "make ablate: fold-0 validation accuracy per setting (grouped folds)"
      x: grouped_val_acc
      y: factor
