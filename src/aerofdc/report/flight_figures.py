"""Figures of the flights: a flight's traces (simulate) and an injected fault (inject)."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from aerofdc.data import signals
from aerofdc.report.figure import Figure, save_figure


def plot_flight_trace(table: pd.DataFrame, title: str, path: str | os.PathLike) -> Path:
    """Altitude, airspeed, attitude and alpha/beta over time, so a reader sees how a flight
    flew. `table` is a simulate-stage flight table (true_ columns, h_agl_m)."""
    t = table[signals.TIME_COLUMN].to_numpy() / 60.0
    true = {s.name: table[signals.true_column(s.column)].to_numpy() for s in signals.SIGNALS}
    fig = Figure(figsize=(9, 8), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, table["h_agl_m"].to_numpy(), color="k")
    axes[0].set_ylabel("height above\nground [m]")
    axes[1].plot(t, true["V"], color="k")
    axes[1].set_ylabel("V [m/s]")
    for name, colour in (("theta", "C0"), ("phi", "C1")):
        axes[2].plot(t, true[name], color=colour, label=name)
    heading = axes[2].twinx()
    heading.plot(t, true["psi"], ".", color="C2", ms=1, label="psi")  # dots: no line at 360->0
    heading.set_ylabel("psi [deg]", color="C2")
    axes[2].set_ylabel("attitude [deg]")
    axes[2].legend(loc="upper left", fontsize=8)
    for name, colour in (("alpha", "C3"), ("beta", "C4")):
        axes[3].plot(t, true[name], color=colour, lw=0.8, label=name)
    axes[3].set_ylabel("[deg]")
    axes[3].legend(loc="upper left", fontsize=8)
    axes[3].set_xlabel("time [min]")
    fig.suptitle(title)
    path = Path(path)
    save_figure(fig, path)
    return path


def plot_injection(
    clean: pd.DataFrame,
    faulty: pd.DataFrame,
    faults: pd.DataFrame,
    path: str | os.PathLike,
    minutes: float = 10.0,
) -> Path:
    """Clean (black) and fault-injected (red) V, alpha, beta, q and Gz over the first minutes of
    a flight, with the fault cases shaded (cf. paper Fig. 2)."""
    t = clean[signals.TIME_COLUMN].to_numpy()
    keep = t <= t[0] + minutes * 60
    names = ("V", "alpha", "beta", "q", "Gz")
    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(len(names), 1, sharex=True)
    for ax, name in zip(axes, names, strict=False):
        s = signals.SIGNALS[signals.row(name)]
        ax.plot(t[keep], faulty[s.column].to_numpy()[keep], color="red", lw=0.7)
        ax.plot(t[keep], clean[s.column].to_numpy()[keep], color="black", lw=0.7)
        ax.set_ylabel(f"{name} [{s.unit}]")
        for f in faults.itertuples():
            if f.start_s <= t[keep][-1]:
                ax.axvspan(f.start_s, f.end_s, color="C0", alpha=0.12)
    for f in faults.itertuples():
        if f.start_s <= t[keep][-1]:
            axes[0].text(
                f.start_s,
                1.02,
                f"case {f.case}",
                transform=axes[0].get_xaxis_transform(),
                fontsize=7,
            )
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Fault injection: clean (black) and measured with faults (red); cf. paper Fig. 2")
    path = Path(path)
    save_figure(fig, path)
    return path
