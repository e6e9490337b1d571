"""The gradcam stage's report: reports/gradcam_scores.md from the summary of
aerofdc.explain.relevance."""

from __future__ import annotations

import pandas as pd

from aerofdc.explain.relevance import ALL
from aerofdc.report.markdown import table

LAYER_HEADER = (
    *("layer", "net", "windows", "relevance mass", "uniform", "pointing", "uniform"),
    *("faulty-sensor rows", "uniform"),
)
CLASS_HEADER = (
    *("class", "net", "windows", "relevance mass", "uniform", "pointing"),
    *("faulty-sensor rows", "uniform"),
)
SCORES_NOTE = (
    "All fault classes, per layer (relevance mass = share of the CAM inside the fault region; "
    "pointing = share of maps whose maximum lies inside it; uniform = the region's area share):"
)


def _resolution(resolving: int | None) -> str:
    if resolving:
        return (
            " A sensor row is one pixel row of the inflated image; the deepest listed layer "
            f"whose map resolves it is layer {resolving} (deeper maps pool 2^b x 2^b pixels per "
            "cell)."
        )
    return (
        " No listed layer's map resolves one sensor row (only layers 1 and 2 keep full resolution)."
    )


def _empty(net: str, spread: float) -> str:
    return (
        f"**{net}: every map is empty.** Its class scores do not vary over these windows "
        f"(largest standard deviation of a logit: {spread:.2g}), so every gradient is zero and "
        "there is nothing to explain; a net that has not learned the faults cannot look at them."
    )


def markdown(summary: pd.DataFrame, header: str, last: int, resolving: int | None) -> str:
    """The scores of every layer over all fault classes, then of layer `last` per class."""
    overall = summary[summary["class"] == ALL]
    layer_rows = [
        [str(r.layer), r.net, str(r.windows), f"{r.relevance_mass:.3f}", f"{r.uniform:.3f}"]
        + [f"{r.pointing:.3f}", f"{r.uniform:.3f}", f"{r.sensor_mass:.3f}"]
        + [f"{r.sensor_uniform:.3f}"]
        for r in overall.sort_values(["layer", "net"]).itertuples()
    ]
    per_class = summary[(summary["class"] != ALL) & (summary.layer == last)]
    class_rows = [  # by name: "class" is not a namedtuple field
        [r["class"], r["net"], str(r["windows"]), f"{r['relevance_mass']:.3f}"]
        + [f"{r['uniform']:.3f}", f"{r['pointing']:.3f}", f"{r['sensor_mass']:.3f}"]
        + [f"{r['sensor_uniform']:.3f}"]
        for r in per_class.to_dict("records")
    ]
    empty = overall[overall.empty_maps == overall.windows].drop_duplicates("net")
    lines = [header + _resolution(resolving), "", SCORES_NOTE, ""]
    lines += table(LAYER_HEADER, layer_rows)
    for r in empty.itertuples():
        lines += ["", _empty(r.net, r.output_spread)]
    lines += ["", f"Layer {last}, per class:", "", *table(CLASS_HEADER, class_rows)]
    return "\n".join(lines) + "\n"
