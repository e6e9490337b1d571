"""The result blocks of README.md and docs/*.md, rendered from the committed files in reports/.

A block is the text between `<!-- results:NAME -->` and `<!-- /results:NAME -->`. `make
results` (`python -m aerofdc.report.results`) rewrites every block of README.md and docs/*.md
from reports/; `--check` changes nothing and exits 1 naming each stale block
(tests/test_results.py holds the committed pages to it). So a result in a page is either in a
block or not a result: nothing is copied by hand. Each block sets our number beside the
paper's where the paper has one, the majority-class rate where an accuracy needs it, and the
profile the numbers come from. A report file that is missing ends the run with one line
naming it and the stage that writes it (exit status 2).

    python -m aerofdc.report.results [--check] [--reports reports] [PAGE.md ...]
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from aerofdc import progress
from aerofdc.data.faults import CLASS_NAMES, FAULT_CASES
from aerofdc.errors import InputError
from aerofdc.io import write_text
from aerofdc.report.fidelity import RHO_TARGET

log = logging.getLogger("aerofdc.report.results")  # not __name__: as `python -m` it is __main__

# Who writes each report file a block reads, and the command that runs it (dvc.yaml's outs;
# tests/test_results.py checks the stages against it). prune/<criterion>_tuning.csv: prune@<c>.
SOURCES: dict[str, str] = {
    "augment_comparison.csv": "compare",
    "augment_comparison.md": "compare",
    "augment_pick.json": "compare",
    "pruning.csv": "evaluate",
    "pruning.md": "evaluate",
    "metrics.json": "evaluate",
    "per_class.csv": "evaluate",
    "best_model.json": "evaluate",
    "gradcam_scores.csv": "gradcam",
    "gradcam_metrics.json": "gradcam",
    "generalization.csv": "generalize",
    "generalization_fresh.csv": "generalize",
    "generalization_detector.csv": "generalize",
    "generalization_clean.csv": "generalize",
    "generalization_unseen.csv": "generalize",
    "ablation.csv": "ablate",
    "prune/pareto.csv": "evaluate",
    "prune/fidelity.csv": "fidelity",
    "prune/patience.csv": "fidelity",
    "deploy.csv": "bench-deploy",
}
# the rest: make run
COMMANDS = {
    "generalize": "make generalize",
    "ablate": "make ablate",
    "fidelity": "make fidelity",
    "bench-deploy": "make bench-deploy",
}

# The paper's Table 4 (test accuracy [%], average and STD of its 5 folds) and Table 5 (Taylor
# pruning of VGG16-FDC), as printed in shared/reference/paper.tex.
PAPER_TABLE4: dict[str, tuple[float, float]] = {
    "All_Tile": (98.44, 0.1756),
    "All_Repeat": (97.15, 0.2847),
    "All_Flip": (97.70, 0.1948),
    "LR_Flip_Tile": (96.78, 0.2988),
    "LR_Flip_Repeat": (97.37, 0.4514),
    "UD_Flip_Tile": (97.74, 0.2038),
    "UD_Flip_Repeat": (97.45, 0.2917),
}
PAPER_TABLE5 = {  # parameters, size [the paper's "MB"], time [ms], accuracy [%]
    "before": (134_300_362, 512.0, 315.0, 97.37),
    "after": (1_387_333, 5.60, 26.0, 98.90),
}
PAPER_SCALE = (
    "the paper: 5 folds, 50 epochs, 224×224 images, full-width VGG16 fine-tuned from ImageNet"
)

# The product's targets (the issues'), each checked against the reports in the targets block.
TARGET_ACCURACY = 95.0  # Table 4, random folds [%]; macro-F1 0.95
TARGET_GROUPED = 85.0  # VGG16-FDC on grouped folds [%]
TARGET_PRUNED_POINTS = 1.0  # a pruned net within this many points of its parent
TARGET_GRADCAM = 3.0  # relevance mass at the resolving layer, in multiples of a uniform map's
TARGET_DETECTED = 95.0  # faults detected on fresh flights [%]
TARGET_DELAY_S = 4.0  # median detection delay (issue: the detector on your own aircraft)
TARGET_ALARMS = 1.0  # false alarms per fault-free flight hour

_BLOCK = re.compile(
    r"<!-- results:(?P<name>[a-z0-9_]+) -->\n?(?P<body>.*?)<!-- /results:(?P=name) -->", re.S
)
_MARKER = re.compile(r"<!-- (/?)results:([^ ]*) -->")


class Reports:
    """The report files under one folder, read on demand; a missing one is an InputError
    naming the stage that writes it."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def path(self, name: str) -> Path:
        path = self.root / name
        if not path.is_file():
            stage = SOURCES.get(name)
            if stage is None and name.startswith("prune/") and name.endswith("_tuning.csv"):
                stage = f"prune@{name.removeprefix('prune/').removesuffix('_tuning.csv')}"
            stage = stage or "pipeline"
            command = COMMANDS.get(stage, "make run")
            raise InputError(f"{path}: missing; the {stage} stage writes it ({command})")
        return path

    def csv(self, name: str) -> pd.DataFrame:
        return pd.read_csv(self.path(name))

    def json(self, name: str) -> Any:
        return json.loads(self.path(name).read_text())

    def header(self, name: str, prefix: str) -> str:
        """The first line of a markdown report that starts with `prefix` (its profile line)."""
        for line in self.path(name).read_text().splitlines():
            if line.startswith(prefix):
                return line.strip()
        raise InputError(f"{self.root / name}: no line starting {prefix!r}")


def _pct(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}"


def _span(values: Iterable[float], fmt: str = "{:.1f}") -> str:
    """`lo–hi` of the values (one value when they are all equal)."""
    vals = sorted(float(v) for v in values)
    lo, hi = fmt.format(vals[0]), fmt.format(vals[-1])
    return lo if lo == hi else f"{lo}–{hi}"


