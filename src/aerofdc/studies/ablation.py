"""`make ablate`: which data and training settings make VGG16-FDC learn, one factor at a time.

The grid is config, conf/ablation/grid.yaml: data settings (flight minutes, SDI stride),
training factors and image sizes, each a set of overrides of the profile. Every setting trains
fold 0 of each splitter in `ablate.splitters` through the `ablate` stage (aerofdc.stages.ablate)
and is scored on that fold's validation part only: the test parts stay held out.

- Data settings rerun the data stages into `data/ablate/<name>/` (flights flown once per flight
  set, the stride stages per setting), each stage script run with `--params` and the setting's
  overrides.
- Image sizes need index maps of their own: the augment stage into `data/ablate/<base>_<size>px/`,
  which shares the base's SDIs and folds.
- Training factors are Hydra multiruns of `pipelines/ablate.py` over one key each, from the
  profile's own values (the base): `python pipelines/ablate.py -m model.arch=vgg16,vgg16_bn`.

Each setting is one nested MLflow run under the parent run `ablation` (`tracking.parent_run`;
a training factor's multirun is a sweep run between them) and one row file under
`ablate.rows`, named by a digest of what shapes training, so a rerun trains only what is
missing. aerofdc.report.ablation gathers the rows into `reports/ablation.csv` and `.md`.
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mlflow
import yaml

from aerofdc import progress, tracking
from aerofdc.config import CONF_DIR, load_params
from aerofdc.errors import ConfigError
from aerofdc.report.ablation import ablation_setting, report

log = logging.getLogger("aerofdc.studies.ablation")  # not __name__: as `python -m` it is __main__

ROOT = Path(__file__).resolve().parents[3]
GRID = CONF_DIR / "ablation" / "grid.yaml"
ABLATE_DIR = Path("data") / "ablate"


@dataclass(frozen=True)
class Grid:
    base_method: str
    flight_sets: dict[str, list[str]]  # name -> overrides of the flights' durations
    data_settings: dict[str, tuple[str, list[str]]]  # name -> (flight set, stack overrides)
    training_factors: dict[str, list[Any]]
    image_sizes: list[int]

    @property
    def base_data(self) -> str:
        return next(iter(self.data_settings))

    @property
    def methods(self) -> list[str]:
        """The index maps every data setting needs: the base's and the augment factor's."""
        return [self.base_method, *map(str, self.training_factors.get("augment", []))]


def table1_minutes() -> dict[str, float]:
    """Each flight's duration in the paper's Table 1 [min], as conf/flights/ states it."""
    return {
        f.stem: yaml.safe_load(f.read_text())["duration_min"]
        for f in sorted((CONF_DIR / "flights").glob("*.yaml"))
    }


def load_grid(path: Path = GRID) -> Grid:
    """The grid of `path`; a missing or unknown key, or a data setting naming a flight set
    that is not there, is a ConfigError naming it."""
    raw = yaml.safe_load(path.read_text()) or {}
    keys = {"base_method", "flight_sets", "data_settings"}
    keys |= {"training_factors", "image_sizes"}
    if missing := keys - raw.keys():
        raise ConfigError(f"{path}: missing {', '.join(sorted(missing))}")
    if unknown := raw.keys() - keys:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}")
    minutes = table1_minutes()
    flight_sets = {}
    for name, spec in raw["flight_sets"].items():
        if "times" in spec:
            durations = {f: spec["times"] * m for f, m in minutes.items()}
        elif "minutes" in spec:
            durations = dict.fromkeys(minutes, spec["minutes"])
        else:
            raise ConfigError(f"{path}: flight_sets.{name}: give `times` or `minutes`")
        flight_sets[name] = [f"flights.{f}.duration_min={m}" for f, m in durations.items()]
    data_settings = {}
    for name, spec in raw["data_settings"].items():
        if spec.get("flights") not in flight_sets:
            raise ConfigError(f"{path}: data_settings.{name}.flights: not one of flight_sets")
        data_settings[name] = (spec["flights"], list(spec.get("stack", [])))
    return Grid(
        raw["base_method"],
        flight_sets,
        data_settings,
        dict(raw["training_factors"]),
        [int(s) for s in raw["image_sizes"]],
    )


def _run(script: str, args: list[str]) -> None:
    cmd = [sys.executable, str(ROOT / "pipelines" / f"{script}.py"), *args]
    log.info(" ".join(cmd[1:]))
    subprocess.run(cmd, cwd=ROOT, check=True)


def _stage(stage: str, data: Path, overrides: list[str]) -> None:
    paths = [f"paths.data={data}", f"paths.reports={data / 'reports'}"]
    _run(stage, ["--params", "params.yaml", *paths, *overrides])


def _has_maps(grid: Grid, data: Path) -> bool:
    return all((data / "augment" / f"{m}.npy").is_file() for m in grid.methods)


def _link(link: Path, target: Path) -> None:
    if not link.exists():
        link.symlink_to(target)


def prepare(grid: Grid, names: list[str]) -> None:
    """Run the data stages for each data setting, skipping what is there already."""
    maps = [f"augment.methods=[{','.join(grid.methods)}]"]
    for name in names:
        flight_set, stack = grid.data_settings[name]
        flights = ABLATE_DIR / f"flights_{flight_set}"
        if not (ROOT / flights / "injected" / "flights.csv").is_file():
            for stage in ("simulate", "inject"):
                _stage(stage, flights, grid.flight_sets[flight_set])
        data = ABLATE_DIR / name
        if not (ROOT / data / "folds" / "folds.parquet").is_file() or not _has_maps(
            grid, ROOT / data
        ):
            (ROOT / data).mkdir(parents=True, exist_ok=True)
            # the stride stages read paths.data/injected
            _link(ROOT / data / "injected", Path("..") / flights.name / "injected")
            _stage("stack", data, stack)
            _stage("augment", data, maps)
            _stage("folds", data, [])


def sized_data(size: int, base: str) -> Path:
    return ABLATE_DIR / f"{base}_{size}px"


def prepare_sizes(grid: Grid, sizes: list[int], base: str) -> None:
    """Data setting `base`'s SDIs and folds with index maps at each image size."""
    if not sizes:
        return
    prepare(grid, [base])
    for size in sizes:
        data = sized_data(size, base)
        if _has_maps(grid, ROOT / data):
            continue
        (ROOT / data).mkdir(parents=True, exist_ok=True)
        for part in ("sdi", "folds"):
            _link(ROOT / data / part, Path("..") / base / part)
        maps = [f"augment.methods=[{','.join(grid.methods)}]", f"augment.image_size={size}"]
        _stage("augment", data, maps)


