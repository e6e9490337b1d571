"""The prune stage for one criterion: tune the ratio with Optuna on fold 0, then prune every
fold's fine-tuned net and fine-tune it again (the paper's three stages: pre-train, prune,
fine-tune), cross-validated like Table 4.

Writes models/pruned/<criterion>/ (fold<k>.pt model files, fold<k>_history.csv, summary.json)
and reports/prune/<criterion>_tuning.csv and .png (every Optuna trial).

Several workers may share one study (a PostgreSQL `tune.storage`): the stage is worker 0, and
`tune.worker=1`, `2`, ... start extra workers that only run trials and write nothing. Together
they run `tune.trials` trials; worker 0 waits for the others' last trials before it chooses.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import random
import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import lightning as L
import mlflow
import numpy as np
import optuna
import pandas as pd
import torch
from optuna.trial import TrialState

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, tracked
from aerofdc.data.datamodule import SdiDataModule, datamodule_for
from aerofdc.data.folds import check_splitters
from aerofdc.errors import InputError
from aerofdc.io import atomic_dir, sha256_file, write_text
from aerofdc.logs.detect import choose_rule, validation_spans
from aerofdc.nets.latency import latency_ms
from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file, save_model_file
from aerofdc.nets.train import check_train, fdc_module, fit
from aerofdc.pruning.prune import check_pruning, importance_for, prune
from aerofdc.report.training_figures import plot_tuning


def prune_and_finetune(
    cfg: Config,
    criterion: str,
    ratio: float,
    parent: Path,
    datamodule: SdiDataModule,
    epochs: int,
    seed: int,
) -> tuple[torch.nn.Module, list[dict[str, float]]]:
    """Load `parent`, prune `ratio` of its channels by `criterion`, fine-tune `epochs` epochs."""
    L.seed_everything(seed, verbose=False)
    net, _ = load_model_file(parent)
    importance = importance_for(criterion)
    if criterion == "taylor":
        datamodule.setup("fit")
        loader = datamodule.train_dataloader()
        importance.accumulate(
            net, (datamodule.images(b) for b in itertools.islice(loader, cfg.prune.taylor_batches))
        )
    size = cfg.augment.image_size
    prune(net, importance, ratio, torch.zeros(1, 1, size, size), cfg.prune.min_channels)
    net.train()  # Lightning keeps each submodule's mode: dropout must be on for fine-tuning
    t = cfg.train
    module = fdc_module(net, t, lr=cfg.prune.lr or t.lr)
    fit(module, datamodule, t, epochs, progress=False)
    return net, module.history


# Trials that count towards tune.trials: finished, or being run by a live worker. A trial keeps a
# heartbeat in the study's storage while it runs; one whose worker died is failed once its
# heartbeat is GRACE_S old, so it neither fills the study nor keeps worker 0 waiting.
COUNTED = (TrialState.COMPLETE, TrialState.RUNNING)
HEARTBEAT_S = 30
GRACE_S = 90
POLL_S = 2.0  # how often worker 0 looks whether the other workers' trials have finished


class StudyFull(Exception):
    """Another worker took the study's last trial between this worker's check and its ask."""


def _study_name(cfg: Config, criterion: str, parent: Path) -> str:
    """Same parent net and settings -> same study, so a rerun only adds missing trials, and
    workers with the same config share one study."""
    p = cfg.prune
    tune = tracked(cfg.tune)
    tune.pop("trials")  # more trials extend the same study
    settings = {
        "tune": tune,
        "prune": {"taylor_batches": p.taylor_batches, "lr": p.lr, "min_channels": p.min_channels},
        "train": tracked(cfg.train),
        "parent": sha256_file(parent),
    }
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    return f"prune-{criterion}-{digest}"


def sampler_seed(seed: int, worker: int, started: int) -> int:
    """The TPE seed of a worker that finds `started` trials in its study. The first worker of a
    fresh study keeps `seed`, so a one-worker run draws what it always drew; every other worker,
    and a rerun that extends a study, gets a stream of its own, so no two draw the same ratios."""
    if worker == 0 and started == 0:
        return seed
    return int(np.random.SeedSequence([seed, worker, started]).generate_state(1)[0])


def _storage(url: str) -> optuna.storages.RDBStorage:
    """Optuna's RDB storage with heartbeats. Workers that meet a fresh database at once race to
    create its tables (PostgreSQL: "duplicate key value violates unique constraint
    pg_type_typname_nsp_index"); the loser tries again and finds them made."""
    import sqlalchemy.exc

    for attempt in range(5):
        try:
            with warnings.catch_warnings():  # heartbeats are marked experimental
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(
                    url, heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_S
                )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError):
            if attempt == 4:
                raise
            time.sleep(0.5 + random.random())
    raise AssertionError("unreachable")