def _points(x: float) -> str:
    return f"{x:+.2f}".replace("-", "−")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def profile_caveat(r: Reports) -> str:
    """One line: the profile the numbers come from (the compare stage's own header line)."""
    header = r.header("augment_comparison.md", "Profile ").rstrip(".")
    name, _, rest = header.partition(": ")  # "Profile cpu: 1 of 5 folds, 12 epochs, ..."
    return f"*{name}:* {rest}; one seed. Not the paper's scale ({PAPER_SCALE})."


# ---- the spread over seeds (reports/spread.csv, `make spread`; aerofdc.report.spread) ----

SPREAD_KINDS = {"train": "training seeds", "simulate": "simulation seeds"}
SPREAD_KEYS = {"train": "train.seed", "simulate": "simulate.seed/inject.seed"}


def _reports_profile(r: Reports) -> str:
    """The profile the reports come from: `cpu` of "Profile cpu: ..." (compare's header)."""
    return r.header("augment_comparison.md", "Profile ").partition(":")[0].split()[-1]


def _spread(r: Reports) -> pd.DataFrame | None:
    """reports/spread.csv where it exists and measured the reports' profile; else None."""
    if not (r.root / "spread.csv").is_file():
        return None
    df = pd.read_csv(r.root / "spread.csv", dtype={"seeds": str})
    return df if set(df.profile) == {_reports_profile(r)} else None


def _of_this_run(
    sp: pd.DataFrame | None, table: str, shown: dict[tuple[str, str], float]
) -> pd.DataFrame | None:
    """`sp` without `table`'s rows when a number the table shows lies outside the range its
    training seeds spanned: the first seed is the run shown, so that spread was measured on other
    code or settings."""
    if sp is None:
        return None
    rows = sp[(sp.table == table) & (sp.kind == "train")].set_index(["item", "quantity"])
    for key, value in shown.items():
        if key in rows.index and not (
            rows.loc[key, "min"] - 0.01 <= value <= rows.loc[key, "max"] + 0.01
        ):
            return sp[sp.table != table]
    return sp


def _spread_kinds(sp: pd.DataFrame, table: str) -> list[str]:
    present = set(sp[sp.table == table].kind)
    return [k for k in SPREAD_KINDS if k in present]


def _spread_cell(sp: pd.DataFrame, table: str, item: str, quantity: str, kind: str) -> str:
    """`mean ± std` of one number over one kind's seeds; `–` where not measured."""
    hit = sp[
        (sp.table == table) & (sp["item"] == item) & (sp.quantity == quantity) & (sp.kind == kind)
    ]
    if hit.empty:
        return "–"
    s = hit.iloc[0]
    digits = 3 if quantity.endswith("f1") else 2
    if pd.isna(s["std"]):
        return f"{s['mean']:.{digits}f} (one seed)"
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def _spread_header(sp: pd.DataFrame | None, table: str, what: str) -> list[str]:
    """The spread columns' names: `<what> over training seeds`, ... (none when unmeasured)."""
    if sp is None:
        return []
    return [f"{what} over {SPREAD_KINDS[k]}" for k in _spread_kinds(sp, table)]


def _spread_cells(sp: pd.DataFrame | None, table: str, item: str, quantity: str) -> list[str]:
    if sp is None:
        return []
    return [_spread_cell(sp, table, item, quantity, k) for k in _spread_kinds(sp, table)]


def spread_note(r: Reports, table: str, sp: pd.DataFrame | None = None) -> str:
    """One line: which seeds the spread columns are over, or that no spread was measured (for
    the run shown: `sp`, when given, is the spread `_of_this_run`)."""
    measured = _spread(r)  # of the reports' profile
    sp = measured if sp is None else sp
    if sp is None or not _spread_kinds(sp, table):
        stale = measured is not None and table in set(measured.table)
        return (
            "Spread over seeds: not yet measured for this run (`make spread`; `reports/"
            "spread.csv` spans other code or settings here); every number here is of one "
            "training seed and one simulation seed (one set of flights and faults)."
            if stale
            else "Spread over seeds: not yet measured (`make spread`); every number here is of "
            "one training seed and one simulation seed (one set of flights and faults)."
        )
    part = sp[sp.table == table]
    seeds = []
    for k in _spread_kinds(sp, table):
        rows = part[part.kind == k]
        most = rows.loc[rows.n.idxmax()]
        kind = SPREAD_KINDS[k].removesuffix("s") if most.n == 1 else SPREAD_KINDS[k]
        seeds.append(f"{most.n} {kind} ({SPREAD_KEYS[k]} {most.seeds})")
    return (
        f"Spread over seeds (`reports/spread.csv`, `make spread`): mean ± sample std over "
        f"{' and over '.join(seeds)}, each seed a rerun of the pipeline; the first of each is "
        "the run above. Min and max: `reports/spread.md`."
    )


# ---- the blocks: each a function of the reports, returning markdown lines ----


def table4(r: Reports) -> list[str]:
    """Table 4: test accuracy per augmentation method beside the paper's average and STD."""
    df = r.csv("augment_comparison.csv")
    pick = r.json("augment_pick.json")["method"]
    folds = [c for c in df.columns if c.startswith("fold ")]
    sp = _spread(r)
    rows = []
    for _, s in df.iterrows():
        paper = PAPER_TABLE4.get(s.method)
        picked = " (picked)" if s.key == pick else ""
        rows.append(
            [
                f"{s.method}{picked}",
                *(_pct(s[c]) for c in folds),
                _pct(s["mean"]),
                _pct(s["std"]) if pd.notna(s["std"]) else "– (one fold)",
                *_spread_cells(sp, "table4", str(s.method), "test_accuracy_pct"),
                _pct(s.val_mean),
                f"{s.test_macro_f1:.3f}",
                _pct(s.majority_rate),
                f"{paper[0]:.2f}, {paper[1]:.4f}" if paper else "–",
            ]
        )
    others = [f"{m} {a:.2f}" for m, (a, _) in PAPER_TABLE4.items() if m not in set(df.method)]
    best = max(PAPER_TABLE4, key=lambda m: PAPER_TABLE4[m][0])
    return [
        (
            "Table 4 (augmentation methods): test accuracy [%] per fold, the mean of each fold's "
            "last 5 epochs as in the paper; the validation mean picks the method "
            "(`reports/augment_comparison.csv`)."
        ),
        "",
        *_table(
            [
                "method",
                *folds,
                "mean",
                "STD",
                *_spread_header(sp, "table4", "mean"),
                "val mean",
                "test macro-F1",
                "majority rate",
                "paper: average, STD",
            ],
            rows,
        ),
        "",
        (
            f"The paper's other methods: {', '.join(others)}. "
            if others
            else "All the paper's methods ran. "
        )
        + f"The paper's best average is {best}'s ({PAPER_TABLE4[best][0]:.2f} %), "
        "although its text names All_Repeat.",
        "",
        spread_note(r, "table4"),
        "",
        profile_caveat(r),
    ]


