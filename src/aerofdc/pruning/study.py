"""Optuna's search for a criterion's pruning ratio, on fold 0's train/validation split, in a study
that several workers may share (a PostgreSQL `tune.storage`; `tune.worker` 0 is the prune
stage, 1, 2, ... extra workers that only run trials). Each trial prunes the fine-tuned fold-0
net at a drawn ratio and fine-tunes it briefly (aerofdc.pruning.retrain). The share of channels
kept, 1 - ratio, is drawn log-uniformly, so the nets' sizes (about its square) spread evenly on
a log scale. `tune.objective: pareto` searches two objectives, validation accuracy up and
parameters down, and the net inside the parameter budget comes from their front; `accuracy`
searches validation accuracy alone, trials over the budget infeasible (TPE's constraints). A
trial whose pruned net has the widths of an earlier one (the same net: pruning is deterministic
for a seed) takes that trial's scores instead of training it again. A running trial keeps a
heartbeat in the storage, and a worker that died has its trial failed once the heartbeat is
stale."""

from __future__ import annotations

import contextlib
import logging
import os
import random
import socket
import time
import warnings
from collections import Counter
from pathlib import Path

import mlflow
import numpy as np
import optuna
import pandas as pd
from optuna.trial import TrialState

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config, tracked
from aerofdc.data.datamodule import datamodule_for
from aerofdc.errors import InputError
from aerofdc.io import digest, process_alive, sha256_file
from aerofdc.killpoints import reached
from aerofdc.nets.evaluate import count_macs
from aerofdc.nets.model import count_parameters, widths_of
from aerofdc.nets.modelfile import load_model_file
from aerofdc.pruning.front import on_front
from aerofdc.pruning.prune import importance_for, prune_as_configured
from aerofdc.pruning.retrain import pruned_parent, trial_finetune, trial_seed

log = logging.getLogger(__name__)

# Trials that count towards tune.trials: finished, or being run by a live worker. A trial keeps a
# heartbeat in the study's storage while it runs; one whose worker died is failed once its
# heartbeat is GRACE_S old, so it neither fills the study nor keeps worker 0 waiting.
COUNTED = (TrialState.COMPLETE, TrialState.RUNNING)
HEARTBEAT_S = 30
GRACE_S = 90
POLL_S = 2.0  # how often worker 0 looks whether the other workers' trials have finished


# reports/prune/<criterion>_tuning.csv: a row per finished trial
TUNING_COLUMNS = (
    "trial",
    "ratio",
    "parameters",
    "macs",
    "val_acc",
    "same_net_as",
    "within_budget",
    "on_front",
    "chosen",
)


class StudyFull(Exception):
    """Another worker took the study's last trial between this worker's check and its ask."""


def study_name(cfg: Config, criterion: str, parent: Path) -> str:
    """Same parent net and settings -> same study, so a rerun only adds missing trials, and
    workers with the same config share one study."""
    p = cfg.prune
    tune = tracked(cfg.tune)
    tune.pop("trials")  # more trials extend the same study
    settings = {
        "tune": tune,
        "prune": {
            "taylor_batches": p.taylor_batches,
            "lr": p.lr,
            "min_channels": p.min_channels,
            "classifier_ratio": p.classifier_ratio,
        },
        "train": tracked(cfg.train),
        "parent": sha256_file(parent),
    }
    return f"prune-{criterion}-{digest(settings, 12)}"


def ratio_for_size(cfg: Config, parent: Path, budget: int) -> float:
    """The smallest ratio of the searched range whose pruned net fits `budget` parameters (the
    paper's budget for a fresh study's first trial; the near net's largest size): a bisection
    on the pruned size, no training. A uniform ratio gives every criterion the same widths, so
    l1 (no data needed) stands in for all. tune.ratio_max when nothing fits."""
    tu = cfg.tune

    def fits(ratio: float) -> bool:
        net, _ = load_model_file(parent)
        prune_as_configured(cfg, net, importance_for("l1"), ratio)
        return count_parameters(net) <= budget

    low, high = tu.ratio_min, tu.ratio_max
    if fits(low):
        return low
    if not fits(high):
        return high
    while high - low > 1e-4:
        middle = (low + high) / 2
        low, high = (low, middle) if fits(middle) else (middle, high)
    return high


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