def _counted(study: optuna.Study, below: int | None = None) -> int:
    trials = study.get_trials(deepcopy=False, states=COUNTED)
    return len([t for t in trials if below is None or t.number < below])


def _fail_stale(study: optuna.Study) -> None:
    with warnings.catch_warnings():  # so is fail_stale_trials
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)


def _wait_for_other_workers(study: optuna.Study, criterion: str) -> None:
    """Until no trial of the study runs. A worker that died stops its trial's heartbeat, and the
    trial is failed GRACE_S later. A trial still RUNNING without the `worker` attribute that
    every worker sets at once was left by a run without heartbeats (older code): it is failed."""
    orphans: set[int] = set()
    waited = False
    while True:
        _fail_stale(study)
        running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
        seen, orphans = orphans, {t.number for t in running if "worker" not in t.user_attrs}
        for number in seen & orphans:
            print(f"prune: {criterion}: trial {number} runs in no worker; marked failed")
            with contextlib.suppress(ValueError, optuna.exceptions.UpdateFinishedTrialError):
                study.tell(number, state=TrialState.FAIL)
        if not [t for t in running if t.number not in seen & orphans]:
            return
        if not waited:
            print(
                f"prune: {criterion}: waiting for {len(running)} trial(s) of other workers",
                flush=True,
            )
            waited = True
        time.sleep(POLL_S)


def tune_study(cfg: Config, criterion: str, method: str, budget: int) -> optuna.Study:
    """Run this worker's share of the study's `tune.trials` trials for `criterion` (fold 0's
    train/val split). Any number of workers may share the study (`tune.storage`, `tune.worker`):
    together they run `tune.trials` trials, and a worker that finds the study full runs none.
    Worker 0 then waits for the other workers' trials, so its study is complete."""
    tu = cfg.tune
    parent = Artifacts.of(cfg).require_parent(method, 0)
    # tuning never sees test data, and may fine-tune on a subset of the training part
    datamodule = datamodule_for(cfg, method, 0, score_test=False, train_fraction=tu.train_fraction)
    pareto = tu.objective == "pareto"
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = _storage(tracking.store_uri(tu.storage))
    name = _study_name(cfg, criterion, parent)
    maximize, minimize = optuna.study.StudyDirection.MAXIMIZE, optuna.study.StudyDirection.MINIMIZE
    directions = [maximize, minimize] if pareto else [maximize]
    # load_if_exists: the first of several workers starting together creates it, the rest load it
    study = optuna.create_study(
        study_name=name, storage=storage, load_if_exists=True, directions=directions
    )
    _fail_stale(study)
    # n_startup_trials: Optuna's default (10 random trials) would leave a shorter study all random
    sampler = optuna.samplers.TPESampler(
        seed=sampler_seed(tu.seed, tu.worker, len(study.trials)),
        n_startup_trials=tu.startup_trials,
        constraints_func=lambda trial: [trial.user_attrs["parameters"] - budget],
    )
    study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    ran: list[int] = []

    def objective(trial: optuna.Trial) -> float | tuple[float, float]:
        trial.set_user_attr("worker", tu.worker)  # first: _wait_for_other_workers looks for it
        # Trial numbers are drawn under a lock on the study, so the trials numbered below this one
        # are all visible here: if they already fill the study, this trial is one too many.
        if _counted(study, below=trial.number) >= tu.trials:
            study.stop()
            raise StudyFull(f"the study already has {tu.trials} trials")
        ratio = trial.suggest_float("ratio", tu.ratio_min, tu.ratio_max)
        with tracking.child_run(
            f"tune {criterion} trial {trial.number}",
            {"criterion": criterion, "trial": str(trial.number), "method": method},
        ):
            net, history = prune_and_finetune(
                cfg, criterion, ratio, parent, datamodule, tu.epochs, tu.seed
            )
            parameters = count_parameters(net)
            trial.set_user_attr("parameters", parameters)
            val_acc = history[-1]["val_acc"]
            metrics = {"val_acc": val_acc, "parameters": parameters}
            if pareto:
                metrics["latency_ms"] = latency_ms(net, cfg.augment.image_size)
            mlflow.log_params({"ratio": ratio})
            mlflow.log_metrics(metrics)
        print(
            f"prune: {criterion} trial {trial.number}: ratio {ratio:.3f}, {parameters:,} "
            "parameters, "
            f"val acc {val_acc:.3f}",
            flush=True,
        )
        ran.append(trial.number)
        return (val_acc, metrics["latency_ms"]) if pareto else val_acc

    # MaxTrialsCallback stops before a trial that would overfill the study; StudyFull catches the
    # one left that two workers finishing together can still start (it fails with no parameters).
    full = optuna.study.MaxTrialsCallback(tu.trials, states=COUNTED)
    while True:
        if _counted(study) < tu.trials:
            study.optimize(objective, callbacks=[full], catch=(StudyFull,))
        if tu.worker > 0:
            break
        _wait_for_other_workers(study, criterion)
        if len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) >= tu.trials:
            break  # else a worker died mid-trial: run its trial here
    trials = study.get_trials(deepcopy=False)  # one snapshot for the counts
    if tu.worker > 0 or any(t.user_attrs.get("worker", 0) != tu.worker for t in trials):
        states = Counter(t.state for t in trials)
        running = states[TrialState.RUNNING]
        print(
            f"prune: {criterion}: worker {tu.worker} ran {len(ran)} of the study's trials "
            f"({', '.join(map(str, ran)) or 'none'}); {states[TrialState.COMPLETE]} complete"
            + (f", {running} running in other workers" if running else ""),
            flush=True,
        )
    return study


