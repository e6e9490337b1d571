"""Every make target the README and docs name, and every other target of the Makefile, wired to
the commands it promises: `make -n` dry runs for those that take half an hour or rewrite the
workspace (run, generalize, ablate, test, results, clean), and real runs at the smallest size
for the rest (help, params into a temporary file, ui answering /health); bench's scripts run
at --quick in tests/test_benchmarks.py, so here its wiring is dry-run.

Every run passes `-o .venv/.installed`, so no test re-syncs the environment it runs in."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from conftest import ROOT, stage_env
from postgres import free_port

from aerofdc import tracking
from aerofdc.config import params_yaml

MAKEFILE = (ROOT / "Makefile").read_text()
# targets with a `## help` comment, in the Makefile's order
DOCUMENTED = re.findall(r"^([a-z][a-z-]*):.*## ", MAKEFILE, re.M)
PHONY = {t for line in re.findall(r"^\.PHONY:(.*)$", MAKEFILE, re.M) for t in line.split()}
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
VENV_BIN = Path(sys.executable).parent
RUN = "uv run --frozen"  # RUN, with UV=uv given on the command line


def make(*args: str, env: dict[str, str] | None = None, timeout: float = 60) -> str:
    """stdout of `make -o .venv/.installed ARGS` in the repository; it must exit 0."""
    done = subprocess.run(
        ["make", "--no-print-directory", "-o", ".venv/.installed", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env=env or stage_env(),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def dry(target: str, *variables: str) -> list[str]:
    """The commands `make TARGET` would run, one per line (continuations joined, runs of spaces
    one space)."""
    out = make("-n", "UV=uv", target, *variables)
    return [
        " ".join(line.split()) for line in out.replace("\\\n", " ").splitlines() if line.strip()
    ]


def check_commands_exist(commands: list[str]) -> None:
    """Each `python -m MODULE` is a module with a __main__ guard, each `python SCRIPT.py` a file,
    each program uv runs an executable of the environment."""
    for command in commands:
        for module in re.findall(r"python -m ([\w.]+)", command):
            spec = importlib.util.find_spec(module)
            assert spec is not None and spec.origin, f"{command}: no module {module}"
            assert 'if __name__ == "__main__":' in Path(spec.origin).read_text(), module
        for script in re.findall(r"python (\S+\.py)", command):
            assert (ROOT / script).is_file(), f"{command}: no {script}"
        for program in re.findall(rf"{RUN} (\S+)", command):
            assert (VENV_BIN / program).is_file(), f"{command}: {program} not in {VENV_BIN}"


def test_help_lists_every_target_with_its_line():
    out = make("help")
    listed = re.findall(r"^  make (\S+) +\S", out, re.M)
    assert listed == DOCUMENTED
    assert PHONY == set(DOCUMENTED), "a .PHONY target without a ## line, or one not .PHONY"
    assert {
        "help",
        "install",
        "params",
        "run",
        "generalize",
        "ablate",
        "results",
        "lint",
        "test",
        "test-fast",
        "bench",
        "bench-gpu",
        "ui",
        "clean",
    } <= set(listed)
    assert "PROFILE=smoke|cpu|paper" in out


def test_every_target_the_pages_name_is_a_listed_target():
    named = {
        name
        for page in PAGES
        for name in re.findall(r"(?:^|`)make ([a-z][a-z-]*)", page.read_text(), re.M)
    }
    assert named >= {"run", "test", "ui", "bench", "help"}, named  # the search finds them
    assert named <= set(DOCUMENTED), f"named but not make targets: {named - set(DOCUMENTED)}"


def test_install_fetches_uv_when_it_is_not_on_the_path_then_syncs_the_lock():
    out = subprocess.run(
        [
            "make",
            "--no-print-directory",
            "-n",
            "-W",
            "pyproject.toml",
            "UV=.tools/bin/uv",
            "install",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    sync = [".tools/bin/uv sync --frozen --compile-bytecode", "touch .venv/.installed"]
    if not (ROOT / ".tools/bin/uv").exists():
        sync.insert(0, "python3 -m pip install --quiet --target .tools uv")
    assert out == sync


@pytest.mark.parametrize(
    ("profile", "expected"),
    [
        ("cpu", f"{RUN} python -m aerofdc.params --profile cpu -o params.yaml && {RUN} dvc repro"),
        (
            "smoke",
            (
                f"{RUN} python -m aerofdc.params --profile smoke >/dev/null && "
                f"{RUN} dvc exp run --temp -S profile=smoke"
            ),
        ),
    ],
    ids=["cpu", "smoke"],
)
@pytest.mark.parametrize("target", ["run", "generalize"])
def test_run_and_generalize_reproduce_their_stage_on_the_profile(target, profile, expected):
    stage = {"run": "gradcam", "generalize": "generalize"}[target]
    commands = dry(target, f"PROFILE={profile}")
    assert commands == [f"{expected} {stage}"]
    assert stage in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    check_commands_exist(commands)


@pytest.mark.parametrize(
    ("target", "expected"),
    [
        ("ablate", [f"{RUN} python -m aerofdc.studies.ablation"]),
        ("fidelity", [f"{RUN} python -m aerofdc.studies.fidelity"]),
        ("results", [f"{RUN} python -m aerofdc.report.results"]),
        ("test", [f"{RUN} pytest -q -n 2 --dist loadgroup --no-loadscope-reorder"]),
        (
            "test-fast",
            [f'{RUN} pytest -q -n 2 --dist loadgroup --no-loadscope-reorder -m "not slow"'],
        ),
        (
            "lint",
            [
                f"{RUN} ruff check src tests pipelines benchmarks",
                f"{RUN} ruff format --check src tests pipelines benchmarks",
                f"{RUN} mypy",
            ],
        ),
        ("bench-gpu", [f"{RUN} python benchmarks/bench_train.py --gpu"]),
        ("clean", ["rm -rf data outputs multirun"]),
    ],
)
def test_target_runs_its_commands(target, expected):
    commands = dry(target)
    assert commands == expected
    check_commands_exist(commands)


def test_mypy_covers_the_package_benchmarks_pipelines_and_tests():
    mypy = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]
    assert set(mypy["files"]) >= {"src/aerofdc", "benchmarks", "pipelines", "tests"}
    assert mypy["check_untyped_defs"]  # a test's body is checked, its parameters typed or not
    (strict,) = [o for o in mypy["overrides"] if "aerofdc.*" in o["module"]]
    assert strict["disallow_untyped_defs"] and strict["disallow_incomplete_defs"]
    scripts = {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
    assert scripts <= set(strict["module"]), "a benchmark mypy does not hold to full types"


def test_bench_args_reach_every_benchmark():
    commands = dry("bench", "BENCH_ARGS=--quick")
    assert commands == [
        f"{RUN} python benchmarks/{script}.py --quick"
        for script in ("bench_data", "bench_train", "bench_prune", "bench_deploy", "bench_detect")
    ]
    assert dry("bench-deploy") == [
        f"{RUN} python benchmarks/bench_deploy.py --out reports/deploy.csv"
    ]
    assert dry("bench-gpu", "BENCH_ARGS=--quick") == [
        f"{RUN} python benchmarks/bench_train.py --gpu --quick"
    ]
    check_commands_exist(commands)


def test_ship_copies_the_registered_net_into_the_package():
    commands = dry("ship")
    assert commands == [f"{RUN} python -m aerofdc.deploy.shipped"]
    check_commands_exist(commands)


@pytest.mark.slow
def test_params_writes_the_cpu_composition(tmp_path):
    target = tmp_path / "params.yaml"
    make("params", f"PARAMS_FILE={target}", timeout=300)
    assert target.read_text() == params_yaml("cpu")


def test_ui_serves_what_aerofdc_ui_resolves():
    (command,) = dry("ui")
    assert command == f"exec {RUN} aerofdc ui --port 5000"
    assert "sqlite:///mlflow.db" not in MAKEFILE  # the default lives in the schema, once
    check_commands_exist([command])


@pytest.fixture
def no_tracking_env(monkeypatch, tmp_path) -> Path:
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.delenv("DVC_ROOT", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def served(params: Path) -> str:
    return tracking.tracking_uri(tracking.configured_tracking(params).uri)


def test_the_tracking_uri_is_params_tracking_uri_unless_the_environment_names_one(
    no_tracking_env, monkeypatch
):
    params = no_tracking_env / "params.yaml"
    default = "  uri: sqlite:///mlflow.db\n"
    assert default in params_yaml("cpu")
    params.write_text(params_yaml("cpu").replace(default, "  uri: sqlite:///elsewhere.db\n"))
    assert served(params) == f"sqlite:///{no_tracking_env.resolve()}/elsewhere.db"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "postgresql://db.example/mlflow")
    assert served(params) == "postgresql://db.example/mlflow"


def test_without_a_params_file_the_tracking_uri_is_the_schemas_default(no_tracking_env):
    assert (
        served(no_tracking_env / "none.yaml") == f"sqlite:///{no_tracking_env.resolve()}/mlflow.db"
    )


@contextlib.contextmanager
def make_ui(uri: str, log: Path) -> Iterator[str]:
    """`make ui` with MLFLOW_TRACKING_URI=`uri` on a free port while the block runs (one
    worker, no GenAI job runner, as conftest's mlflow_server); its URL."""
    port = free_port()
    env = {
        **stage_env(),
        "MLFLOW_TRACKING_URI": uri,
        "MLFLOW_WORKERS": "1",
        "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false",
    }
    with log.open("w") as out:
        server = subprocess.Popen(
            ["make", "--no-print-directory", "-o", ".venv/.installed", "ui", f"UI_PORT={port}"],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=env,
        )
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 240  # a busy 2-core machine needs a minute or more
            while True:
                with contextlib.suppress(OSError):
                    with urllib.request.urlopen(f"{url}/health", timeout=5) as r:
                        if r.status == 200:
                            break
                assert server.poll() is None, log.read_text()
                assert time.monotonic() < deadline, "make ui: no /health within 240 s"
                time.sleep(1)
            yield url
        finally:
            with contextlib.suppress(ProcessLookupError):  # make, uv, mlflow and uvicorn
                os.killpg(server.pid, signal.SIGTERM)
                try:
                    server.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(server.pid, signal.SIGKILL)
            server.wait()


@pytest.mark.slow
def test_make_ui_serves_the_store_of_mlflow_tracking_uri(tmp_path):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'elsewhere.db'}"
    MlflowClient(tracking_uri=uri).create_experiment("make-ui-check")
    log = tmp_path / "ui.log"
    with make_ui(uri, log) as url:
        query = urllib.parse.urlencode({"experiment_name": "make-ui-check"})
        with urllib.request.urlopen(
            f"{url}/ajax-api/2.0/mlflow/experiments/get-by-name?{query}", timeout=30
        ) as r:
            assert json.load(r)["experiment"]["name"] == "make-ui-check"
    first = log.read_text().splitlines()[0]
    assert first == (f"aerofdc's runs in {uri}: {url}/#/experiments/1/runs{tracking.UI_QUERY}"), (
        first
    )
    assert not (ROOT / "elsewhere.db").exists()
