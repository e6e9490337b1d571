"""`make spread`: the seeds it plans, the tables it exports, the experiments it reuses, the
spread it collects from small hand-made reports, and (slow) the target end to end on the smoke
profile with two training seeds, in a git copy of a smoke-profile DVC project."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from conftest import ROOT, copy_repo, stage_env

from aerofdc.config import params_yaml
from aerofdc.errors import ConfigError, InputError
from aerofdc.report import spread as collect
from aerofdc.studies import spread

# ---- the collector on hand-made reports ----

MANIFEST = """kind,seed,name,profile,overrides,stages,tables,baseline,commit
train,0,spread-cpu-base,cpu,profile=cpu,compare evaluate,table4 table5,b0,c0
train,1,spread-cpu-train1,cpu,profile=cpu train.seed=1,compare evaluate,table4 table5,b0,c1
train,2,spread-cpu-train2,cpu,profile=cpu train.seed=2,compare evaluate,table4 table5,b0,c2
simulate,0/1,spread-cpu-base,cpu,profile=cpu,compare,table4,b0,c0
"""
COMPARISON = """method,key,fold 0,mean,std,val_mean,val_std,test_macro_f1,majority_rate
All_Repeat,all_repeat,{a},{a},,{v},,0.9,24.5
All_Flip,all_flip,70.0,70.0,,71.0,,0.7,24.5
"""
PRUNING = """criterion,quantity,before,after,change
l1,parameters,2105410,{p},-0.99
l1,accuracy_pct,90.0,{a},{c}
"""
# (All_Repeat test and validation accuracy, l1's pruned accuracy and parameters) per experiment
NUMBERS = {
    "spread-cpu-base": (80.0, 81.0, 85.0, 8000),
    "spread-cpu-train1": (82.0, 83.0, 86.0, 9000),
    "spread-cpu-train2": (84.0, 85.0, None, None),  # ran compare only
}


@pytest.fixture
def exported(tmp_path) -> Path:
    """reports/ with a spread/ folder as `make spread` exports it: three training seeds (the
    third without Table 5) and one simulation seed of Table 4 only, the first shared."""
    folder = tmp_path / "reports" / "spread"
    folder.mkdir(parents=True)
    (folder / "experiments.csv").write_text(MANIFEST)
    for name, (acc, val, pruned, params) in NUMBERS.items():
        (folder / name).mkdir()
        (folder / name / "augment_comparison.csv").write_text(COMPARISON.format(a=acc, v=val))
        if pruned is not None:
            text = PRUNING.format(p=params, a=pruned, c=pruned - 90)
            (folder / name / "pruning.csv").write_text(text)
    return tmp_path / "reports"


def _row(df: pd.DataFrame, table: str, item: str, quantity: str, kind: str) -> pd.Series:
    hit = df[
        (df.table == table) & (df["item"] == item) & (df.quantity == quantity) & (df.kind == kind)
    ]
    assert len(hit) == 1, (table, item, quantity, kind, df)
    return hit.iloc[0]


def test_the_spread_of_each_number_over_each_kinds_seeds(exported, capsys):
    assert collect.main(["--reports", str(exported)]) == 0
    assert "spread: " in capsys.readouterr().out
    df = pd.read_csv(exported / "spread.csv", dtype={"seeds": str})
    assert list(df.columns) == list(collect.COLUMNS)
    acc = _row(df, "table4", "All_Repeat", "test_accuracy_pct", "train")
    assert (acc.seeds, acc.n, acc["mean"], acc["min"], acc["max"]) == ("0 1 2", 3, 82.0, 80.0, 84.0)
    assert acc["std"] == pytest.approx(2.0)  # sample std (n - 1)
    flip = _row(df, "table4", "All_Flip", "test_accuracy_pct", "train")
    assert (flip["mean"], flip["std"]) == (70.0, 0.0)
    one = _row(df, "table4", "All_Repeat", "test_accuracy_pct", "simulate")
    assert (one.seeds, one.n, one["mean"]) == ("0/1", 1, 80.0) and math.isnan(one["std"])
    # the third training seed exported no pruning.csv: Table 5 is over the first two
    l1 = _row(df, "table5", "l1", "accuracy_pct", "train")
    assert (l1.seeds, l1.n, l1["mean"]) == ("0 1", 2, 85.5)
    assert _row(df, "table5", "l1", "change_points", "train")["mean"] == pytest.approx(-4.5)
    assert _row(df, "table5", "l1", "parameters", "train")["max"] == 9000
    assert _row(df, "table5", "unpruned", "accuracy_pct", "train")["std"] == 0.0
    assert set(df.table) == {"table4", "table5"}  # no experiment exported generalization.csv
    # the simulation seeds measure Table 4 only: the shared baseline's pruning.csv is not theirs
    assert set(df.kind[df.table == "table5"]) == {"train"}
    # every number's training row before its simulation row
    assert list(df.kind[df["item"] == "All_Repeat"][:2]) == ["train", "simulate"]

    md = (exported / "spread.md").read_text()
    assert "3 training seeds (train.seed 0 1 2; stages compare evaluate); 1 simulation seed (" in md
    row = "| All_Repeat | test accuracy [%] | 82.00 ± 2.00 [80.00 to 84.00] | 80.00 (one seed) |"
    assert row in md
    assert "| l1 | parameters | 8,500 ± 707 [8,000 to 9,000] | not measured |" in md


def test_generalization_numbers_are_per_split_aircraft_and_model():
    df = pd.read_csv(ROOT / "reports" / "generalization.csv")
    numbers = collect.generalization_numbers(df)
    items = {item for item, _, _ in numbers}
    assert "leave-one-aircraft-out/D/vgg16" in items and "grouped/all/boosting" in items
    assert len(numbers) == 2 * len(df)
    assert all(0 <= v <= 100 for _, q, v in numbers if q == "accuracy_pct")


@pytest.mark.parametrize(
    ("manifest", "message"),
    [
        (None, "experiments.csv: missing; `make spread` writes it"),
        ("kind,seed\ntrain,0\n", "no column(s) name, profile"),
        (MANIFEST.replace(",tables,", ","), "no column(s) tables"),
        (MANIFEST.replace("simulate,0/1", "flights,0/1"), "kind 'flights': not one of"),
        (MANIFEST + MANIFEST.splitlines()[1] + "\n", "a kind x seed listed twice"),
    ],
)
def test_a_bad_manifest_is_one_line(exported, capsys, manifest, message):
    path = exported / "spread" / "experiments.csv"
    if manifest is None:
        path.unlink()
    else:
        path.write_text(manifest)
    assert collect.main(["--reports", str(exported)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (exported / "spread.csv").exists()


# ---- the runner: the plan, the tables, the experiments reused ----


def test_the_plan_starts_every_kind_at_the_profiles_own_seed():
    samples = spread.plan("cpu", 3, ["train", "simulate"])
    assert [(s.kind, s.seed, s.experiment.name) for s in samples] == [
        ("train", "0", "spread-cpu-base"),
        ("train", "1", "spread-cpu-train1"),
        ("train", "2", "spread-cpu-train2"),
        # simulate.seed 1 and 2 are generalize's fresh and fault-free flights: skipped
        ("simulate", "0/1", "spread-cpu-base"),
        ("simulate", "3/4", "spread-cpu-simulate1"),
        ("simulate", "4/5", "spread-cpu-simulate2"),
    ]
    assert samples[0].experiment is samples[3].experiment  # one experiment for both kinds
    assert samples[0].experiment.overrides == ("profile=cpu",)
    assert samples[1].experiment.overrides == (
        *("profile=cpu", "train.seed=1"),
        "evaluate.alias=spread-cpu-train1",  # the pipeline's @best is left alone
    )
    assert samples[4].experiment.overrides == (
        *("profile=cpu", "simulate.seed=3", "inject.seed=4"),
        "evaluate.alias=spread-cpu-simulate1",
    )
    assert "  fresh_seed: 1\n  clean_seed: 2\n" in params_yaml("cpu")


@pytest.mark.parametrize(
    ("seeds", "kinds", "message"),
    [(0, ["train"], "seeds: 0; at least 1"), (2, ["flights"], "kinds: 'flights': not one of")],
)
def test_a_bad_plan_is_a_config_error(seeds, kinds, message):
    with pytest.raises(ConfigError, match=message):
        spread.plan("smoke", seeds, kinds)


def test_each_table_is_exported_only_where_its_stage_runs():
    reached = spread.upstream(ROOT)
    assert spread.tables_run(reached, ["compare"]) == ["table4"]
    assert spread.tables_run(reached, ["evaluate"]) == ["table4", "table5"]
    assert spread.tables_run(reached, ["generalize"]) == ["table4", "table5", "generalization"]
    assert spread.tables_run(reached, ["gradcam", "compare"]) == ["table4", "table5"]
    with pytest.raises(ConfigError, match="reach none of compare, evaluate, generalize"):
        spread.tables_run(reached, ["folds", "finetune@all_repeat-0"])
    with pytest.raises(ConfigError, match="stages: 'nosuch': not a stage of dvc.yaml; known: "):
        spread.tables_run(reached, ["nosuch"])
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for stage, table in spread.TABLE_STAGES.items():  # the stage writes the table's report
        outs = {out if isinstance(out, str) else next(iter(out)) for out in stages[stage]["outs"]}
        assert f"reports/{collect.TABLES[table][0]}" in outs


def test_a_kind_with_stages_of_its_own_counts_only_their_tables(tmp_path, monkeypatch):
    """The baseline experiment, shared, runs every stage a kind needs; each kind's rows list
    the tables its own stages reach."""
    reached = spread.upstream(ROOT)
    ran: dict[str, list[str]] = {}
    exported: dict[str, list[str]] = {}
    monkeypatch.setattr(spread, "upstream", lambda root: reached)
    monkeypatch.setattr(spread, "fingerprint", lambda root: "clean")

    def run_experiment(root, exp, stages, changes):
        ran[exp.name] = stages
        return "b0", f"c-{exp.name}"

    monkeypatch.setattr(spread, "run_experiment", run_experiment)
    monkeypatch.setattr(spread, "export", lambda r, c, tables, folder: exported.update({c: tables}))
    stages_for = spread.parse_stages_for(["simulate=compare,evaluate"])
    out = spread.run(tmp_path, "cpu", 2, ["train", "simulate"], ["generalize"], stages_for)
    assert ran == {
        "spread-cpu-base": ["generalize", "compare", "evaluate"],
        "spread-cpu-train1": ["generalize"],
        "spread-cpu-simulate1": ["compare", "evaluate"],
    }
    assert exported["c-spread-cpu-simulate1"] == ["table4", "table5"]
    assert exported["c-spread-cpu-base"] == ["table4", "table5", "generalization"]
    manifest = collect.read_manifest(out)
    assert list(manifest.tables) == ["table4 table5 generalization"] * 2 + ["table4 table5"] * 2
    assert list(manifest.stages) == ["generalize"] * 2 + ["compare evaluate"] * 2


@pytest.mark.parametrize(
    ("values", "kinds", "message"),
    [
        (["simulate"], ["simulate"], "--stages-for 'simulate': KIND=STAGE[,STAGE...]"),
        (["flights=compare"], ["train"], "--stages-for 'flights=compare': KIND=STAGE"),
        (["simulate=,"], ["simulate"], "--stages-for 'simulate=,'"),
        (["simulate=compare"], ["train"], "--stages-for simulate: not one of the kinds run"),
    ],
)
def test_bad_stages_for_is_a_config_error(values, kinds, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        spread.stages_of(kinds, ["compare"], spread.parse_stages_for(values))


def _git(work: Path, *args: str) -> str:
    done = subprocess.run(
        ["git", "-c", "user.email=t@aerofdc", "-c", "user.name=t", *args],
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.strip()


def test_an_experiment_saved_with_the_same_message_is_reused_another_replaced(tmp_path):
    """Reused on its baseline and on later commits that leave the stages' inputs alone."""
    work = tmp_path / "repo"
    (work / "src").mkdir(parents=True)
    _git(work, "init", "-q")
    stage = {"stages": {"s": {"cmd": "python src/stage.py", "deps": ["src/stage.py"]}}}
    (work / "dvc.yaml").write_text(yaml.safe_dump(stage))
    (work / "src" / "stage.py").write_text("x = 1\n")
    _git(work, "add", "dvc.yaml", "src")
    _git(work, "commit", "-qm", "base")
    head = _git(work, "rev-parse", "HEAD")
    exp = spread.Experiment("spread-smoke-train1", ("profile=smoke", "train.seed=1"))
    assert spread.fingerprint(work) == "clean"
    text = spread.message(exp, ["compare"], "clean")
    assert text == "aerofdc spread: profile=smoke train.seed=1; stages compare; clean"
    saved = _git(work, "commit-tree", "HEAD^{tree}", "-p", head, "-m", text)
    ref = spread.exp_ref(head, exp.name)
    _git(work, "update-ref", ref, saved)

    assert spread.run_experiment(work, exp, ["compare"], "clean") == (head, saved)
    # a later commit of what the stages do not run (docs; code no stage lists as a
    # dependency, as this study's own): still reused, and uncommitted it leaves them clean
    (work / "README.md").write_text("results\n")
    (work / "src" / "study.py").write_text("y = 1\n")
    _git(work, "add", "README.md", "src")
    _git(work, "commit", "-qm", "docs")
    assert spread.run_experiment(work, exp, ["compare"], "clean") == (head, saved)
    (work / "src" / "study.py").write_text("y = 2\n")
    (work / "src" / "new.py").write_text("z = 1\n")
    assert spread.fingerprint(work) == "clean"
    # a later commit of code a stage runs: no longer (dvc runs, and fails: no DVC project)
    (work / "src" / "stage.py").write_text("x = 2\n")
    _git(work, "add", "src")
    _git(work, "commit", "-qm", "code")
    with pytest.raises(InputError, match="spread-smoke-train1: dvc exp run exited"):
        spread.run_experiment(work, exp, ["compare"], "clean")
    _git(work, "reset", "-q", "--hard", head)
    # other stages: replaced, so dvc runs (and fails here: no DVC project)
    with pytest.raises(InputError, match="spread-smoke-train1: dvc exp run exited"):
        spread.run_experiment(work, exp, ["evaluate"], "clean")
    assert subprocess.run(["git", "rev-parse", "-q", "--verify", ref], cwd=work).returncode != 0
    # an uncommitted change to what the stages run changes the fingerprint
    (work / "src" / "stage.py").write_text("x = 3\n")
    assert spread.fingerprint(work).startswith("changes ")


