"""`make spread`: the pipeline's headline numbers again under other seeds, each seed one DVC
experiment, and the reports each wrote exported for aerofdc.report.spread to summarise.

Two kinds of seed, each `--seeds N` values, the first the pipeline's own (so it reruns
nothing while `dvc status` is clean):

- `train`: `train.seed` = the profile's, +1, +2, ... (finetune, prune's re-training and
  generalize's models; the flights, folds and Optuna's seed stay);
- `simulate`: `simulate.seed` and `inject.seed` moved together by the same offset (new
  flights, turbulence, noise and faults; then every later stage), skipping the values that
  generalize flies its fresh and fault-free flights with (`generalize.fresh_seed`,
  `clean_seed`), which would otherwise be the training flights again.

Each experiment is `dvc exp run --temp -n spread-<profile>-<kind><k> -S profile=<profile>
-S <seed overrides> <stages>`, one after another: DVC composes the copy's params.yaml from
conf/, reruns what the seed changes and saves params, dvc.lock and reports/ in a git ref
(`dvc exp show` lists the experiments; the workspace's params.yaml is never touched). From
that ref the report of each table whose stage the targets reach is written to
`reports/spread/<experiment>/` (a table whose stage did not run would be the baseline's),
and `reports/spread/experiments.csv` lists kind, seed, experiment, the stages and tables
that kind measures, and commit. `--stages-for simulate=compare,evaluate` gives one kind stages
of its own (a simulation seed reruns every stage, so its generalize costs the most); the
baseline experiment, shared by the kinds, runs all that any kind needs.

An experiment already saved under its name with the same overrides, stages and uncommitted
changes (its commit message records them), on this baseline commit or on an earlier one from
which no committed change touched what the stages run (`fingerprinted`), is reused: `make
spread` after an interruption, or after commits of reports, tests or docs, runs only the seeds
still missing. One of that name on this baseline that differs is replaced.

    python -m aerofdc.studies.spread --profile cpu --seeds 3 --kinds train simulate \\
        --stages compare evaluate generalize [--stages-for simulate=compare,evaluate]
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from aerofdc import progress
from aerofdc.artifacts import Artifacts
from aerofdc.config import PROFILES, params_yaml
from aerofdc.errors import ConfigError, InputError
from aerofdc.io import write_text
from aerofdc.report.spread import KINDS, MANIFEST, MANIFEST_COLUMNS, TABLES

# the stage that writes each table's report (dvc.yaml; tests/test_spread.py checks them)
TABLE_STAGES = {"compare": "table4", "evaluate": "table5", "generalize": "generalization"}
DEFAULT_STAGES = ("compare", "evaluate", "generalize")
# what an experiment runs besides the baseline commit: its uncommitted changes to these, and
# to every file dvc.yaml names as a stage's dependency (`fingerprinted`)
FINGERPRINTED = ("dvc.yaml", "dvc.lock", "params.yaml", ".dvc/config", "uv.lock", "conf")

log = logging.getLogger("aerofdc.studies.spread")  # not __name__: as `python -m` it is __main__


@dataclass(frozen=True)
class Experiment:
    name: str
    overrides: tuple[str, ...]  # Hydra overrides of conf/, `-S` each


@dataclass(frozen=True)
class Sample:
    """One seed of one kind, and the experiment that measures it."""

    kind: str
    seed: str  # its label: `1`, or `3/4` (simulate.seed/inject.seed)
    experiment: Experiment


def plan(profile: str, seeds: int, kinds: list[str]) -> list[Sample]:
    """The samples of `seeds` seeds per kind on `profile`; the first seed of every kind is
    the profile's own, one experiment `spread-<profile>-base` shared by the kinds."""
    if seeds < 1:
        raise ConfigError(f"seeds: {seeds}; at least 1 (2 for a std)")
    cfg: dict[str, Any] = yaml.safe_load(params_yaml(profile))
    base = Experiment(f"spread-{profile}-base", (f"profile={profile}",))
    out: list[Sample] = []
    for kind in dict.fromkeys(kinds):  # each kind once
        if kind not in KINDS:
            raise ConfigError(f"kinds: {kind!r}: not one of {', '.join(KINDS)}")
        for k, (label, overrides) in enumerate(_seeds(kind, cfg, seeds)):
            name = f"spread-{profile}-{kind}{k}"
            # its evaluate registers its best net under an alias of its own, in the project's
            # registry: `@best` stays the pipeline's net
            exp = base if k == 0 else Experiment(name, (*overrides, f"evaluate.alias={name}"))
            out.append(Sample(kind, label, exp))
    return out


