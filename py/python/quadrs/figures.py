"""The paper's figures from the simulator: ``python -m quadrs.figures --out DIR``.

* Fig. 3 — Example 1: attitude recovery from ξ(0) = [π/6, −π/6, 0] at constant altitude.
* Fig. 4 — Example 2: x/y drift caused by the 2 N·m torque pulse (5 s ≤ t < 7 s) in mode 1.
* Fig. 5 — Example 3: the two-mode controller; mode 2 from t = 8 s returns x, y to the origin.

Each ``figN`` function returns the Trace it plotted, so the data behind a figure can be checked.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from .scenarios import Trace, run_scenario


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig3(out: Path) -> Trace:
    """Fig. 3: attitude [rad] and altitude h = −z [m] of Example 1."""
    plt = _plt()
    tr = run_scenario("example1")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, (name, label) in enumerate([("phi", "φ"), ("theta", "θ"), ("psi", "ψ")]):
        a1.plot(tr.t, tr.column(name), label=label)
    a1.set_ylabel("attitude [rad]")
    a1.legend()
    a1.grid(True)
    a1.set_title("Fig. 3 — Example 1: attitude regulation at constant altitude")
    a2.plot(tr.t, -tr.column("z"), color="k")
    a2.set_ylabel("altitude h = −z [m]")
    a2.set_xlabel("time t [s]")
    a2.set_ylim(9.0, 11.0)
    a2.grid(True)
    fig.tight_layout()
    fig.savefig(out / "fig3_example1_attitude_altitude.png", dpi=120)
    plt.close(fig)
    return tr


def fig4(out: Path) -> Trace:
    """Fig. 4: x and y drift [m] of Example 2 (mode 1 only)."""
    plt = _plt()
    tr = run_scenario("example2")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(tr.t, tr.column("x"), label="x")
    ax.plot(tr.t, tr.column("y"), label="y")
    ax.axvspan(5.0, 7.0, color="0.9", label="torque pulse M = [2, 2, 0] N·m")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("position [m]")
    ax.set_title("Fig. 4 — Example 2: drift in x, y during attitude/altitude regulation")
    ax.legend()
    ax.grid(True)
    fig.tight_layout()
    fig.savefig(out / "fig4_example2_drift.png", dpi=120)
    plt.close(fig)
    return tr


def fig5(out: Path) -> Trace:
    """Fig. 5: x and y [m] of Example 3 with the mode-2 switch at t = 8 s."""
    plt = _plt()
    tr = run_scenario("example3")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a1.plot(tr.t, tr.column("x"), label="x")
    a1.plot(tr.t, tr.column("y"), label="y")
    a1.axvspan(5.0, 7.0, color="0.9", label="torque pulse")
    a1.axvline(8.0, color="r", ls="--", label="switch to mode 2")
    a1.set_ylabel("position [m]")
    a1.legend()
    a1.grid(True)
    a1.set_title("Fig. 5 — Example 3: the second mode corrects the drift")
    a2.step(tr.t, tr.mode, where="post", color="k")
    a2.set_yticks([1, 2])
    a2.set_ylabel("mode")
    a2.set_xlabel("time t [s]")
    a2.grid(True)
    fig.tight_layout()
    fig.savefig(out / "fig5_example3_two_mode.png", dpi=120)
    plt.close(fig)
    return tr


FIGURES = {"fig3": fig3, "fig4": fig4, "fig5": fig5}


def main(argv: list[str] | None = None) -> dict[str, Trace]:
    ap = argparse.ArgumentParser(prog="python -m quadrs.figures", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory for the PNG files (created if missing)")
    ap.add_argument("--only", choices=sorted(FIGURES), action="append", help="draw only these figures")
    args = ap.parse_args(argv)
    out = Path(args.out)
    os.makedirs(out, exist_ok=True)
    traces = {}
    for name in args.only or sorted(FIGURES):
        traces[name] = FIGURES[name](out)
    for p in sorted(out.glob("*.png")):
        print(p)
    summary = traces.get("fig3")
    if summary is not None:
        print(f"fig3: final |attitude| = {np.max(np.abs(summary.final_state[6:9])):.2e} rad")
    return traces


if __name__ == "__main__":
    main()