def same_net(study: optuna.Study, widths: str) -> optuna.trial.FrozenTrial | None:
    """A finished trial of `study` whose pruned net had these widths, if any."""
    finished = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return next((t for t in finished if t.user_attrs.get("widths") == widths), None)


def _fail_stale(study: optuna.Study) -> None:
    """Fail the RUNNING trials whose worker is gone: a process of this machine that no longer
    runs (killed: at once), or a heartbeat GRACE_S old (any machine)."""
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        host, pid = trial.user_attrs.get("host"), trial.user_attrs.get("pid")
        if host == socket.gethostname() and isinstance(pid, int) and not process_alive(pid):
            log.info(f"trial {trial.number}: its process {pid} was killed; marked failed")
            with contextlib.suppress(ValueError, optuna.exceptions.UpdateFinishedTrialError):
                study.tell(trial.number, state=TrialState.FAIL)
    with warnings.catch_warnings():  # so is fail_stale_trials
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)


def _wait_for_other_workers(study: optuna.Study, criterion: str) -> None:
    """Until no trial of the study runs. A worker that died stops its trial's heartbeat, and the
    trial is failed GRACE_S later. A trial still RUNNING without the `worker` attribute that
    every worker sets at once was left by a worker that never set it: it is failed."""
    orphans: set[int] = set()
    waited = False
    while True:
        _fail_stale(study)
        running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
        seen, orphans = orphans, {t.number for t in running if "worker" not in t.user_attrs}
        for number in seen & orphans:
            log.info(f"{criterion}: trial {number} runs in no worker; marked failed")
            with contextlib.suppress(ValueError, optuna.exceptions.UpdateFinishedTrialError):
                study.tell(number, state=TrialState.FAIL)
        if not [t for t in running if t.number not in seen & orphans]:
            return
        if not waited:
            log.info(
                f"{criterion}: waiting for {len(running)} trial(s) of other workers",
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
    name = study_name(cfg, criterion, parent)
    maximize, minimize = optuna.study.StudyDirection.MAXIMIZE, optuna.study.StudyDirection.MINIMIZE
    directions = [maximize, minimize] if pareto else [maximize]
    # load_if_exists: the first of several workers starting together creates it, the rest load it
    study = optuna.create_study(
        study_name=name, storage=storage, load_if_exists=True, directions=directions
    )
    _fail_stale(study)
    # n_startup_trials: Optuna's default (10 random trials) would leave a shorter study all random.
    # A Pareto study has no constraint: its front spans every size, the budget's net is read off it.
    sampler = optuna.samplers.TPESampler(
        seed=sampler_seed(tu.seed, tu.worker, len(study.trials)),
        n_startup_trials=tu.startup_trials,
        constraints_func=None
        if pareto
        else (lambda trial: [trial.user_attrs["parameters"] - budget]),
    )
    study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    if tu.worker == 0 and not study.trials:
        # accuracy grows with size, so the largest net inside the budget is the likeliest best
        # one there: a fresh study tries it first, whatever the sampler draws
        study.enqueue_trial({"kept": 1 - ratio_for_size(cfg, parent, budget)})
    ran: list[int] = []

    def objective(trial: optuna.Trial) -> float | tuple[float, float]:
        trial.set_user_attr("worker", tu.worker)  # first: _wait_for_other_workers looks for it
        trial.set_user_attr("host", socket.gethostname())  # _fail_stale tells a killed one
        trial.set_user_attr("pid", os.getpid())
        # Trial numbers are drawn under a lock on the study, so the trials numbered below this one
        # are all visible here: if they already fill the study, this trial is one too many.
        if _counted(study, below=trial.number) >= tu.trials:
            study.stop()
            raise StudyFull(f"the study already has {tu.trials} trials")
        ratio = 1 - trial.suggest_float("kept", 1 - tu.ratio_max, 1 - tu.ratio_min, log=True)
        net = pruned_parent(cfg, criterion, ratio, parent, datamodule, trial_seed(cfg))
        widths = str(widths_of(net))
        parameters = count_parameters(net)
        for key, value in {"ratio": ratio, "widths": widths, "parameters": parameters}.items():
            trial.set_user_attr(key, value)
        trial.set_user_attr("macs", count_macs(net, cfg.augment.image_size))
        same = same_net(study, widths)
        with tracking.child_run(
            f"tune {criterion} trial {trial.number}",
            {"criterion": criterion, "trial": str(trial.number), "method": method},
        ):
            if same is None:
                history = trial_finetune(cfg, net, datamodule, parent)
                for row in history:  # the trial's curve, epoch by epoch
                    mlflow.log_metric("epoch_val_acc", row["val_acc"], step=int(row["epoch"]))
                val_acc = history[-1]["val_acc"]
            else:
                val_acc = same.values[0]
                trial.set_user_attr("same_net_as", same.number)
                mlflow.set_tag("same_net_as", str(same.number))
            mlflow.log_params({"ratio": ratio})
            mlflow.log_metrics(
                {"val_acc": val_acc, "parameters": parameters, "macs": trial.user_attrs["macs"]}
            )
        log.info(
            f"{criterion} trial {trial.number}: ratio {ratio:.3f}, {parameters:,} parameters, "
            f"val acc {val_acc:.3f}"
            + ("" if same is None else f" (the net of trial {same.number}: not trained again)")
        )
        ran.append(trial.number)
        reached("trial_end")  # scored, not yet recorded: a kill here leaves the trial RUNNING
        return (val_acc, parameters) if pareto else val_acc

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
        log.info(
            f"{criterion}: worker {tu.worker} ran {len(ran)} of the study's trials "
            f"({', '.join(map(str, ran)) or 'none'}); {states[TrialState.COMPLETE]} complete"
            + (f", {running} running in other workers" if running else ""),
        )
    return study


def budget_trial(table: pd.DataFrame, rule: str) -> pd.Series | None:
    """Of the trials inside the budget (not repeats of an earlier trial's net), the one
    `tune.budget_net` names: accurate, the most accurate (then the smaller: on the front);
    largest, the most parameters (then the more accurate). None when no trial fits."""
    inside = table[table.within_budget & table.same_net_as.isna()]
    order = (
        (["val_acc", "parameters"], [False, True])
        if rule == "accurate"
        else (["parameters", "val_acc"], [False, False])
    )
    inside = inside.sort_values(order[0], ascending=order[1])
    return None if inside.empty else inside.iloc[0]


def tune_ratio(cfg: Config, criterion: str, method: str, budget: int) -> tuple[float, pd.DataFrame]:
    """The Optuna-tuned ratio for `criterion` (fold 0's train/val split): the trial inside the
    parameter budget that `tune.budget_net` names (budget_trial); and the trials table."""
    study = tune_study(cfg, criterion, method, budget)
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    table = pd.DataFrame(
        [
            {
                "trial": t.number,
                "ratio": t.user_attrs["ratio"],
                "parameters": t.user_attrs["parameters"],
                "macs": t.user_attrs["macs"],
                "val_acc": t.values[0],
                "same_net_as": t.user_attrs.get("same_net_as", pd.NA),
            }
            for t in complete
        ],
        columns=TUNING_COLUMNS[:-3],
    )
    table["within_budget"] = table.parameters <= budget
    table["on_front"] = on_front(table)
    best = budget_trial(table, cfg.tune.budget_net)
    if best is None:
        raise InputError(
            f"tune: no {criterion} trial within the budget of {budget:,} parameters; "
            f"raise tune.ratio_max (now {cfg.tune.ratio_max})"
        )
    table["chosen"] = table.trial == best.trial
    return float(best.ratio), table