def _seeds(kind: str, cfg: dict[str, Any], n: int) -> list[tuple[str, tuple[str, ...]]]:
    """(label, overrides) of the first `n` seeds of `kind`, the profile's own first."""
    profile = f"profile={cfg['profile']}"
    if kind == "train":
        t0 = int(cfg["train"]["seed"])
        return [(str(t), (profile, f"train.seed={t}")) for t in range(t0, t0 + n)]
    s0, i0 = int(cfg["simulate"]["seed"]), int(cfg["inject"]["seed"])
    taken = {int(cfg["generalize"]["fresh_seed"]), int(cfg["generalize"]["clean_seed"])}
    out: list[tuple[str, tuple[str, ...]]] = []
    offset = 0
    while len(out) < n:
        s, i = s0 + offset, i0 + offset
        if offset == 0 or s not in taken:
            out.append((f"{s}/{i}", (profile, f"simulate.seed={s}", f"inject.seed={i}")))
        offset += 1
    return out


def upstream(root: Path) -> dict[str, set[str]]:
    """Each stage of the project's dvc.yaml (a foreach stage under its name) -> itself and
    every stage upstream of it: what `dvc exp run STAGE` may rerun (DVC's own graph)."""
    import networkx as nx
    from dvc.repo import Repo

    out: dict[str, set[str]] = {}
    with Repo(str(root)) as repo:
        graph = repo.index.graph  # edges run from a stage to the stages it depends on
        for node in graph:
            name = node.name.partition("@")[0]
            ups = {s.name.partition("@")[0] for s in nx.descendants(graph, node)}
            out.setdefault(name, set()).update({name, *ups})
    return out


def tables_run(reached: dict[str, set[str]], stages: list[str]) -> list[str]:
    """The tables (aerofdc.report.spread.TABLES) whose stage `dvc exp run STAGES` runs, by
    `reached` (upstream): the targets and everything upstream of them."""
    run: set[str] = set()
    for target in stages:
        name = target.partition("@")[0]
        if name not in reached:
            known = ", ".join(sorted(reached))
            raise ConfigError(f"stages: {target!r}: not a stage of dvc.yaml; known: {known}")
        run |= reached[name]
    tables = [table for stage, table in TABLE_STAGES.items() if stage in run]
    if not tables:
        raise ConfigError(
            f"stages: {' '.join(stages)} reach none of {', '.join(TABLE_STAGES)}: no table"
        )
    return tables


def _git(root: Path, *args: str, check: bool = True) -> str:
    done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=False)
    if check and done.returncode != 0:
        raise InputError(f"git {' '.join(args)}: {done.stderr.strip()}")
    return done.stdout


def fingerprinted(root: Path) -> tuple[str, ...]:
    """What the stages run: FINGERPRINTED and every dependency of a stage in dvc.yaml (the
    code each imports: tests/test_dvc_deps.py holds the lists to the imports). Code no stage
    runs (this study, the results and spread reports, the CLI) is not in it."""
    dvc_yaml = root / "dvc.yaml"
    stages = yaml.safe_load(dvc_yaml.read_text())["stages"] if dvc_yaml.is_file() else {}
    deps = {
        dep
        for stage in stages.values()
        for dep in stage.get("do", stage).get("deps", [])
        if "${" not in dep  # a foreach item's own path: under the folders named as well
    }
    return (*FINGERPRINTED, *sorted(deps))