def _pruning(r: Reports) -> pd.DataFrame:
    """reports/pruning.csv as one row per pruned net (index: its name, the criterion or
    <criterion>_near), a column per quantity and stage, and its criterion and kind."""
    df = r.csv("pruning.csv")
    if "net" not in df:  # written before the near net: one net per criterion, its budget net
        df = df.assign(net=df.criterion, pruned="budget")
    wide = df.pivot(index="net", columns="quantity", values=["before", "after", "change"])
    wide.columns = [f"{stage}_{q}" for stage, q in wide.columns]
    kinds = df.drop_duplicates("net").set_index("net")[["criterion", "pruned"]]
    return wide.join(kinds).reindex(df.net.drop_duplicates())


def table5(r: Reports) -> list[str]:
    """Table 5: each criterion's pruned net against its parent, beside the paper's."""
    wide = _pruning(r)
    metrics = r.json("metrics.json")
    best = r.json("best_model.json")
    majority = r.csv("augment_comparison.csv").majority_rate.iloc[0]
    shown = {("unpruned", "accuracy_pct"): wide.before_accuracy_pct.iloc[0]}
    for net, s in wide.iterrows():
        shown[(str(net), "accuracy_pct")] = s.after_accuracy_pct
        shown[(str(net), "parameters")] = s.after_parameters
    sp = _of_this_run(_spread(r), "table5", shown)
    rows = []
    ratios = {str(net): metrics.get(str(net), {}).get("ratio") for net in wide.index}
    for net, s in wide.iterrows():
        ratio = ratios[str(net)]
        # a near net at its budget net's ratio is that net (the search found the budget net
        # near enough): one row for both
        twin = {"budget": f"{s.criterion}_near", "near": str(s.criterion)}.get(str(s.pruned))
        same = twin in ratios and ratio is not None and ratios[twin] == ratio
        if same and s.pruned == "near":
            continue
        kinds = ("budget", "near") if same else (str(s.pruned),)
        registered = (best["criterion"], best.get("net", "budget")) in {
            (s.criterion, kind) for kind in kinds
        }
        mark = " (registered)" if registered else ""
        share = 100 * s.after_parameters / s.before_parameters
        rows.append(
            [
                f"{s.criterion}, {' = '.join(kinds)}{mark}",
                f"{ratio:.3f}" if ratio is not None else "–",
                f"{s.before_parameters:,.0f} → {s.after_parameters:,.0f} ({share:.2f} %)",
                f"{s.before_size_mib:.2f} → {s.after_size_mib:.2f}",
                f"{s.before_latency_ms:.2f} → {s.after_latency_ms:.2f}",
                f"{s.before_accuracy_pct:.2f} → {s.after_accuracy_pct:.2f}",
                f"{_points(s.change_accuracy_pct)} points",
                *_spread_cells(sp, "table5", str(net), "accuracy_pct"),
            ]
        )
    if sp is not None and _spread_kinds(sp, "table5"):
        parent = f"{wide.before_accuracy_pct.iloc[0]:.2f}"
        spread = _spread_cells(sp, "table5", "unpruned", "accuracy_pct")
        rows.append(["unpruned parent", *["–"] * 4, parent, "–", *spread])
    (p0, s0, t0, a0), (p1, s1, t1, a1) = PAPER_TABLE5["before"], PAPER_TABLE5["after"]
    rows.append(
        [
            "paper (Taylor)",
            "–",
            f"{p0:,} → {p1:,} ({100 * p1 / p0:.2f} %)",
            f'{s0:.0f} → {s1:.2f} (its "MB")',
            f"{t0:.0f} → {t1:.0f}",
            f"{a0:.2f} → {a1:.2f}",
            f"{_points(a1 - a0)} points",
            *["–" for _ in _spread_header(sp, "table5", "")],
        ]
    )
    # "Profile cpu, method all_repeat, random folds [0], 32x32 input; latency: CPU, batch 1, ..."
    measured = r.header("pruning.md", "Profile ").partition(", ")[2].rstrip(".")
    return [
        (
            "Table 5 (pruning): each criterion's pruned and re-trained nets against their "
            "unpruned parent on the test part: the budget net, the most accurate of Optuna's "
            "size-accuracy front inside the paper's parameter share, and the near net, the "
            "smallest found whose re-training comes within `prune.near_points` of the parent's "
            "validation accuracy, at most `prune.near_share` of its parameters (a criterion "
            "without a near-net row has none, or reports from before the near net; `budget = "
            "near`: the budget net is near enough, and is both) "
            "(`reports/pruning.csv`, `reports/metrics.json`)."
        ),
        "",
        *_table(
            [
                "criterion, net",
                "ratio",
                "parameters (share kept)",
                "size [MiB]",
                "time [ms]",
                "accuracy [%]",
                "change",
                *_spread_header(sp, "table5", "accuracy"),
            ],
            rows,
        ),
        "",
        (
            f"Majority-class rate of the test part: {majority:.2f} %. The parent's accuracy is its "
            "last epoch's (Table 4 takes the mean of the last 5). Measured: "
            f"{measured}; the paper's time is at 224×224 on its own hardware. Registered: "
            f"`{best['uri']}` (`{best['pruned']}`)."
        ),
        "",
        spread_note(r, "table5", sp),
        "",
        profile_caveat(r),
    ]