def base_setting(grid: Grid, params: Path) -> dict[str, Any]:
    """The base: the profile's training settings on the first data setting, its method."""
    data, method = (
        f"paths.data={ABLATE_DIR / grid.base_data}",
        f"augment.methods=[{grid.base_method}]",
    )
    return ablation_setting(load_params(params, [data, method]))


def parent_run() -> str:
    """The id of the study's parent MLflow run `ablation`: the existing one, so that a rerun
    (which adds only the missing settings) nests them beside the others, or a new one."""
    found = mlflow.search_runs(
        filter_string="tags.stage = 'ablate' and tags.mlflow.runName = 'ablation'",
        order_by=["attributes.start_time ASC"],
        max_results=1,
    )
    if len(found):
        return str(found.run_id.iloc[0])
    with tracking.stage_run("ablation", {}, {"stage": "ablate"}) as parent:
        return parent.info.run_id


def train_all(
    grid: Grid, params: Path, data: list[str], factors: list[str], sizes: list[int], sizes_on: str
) -> None:
    """Every data setting with the base training, then a multirun per training factor on the
    base data, then each image size; each under the parent run."""
    prepare(grid, data)
    prepare_sizes(grid, sizes, sizes_on)
    cfg = load_params(params)
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    parent = f"tracking.parent_run={parent_run()}"
    method = f"augment={grid.base_method}"
    for name in data:
        _run("ablate", [f"paths.data={ABLATE_DIR / name}", method, parent])
    base_data = f"paths.data={ABLATE_DIR / grid.base_data}"
    for key in factors:
        values = f"{key}={','.join(map(str, grid.training_factors[key]))}"
        _run("ablate", ["-m", base_data, parent, values, *([method] if key != "augment" else [])])
    for size in sizes:  # the image size needs its own maps: one folder per size
        folder = f"paths.data={sized_data(size, sizes_on)}"
        _run("ablate", [folder, f"augment.image_size={size}", method, parent])


def main(argv: list[str] | None = None) -> int:
    grid = load_grid()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", default="params.yaml", type=Path, help="the base profile")
    parser.add_argument("--data", nargs="*", default=list(grid.data_settings))
    parser.add_argument("--factors", nargs="*", default=list(grid.training_factors))
    parser.add_argument("--sizes", nargs="*", type=int, default=grid.image_sizes)
    parser.add_argument("--sizes-on", default=grid.base_data, help="the data setting of --sizes")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--out", default="reports", type=Path)
    args = parser.parse_args(argv)

    def ablate() -> None:
        if unknown := set(args.data) - grid.data_settings.keys():
            raise ConfigError(f"--data: {', '.join(sorted(unknown))}: not in {GRID}")
        if unknown := set(args.factors) - grid.training_factors.keys():
            raise ConfigError(f"--factors: {', '.join(sorted(unknown))}: not in {GRID}")
        if not args.report_only:
            train_all(grid, args.params, args.data, args.factors, args.sizes, args.sizes_on)
        rows = Path(load_params(args.params).ablate.rows)
        table = report(base_setting(grid, args.params), rows, args.out)
        for line in table.drop(columns="setting").to_string(index=False).splitlines():
            log.info("%s", line)

    return progress.command("ablate", ablate)


if __name__ == "__main__":
    sys.exit(main())
