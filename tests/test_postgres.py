"""Scale-out on a real PostgreSQL server (tests/postgres.py; skipped where Debian's
`postgresql` package is missing): two Optuna workers on one study, and an MLflow tracking
server whose backend store is the same server."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import mlflow
import optuna
import pandas as pd
import psycopg2
import pytest
from conftest import ROOT, copy_run, mlflow_server, stage_env
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from aerofdc import tracking

pytestmark = pytest.mark.postgres

TRIALS = 6  # the study's tune.trials, shared by both workers


@pytest.fixture(scope="module")
def tracking_server(postgres, tmp_path_factory) -> Iterator[str]:
    """`mlflow server` with a PostgreSQL backend store and a local artifact root; its URL."""
    artifacts = tmp_path_factory.mktemp("mlartifacts")
    backend = postgres.create_database("mlflow")
    log = artifacts.parent / "mlflow-server.log"
    with mlflow_server(backend, log, "--artifacts-destination", str(artifacts)) as url:
        yield url


def test_mlflow_server_on_postgres_logs_a_run_and_reads_it_back(
    tracking_server, postgres, tmp_path, monkeypatch
):
    before = mlflow.get_tracking_uri()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", tracking_server)
    (tmp_path / "table.csv").write_text("fold,acc\n0,0.9\n")
    try:
        tracking.setup("sqlite:///not-used.db", "aerofdc-server-check")  # the environment wins
        with tracking.stage_run("check", {"train": {"lr": 0.001}}, {"method": "all_tile"}) as run:
            mlflow.log_metric("val_acc", 0.875, step=3)
            mlflow.log_artifact(str(tmp_path / "table.csv"))
    finally:
        mlflow.set_tracking_uri(before)
    client = MlflowClient(tracking_uri=tracking_server)
    got = client.get_run(run.info.run_id)
    assert got.data.params == {"train.lr": "0.001"} and got.data.metrics == {"val_acc": 0.875}
    assert got.data.tags["stage"] == "check" and got.data.tags["method"] == "all_tile"
    assert [a.path for a in client.list_artifacts(run.info.run_id)] == ["table.csv"]
    local = client.download_artifacts(run.info.run_id, "table.csv", str(tmp_path / "back"))
    assert Path(local).read_text() == "fold,acc\n0,0.9\n"
    # the run is a row of the PostgreSQL backend store, not of some local file
    conn = psycopg2.connect(host="127.0.0.1", port=postgres.port, user="aerofdc", dbname="mlflow")
    with conn, conn.cursor() as cur:
        cur.execute("SELECT name FROM runs WHERE run_uuid = %s", (run.info.run_id,))
        assert cur.fetchall() == [("check",)]
    conn.close()


def test_two_workers_share_one_study_on_postgres(smoke_trained, postgres, tmp_path_factory):
    """The prune stage (worker 0) and an extra worker (1) on one study: together they run
    tune.trials trials, none twice, and the stage prunes at the study's best ratio."""
    work = copy_run(smoke_trained, tmp_path_factory.mktemp("workers"))
    storage = postgres.create_database("optuna")
    # the accuracy objective: one value per trial, the best one plain (the Pareto study's front
    # is tests/test_prune_stage.py's)
    common = f"profile=smoke prune=taylor tune.storage={storage} tune.trials={TRIALS}".split()
    common.append("tune.objective=accuracy")
    workers = {
        w: subprocess.Popen(
            [sys.executable, str(ROOT / "pipelines" / "prune.py"), *common, f"tune.worker={w}"]
            + [f"tracking.uri=sqlite:///mlflow{w}.db", f"hydra.run.dir={work}/hydra{w}"],
            cwd=work,
            env=stage_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for w in (0, 1)
    }
    out = {w: p.communicate(timeout=600)[0] for w, p in workers.items()}
    for w, p in workers.items():
        assert p.returncode == 0, f"worker {w}:\n{out[w]}"

    (name,) = [s.study_name for s in optuna.get_all_study_summaries(storage)]
    study = optuna.load_study(study_name=name, storage=storage)
    trials = study.get_trials()
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(complete) == TRIALS
    # a trial one worker started too many (both finishing at once) fails before drawing a ratio
    assert all(t.state == TrialState.COMPLETE for t in trials if t.params)
    assert len({t.number for t in trials}) == len(trials)
    assert len({t.user_attrs["ratio"] for t in complete}) == TRIALS, "two trials drew one ratio"
    by_worker = Counter(t.user_attrs["worker"] for t in complete)
    assert set(by_worker) == {0, 1}, f"one worker ran every trial: {by_worker}"
    for w in (0, 1):
        assert out[w].count("prune: taylor trial ") == by_worker[w]
        assert f"worker {w} ran {by_worker[w]} of the study's trials" in out[w]
    assert f"; {TRIALS} complete\n" in out[0]  # the stage waited for worker 1's trials
    assert "fold 0" not in out[1]  # the extra worker only tunes

    pruned = json.loads((work / "models/pruned/taylor/summary.json").read_text())
    feasible = [t for t in complete if t.user_attrs["parameters"] <= pruned["param_budget"]]
    best = max(feasible, key=lambda t: (t.value, -t.user_attrs["parameters"]))
    assert best.value == max(t.value for t in feasible if t.value is not None)
    assert pruned["ratio"] == best.user_attrs["ratio"] and pruned["ratio_source"] == "optuna"
    table = pd.read_csv(work / "reports/prune/taylor_tuning.csv")
    assert sorted(table.trial) == sorted(t.number for t in complete)
    assert table.trial[table.chosen].tolist() == [best.number]

    # each worker's trials are nested runs of its own MLflow store (a tracking server would
    # take both: see the test above and the README)
    names = {}
    for w in (0, 1):
        client = MlflowClient(tracking_uri=f"sqlite:///{work / f'mlflow{w}.db'}")
        experiment = client.get_experiment_by_name("aerofdc")
        assert experiment is not None
        runs = client.search_runs([experiment.experiment_id], "tags.stage = 'prune'")
        names[w] = {r.info.run_name for r in runs if " trial " in r.info.run_name}
        assert len(names[w]) == by_worker[w]
        parent = [r for r in runs if r.info.run_name == "prune taylor"]
        assert [r.data.tags.get("tune_worker") for r in parent] == [None if w == 0 else "1"]
    assert names[0] | names[1] == {f"tune taylor trial {t.number}" for t in complete}
    print(f"trials per worker: {dict(by_worker)}")