def fingerprint(root: Path) -> str:
    """`clean`, or a digest of the uncommitted changes (untracked files included) to what the
    stages run (`fingerprinted`): the temporary copy DVC runs an experiment in carries them."""
    paths = fingerprinted(root)
    diff = _git(root, "diff", "HEAD", "--binary", "--", *paths)
    untracked = _git(root, "ls-files", "--others", "--exclude-standard", "-z", "--", *paths).split(
        "\0"
    )
    h = hashlib.sha256(diff.encode())
    for name in sorted(n for n in untracked if n):
        h.update(name.encode() + b"\0" + (root / name).read_bytes())
    return "clean" if not diff and not any(untracked) else f"changes {h.hexdigest()[:12]}"


def message(exp: Experiment, stages: list[str], changes: str) -> str:
    """The experiment's commit message: what it ran, so a later run can tell if it may reuse
    it."""
    return f"aerofdc spread: {' '.join(exp.overrides)}; stages {' '.join(stages)}; {changes}"


def exp_ref(baseline: str, name: str) -> str:
    """DVC's git ref of experiment `name` on `baseline` (dvc.repo.experiments.refs)."""
    return f"refs/exps/{baseline[:2]}/{baseline[2:]}/{name}"


def _env() -> dict[str, str]:
    # stages call `python`: this one (as under `uv run`); a DVC_ROOT of an enclosing
    # experiment would send the stores elsewhere
    env = {k: v for k, v in os.environ.items() if k != "DVC_ROOT"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def reusable(root: Path, name: str, text: str) -> tuple[str, str] | None:
    """The baseline and commit of an experiment `name` saved with message `text` on HEAD, or
    else on a commit from which HEAD changed nothing the stages run (`fingerprinted`); None."""
    head = _git(root, "rev-parse", "HEAD").strip()
    found = []
    pattern = f"refs/exps/*/*/{name}"  # exp_ref of any baseline
    saved = _git(root, "for-each-ref", "--format=%(refname) %(objectname)", pattern)
    for line in saved.splitlines():
        ref, commit = line.split()
        if _git(root, "log", "-1", "--format=%B", commit).strip() != text:
            continue
        _, _, a, b, _ = ref.split("/")  # refs/exps/<2 hex>/<38 hex>/<name>
        baseline = a + b
        if baseline == head:
            return baseline, commit
        if not _git(root, "rev-parse", "-q", "--verify", f"{baseline}^{{commit}}", check=False):
            continue  # its baseline is gone
        changed = _git(root, "diff", "--name-only", baseline, "HEAD", "--", *fingerprinted(root))
        if not changed.strip():
            found.append((baseline, commit))
    return found[0] if found else None


def run_experiment(root: Path, exp: Experiment, stages: list[str], changes: str) -> tuple[str, str]:
    """The baseline and commit of `exp`: one saved with the same message reused (`reusable`),
    else (re)run on HEAD by `dvc exp run --temp`."""
    baseline = _git(root, "rev-parse", "HEAD").strip()
    ref, text = exp_ref(baseline, exp.name), message(exp, stages, changes)
    if hit := reusable(root, exp.name, text):
        log.info(f"{exp.name}: reused ({hit[1][:7]} on {hit[0][:7]}, {text})")
        return hit
    saved = _git(root, "rev-parse", "--verify", "-q", ref, check=False).strip()
    if saved:  # another run under this name: replaced
        _git(root, "update-ref", "-d", ref)
    sets = [arg for o in exp.overrides for arg in ("-S", o)]
    command = [sys.executable, "-m", "dvc", "exp", "run", "--temp", "-n", exp.name, "-m", text]
    log.info(f"{exp.name}: dvc exp run --temp {' '.join(sets)} {' '.join(stages)}")
    done = subprocess.run([*command, *sets, *stages], cwd=root, env=_env(), check=False)
    if done.returncode != 0:
        raise InputError(f"{exp.name}: dvc exp run exited {done.returncode}")
    commit = _git(root, "rev-parse", "--verify", "-q", ref, check=False).strip()
    if not commit:
        raise InputError(f"{exp.name}: dvc exp run saved no experiment {ref}")
    return baseline, commit


def export(root: Path, commit: str, tables: list[str], folder: Path) -> None:
    """The report file of each table, as experiment `commit` saved it, into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    for table in tables:
        name = TABLES[table][0]
        text = _git(root, "show", f"{commit}:reports/{name}")
        write_text(folder / name, text)


def stages_of(
    kinds: list[str], stages: list[str], stages_for: dict[str, list[str]]
) -> dict[str, list[str]]:
    """The stages each kind's experiments run to: `stages_for` its own, else `stages`."""
    for kind in stages_for:
        if kind not in kinds:
            raise ConfigError(f"--stages-for {kind}: not one of the kinds run ({' '.join(kinds)})")
    return {k: list(stages_for.get(k, stages)) for k in dict.fromkeys(kinds)}


def run(
    root: Path,
    profile: str,
    seeds: int,
    kinds: list[str],
    stages: list[str],
    stages_for: dict[str, list[str]] | None = None,
) -> Path:
    """Every sample's experiment run (or reused) and exported under reports/spread/; that
    folder. A kind's samples count the tables its stages reach; the baseline experiment,
    shared by the kinds, runs every stage any kind needs."""
    samples = plan(profile, seeds, kinds)
    reached = upstream(root)
    per_kind = stages_of(kinds, stages, stages_for or {})
    tables = {kind: tables_run(reached, names) for kind, names in per_kind.items()}
    needs: dict[str, list[str]] = {}  # experiment -> the stages it runs
    for s in samples:
        before = needs.get(s.experiment.name, [])
        needs[s.experiment.name] = list(dict.fromkeys([*before, *per_kind[s.kind]]))
    changes = fingerprint(root)
    commits: dict[str, tuple[str, str]] = {}  # experiment -> (baseline, commit)
    for s in samples:
        name = s.experiment.name
        if name not in commits:
            commits[name] = run_experiment(root, s.experiment, needs[name], changes)
    out = root / Artifacts.default().spread_dir
    shutil.rmtree(out, ignore_errors=True)  # this run's seeds only
    for name, (_, commit) in commits.items():
        export(root, commit, tables_run(reached, needs[name]), out / name)
    rows = []
    for s in samples:
        baseline, commit = commits[s.experiment.name]
        overrides, ran = " ".join(s.experiment.overrides), " ".join(per_kind[s.kind])
        rows.append(
            (s.kind, s.seed, s.experiment.name, profile, overrides, ran, " ".join(tables[s.kind]))
            + (baseline, commit)
        )
    manifest = pd.DataFrame(rows, columns=list(MANIFEST_COLUMNS))
    write_text(out / MANIFEST, manifest.to_csv(index=False))
    return out


def parse_stages_for(values: list[str]) -> dict[str, list[str]]:
    """`--stages-for simulate=compare,evaluate` (repeatable) as {kind: stages}."""
    out: dict[str, list[str]] = {}
    for value in values:
        kind, sep, names = value.partition("=")
        if not sep or kind not in KINDS or not names.strip(","):
            raise ConfigError(
                f"--stages-for {value!r}: KIND=STAGE[,STAGE...], KIND one of {', '.join(KINDS)}"
            )
        out[kind] = [n for n in names.split(",") if n]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Run the pipeline under other seeds as DVC experiments (make spread)."
    )
    parser.add_argument("--profile", default="cpu", choices=PROFILES)
    parser.add_argument("--seeds", type=int, default=3, help="seeds per kind (default 3)")
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), help="train, simulate")
    parser.add_argument("--stages", nargs="+", default=list(DEFAULT_STAGES))
    parser.add_argument(
        "--stages-for",
        action="append",
        default=[],
        metavar="KIND=STAGE[,STAGE...]",
        help="the stages of one kind's experiments instead of --stages (repeatable)",
    )
    parser.add_argument("--root", type=Path, default=Path("."), help="the project (a git repo)")
    args = parser.parse_args(argv)

    def spread() -> None:
        stages_for = parse_stages_for(args.stages_for)
        root = args.root.resolve()
        out = run(root, args.profile, args.seeds, args.kinds, args.stages, stages_for)
        log.info("%s: written; `python -m aerofdc.report.spread` summarises it", out / MANIFEST)

    return progress.command("spread", spread)


if __name__ == "__main__":
    sys.exit(main())