def tune_ratio(cfg: Config, criterion: str, method: str, budget: int) -> tuple[float, pd.DataFrame]:
    """The Optuna-tuned ratio for `criterion` (fold 0's train/val split) and the trials table."""
    pareto = cfg.tune.objective == "pareto"
    study = tune_study(cfg, criterion, method, budget)
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    table = pd.DataFrame(
        [
            {
                "trial": t.number,
                "ratio": t.params["ratio"],
                "parameters": t.user_attrs["parameters"],
                "val_acc": t.values[0],
                **({"latency_ms": t.values[1]} if pareto else {}),
                "within_budget": t.user_attrs["parameters"] <= budget,
            }
            for t in complete
        ]
    )
    candidates = study.best_trials if pareto else complete
    feasible = [t for t in candidates if t.user_attrs["parameters"] <= budget]
    if not feasible:
        raise InputError(
            f"tune: no {criterion} trial within the budget of {budget:,} parameters; "
            f"raise tune.ratio_max (now {cfg.tune.ratio_max})"
        )
    best = max(feasible, key=lambda t: (t.values[0], -t.user_attrs["parameters"]))
    table["chosen"] = table.trial == best.number
    return float(best.params["ratio"]), table


def run(cfg: Config) -> None:
    """Every configured criterion, each under its own parent MLflow run."""
    check_splitters(cfg)
    check_train(cfg)
    check_pruning(cfg)
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    method = Artifacts.of(cfg).require_picked_method()
    worker = cfg.tune.worker
    for criterion in cfg.prune.criteria:
        with tracking.stage_run(
            f"prune {criterion}",
            {"profile": cfg.profile, "criterion": criterion, "method": method},
            {
                "criterion": criterion,
                "method": method,
                **({"tune_worker": str(worker)} if worker else {}),
            },
        ):
            run_criterion(cfg, criterion, method)