def _gradcam_rows(r: Reports) -> tuple[dict[str, Any], list[list[str]]]:
    g = r.json("gradcam_metrics.json")
    rows = []
    for layer, part, note in (
        (g["resolving"]["layer"], g["resolving"], "the deepest that resolves a sensor row"),
        (g["layer"], g, "the last"),
    ):
        for net, name in (("unpruned", "parent (unpruned)"), ("pruned", "pruned")):
            s = part[net]
            rows.append(
                [
                    name,
                    f"{layer} ({note})",
                    f"{100 * s['relevance_mass']:.1f} %",
                    f"{100 * s['uniform']:.1f} %",
                    f"{s['relevance_mass'] / s['uniform']:.2f}×",
                    f"{100 * s['pointing']:.1f} %",
                    f"{s['empty_maps']} of {s['windows']}",
                ]
            )
    return g, rows


def gradcam(r: Reports) -> list[str]:
    """Grad-CAM scored against the injected fault region, per net, at two layers."""
    g, rows = _gradcam_rows(r)
    scores = r.csv("gradcam_scores.csv")
    best = r.json("best_model.json")
    overall = scores[scores["class"] == "all faults"]
    peaks = []
    for net, part in overall.groupby("net", sort=False):
        top = part.loc[part.relevance_mass.idxmax()]
        peaks.append(
            f"{net} at layer {top.layer} ({100 * top.relevance_mass:.1f} %, "
            f"{top.relevance_mass / top.uniform:.2f}× uniform)"
        )
    return [
        (
            f"Grad-CAM of the best pruned net (`{best['pruned']}`) and its unpruned parent on "
            f"{g['pruned']['windows']} fold-0 test windows of the nine fault classes: relevance "
            "mass (the map's share inside the injected fault region), a uniform map's share, "
            "pointing game (the map's maximum inside the region) and empty maps "
            "(`reports/gradcam_metrics.json`, `reports/gradcam_scores.csv`)."
        ),
        "",
        *_table(
            [
                "net",
                "conv layer",
                "relevance mass",
                "uniform",
                "× uniform",
                "pointing",
                "empty maps",
            ],
            rows,
        ),
        "",
        (
            f"Highest relevance mass over the layers: {'; '.join(peaks)}. The paper gives no "
            "score: it shows maps (its Figs. 7–8) and says layer 13 'focuses exclusively around "
            "the fault region'."
        ),
        "",
        profile_caveat(r),
    ]


def _detector_frames(r: Reports) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame, str]:
    df = r.csv("generalization_detector.csv")
    clean = r.csv("generalization_clean.csv")
    pruned = r.json("best_model.json")["pruned"]
    return df[df.model == pruned], df[df.model != pruned], clean, pruned


def _detector_row(name: str, part: pd.DataFrame, clean: pd.DataFrame | None) -> list[str]:
    faults, detected = int(part.faults.sum()), int(part.detected.sum())
    gaps = part.false_alarms.sum() / part.fault_free_hours.sum()
    free = "–"
    if clean is not None:
        alarms, hours = int(clean.false_alarms.sum()), clean.hours.sum()
        free = f"{alarms / hours:.1f} ({alarms} in {hours:.1f} h)"
    return [
        name,
        f"{detected:,} of {faults:,} ({100 * detected / faults:.1f} %)",
        _span(part.median_delay_s),
        _span(part.p90_delay_s),
        free,
        f"{gaps:.1f}",
        _span(part.isolation_accuracy, "{:.3f}"),
        _span(part.windows_per_s, "{:,.0f}"),
    ]


def _unseen_rows(steps: pd.DataFrame) -> list[list[str]]:
    """The leave-one-aircraft-out nets under each decision rule, pooled over the aircraft."""
    rows = []
    for step, part in steps.groupby("step", sort=False):
        faults, detected = int(part.faults.sum()), int(part.detected.sum())
        alarms, hours = int(part.false_alarms.sum()), part.fault_free_hours.sum()
        rows.append(
            [
                f"… {step}",
                f"{detected:,} of {faults:,} ({100 * detected / faults:.1f} %)",
                _span(part.median_delay_s),
                _span(part.p90_delay_s),
                f"{alarms / hours:.1f} ({alarms} in {hours:.1f} h)",
                "",
                "",
                "",
            ]
        )
    return rows


def detector(r: Reports) -> list[str]:
    """The flight-log detector (`aerofdc detect`) on fresh and fault-free flights."""
    best, held_out, clean, pruned = _detector_frames(r)
    rows = [_detector_row(f"best pruned net (`{pruned}`)", best, clean)]
    if len(held_out):
        rows.append(_detector_row("unpruned nets, on the aircraft each never saw", held_out, None))
        rows += _unseen_rows(r.csv("generalization_unseen.csv"))
    rows.append(
        [
            "target",
            f"≥ {TARGET_DETECTED:.0f} %",
            f"≤ {TARGET_DELAY_S:.0f}",
            "",
            f"≤ {TARGET_ALARMS:.0f}",
            "",
            "",
            "",
        ]
    )
    return [
        (
            f"The detector on {best.flight.nunique()} fresh flights (new turbulence, noise and "
            "faults) and on every flight flown again without faults: a window every second, a "
            "fault declared by the decision rule stored in the model file "
            "(`reports/generalization_detector.csv`, `reports/generalization_clean.csv`). "
            "The unpruned leave-one-aircraft-out nets then under three rules "
            "(`reports/generalization_unseen.csv`): their plain answers, the rule chosen on their "
            "own validation windows, and the rule `aerofdc calibrate` chooses on the first "
            "`generalize.calibrate_minutes` of the aircraft's fault-free flights (no training; "
            "false alarms counted on the rest of them)."
        ),
        "",
        *_table(
            [
                "detector",
                "faults detected",
                "median delay per flight [s]",
                "p90 delay per flight [s]",
                "false alarms per hour, fault-free flights",
                "false alarms per fault-free hour, between faults",
                "isolation",
                "windows/s (CPU)",
            ],
            rows,
        ),
        "",
        "The paper has no detector: these measures are this project's.",
        "",
        profile_caveat(r),
    ]


