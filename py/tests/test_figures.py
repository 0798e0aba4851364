"""The figures script writes real PNGs of the paper's Figs. 3-5, from checked data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from quadrs import figures  # noqa: E402


def test_figures_write_pngs_with_the_papers_behaviour(tmp_path: Path) -> None:
    traces = figures.main(["--out", str(tmp_path)])
    pngs = sorted(tmp_path.glob("*.png"))
    assert [p.name for p in pngs] == [
        "fig3_example1_attitude_altitude.png",
        "fig4_example2_drift.png",
        "fig5_example3_two_mode.png",
        "landing.png",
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
    assert t5.mode[t5.t >= 8.0].min() == 2
    # Landing: on the marker, gently.
    tl = traces["landing"]
    assert tl.metrics["landed"] and tl.metrics["touchdown"]["error_m"] <= 0.05
