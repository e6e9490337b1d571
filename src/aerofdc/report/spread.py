"""The spread of the headline numbers over seeds: `reports/spread.csv` and `reports/spread.md`
from the per-seed reports that `make spread` (aerofdc.studies.spread) exported.

Input, under `reports/spread/`: `experiments.csv` (one row per kind and seed: kind
`train` or `simulate`, the seed's label, the DVC experiment's name, overrides, the stages it
ran to for that kind and the tables those measure, commit) and, per experiment, a folder of
the report files it wrote (`augment_comparison.csv`, `pruning.csv`, `generalization.csv`;
only those of the stages it ran). Output: one row per
table x item x quantity x kind with the seeds, n, mean, sample std (n - 1; empty for one
seed), min and max. Reading only those files, this module runs nothing: its tests feed it
small hand-made tables.

    python -m aerofdc.report.spread [--reports reports]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from aerofdc import progress
from aerofdc.artifacts import REPORTS, Artifacts
from aerofdc.errors import InputError
from aerofdc.io import write_text

log = logging.getLogger("aerofdc.report.spread")  # not __name__: as `python -m` it is __main__

MANIFEST = "experiments.csv"
MANIFEST_COLUMNS = (
    *("kind", "seed", "name", "profile", "overrides", "stages", "tables"),
    *("baseline", "commit"),
)
KINDS = {"train": "training seeds", "simulate": "simulation seeds"}
KIND_KEYS = {"train": "train.seed", "simulate": "simulate.seed/inject.seed"}
COLUMNS = (
    *("table", "item", "quantity", "kind", "profile", "seeds", "n"),
    *("mean", "std", "min", "max"),
)

Numbers = list[tuple[str, str, float]]  # (item, quantity, value)


def table4_numbers(df: pd.DataFrame) -> Numbers:
    """Table 4 (reports/augment_comparison.csv): per method, the test accuracy (the mean over
    the folds trained), the validation accuracy that picks the method, and test macro-F1."""
    out: Numbers = []
    for _, s in df.iterrows():
        out += [
            (str(s.method), "test_accuracy_pct", float(s["mean"])),
            (str(s.method), "val_accuracy_pct", float(s.val_mean)),
            (str(s.method), "test_macro_f1", float(s.test_macro_f1)),
        ]
    return out


def table5_numbers(df: pd.DataFrame) -> Numbers:
    """Table 5 (reports/pruning.csv): the unpruned parent's test accuracy, and per pruned net
    (its column `net`: the criterion, or <criterion>_near; the criterion in older files) its
    test accuracy, its change from the parent [points] and its parameters."""
    names = df.net if "net" in df else df.criterion
    by = {(str(n), str(s.quantity)): s for n, (_, s) in zip(names, df.iterrows(), strict=True)}
    nets = list(dict.fromkeys(str(n) for n in names))
    out: Numbers = []
    if nets:
        out.append(("unpruned", "accuracy_pct", float(by[(nets[0], "accuracy_pct")].before)))
    for n in nets:
        acc = by[(n, "accuracy_pct")]
        out += [
            (n, "accuracy_pct", float(acc.after)),
            (n, "change_points", float(acc.change)),
            (n, "parameters", float(by[(n, "parameters")].after)),
        ]
    return out


def generalization_numbers(df: pd.DataFrame) -> Numbers:
    """The generalize splits (reports/generalization.csv): per split, test aircraft and
    model (item `split/test_aircraft/model`), test accuracy and macro-F1."""
    out: Numbers = []
    for _, s in df.iterrows():
        item = f"{s.split}/{s.test_aircraft}/{s.model}"
        out += [
            (item, "accuracy_pct", 100 * float(s.accuracy)),
            (item, "macro_f1", float(s.macro_f1)),
        ]
    return out


# table -> (the report file an experiment exported, its headline numbers)
TABLES: dict[str, tuple[str, Callable[[pd.DataFrame], Numbers]]] = {
    "table4": (REPORTS["compare"]["table4"], table4_numbers),
    "table5": (REPORTS["evaluate"]["table5"], table5_numbers),
    "generalization": (REPORTS["generalize"]["splits"], generalization_numbers),
}
QUANTITIES = {
    "test_accuracy_pct": "test accuracy [%]",
    "val_accuracy_pct": "validation accuracy [%]",
    "test_macro_f1": "test macro-F1",
    "accuracy_pct": "test accuracy [%]",
    "change_points": "change [points]",
    "parameters": "parameters",
    "macro_f1": "test macro-F1",
}


def read_manifest(folder: Path) -> pd.DataFrame:
    """`folder`/experiments.csv, checked: its columns, known kinds, one row per kind x seed."""
    path = folder / MANIFEST
    if not path.is_file():
        raise InputError(f"{path}: missing; `make spread` writes it")
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    if missing := [c for c in MANIFEST_COLUMNS if c not in df.columns]:
        raise InputError(f"{path}: no column(s) {', '.join(missing)}")
    if bad := sorted(set(df.kind) - set(KINDS)):
        raise InputError(f"{path}: kind {bad[0]!r}: not one of {', '.join(KINDS)}")
    if df.duplicated(["kind", "seed"]).any():
        raise InputError(f"{path}: a kind x seed listed twice")
    return df


def samples(folder: Path) -> pd.DataFrame:
    """Every headline number of every experiment: table, item, quantity, kind, seed, value."""
    manifest = read_manifest(folder)
    rows = []
    for _, e in manifest.iterrows():
        for table, (name, numbers) in TABLES.items():
            path = folder / e["name"] / name
            # a table this kind does not measure, or a stage the experiment did not run
            if table not in e.tables.split() or not path.is_file():
                continue
            for item, quantity, value in numbers(pd.read_csv(path)):
                rows.append((table, item, quantity, e.kind, e.profile, e.seed, value))
    return pd.DataFrame(
        rows, columns=["table", "item", "quantity", "kind", "profile", "seed", "value"]
    )


def spread(folder: Path) -> pd.DataFrame:
    """One row per table x item x quantity x kind, in the order the reports list them."""
    df = samples(folder)
    if df.empty:
        raise InputError(f"{folder}: no experiment exported a report of {', '.join(TABLES)}")
    rows = []
    keys = ["table", "item", "quantity", "kind", "profile"]
    for key, part in df.groupby(keys, sort=False):
        values = part.value.astype(float)
        rows.append(
            {
                **dict(zip(keys, key, strict=True)),
                "seeds": " ".join(part.seed),
                "n": len(values),
                "mean": values.mean(),
                "std": values.std(ddof=1),  # NaN for one seed
                "min": values.min(),
                "max": values.max(),
            }
        )
    out = pd.DataFrame(rows, columns=list(COLUMNS))
    # train before simulate, within each number
    out["_k"] = out.kind.map(list(KINDS).index)
    out["_n"] = out.groupby(["table", "item", "quantity"], sort=False).ngroup()
    return out.sort_values(["_n", "_k"], kind="stable").drop(columns=["_k", "_n"])


def counted(n: int, kind: str) -> str:
    """`3 training seeds`, `1 simulation seed`."""
    return f"{n} {KINDS[kind].removesuffix('s') if n == 1 else KINDS[kind]}"


def _number(x: float, quantity: str) -> str:
    if quantity == "parameters":
        return f"{x:,.0f}"
    return f"{x:.3f}" if quantity.endswith("f1") else f"{x:.2f}"


def cell(s: pd.Series) -> str:
    """`mean ± std [min to max]` of one row of spread.csv (`mean [one seed]` for n = 1)."""
    q = str(s.quantity)
    if s.n < 2 or pd.isna(s["std"]):
        return f"{_number(s['mean'], q)} (one seed)"
    lo, hi = _number(s["min"], q), _number(s["max"], q)
    return f"{_number(s['mean'], q)} ± {_number(s['std'], q)} [{lo} to {hi}]"


def markdown(df: pd.DataFrame, manifest: pd.DataFrame) -> str:
    profile = ", ".join(dict.fromkeys(manifest.profile))
    kinds = [k for k in KINDS if k in set(df.kind)]
    seeds = "; ".join(
        f"{counted(len(mine), k)} ({KIND_KEYS[k]} {' '.join(mine.seed)}; stages "
        f"{', '.join(dict.fromkeys(mine.stages))})"
        for k in kinds
        for mine in [manifest[manifest.kind == k]]
    )
    names = ", ".join(f"`{n}`" for n in dict.fromkeys(manifest.name))
    baselines = ", ".join(b[:7] for b in dict.fromkeys(manifest.baseline))
    lines = [
        "# Spread over seeds",
        "",
        f"Profile {profile}: {seeds}. Baseline commit {baselines}.",
        "",
        (
            "Each seed is one DVC experiment (`make spread`; `dvc exp show` lists them: "
            f"{names}); the first seed of each kind is the pipeline's own. A cell is the "
            "mean ± sample std [min to max] over the seeds (`reports/spread.csv`)."
        ),
    ]
    titles = {
        "table4": "Table 4 (`reports/augment_comparison.csv`)",
        "table5": "Table 5 (`reports/pruning.csv`)",
        "generalization": "Generalize splits (`reports/generalization.csv`)",
    }
    for table, part in df.groupby("table", sort=False):
        rows = []
        for (item, quantity), number in part.groupby(["item", "quantity"], sort=False):
            by = number.set_index("kind")
            cells = [cell(by.loc[k]) if k in by.index else "not measured" for k in kinds]
            rows.append(f"| {item} | {QUANTITIES.get(quantity, quantity)} | {' | '.join(cells)} |")
        lines += [
            "",
            f"## {titles[str(table)]}",
            "",
            f"| item | quantity | {' | '.join(KINDS[k] for k in kinds)} |",
            "|---|---|" + "---|" * len(kinds),
            *rows,
        ]
    return "\n".join(lines) + "\n"


def write(reports: Path) -> pd.DataFrame:
    """reports/spread.csv and reports/spread.md from reports/spread/; the table written."""
    art = dataclasses.replace(Artifacts.default(), reports=reports)
    df = spread(art.spread_dir)
    write_text(art.report("spread", "table"), df.to_csv(index=False, float_format="%.4f"))
    write_text(art.report("spread", "markdown"), markdown(df, read_manifest(art.spread_dir)))
    return df


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Collect reports/spread/ (make spread) into reports/spread.csv and .md."
    )
    parser.add_argument("--reports", type=Path, default=Path("reports"))
    args = parser.parse_args(argv)

    def collect() -> None:
        df = write(args.reports)
        numbers = df.groupby(["table", "item", "quantity"]).ngroups
        table = args.reports / REPORTS["spread"]["table"]
        log.info("%s: %d numbers, %d rows", table, numbers, len(df))

    return progress.command("spread", collect)


if __name__ == "__main__":
    sys.exit(main())