def generalization(r: Reports) -> list[str]:
    """The same recipe under leak-free splits and on fresh flights, beside two baselines."""
    df = r.csv("generalization.csv")
    fresh = r.csv("generalization_fresh.csv").assign(split="fresh flights", test_aircraft="all")
    df = pd.concat([df, fresh], ignore_index=True)
    t4 = r.csv("augment_comparison.csv")
    picked = str(t4[t4.key == r.json("augment_pick.json")["method"]].method.iloc[0])
    sp = _spread(r)
    rows = []
    for (split, aircraft), part in df.groupby(["split", "test_aircraft"], sort=False):
        by = part.set_index("model")
        name = f"leave out {aircraft}" if split == "leave-one-aircraft-out" else split
        cells = [
            f"{100 * by.accuracy[m]:.2f} / {by.macro_f1[m]:.3f}" if m in by.index else "–"
            for m in ("vgg16", "shallow_cnn", "boosting")
        ]
        gap = (
            _points(100 * (by.accuracy["vgg16"] - by.accuracy["boosting"]))
            if {"vgg16", "boosting"} <= set(by.index)
            else "–"
        )
        clean = (
            f"{100 * by.accuracy_without_fully_covered['vgg16']:.2f}"
            if "vgg16" in by.index
            else "–"
        )
        spread = _spread_cells(sp, "generalization", f"{split}/{aircraft}/vgg16", "accuracy_pct")
        rows.append([name, *cells, *spread, gap, clean, f"{100 * part.majority_rate.iloc[0]:.2f}"])
    return [
        (
            "Is the accuracy real? Test accuracy [%] / macro-F1 of the same recipe where "
            "overlapping windows cannot leak, beside two baselines "
            "(`reports/generalization.csv`, `reports/generalization_fresh.csv`)."
        ),
        "",
        *_table(
            [
                "split",
                "VGG16-FDC",
                "shallow CNN (prior art)",
                "gradient boosting",
                *_spread_header(sp, "generalization", "VGG16-FDC"),
                "VGG16 − boosting [points]",
                "VGG16 without fully covered drifts",
                "majority rate",
            ],
            rows,
        ),
        "",
        (
            "random: the paper's shuffled windows (fold 0); grouped: whole 300 s flight segments "
            "per fold (fold 0); leave out X: trained on the other three aircraft; fresh flights: "
            "every flight flown again with new seeds, scored by the random-split models. The paper "
            f"reports random folds only (its Table 4 average for {picked}: "
            f"{PAPER_TABLE4[picked][0]:.2f} "
            "%, over 5 folds)."
        ),
        "",
        spread_note(r, "generalization"),
        "",
        profile_caveat(r),
    ]


def detector_flights(r: Reports) -> list[str]:
    """The detector per fresh flight, and each fault-free flight's false alarms."""
    best, held_out, clean, _ = _detector_frames(r)
    rows = [
        [
            s.flight,
            str(s.model),
            f"{100 * s.window_accuracy:.2f}",
            f"{s.macro_f1:.3f}",
            f"{s.detected:,}/{s.faults:,}",
            f"{s.median_delay_s:.1f}",
            f"{s.p90_delay_s:.1f}",
            f"{s.false_alarms_per_hour:.1f}",
            f"{s.isolation_accuracy:.3f}",
            f"{s.windows_per_s:,.0f}",
        ]
        for part in (best, held_out)
        for _, s in part.iterrows()
    ]
    free = [
        [
            s.flight,
            f"{s.hours:.2f}",
            str(int(s.false_alarms)),
            f"{s.false_alarms_per_hour:.2f}",
            f"{100 * s.window_false_alarm_rate:.2f} %",
        ]
        for _, s in clean.iterrows()
    ]
    return [
        "Per fresh flight (`reports/generalization_detector.csv`):",
        "",
        *_table(
            [
                "flight",
                "model",
                "window accuracy [%]",
                "macro-F1",
                "faults detected",
                "median delay [s]",
                "p90 delay [s]",
                "false alarms per fault-free hour",
                "isolation",
                "windows/s",
            ],
            rows,
        ),
        "",
        "Per fault-free flight, the best pruned net (`reports/generalization_clean.csv`):",
        "",
        *_table(
            ["flight", "hours", "false alarms", "per hour", "windows naming a fault"],
            free,
        ),
        "",
        profile_caveat(r),
    ]


