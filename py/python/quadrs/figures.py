"""The paper's figures from the simulator: ``python -m quadrs.figures --out DIR``.

* Fig. 3 — Example 1: attitude recovery from ξ(0) = [π/6, −π/6, 0] at constant altitude.
* Fig. 4 — Example 2: x/y drift caused by the 2 N·m torque pulse (5 s ≤ t < 7 s) in mode 1.
* Fig. 5 — Example 3: the two-mode controller; mode 2 from t = 8 s returns x, y to the origin.
* Landing — the §6.3 application in simulation: top-down path onto the marker, altitude, mode
  and mission phase, and the estimator's error against truth with its reported 3σ.
* Monte Carlo — ``--mc-n`` seeded landings (default 50, perturbed as
  :func:`quadrs.monte_carlo` perturbs them): the touchdown points on the pad (top-down,
  coloured by touchdown speed, failed runs marked) and the histogram of the touchdown error.
* Wind (``--only wind``, not drawn by default: it is a landing sweep) — touchdown-error p50/p95
  and success rate against the gust peak [m/s], from ``quadrs.sweep``.

Each ``figN`` function returns the Trace it plotted (``monte_carlo_figures`` the per-run rows),
so the data behind a figure can be checked.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

import numpy as np

from .campaigns import monte_carlo, sweep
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


# Legend locations tried inside the axes, in order of preference.
_INSIDE = ("upper right", "upper left", "lower left", "lower right", "center right", "center left", "lower center", "upper center")


def place_legend(ax, points: np.ndarray, **kwargs):
    """A legend of ``ax`` that covers none of ``points`` (N, 2) [data coordinates].

    Tries the corners and edges of the axes in turn and takes the first whose box holds no
    point; when every one would cover some, the legend goes outside, below the axes. The figure
    must be laid out (``tight_layout``) before: the check is made in display coordinates, on the
    figure as drawn.
    """
    fig = ax.figure
    # Lay the figure out as it will be drawn (an equal-aspect axes shrinks its box only then).
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    shown = ax.transData.transform(np.asarray(points, dtype=float))
    for loc in _INSIDE:
        leg = ax.legend(loc=loc, **kwargs)
        box = leg.get_window_extent(renderer).padded(2.0)
        inside = (shown[:, 0] >= box.x0) & (shown[:, 0] <= box.x1) & (shown[:, 1] >= box.y0) & (shown[:, 1] <= box.y1)
        if not inside.any():
            return leg
        leg.remove()
    return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, **kwargs)


def landing_figure(tr: Trace, seed: int):
    """The landing figure of ``tr`` (a ``landing`` Trace): a matplotlib Figure of 4 panels."""
    plt = _plt()
    m = tr.metrics
    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(2, 2, 1)
    ax.plot(tr.state[:, 1], tr.state[:, 0], label="true path")
    ax.plot(tr.estimate[tr.marker_visible, 1], tr.estimate[tr.marker_visible, 0], ".", ms=1, alpha=0.3, label="estimate (marker visible)")
    ax.add_patch(plt.Rectangle((-0.16, 0.30 - 0.16), 0.32, 0.32, fill=False, color="k", label="large marker"))
    ax.add_patch(plt.Rectangle((-0.04, -0.04), 0.08, 0.08, fill=False, color="r", label="small marker (landing point)"))
    td = m.get("touchdown")
    if td:
        ax.plot([td["y"]], [td["x"]], "rx", ms=10, label=f"touchdown ({100 * td['error_m']:.1f} cm, {td['speed']:.2f} m/s)")
    ax.plot([tr.state[0, 1]], [tr.state[0, 0]], "go", label="start")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_aspect("equal")
    ax.set_title("Top-down path (marker-centred NED)")
    ax.grid(True)
    top_down = ax
    ax = fig.add_subplot(2, 2, 2)
    ax.plot(tr.t, -tr.state[:, 2], label="true h = −z")
    ax.plot(tr.t, -tr.estimate[:, 2], "--", label="estimate")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("altitude of the centre of mass [m]")
    ax.legend()
    ax.grid(True)
    ax.set_title("Altitude")
    ax = fig.add_subplot(2, 2, 3)
    ax.step(tr.t, tr.mode, where="post", label="controller mode (1, 2)")
    ax.step(tr.t, tr.phase / 4.0, where="post", alpha=0.6, label="mission phase index / 4")
    ax.plot(tr.t, tr.marker_visible * 0.5, lw=0.8, label="marker visible (0.5)")
    ax.set_xlabel("time t [s]")
    ax.set_yticks([0, 0.5, 1, 2])
    ax.legend(fontsize=7)
    ax.grid(True)
    ax.set_title("Mode, phase and marker")
    ax = fig.add_subplot(2, 2, 4)
    err = tr.estimate[:, :3] - tr.state[:, :3]
    for i, name in enumerate("xyz"):
        ax.plot(tr.t, 100 * err[:, i], lw=0.8, label=f"{name} error")
    ax.plot(tr.t, 300 * tr.estimate_std[:, 0], "k:", lw=0.8, label="±3σ (x)")
    ax.plot(tr.t, -300 * tr.estimate_std[:, 0], "k:", lw=0.8)
    ax.set_ylim(-20, 20)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("estimate − truth [cm]")
    ax.legend(fontsize=7)
    ax.grid(True)
    ax.set_title("Estimator error")
    fig.suptitle(f"Vision-based landing (seed {seed}): landed = {m.get('landed')}")
    fig.tight_layout()
    # The legend of the path goes where it covers no point of the path (true and estimated).
    path = np.vstack([tr.state[:, [1, 0]], tr.estimate[tr.marker_visible][:, [1, 0]]])
    leg = place_legend(top_down, path, fontsize=7)
    if leg.get_bbox_to_anchor() is not top_down.bbox:
        fig.tight_layout()
    return fig


def landing(out: Path, seed: int = 3) -> Trace:
    """The vision landing (seeded): path, altitude, mode/phase, estimator error vs 3σ."""
    plt = _plt()
    tr = run_scenario("landing", seed=seed)
    fig = landing_figure(tr, seed)
    fig.savefig(out / "landing.png", dpi=110)
    plt.close(fig)
    return tr


# Side of the small marker the vehicle lands on [m] (centred on the pad's origin).
_SMALL_MARKER = 0.08


def monte_carlo_figures(out: Path, n: int = 50, seed: int = 0) -> dict[str, np.ndarray]:
    """Monte Carlo of ``n`` landings from ``seed``: touchdown scatter and error histogram.

    Writes ``mc_touchdown_scatter.png`` (touchdown x north / y east relative to the pad [cm],
    coloured by touchdown speed [m/s]; runs that did not meet the mission marked ×) and
    ``mc_touchdown_error_hist.png`` (touchdown error [cm] with its median and 95th percentile).
    Returns the per-run columns plotted (``touchdown_x``, ``touchdown_y``,
    ``touchdown_error_m``, ``touchdown_speed``, ``success``) as numpy arrays.
    """
    plt = _plt()
    rows = monte_carlo("landing", n, seed=seed, progress=False)
    cols = {k: np.asarray(rows[k]) for k in ("touchdown_x", "touchdown_y", "touchdown_error_m", "touchdown_speed", "success")}
    x, y, err, speed = cols["touchdown_x"], cols["touchdown_y"], cols["touchdown_error_m"], cols["touchdown_speed"]
    ok = cols["success"].astype(bool)
    seen = np.isfinite(x) & np.isfinite(y)

    fig, ax = plt.subplots(figsize=(7, 6))
    cm_x, cm_y = 100.0 * x, 100.0 * y
    h = 100.0 * _SMALL_MARKER / 2
    ax.add_patch(plt.Rectangle((-h, -h), 2 * h, 2 * h, fill=False, color="r", label="small marker (landing point)"))
    good = seen & ok
    sc = ax.scatter(cm_y[good], cm_x[good], c=speed[good], cmap="viridis", s=18, label=f"touchdown ({good.sum()} met the mission)")
    if (seen & ~ok).any():
        ax.plot(cm_y[seen & ~ok], cm_x[seen & ~ok], "rx", ms=7, label=f"touchdown, mission not met ({(seen & ~ok).sum()})")
    fig.colorbar(sc, ax=ax, label="touchdown speed [m/s]", shrink=0.8)
    ax.set_aspect("equal")
    reach = float(np.max(np.abs(np.concatenate([cm_x[seen], cm_y[seen]])))) if seen.any() else 0.0
    lim = max(1.5 * h, 1.15 * reach)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("east y [cm]")
    ax.set_ylabel("north x [cm]")
    ax.grid(True)
    ax.set_title(f"Monte Carlo landing: {n} runs from seed {seed}\n{n - seen.sum()} without touchdown")
    fig.tight_layout()
    points = np.column_stack([cm_y[seen], cm_x[seen]]) if seen.any() else np.zeros((0, 2))
    place_legend(ax, points, fontsize=7)
    fig.savefig(out / "mc_touchdown_scatter.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    e = 100.0 * err[np.isfinite(err)]
    if e.size:
        ax.hist(e, bins=max(5, min(30, e.size // 2)), color="C0", edgecolor="k")
        med, p95 = np.median(e), np.percentile(e, 95)
        ax.axvline(med, color="k", ls="--", label=f"median {med:.1f} cm")
        ax.axvline(p95, color="r", ls=":", label=f"95th percentile {p95:.1f} cm")
        ax.legend()
    ax.set_xlabel("touchdown error |(x, y)| [cm]")
    ax.set_ylabel("runs")
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"Touchdown error over {e.size} landings")
    ax.grid(True)
    fig.tight_layout()
    fig.savefig(out / "mc_touchdown_error_hist.png", dpi=110)
    plt.close(fig)
    return cols


FIGURES = {"fig3": fig3, "fig4": fig4, "fig5": fig5, "landing": landing, "montecarlo": monte_carlo_figures}


def wind_stats(df: Any, by: str = "gust_peak") -> Any:
    """Per value of ``by`` in a landing sweep's DataFrame: ``runs``, ``touchdowns`` (runs that
    touched down), ``success_rate`` (landed on the marker, over all runs), and the touchdown
    error's ``p50_m`` and ``p95_m`` [m] over the runs that touched down (NaN if none did)."""
    import pandas as pd

    rows = []
    for value, g in df.groupby(by, sort=True):
        err = g["touchdown_error_m"].to_numpy(dtype=float)
        err = err[np.isfinite(err)]
        rows.append(
            {
                by: value,
                "runs": len(g),
                "touchdowns": len(err),
                "success_rate": float(g["success"].mean()),
                "p50_m": float(np.percentile(err, 50)) if len(err) else float("nan"),
                "p95_m": float(np.percentile(err, 95)) if len(err) else float("nan"),
            }
        )
    return pd.DataFrame(rows)