# ---- make spread: its commands (make -n), then end to end on the smoke profile ----


def _dry(target: str, *variables: str) -> list[str]:
    """The commands `make TARGET` would run (make -n), one per line."""
    done = subprocess.run(
        ["make", "-n", "--no-print-directory", "-o", ".venv/.installed", "UV=uv", target]
        + list(variables),
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return [line.strip() for line in done.stdout.splitlines() if line.strip()]


def test_make_spread_runs_the_experiments_then_collects_their_reports():
    run = "uv run --frozen python -m aerofdc.studies.spread"
    collect = "uv run --frozen python -m aerofdc.report.spread"
    default = f"{run} --profile cpu --seeds 3 --kinds train simulate --stages compare evaluate"
    assert _dry("spread") == [f"{default} generalize", collect]
    smoke = _dry("spread", "PROFILE=smoke", "SEEDS=2", "SPREAD=train", "SPREAD_STAGES=evaluate")
    assert smoke == [f"{run} --profile smoke --seeds 2 --kinds train --stages evaluate", collect]
    own = _dry("spread", "SPREAD_STAGES_FOR=simulate=compare,evaluate")
    assert own[0] == f"{default} generalize --stages-for simulate=compare,evaluate"
    assert "spread" not in " ".join(_dry("run"))  # not part of make run


# what the project copy needs besides the fixture's DVC project
PROJECT = ("Makefile", ".gitignore", ".dvc/.gitignore")


def _make(work: Path, *args: str) -> subprocess.CompletedProcess:
    # RUN= : the commands run on this interpreter's environment (no uv in the copy)
    env = {**stage_env(), "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("DVC_ROOT", None)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT / "src"), env.get("PYTHONPATH")) if p)
    return subprocess.run(
        ["make", "--no-print-directory", "-o", ".venv/.installed", "RUN=", *args],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=1200,
        env=env,
        check=False,
    )


@pytest.fixture
def smoke_project(dvc_repo, tmp_path) -> Path:
    """A copy of `dvc_repo` (the smoke profile, every stage run once) as one git commit."""
    work = copy_repo(dvc_repo, tmp_path / "repo")
    for item in PROJECT:
        shutil.copy(ROOT / item, work / item)
    _git(work, "add", "-A")
    _git(work, "commit", "-qm", "smoke project")
    return work


@pytest.mark.slow  # the smoke pipeline's finetune and compare again for one more seed
def test_make_spread_on_the_smoke_profile_with_two_training_seeds(smoke_project):
    work = smoke_project
    # Table 4 alone (SPREAD_STAGES=compare): the test's time is one seed's finetune + compare
    args = ("spread", "PROFILE=smoke", "SEEDS=2", "SPREAD=train", "SPREAD_STAGES=compare")
    done = _make(work, *args)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert "spread-smoke-train1: dvc exp run --temp -S profile=smoke -S train.seed=1" in out
    # the new seed retrains; the flights, SDIs and folds are the baseline's, prune is not run
    assert out.count("Running stage 'finetune@") == 4 and "Running stage 'compare'" in out
    assert "Running stage 'simulate'" not in out and "Running stage 'prune" not in out

    manifest = pd.read_csv(work / "reports/spread/experiments.csv", dtype=str)
    assert list(manifest.name) == ["spread-smoke-base", "spread-smoke-train1"]
    assert list(manifest.seed) == ["0", "1"]
    for name in manifest.name:  # Table 4 only: the commit's pruning.csv is the baseline's
        exported = sorted(p.name for p in (work / "reports/spread" / name).iterdir())
        assert exported == ["augment_comparison.csv"]
    base = work / "reports/spread/spread-smoke-base/augment_comparison.csv"
    assert base.read_text() == (work / "reports/augment_comparison.csv").read_text()
    df = pd.read_csv(work / "reports/spread.csv", dtype={"seeds": str})
    assert set(df.table) == {"table4"} and set(df.kind) == {"train"}
    assert set(df.seeds) == {"0 1"} and set(df.n) == {2} and set(df.profile) == {"smoke"}
    assert (work / "reports/spread.md").read_text().startswith("# Spread over seeds\n")
    shown = subprocess.run(
        [sys.executable, "-m", "dvc", "exp", "list", "--name-only"],
        cwd=work,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert {"spread-smoke-base", "spread-smoke-train1"} <= set(shown)
    assert _git(work, "status", "--porcelain", "params.yaml", "dvc.lock") == ""

    # again: both experiments reused, nothing run
    again = _make(work, *args)
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.count(": reused (") == 2 and "dvc exp run --temp" not in again.stdout