def tuning(r: Reports) -> list[str]:
    """The Optuna trials of each criterion's pruning ratio (fold 0, validation accuracy)."""
    criteria = list(_pruning(r).criterion.drop_duplicates())
    folds = r.csv("pruning_folds.csv")
    rows = []
    for c in criteria:
        t = r.csv(f"prune/{c}_tuning.csv")
        near = folds[(folds.criterion == c) & (folds.stage == "after")]
        near = near[near.get("pruned", pd.Series("budget", near.index)) == "near"]
        chosen = t[t.chosen.astype(bool)]
        pick = chosen.iloc[0] if len(chosen) else None
        rows.append(
            [
                str(c),
                str(len(t)),
                _span(t.ratio, "{:.3f}"),
                _span(100 * t.val_acc),
                str(int(t.within_budget.astype(bool).sum())),
                str(int(t.on_front.astype(bool).sum())) if "on_front" in t else "–",
                (
                    f"{pick.ratio:.3f}: {pick.parameters:,.0f} parameters, "
                    f"{100 * pick.val_acc:.1f} %"
                    if pick is not None
                    else "–"
                ),
                (
                    f"{near.ratio.iloc[0]:.3f}: {near.parameters.iloc[0]:,.0f} parameters, "
                    f"{100 * near.val_acc.iloc[0]:.1f} % re-trained"
                    if len(near)
                    else "none"
                ),
            ]
        )
    return [
        (
            "The pruning ratio's Optuna trials: each trial prunes fold 0's net, re-trains it "
            "briefly (with `tune.prefix`, the first `tune.epochs` of its full re-training) and "
            "scores validation accuracy "
            "(`reports/prune/<criterion>_tuning.csv`); the trials no other beats on both "
            "accuracy and size form the Pareto front (`reports/prune/pareto.csv`, "
            "`pareto.png`). The budget net is the front's most accurate inside the budget; the "
            "near net is the smallest within `prune.near_points` of the parent's validation "
            "accuracy and at most `prune.near_share` of its parameters, found by re-training "
            "nets in full on fold 0, bisecting on the ratio from the budget net "
            "(`prune.near_retrains` re-trainings at most)."
        ),
        "",
        *_table(
            [
                "criterion",
                "trials",
                "ratios tried",
                "trial val acc [%]",
                "within budget",
                "on the front",
                "budget net (trial)",
                "near net (fold-0 validation)",
            ],
            rows,
        ),
        "",
        profile_caveat(r),
    ]


def fidelity(r: Reports) -> list[str]:
    """How well a tuning trial ranks the ratios: Spearman rho against full re-training."""
    t = r.csv("prune/fidelity.csv")
    rows = [
        [
            str(x.criterion),
            f"{x.spearman_rho:.2f}",
            str(x.ratios),
            f"{x.trial_seconds:.1f}",
            f"{x.full_seconds:.0f}",
            "–"
            if pd.isna(x.full_ranks_from_epoch)
            else f"{x.full_ranks_from_epoch:.0f} (rho {x.full_rho_from_then:.2f})",
        ]
        for x in t.itertuples()
    ]
    return [
        (
            f"Trials of {t.trial_recipe.iloc[0]} against full re-training "
            f"({t.full_recipe.iloc[0]}), both on fold 0's validation part "
            "(`reports/prune/fidelity.csv`, `make fidelity`):"
        ),
        "",
        *_table(
            [
                "criterion",
                "Spearman rho",
                "ratios",
                "s per trial",
                "s per full re-training",
                f"full re-training ranks from epoch (rho >= {RHO_TARGET:g} from then on)",
            ],
            rows,
        ),
        "",
        *patience(r),
    ]


def patience(r: Reports) -> list[str]:
    """What early stopping would have done to the fidelity's full re-trainings."""
    t = r.csv("prune/patience.csv")
    rows = [
        [
            str(x.patience),
            f"{x.stopped_early} of {x.retrainings}",
            str(x.epochs_saved),
            f"{100 * x.most_lost:.1f}",
        ]
        for x in t.itertuples()
    ]
    return [
        (
            "Early stopping on validation accuracy (Lightning's EarlyStopping, `prune.patience`) "
            "replayed on the same full re-trainings' curves (`reports/prune/patience.csv`):"
        ),
        "",
        *_table(
            [
                "patience [epochs]",
                "re-trainings stopped early",
                "epochs saved in all",
                "most accuracy lost [points]",
            ],
            rows,
        ),
    ]


DEPLOY_PATHS = ("eager", "channels_last", "compile", "ort fp32", "ort int8")


def deploy(r: Reports) -> list[str]:
    """Each pruned net's batch-1 time on each deployment path (benchmarks/bench_deploy.py)."""
    t = r.csv("deploy.csv")
    rows = []
    for (size, criterion, threads), g in t.groupby(["size", "criterion", "threads"], sort=False):
        ms = g.set_index("path").ms
        best = g.loc[g.ms.idxmin()]
        speedup = f"{best.x_unpruned_eager:.0f}×" if size == "paper" else "–"
        accuracy = (
            f"{100 * best.torch_test_acc:.2f} / {100 * best.int8_test_acc:.2f}"
            if pd.notna(best.torch_test_acc)
            else "– (untrained)"
        )
        rows.append(
            [
                f"{size}, {criterion}",
                f"{best.parameters:,.0f}",
                str(threads),
                *[f"{ms[p]:.2f}" for p in DEPLOY_PATHS],
                f"{best.path}: {100 * best.share_of_peak:.0f} %",
                speedup,
                accuracy,
            ]
        )
    paper = t[t["size"] == "paper"]
    unpruned = (
        f" The unpruned full-width net in torch eager: {paper.unpruned_eager_ms.min():.0f}–"
        f"{paper.unpruned_eager_ms.max():.0f} ms."
        if len(paper)
        else ""
    )
    return [
        (
            "Batch-1 time [ms] of each criterion's pruned net on five paths, timed in alternating "
            "rounds in one process on this project's 2-core CPU (`reports/deploy.csv`, "
            "`make bench-deploy`): `paper` is the full-width net at 224×224 pruned at ratio 0.898 "
            "(random weights: timed only), `cpu` the cpu profile's trained nets at 32×32. The "
            "fastest path's share of the CPU's peak (the best of a GEMM and a VGG-sized conv "
            "micro-benchmark at that thread count), its speed-up over the unpruned net in eager "
            "in the same process, and the trained nets' test accuracy in torch and in ONNX "
            "Runtime int8 [%]." + unpruned
        ),
        "",
        *_table(
            [
                "net",
                "parameters",
                "threads",
                *DEPLOY_PATHS,
                "fastest: of peak",
                "× unpruned",
                "accuracy: torch / int8",
            ],
            rows,
        ),
    ]