def wind_figure(stats: Any, n: int, seed: int, camera: str = "rendered"):
    """Touchdown error p50/p95 [cm] and success rate [%] against the gust peak [m/s], from
    :func:`wind_stats`: a matplotlib Figure (``camera`` names the simulated camera in the
    title)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    g = stats["gust_peak"].to_numpy(dtype=float)
    a1.plot(g, 100.0 * stats["p50_m"], "o-", label="p50")
    a1.plot(g, 100.0 * stats["p95_m"], "s--", label="p95")
    a1.set_ylabel("touchdown error [cm]")
    a1.set_title(f"Vision landing against wind: {n} seeded runs per gust peak (seed {seed}, {camera} camera)")
    a1.legend()
    a1.grid(True)
    a2.plot(g, 100.0 * stats["success_rate"], "o-", color="k")
    a2.set_ylabel("success rate [%]")
    a2.set_ylim(-5, 105)
    a2.set_xlabel("gust peak [m/s]")
    a2.grid(True)
    fig.tight_layout()
    return fig


def wind(
    out: Path,
    n: int = 20,
    seed: int = 0,
    gust_peaks: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0),
    executor: Any = None,
    **overrides: Any,
) -> Any:
    """The wind figure: a ``landing`` sweep over ``gust_peaks`` [m/s], ``n`` runs each (run
    ``i`` seeded from ``(seed, i)`` at every peak); writes ``wind.png`` and returns
    :func:`wind_stats` of the sweep (its DataFrame in ``.attrs["sweep"]``)."""
    plt = _plt()
    df = sweep("landing", {"gust_peak": list(gust_peaks)}, n=n, seed=seed, executor=executor, **overrides)
    stats = wind_stats(df)
    stats.attrs["sweep"] = df
    fig = wind_figure(stats, n, seed, overrides.get("camera", "rendered"))
    fig.savefig(out / "wind.png", dpi=110)
    plt.close(fig)
    return stats


#: Figures drawn only when asked for with ``--only`` (they run campaigns).
CAMPAIGN_FIGURES = {"wind": wind}


def _wind_main(
    out: Path, n: int, seed: int, peaks: tuple[float, ...], dask_workers: int, camera: str = "rendered"
) -> Any:
    """``--only wind``: the sweep (on a local Dask cluster if asked) and its table on stdout."""
    if dask_workers > 0:
        from dask.distributed import Client, LocalCluster

        with LocalCluster(n_workers=dask_workers, processes=True, threads_per_worker=1, dashboard_address=":0") as cluster:
            with Client(cluster) as client:
                stats = wind(out, n=n, seed=seed, gust_peaks=peaks, executor=client, camera=camera)
    else:
        stats = wind(out, n=n, seed=seed, gust_peaks=peaks, camera=camera)
    print(f"wind: landing, n = {n} per gust peak, seed {seed}, {camera} camera")
    print(stats.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    return stats


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(prog="python -m quadrs.figures", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory for the PNG files (created if missing)")
    ap.add_argument(
        "--only", choices=sorted(FIGURES) + sorted(CAMPAIGN_FIGURES), action="append", help="draw only these figures"
    )
    ap.add_argument("--mc-n", type=int, default=50, help="landings of the Monte Carlo figures (default 50)")
    ap.add_argument("--mc-seed", type=int, default=0, help="seed of the Monte Carlo figures (default 0)")
    ap.add_argument("--n", type=int, default=20, help="wind: runs per gust peak (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="wind: campaign seed (default 0)")
    ap.add_argument(
        "--gust-peaks", default="0,1,2,3,4", help="wind: comma-separated gust peaks [m/s] (default 0,1,2,3,4)"
    )
    ap.add_argument(
        "--dask-workers",
        type=int,
        default=0,
        help="wind: run the sweep on a local Dask cluster of this many worker processes (default: in process)",
    )
    ap.add_argument(
        "--camera",
        choices=("rendered", "projected"),
        default="rendered",
        help="wind: the simulated camera (default rendered; projected is the fitted corner model, ~40-55x cheaper per landing)",
    )
    args = ap.parse_args(argv)
    if args.mc_n < 1:
        ap.error("--mc-n must be >= 1")
    out = Path(args.out)
    os.makedirs(out, exist_ok=True)
    traces: dict[str, Any] = {}
    for name in args.only or sorted(FIGURES):
        if name in CAMPAIGN_FIGURES:
            peaks = tuple(float(g) for g in args.gust_peaks.split(","))
            traces[name] = _wind_main(out, args.n, args.seed, peaks, args.dask_workers, args.camera)
        elif name == "montecarlo":
            traces[name] = monte_carlo_figures(out, n=args.mc_n, seed=args.mc_seed)
        else:
            traces[name] = FIGURES[name](out)
    for p in sorted(out.glob("*.png")):
        print(p)
    summary = traces.get("fig3")
    if summary is not None:
        print(f"fig3: final |attitude| = {np.max(np.abs(summary.final_state[6:9])):.2e} rad")
    return traces


if __name__ == "__main__":
    main()
