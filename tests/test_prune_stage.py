"""The prune stage on the smoke profile: model files, the kept Optuna study, MLflow runs."""

import dataclasses
import json

import optuna
import pandas as pd
import pytest
import torch
from conftest import copy_run, mlflow_runs, run_pipeline_script

from aerofdc.nets.model import count_parameters
from aerofdc.nets.modelfile import load_model_file
from aerofdc.pruning.front import on_front, smallest_passing
from aerofdc.pruning.study import same_net, sampler_seed


def _stage(work, stage, *overrides):
    done = run_pipeline_script(stage, *overrides, cwd=work)
    assert done.returncode == 0, done.stdout + done.stderr
    return done


@pytest.fixture(scope="module")
def pruned(smoke_trained, tmp_path_factory):
    """The fine-tuned smoke run, pruned by taylor (a Pareto study, the default, with a near net
    that any net passes: the budget net), l1 (a fixed ratio: no search) and random (an
    accuracy-only study, no near net)."""
    work = copy_run(smoke_trained, tmp_path_factory.mktemp("prune"))
    _stage(work, "prune", "prune=taylor", "prune.near_points=100")
    _stage(work, "prune", "prune=l1", "prune.ratio=0.5")
    _stage(work, "prune", "prune=random", "tune.objective=accuracy", "prune.near_points=null")
    return work


def test_pruned_files_load_weights_only_with_their_metadata(pruned):
    pick = json.loads((pruned / "reports" / "augment_pick.json").read_text())["method"]
    summary = json.loads((pruned / "models" / "pruned" / "taylor" / "summary.json").read_text())
    assert summary["ratio_source"] == "optuna" and [f["fold"] for f in summary["folds"]] == [0, 1]
    for fold in (0, 1):
        model, meta = load_model_file(pruned / "models" / "pruned" / "taylor" / f"fold{fold}.pt")
        assert meta.criterion == "taylor" and meta.augment_method == pick and meta.fold == fold
        assert meta.parent is not None
        assert meta.parent.endswith(f"finetune/{pick}/fold{fold}/model.pt")
        assert count_parameters(model) <= summary["param_budget"]
        assert model(torch.zeros(1, 1, 32, 32)).shape == (1, 10)


def test_the_detector_rule_is_chosen_with_a_threshold_on_fault_free_hours_too(pruned):
    from aerofdc.artifacts import Artifacts
    from aerofdc.logs.detect import log_windows, validation_spans
    from aerofdc.logs.persistence import GRID, THRESHOLDS, Rule

    folder = pruned / "models" / "pruned" / "taylor"
    table = pd.read_csv(folder / "fold0_persistence.csv")
    assert len(table) == len(THRESHOLDS) * len(GRID) and table.chosen.sum() == 1
    chosen = table[table.chosen].iloc[0]
    _, meta = load_model_file(folder / "fold0.pt")
    assert Rule.of(meta) == Rule(int(chosen.k), int(chosen.n), float(chosen.threshold))
    # every validation segment comes twice: with its faults, and as flown before injection
    art = dataclasses.replace(Artifacts.default(), data=pruned / "data")
    spans = validation_spans(art)
    faulty = [f for log, f in spans if str(log.path).endswith(" faulty")]
    clean = [(log, f) for log, f in spans if str(log.path).endswith(" fault-free")]
    assert len(faulty) == len(clean) > 0 and all(f.empty for _, f in clean)
    assert sum(len(f) for f in faulty) == chosen.faults > 0
    # the false alarms were counted over every fault-free window (one a second), gaps on top
    hours = sum(len(log_windows(log)[0]) for log, _ in clean) / 3600
    assert hours <= chosen.fault_free_hours <= 2 * hours


def test_optuna_study_is_kept_and_a_rerun_adds_no_trials(pruned):
    storage = f"sqlite:///{pruned / 'optuna.db'}"
    (study,) = [
        s
        for s in optuna.get_all_study_summaries(storage)
        if s.study_name.startswith("prune-taylor-")
    ]
    assert study.n_trials == 2
    trials = pd.read_csv(pruned / "reports" / "prune" / "taylor_tuning.csv")
    assert (
        len(trials) == 2 and trials.chosen.sum() == 1 and trials.within_budget[trials.chosen].all()
    )
    # the fixture's own settings: a rerun with others would rewrite the near net read below
    done = _stage(pruned, "prune", "prune=taylor", "prune.near_points=100")
    assert "trial" not in done.stdout.split("ratio")[0]  # no new trial lines before the ratio line
    (again,) = [
        s for s in optuna.get_all_study_summaries(storage) if s.study_name == study.study_name
    ]
    assert again.n_trials == 2