def deploy_summary(r: Reports) -> list[str]:
    """Table 5's speed on this CPU in two sentences (reports/deploy.csv; the full table: deploy)."""
    t = r.csv("deploy.csv")
    two = t[t.threads == t.threads.max()]
    fastest = two.loc[two.groupby(["size", "criterion"]).ms.idxmin()]
    paper, cpu = fastest[fastest["size"] == "paper"], two[two["size"] == "cpu"]
    out = []
    t0, t1 = PAPER_TABLE5["before"][2], PAPER_TABLE5["after"][2]
    if len(paper):
        out.append(
            f"On this project's CPU ({two.threads.iloc[0]} threads, batch 1, `make bench-deploy`), "
            f"the full-width pruned nets at 224×224 run fastest on "
            f"{', '.join(sorted(set(paper.path)))}: {_span(paper.ms, '{:.2f}')} ms, "
            f"{_span(paper.x_unpruned_eager, '{:.0f}')}× the unpruned net in torch eager in the "
            f"same process (the paper: {t0 / t1:.1f}×), at "
            f"{_span(100 * paper.share_of_peak, '{:.0f}')} % "
            "of the CPU's measured peak."
        )
    trained = cpu[cpu.torch_test_acc.notna()].drop_duplicates("criterion")
    if len(trained):
        change = 100 * (trained.int8_test_acc - trained.torch_test_acc)
        by_path = cpu.groupby("path").ms.median()
        out.append(
            "The cpu profile's trained nets in ONNX Runtime int8 score "
            f"{_span(change, '{:+.2f}')} points against torch on fold 0's test part; at 32×32 "
            f"int8 takes {by_path['ort int8']:.3f} ms against fp32's {by_path['ort fp32']:.3f} "
            "(medians over the criteria). The table: [docs/results.md](docs/results.md#speed)."
        )
    return [" ".join(out)]


def pareto(r: Reports) -> list[str]:
    """Each criterion's Pareto front of its trials, the chosen net marked."""
    t = r.csv("prune/pareto.csv")
    rows = [
        [
            str(x.criterion),
            f"{x.ratio:.3f}",
            f"{x.parameters:,.0f}",
            f"{x.macs / 1e6:.2f}",
            f"{100 * x.val_acc:.1f}",
            "chosen" if bool(x.chosen) else "",
        ]
        for x in t.itertuples()
    ]
    return [
        (
            "The trials no other trial beats on both validation accuracy (the trial recipe) and "
            "size, per criterion (`reports/prune/pareto.csv`, `pareto.png`):"
        ),
        "",
        *_table(["criterion", "ratio", "parameters", "MMACs", "trial val acc [%]", ""], rows),
    ]


def per_class(r: Reports) -> list[str]:
    """Recall per class and net on fold 0's test part."""
    df = r.csv("per_class.csv")
    df = df[df.fold == df.fold.min()]
    nets = list(df.net.drop_duplicates())
    recall = df.pivot(index="class", columns="net", values="recall")
    support = df.drop_duplicates("class").set_index("class").support
    rows = [
        [
            f"{c}: {CLASS_NAMES[int(c)]}",
            f"{support[c]:,}",
            *(f"{recall.loc[c, n]:.3f}" for n in nets),
        ]
        for c in recall.index
    ]
    rows.append(["lowest", "", *(f"{recall[n].min():.3f}" for n in nets)])
    return [
        (
            f"Recall per class on fold {df.fold.min()}'s test part (`reports/per_class.csv`; "
            "precision and F1 are there too):"
        ),
        "",
        *_table(["class", "test windows", *nets], rows),
        "",
        profile_caveat(r),
    ]


def ablation(r: Reports) -> list[str]:
    """`make ablate`: fold-0 validation accuracy, one factor at a time from the base."""
    df = r.csv("ablation.csv")

    def acc(x: float) -> str:
        return f"{100 * x:.1f}" if pd.notna(x) else "–"

    rows = [
        [
            str(s.factor),
            acc(s.grouped_val_acc),
            acc(s.random_val_acc),
            acc(s.grouped_train_acc),
            f"{s.grouped_train_windows:,.0f}",
            f"{s.parameters:,.0f}",
            f"{s.grouped_seconds:,.0f}",
        ]
        for _, s in df.iterrows()
    ]
    return [
        (
            "Which settings make the net learn (`reports/ablation.csv`, `make ablate`): validation "
            "accuracy [%] of fold 0 after training, one factor changed at a time from the base "
            "(`reports/ablation.md` names the base); `data=<flights>_stride<s>`: flight minutes "
            "(table1: the paper's Table 1 durations, x2, x4) and SDI stride [s]."
        ),
        "",
        *_table(
            [
                "factor",
                "grouped val acc",
                "random val acc",
                "grouped train acc",
                "training windows (grouped)",
                "parameters",
                "seconds (grouped, this machine)",
            ],
            rows,
        ),
    ]


def _met(ok: bool) -> str:
    return "met" if ok else "**not met**"


