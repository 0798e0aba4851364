"""detect_markers on frames rendered by OpenCV-Python alone (not quadrs' renderer), against the
true pose and against OpenCV's own best detector configuration on the same frames.

The frames come from ``py/bench/bench_detector_opencv.py`` (its module docs: a 20 cm DICT_4X4_50
marker, 640×480, f = 520 px, noise σ 2 DN, tilt ≤ 15°), here at 2.5 m, the far end of the
accuracy budget, with seeds below 100 (the benchmark's default seed is 9100).
"""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

import quadrs

cv2 = pytest.importorskip("cv2")

_BENCH = pathlib.Path(__file__).resolve().parents[1] / "bench" / "bench_detector_opencv.py"
_spec = importlib.util.spec_from_file_location("bench_detector_opencv", _BENCH)
assert _spec is not None and _spec.loader is not None
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

RANGE_M = 2.5
BOUND_MM = 10.0 * RANGE_M + 5.0  # 1 % of range + 5 mm
POSES = 12
SEED = 26


@pytest.fixture(scope="module")
def frames() -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """(true marker centre in the camera frame [m], image) per rendering, same poses in each."""
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    kinds = ("point", "area", "blur", "motion")
    for kind, _, t, img in bench.frames(SEED, POSES, kinds=kinds, ranges=(RANGE_M,)):
        out.setdefault(kind, []).append((t, img))
    return out


def quadrs_positions(fr: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray | None]:
    return [bench.quadrs_pose(quadrs, img)[0] for _, img in fr]


@pytest.mark.parametrize("kind", ["area", "blur", "point", "motion"])
def test_pose_error_within_the_bound_at_2_5_m(frames, kind: str) -> None:
    # GIVEN 12 poses at 2.5 m (tilt ≤ 15°) rendered by OpenCV's warpPerspective
    fr = frames[kind]
    # WHEN quadrs detects the marker in each
    est = quadrs_positions(fr)
    # THEN every frame gives the marker centre within 1 % of range + 5 mm
    err = bench.errors_mm(est, [t for t, _ in fr])
    assert np.all(err <= BOUND_MM), f"{kind}: errors {np.round(err, 1)} mm, bound {BOUND_MM} mm"


@pytest.mark.parametrize("kind", ["area", "blur"])
def test_no_depth_bias(frames, kind: str) -> None:
    # GIVEN the same frames; WHEN detected; THEN the range is unbiased: the mean relative range
    # error is within ±0.2 % (corners biased inward by a corner window gave +1.4 % here)
    fr = frames[kind]
    est = quadrs_positions(fr)
    assert all(p is not None for p in est)
    rel = [np.linalg.norm(p) / np.linalg.norm(t) - 1.0 for p, (t, _) in zip(est, fr)]
    assert abs(float(np.mean(rel))) <= 0.002, f"{kind}: range errors {np.round(100 * np.array(rel), 2)} %"


@pytest.mark.parametrize("kind", ["area", "blur"])
def test_median_error_not_above_opencv_apriltag_refinement(frames, kind: str) -> None:
    # GIVEN the same frames; WHEN detected by quadrs and by OpenCV's ArucoDetector with
    # CORNER_REFINE_APRILTAG + solvePnP(IPPE_SQUARE)
    fr = frames[kind]
    truth = [t for t, _ in fr]
    ours = bench.errors_mm(quadrs_positions(fr), truth)
    det = bench.opencv_detector(cv2.aruco.CORNER_REFINE_APRILTAG)
    theirs = bench.errors_mm([bench.opencv_pose(det, img)[0] for _, img in fr], truth)
    # THEN quadrs' median error is no larger than OpenCV's
    assert np.median(ours) <= np.median(theirs), (
        f"{kind}: quadrs median {np.median(ours):.2f} mm, OpenCV APRILTAG {np.median(theirs):.2f} mm"
    )
