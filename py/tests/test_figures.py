"""The figures script writes real PNGs of the paper's Figs. 3-5, from checked data."""

from __future__ import annotations

from io import BytesIO
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import quadrs  # noqa: E402
from quadrs import figures  # noqa: E402


def test_figures_write_pngs_with_the_papers_behaviour(tmp_path: Path) -> None:
    traces = figures.main(["--out", str(tmp_path), "--mc-n", "4", "--mc-seed", "1"])
    pngs = sorted(tmp_path.glob("*.png"))
    assert [p.name for p in pngs] == [
        "fig3_example1_attitude_altitude.png",
        "fig4_example2_drift.png",
        "fig5_example3_two_mode.png",
        "landing.png",
        "mc_touchdown_error_hist.png",
        "mc_touchdown_scatter.png",
    ]
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, p
    # Fig. 3: attitude converges, altitude held at 10 m.
    t3 = traces["fig3"]
    assert np.max(np.abs(t3.final_state[6:9])) < 1e-3
    assert np.max(np.abs(t3.column("z") + 10.0)) < 1e-3
    # Fig. 4: the pulse makes x drift negative and y positive, and it keeps drifting.
    t4 = traces["fig4"]
    assert t4.final_state[0] < -1.0 and t4.final_state[1] > 1.0
    assert np.all(np.abs(t4.state[t4.t < 5.0, :2]) < 1e-9)
    # Fig. 5: back to the origin after the switch.
    t5 = traces["fig5"]
    assert np.hypot(*t5.final_state[:2]) < 0.01
    assert t5.mode[t5.t > 8.0 + 1e-9].min() == 2
    # Landing: on the marker, gently.
    tl = traces["landing"]
    assert tl.metrics["landed"] and tl.metrics["touchdown"]["error_m"] <= 0.05
    # Monte Carlo: the 4 runs plotted are quadrs.monte_carlo's, and they landed on the pad.
    mc = traces["montecarlo"]
    rows = quadrs.monte_carlo("landing", 4, seed=1, progress=False)
    for k, v in mc.items():
        assert len(v) == 4, k
        np.testing.assert_array_equal(v, np.asarray(rows[k]), err_msg=k)
    assert mc["success"].all()
    np.testing.assert_allclose(np.hypot(mc["touchdown_x"], mc["touchdown_y"]), mc["touchdown_error_m"], rtol=1e-9)
    assert np.all(mc["touchdown_error_m"] <= 0.1)


def test_monte_carlo_figures_mark_what_they_plot(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    calls = []
    real_savefig = plt.Figure.savefig

    def spy(self, fname, *a, **k):
        calls.append((Path(fname).name, self))
        return real_savefig(self, fname, *a, **k)

    plt.Figure.savefig = spy
    try:
        cols = figures.monte_carlo_figures(tmp_path, n=3, seed=2)
    finally:
        plt.Figure.savefig = real_savefig
    by_name = dict(calls)
    scatter = by_name["mc_touchdown_scatter.png"].axes[0]
    # The scatter's points are the touchdowns (east, north) [cm] of the runs that met the mission.
    offsets = np.vstack([c.get_offsets() for c in scatter.collections if len(c.get_offsets())])
    ok = cols["success"].astype(bool)
    np.testing.assert_allclose(np.sort(offsets[:, 0]), np.sort(100 * cols["touchdown_y"][ok]))
    np.testing.assert_allclose(np.sort(offsets[:, 1]), np.sort(100 * cols["touchdown_x"][ok]))
    hist = by_name["mc_touchdown_error_hist.png"].axes[0]
    assert sum(p.get_height() for p in hist.patches) == np.isfinite(cols["touchdown_error_m"]).sum()


def _covered(ax, points: np.ndarray) -> int:
    """How many of ``points`` (data coordinates) the legend of ``ax`` covers on the canvas."""
    ax.figure.draw_without_rendering()
    renderer = ax.figure.canvas.get_renderer()
    box = ax.get_legend().get_window_extent(renderer)
    shown = ax.transData.transform(points)
    inside = (shown[:, 0] >= box.x0) & (shown[:, 0] <= box.x1) & (shown[:, 1] >= box.y0) & (shown[:, 1] <= box.y1)
    return int(inside.sum())


def test_the_landing_legend_covers_no_point_of_the_path() -> None:
    import matplotlib.pyplot as plt

    from quadrs import run_scenario

    for seed in (3, 7):
        tr = run_scenario("landing", seed=seed)
        fig = figures.landing_figure(tr, seed)
        ax = fig.axes[0]
        assert ax.get_title().startswith("Top-down path")
        true_path = tr.state[:, [1, 0]]
        estimate = tr.estimate[tr.marker_visible][:, [1, 0]]
        assert _covered(ax, true_path) == 0, seed
        assert _covered(ax, estimate) == 0, seed
        # The same holds in the saved image (drawn again at the saved resolution).
        fig.savefig(BytesIO(), format="png", dpi=110)
        assert _covered(ax, np.vstack([true_path, estimate])) == 0, seed
        plt.close(fig)


def test_place_legend_goes_below_the_axes_when_every_place_inside_is_covered() -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 4))
    g = np.linspace(0.0, 1.0, 60)
    points = np.array([(x, y) for x in g for y in g])
    ax.plot(points[:, 0], points[:, 1], ".", ms=1, label="points everywhere")
    fig.tight_layout()
    leg = figures.place_legend(ax, points, fontsize=7)
    renderer = fig.canvas.get_renderer()
    assert _covered(ax, points) == 0
    assert leg.get_window_extent(renderer).y1 <= ax.get_window_extent(renderer).y0
    # With one free corner the legend takes it, inside the axes.
    free = points[~((points[:, 0] > 0.55) & (points[:, 1] > 0.7))]
    ax.cla()
    ax.plot(free[:, 0], free[:, 1], ".", ms=1, label="upper right free")
    leg = figures.place_legend(ax, free, fontsize=7)
    assert _covered(ax, free) == 0
    assert ax.get_window_extent(renderer).contains(*leg.get_window_extent(renderer).corners()[0])
    plt.close(fig)