def run_criterion(cfg: Config, criterion: str, method: str) -> None:
    """Tune, prune and fine-tune every fold; an extra worker (`tune.worker` >= 1) only runs its
    share of the tuning trials and writes nothing."""
    unpruned, _ = load_model_file(Artifacts.of(cfg).require_parent(method, 0))
    budget = round(cfg.tune.param_budget_fraction * count_parameters(unpruned))
    if cfg.tune.worker > 0:
        tune_study(cfg, criterion, method, budget)
        return
    reports = Artifacts.of(cfg).reports / "prune"
    reports.mkdir(parents=True, exist_ok=True)
    if cfg.prune.ratio is None:
        ratio, trials = tune_ratio(cfg, criterion, method, budget)
        trials.to_csv(reports / f"{criterion}_tuning.csv", index=False, float_format="%.5f")
        plot_tuning(
            trials,
            budget,
            f"{criterion}: Optuna trials on fold 0 (validation)",
            reports / f"{criterion}_tuning.png",
        )
        mlflow.log_artifact(str(reports / f"{criterion}_tuning.csv"))
        mlflow.log_artifact(str(reports / f"{criterion}_tuning.png"))
        source = "optuna"
    else:
        ratio, source = cfg.prune.ratio, "config"
        columns = ["trial", "ratio", "parameters", "val_acc", "within_budget", "chosen"]
        pd.DataFrame(columns=columns).to_csv(reports / f"{criterion}_tuning.csv", index=False)
        plot_tuning(
            pd.DataFrame(columns=columns),
            budget,
            f"{criterion}: ratio {ratio} fixed by prune.ratio (no tuning)",
            reports / f"{criterion}_tuning.png",
        )
    mlflow.log_params({"ratio": ratio, "ratio_source": source, "param_budget": budget})
    print(f"prune: {criterion}: ratio {ratio:.3f} ({source}); budget {budget:,} parameters")
    folds: list[dict[str, Any]] = []
    spans = validation_spans(Artifacts.of(cfg))  # the detector's rule is chosen on these
    with atomic_dir(Artifacts.of(cfg).pruned(criterion)) as out:
        for fold in cfg.folds_to_run():
            parent = Artifacts.of(cfg).require_parent(method, fold)
            with tracking.child_run(
                f"prune {criterion} fold {fold}",
                {
                    "criterion": criterion,
                    "fold": str(fold),
                    "method": method,
                    "splitter": cfg.cv.splitter,
                },
            ):
                datamodule = datamodule_for(cfg, method, fold)
                net, history = prune_and_finetune(
                    cfg,
                    criterion,
                    ratio,
                    parent,
                    datamodule,
                    cfg.prune.epochs,
                    cfg.train.seed + fold,
                )
                _, meta = load_model_file(parent)
                meta = meta.replace(criterion=criterion, ratio=ratio, parent=str(parent))
                rule, rules = choose_rule(net.eval(), meta, spans, cfg.sdi.min_fault_s)
                rules.to_csv(out / f"fold{fold}_persistence.csv", index=False, float_format="%.4f")
                save_model_file(
                    out / f"fold{fold}.pt", net, meta.replace(persistence=rule.to_dict())
                )
                pd.DataFrame(history).to_csv(out / f"fold{fold}_history.csv", index=False)
                for row in history:
                    mlflow.log_metrics(
                        {k: v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"])
                    )
                last = history[-1]
                summary: dict[str, Any] = {
                    "fold": fold,
                    "parameters": count_parameters(net),
                    "persistence": rule.to_dict(),
                    "val_acc": last["val_acc"],
                    "test_acc": last["test_acc"],
                    "test_f1": last["test_f1"],
                }
                mlflow.log_metrics(
                    {"parameters": summary["parameters"], "last_val_acc": summary["val_acc"]}
                )
                folds.append(summary)
                print(
                    f"prune: {criterion} fold {fold}: {summary['parameters']:,} parameters, "
                    f"val acc {summary['val_acc']:.3f}, test acc {summary['test_acc']:.3f}; "
                    f"detector rule {rule.k} of {rule.n} windows at P(fault) >= {rule.threshold:g}"
                )
        write_text(
            out / "summary.json",
            json.dumps(
                {
                    "criterion": criterion,
                    "method": method,
                    "ratio": ratio,
                    "ratio_source": source,
                    "param_budget": budget,
                    "splitter": cfg.cv.splitter,
                    "folds": folds,
                },
                indent=2,
            )
            + "\n",
        )