def targets(r: Reports) -> list[str]:
    """Each of the product's targets against the reports: met or not, and by how much."""
    t4 = r.csv("augment_comparison.csv")
    pick = r.json("augment_pick.json")["method"]
    row = t4[t4.key == pick].iloc[0]
    gen = r.csv("generalization.csv")
    fresh = r.csv("generalization_fresh.csv").assign(split="fresh flights", test_aircraft="all")
    gen = pd.concat([gen, fresh], ignore_index=True)
    acc = gen.pivot_table(index=["split", "test_aircraft"], columns="model", values="accuracy")
    grouped = 100 * acc.loc[("grouped", "all"), "vgg16"]
    gaps = 100 * (acc.vgg16 - acc.boosting)
    wide = _pruning(r)
    change = wide.change_accuracy_pct
    g = r.json("gradcam_metrics.json")
    res = g["resolving"]
    times = {n: res[n]["relevance_mass"] / res[n]["uniform"] for n in ("unpruned", "pruned")}
    empty = {n: g[n]["empty_maps"] for n in ("unpruned", "pruned")}
    best, _, clean, _ = _detector_frames(r)
    rate = 100 * best.detected.sum() / best.faults.sum()
    alarms = clean.false_alarms.sum() / clean.hours.sum()
    rows = [
        [
            (
                f"Table 4 ≥ {TARGET_ACCURACY:.0f} %, macro-F1 ≥ {TARGET_ACCURACY / 100:.2f} "
                f"({row.method}, random folds)"
            ),
            f"{row['mean']:.2f} %, {row.test_macro_f1:.3f}",
            _met(row["mean"] >= TARGET_ACCURACY and row.test_macro_f1 >= TARGET_ACCURACY / 100),
        ],
        [
            f"VGG16-FDC ≥ {TARGET_GROUPED:.0f} % on grouped folds",
            f"{grouped:.2f} %",
            _met(grouped >= TARGET_GROUPED),
        ],
        [
            "VGG16-FDC ≥ gradient boosting on every split",
            f"{_points(gaps.min())} to {_points(gaps.max())} points",
            _met(bool((gaps >= 0).all())),
        ],
        [
            f"each pruned net within {TARGET_PRUNED_POINTS:.0f} point of its parent",
            f"{_points(change.min())} to {_points(change.max())} points",
            _met(bool((change >= -TARGET_PRUNED_POINTS).all())),
        ],
        [
            f"Grad-CAM ≥ {TARGET_GRADCAM:.0f}× the uniform share at layer {res['layer']}",
            f"{times['unpruned']:.2f}× parent, {times['pruned']:.2f}× pruned",
            _met(min(times.values()) >= TARGET_GRADCAM),
        ],
        [
            f"no empty Grad-CAM map (layer {g['layer']})",
            f"{empty['unpruned']} (parent), {empty['pruned']} (pruned) of {g['pruned']['windows']}",
            _met(max(empty.values()) == 0),
        ],
        [
            f"detector: ≥ {TARGET_DETECTED:.0f} % of faults detected on fresh flights",
            f"{rate:.1f} %",
            _met(rate >= TARGET_DETECTED),
        ],
        [
            f"detector: median delay ≤ {TARGET_DELAY_S:.0f} s",
            f"{_span(best.median_delay_s)} s per flight",
            _met(bool((best.median_delay_s <= TARGET_DELAY_S).all())),
        ],
        [
            f"detector: ≤ {TARGET_ALARMS:.0f} false alarm per fault-free flight hour",
            f"{alarms:.1f}",
            _met(alarms <= TARGET_ALARMS),
        ],
    ]
    return [
        "The product's targets against the committed reports:",
        "",
        *_table(["target", "measured", ""], rows),
        "",
        profile_caveat(r),
    ]


def fault_cases(r: Reports) -> list[str]:
    """The ten classes: no fault and Table 3's nine fault cases (aerofdc.data.faults)."""
    rows = [["0", CLASS_NAMES[0], "–", "none: noise and turbulence only"]]
    rows += [
        [str(c), CLASS_NAMES[c], ", ".join(f.sensors), f.description]
        for c, f in sorted(FAULT_CASES.items())
    ]
    return _table(["case", "class", "sensors", "fault (paper Table 3)"], rows)


BLOCKS: dict[str, Callable[[Reports], list[str]]] = {
    f.__name__: f
    for f in (
        table4,
        table5,
        gradcam,
        detector,
        generalization,
        detector_flights,
        tuning,
        fidelity,
        pareto,
        deploy,
        deploy_summary,
        per_class,
        ablation,
        targets,
        fault_cases,
    )
}


def _check_markers(text: str, page: Path) -> None:
    """Every opening marker names a known block and is closed before the next one opens."""
    open_name: str | None = None
    for m in _MARKER.finditer(text):
        closing, name = m.group(1) == "/", m.group(2)
        if name not in BLOCKS:
            raise InputError(f"{page}: unknown block results:{name}; known: {', '.join(BLOCKS)}")
        if closing and open_name != name:
            raise InputError(f"{page}: <!-- /results:{name} --> closes no open block")
        if not closing and open_name is not None:
            raise InputError(
                f"{page}: results:{open_name}: no closing <!-- /results:{open_name} -->"
            )
        open_name = None if closing else name
    if open_name is not None:
        raise InputError(f"{page}: results:{open_name}: no closing <!-- /results:{open_name} -->")


def render(text: str, page: Path, reports: Reports, cache: dict[str, str]) -> tuple[str, list[str]]:
    """`text` with every block rendered from `reports`, and the names of the blocks that
    changed (`cache` keeps each block's text across pages)."""
    _check_markers(text, page)
    stale: list[str] = []

    def fill(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in cache:
            cache[name] = "\n".join(BLOCKS[name](reports)) + "\n"
        if m.group("body") != cache[name]:
            stale.append(name)
        return f"<!-- results:{name} -->\n{cache[name]}<!-- /results:{name} -->"

    return _BLOCK.sub(fill, text), stale


def default_pages(root: Path = Path(".")) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Rewrite the result blocks of README.md and docs/*.md from reports/."
    )
    parser.add_argument("pages", nargs="*", type=Path, help="default: README.md docs/*.md")
    parser.add_argument("--reports", type=Path, default=Path("reports"))
    parser.add_argument(
        "--check", action="store_true", help="change nothing; exit 1 if a block is stale"
    )
    args = parser.parse_args(argv)
    return progress.command("results", lambda: rewrite(args.pages, args.reports, args.check))


def rewrite(pages: list[Path], reports_dir: Path, check: bool) -> int:
    """Render every page's result blocks from `reports_dir` and write those that changed (with
    `check`, write nothing): 1 when `check` found a stale block, else 0."""
    reports = Reports(reports_dir)
    cache: dict[str, str] = {}
    changed: dict[Path, tuple[str, list[str]]] = {}
    for page in pages or default_pages():
        if not page.is_file():
            raise InputError(f"{page}: no such page")
        text, stale = render(page.read_text(), page, reports, cache)
        if stale:
            changed[page] = (text, stale)
    for page, (text, stale) in changed.items():
        blocks = ", ".join(f"results:{name}" for name in stale)
        if check:
            log.warning("%s: stale block(s) %s; run `make results`", page, blocks)
        else:
            write_text(page, text)
            log.info("%s: rewrote %s", page, blocks)
    return 1 if check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