def test_the_near_net_is_searched_and_saved_for_every_fold(pruned):
    folder = pruned / "models" / "pruned" / "taylor"
    summary = json.loads((folder / "summary.json").read_text())
    near = summary["near"]
    # the budget net passes prune.near_points=100: it is the near net, and the search trained
    # no other
    assert near["ratio"] == pytest.approx(summary["ratio"])
    assert [t["ratio"] for t in near["tried"]] == pytest.approx([summary["ratio"]])
    assert near["share"] == 0.10 and near["val_acc_floor"] < 0
    assert [f["fold"] for f in near["folds"]] == [0, 1]
    for fold in (0, 1):
        model, meta = load_model_file(folder / f"near_fold{fold}.pt")
        assert meta.ratio == pytest.approx(near["ratio"]) and meta.fold == fold
        assert count_parameters(model) == near["folds"][fold]["parameters"]
        assert (folder / f"near_fold{fold}_history.csv").is_file()
    fold0 = next(t for t in near["tried"] if t["ratio"] == near["ratio"])
    assert near["folds"][0]["val_acc"] == fold0["val_acc"]  # the search's net, not trained again
    assert (
        json.loads((pruned / "models" / "pruned" / "l1" / "summary.json").read_text())["near"]
        is None
    )


def test_evaluate_puts_both_nets_in_table5_and_registers_the_near_one(pruned):
    _stage(pruned, "evaluate", "prune.criteria=[taylor,l1,random]")
    t = pd.read_csv(pruned / "reports" / "pruning.csv")
    assert list(dict.fromkeys(t.net)) == ["taylor", "taylor_near", "l1", "random"]
    assert set(t[t.net == "taylor_near"].pruned) == {"near"}
    best = json.loads((pruned / "reports" / "best_model.json").read_text())
    assert (best["criterion"], best["net"]) == ("taylor", "near")
    assert best["pruned"].endswith("taylor/near_fold0.pt")
    metrics = json.loads((pruned / "reports" / "metrics.json").read_text())
    assert metrics["best_net"] == "near" and "taylor_near" in metrics
    assert "## taylor: near net" in (pruned / "reports" / "pruning.md").read_text()


def test_a_fixed_ratio_skips_tuning(pruned):
    summary = json.loads((pruned / "models" / "pruned" / "l1" / "summary.json").read_text())
    assert summary["ratio"] == 0.5 and summary["ratio_source"] == "config"
    assert pd.read_csv(pruned / "reports" / "prune" / "l1_tuning.csv").empty


def test_trials_and_folds_are_nested_mlflow_runs(pruned):
    runs = mlflow_runs(pruned, "tags.stage = 'prune'")
    names = {r.data.tags.get("mlflow.runName") for r in runs}
    assert {"prune taylor", "tune taylor trial 0", "tune taylor trial 1"} <= names
    # a run per re-trained net: "prune taylor fold 0 ratio 0.912"
    assert {" ".join(n.split()[:4]) for n in names if " ratio " in n} == {
        "prune taylor fold 0",
        "prune taylor fold 1",
        "prune l1 fold 0",
        "prune l1 fold 1",
        "prune random fold 0",
        "prune random fold 1",
    }
    children = [
        r for r in runs if r.data.tags.get("mlflow.runName", "").startswith("prune taylor fold 0")
    ]
    assert children and all(r.data.tags.get("mlflow.parentRunId") for r in children)
    assert all(
        float(r.data.tags["ratio"]) > 0 and "last_val_acc" in r.data.metrics for r in children
    )


def test_a_pareto_study_takes_the_most_accurate_net_inside_the_budget_from_its_front(pruned):
    trials = pd.read_csv(pruned / "reports" / "prune" / "taylor_tuning.csv")
    assert (trials.macs > 0).all() and (trials.parameters > 0).all()
    (chosen,) = trials[trials.chosen].itertuples()
    inside = trials[trials.within_budget]
    assert chosen.on_front and chosen.within_budget and chosen.val_acc == inside.val_acc.max()
    summary = json.loads((pruned / "models" / "pruned" / "taylor" / "summary.json").read_text())
    assert [t["trial"] for t in summary["front"]] == list(trials.trial[trials.on_front])
    assert summary["ratio"] == pytest.approx(chosen.ratio, abs=1e-5)
    storage = f"sqlite:///{pruned / 'optuna.db'}"
    directions = {
        s.study_name.split("-")[1]: len(s.directions)
        for s in optuna.get_all_study_summaries(storage)
    }
    assert directions == {"taylor": 2, "random": 1}  # random: tune.objective=accuracy
    assert (pruned / "reports" / "prune" / "taylor_tuning.png").stat().st_size > 10_000


def test_a_fresh_study_first_tries_the_largest_net_inside_the_budget(pruned):
    from aerofdc.config import compose, validate
    from aerofdc.pruning.prune import importance_for, prune_as_configured
    from aerofdc.pruning.study import ratio_for_size

    cfg = validate(compose("smoke", ["prune=taylor"]))  # the fixture's taylor run
    parent = next((pruned / "models" / "finetune").glob("*/fold0/model.pt"))
    size = count_parameters(load_model_file(parent)[0])

    def pruned_size(ratio):
        net = load_model_file(parent)[0]
        prune_as_configured(cfg, net, importance_for("l1"), ratio)
        return count_parameters(net)

    # the smoke range [0.90, 0.96] fits its 2 % budget throughout: its lower end is the edge
    trials = pd.read_csv(pruned / "reports" / "prune" / "taylor_tuning.csv")
    assert trials.ratio[trials.trial == 0].item() == pytest.approx(cfg.tune.ratio_min, abs=1e-6)
    # a budget the range's lower end just misses: the edge lies above it and fits
    low, high = cfg.tune.ratio_min, cfg.tune.ratio_max
    budget = pruned_size(low) - 1
    assert pruned_size(high) <= budget
    edge = ratio_for_size(cfg, parent, budget)
    assert low < edge <= high and pruned_size(edge) <= budget
    assert ratio_for_size(cfg, parent, 10) == cfg.tune.ratio_max < 1  # nothing fits
    assert size > budget


def test_an_accuracy_study_chooses_inside_the_budget(pruned):
    trials = pd.read_csv(pruned / "reports" / "prune" / "random_tuning.csv")
    assert trials.chosen.sum() == 1 and trials.within_budget[trials.chosen].all()


def test_more_trials_resume_the_same_study_from_its_storage(pruned):
    # A killed study keeps every finished trial in its RDB storage; a rerun adds only the missing
    # ones.
    storage = f"sqlite:///{pruned / 'optuna.db'}"
    before = {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(storage)}
    done = _stage(pruned, "prune", "prune=taylor", "tune.trials=3")
    after = {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(storage)}
    (name,) = [n for n in after if n.startswith("prune-taylor-")]
    assert before[name] == 2 and after[name] == 3 and set(after) == set(before)
    assert done.stdout.count("prune: taylor trial") == 1


def test_each_worker_draws_from_a_seed_of_its_own():
    # the first worker of a fresh study keeps tune.seed: a one-worker run draws what it always drew
    assert sampler_seed(0, worker=0, started=0) == 0 and sampler_seed(7, 0, 0) == 7
    others = {sampler_seed(0, w, n) for w in range(4) for n in range(4)} - {0}
    assert len(others) == 15  # other workers, and reruns that extend a study, never share one
    assert sampler_seed(0, 1, 0) == sampler_seed(0, 1, 0)  # and each is reproducible


def test_the_front_keeps_the_trials_no_other_trial_beats_on_both_objectives():
    trials = pd.DataFrame(
        {
            "val_acc": [0.90, 0.80, 0.85, 0.70, 0.85],
            "parameters": [1000, 100, 500, 400, 600],
        }
    )
    # 0.70 @ 400 loses to 0.80 @ 100 (smaller and better); 0.85 @ 600 to 0.85 @ 500 (as good,
    # smaller)
    assert list(on_front(trials)) == [True, True, True, False, False]
    repeated = trials.assign(same_net_as=[pd.NA, pd.NA, pd.NA, pd.NA, pd.NA])
    repeated.loc[5] = {"val_acc": 0.80, "parameters": 100, "same_net_as": 1}  # trial 1's net
    assert list(on_front(repeated)) == [True, True, True, False, False, False]


@pytest.mark.parametrize(
    ("threshold", "retrains", "near", "tried"),
    [
        (0.85, 3, 0.8, [0.9, 0.7, 0.8, 0.85]),  # budget fails, largest passes, then the middles
        (0.85, 1, 0.7, [0.9, 0.7]),  # one re-training: only the largest net besides the budget's
        (0.80, 3, 0.9, [0.9]),  # the budget net passes: nothing else is trained
        (0.99, 3, None, [0.9, 0.7]),  # the largest net fails too: none
    ],
)
def test_the_near_net_is_the_smallest_that_passes_by_bisection_on_the_ratio(
    threshold, retrains, near, tried
):
    def accuracy(ratio):  # falls as the ratio rises (the net shrinks)
        return 0.95 - 1.0 * (ratio - 0.7) if ratio <= 0.8 else 0.85 - 0.5 * (ratio - 0.8)

    asked = []

    def passes(ratio):
        asked.append(round(ratio, 5))
        return accuracy(ratio) >= threshold - 1e-9

    assert smallest_passing(0.9, 0.7, passes, retrains) == pytest.approx(near)
    assert asked == pytest.approx(tried)


def test_a_trial_with_an_earlier_trials_widths_reuses_its_score():
    study = optuna.create_study(directions=["maximize", "minimize"])
    for number, (widths, acc) in enumerate([("[4, 4]", 0.5), ("[8, 8]", 0.7)]):
        study.add_trial(
            optuna.trial.create_trial(
                values=[acc, 10 * (number + 1)],
                params={"kept": 0.1 * (number + 1)},
                distributions={"kept": optuna.distributions.FloatDistribution(0.01, 0.5)},
                user_attrs={"widths": widths},
            )
        )
    same = same_net(study, "[8, 8]")
    assert same is not None and same.values[0] == 0.7
    assert same_net(study, "[6, 6]") is None
