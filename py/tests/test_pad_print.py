"""`quadd pad` prints the configured pad at 1:1: OpenCV-Python's own ArUco detector (not the
project's code) finds every configured id in the PNG, each marker as wide in pixels as its
`size_m` at the dpi, and the markers where the `[pad]` section puts them relative to each other."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

ROOT = Path(__file__).resolve().parents[2]
QUADD = ROOT / "target" / "release" / "quadd"
DPI = 200

PADS = {
    "default": ("DICT_4X4_50", [], [(0, 0.32, 0.30, 0.0), (1, 0.08, 0.0, 0.0)]),
    "5x5": (
        "DICT_5X5_100",
        ["[pad]", 'dictionary = "DICT_5X5_100"'],
        [(3, 0.06, 0.05, -0.04), (17, 0.04, -0.03, 0.06)],
    ),
    "apriltag": (
        "DICT_APRILTAG_36h11",
        ["[pad]", 'dictionary = "APRILTAG_36h11"'],
        [(5, 0.05, 0.0, 0.0), (586, 0.07, 0.0, 0.1)],
    ),
}


def _detect(gray: np.ndarray, dictionary: str) -> dict[int, np.ndarray]:
    """id -> corners (4, 2) with sub-pixel refinement; cv2 4.7+ (ArucoDetector) or older."""
    aruco = cv2.aruco
    name = getattr(aruco, dictionary)
    if hasattr(aruco, "ArucoDetector"):
        params = aruco.DetectorParameters()
        params.cornerRefinementMethod = aruco.CORNER_REFINE_SUBPIX
        detector = aruco.ArucoDetector(aruco.getPredefinedDictionary(name), params)
        corners, ids, _ = detector.detectMarkers(gray)
    else:  # OpenCV < 4.7
        params = aruco.DetectorParameters_create()
        params.cornerRefinementMethod = aruco.CORNER_REFINE_SUBPIX
        corners, ids, _ = aruco.detectMarkers(gray, aruco.Dictionary_get(name), parameters=params)
    assert ids is not None, "no marker found"
    found: dict[int, np.ndarray] = {}
    for i, c in zip(ids.ravel().tolist(), corners):
        assert i not in found, f"id {i} found twice"
        found[i] = np.asarray(c, dtype=float).reshape(4, 2)
    return found


@pytest.mark.parametrize("name", sorted(PADS))
def test_quadd_pad_png_is_found_by_opencv_python_at_its_printed_size(
    tmp_path: Path, name: str
) -> None:
    if not QUADD.exists():
        pytest.fail(f"{QUADD} is missing: build it first (make build)")
    dictionary, head, markers = PADS[name]
    # GIVEN a configuration file with the pad (the default pad: no [pad] section at all)
    lines = list(head)
    if head:
        for mid, size, north, east in markers:
            lines += ["[[pad.markers]]", f"id = {mid}", f"size_m = {size}",
                      f"north_m = {north}", f"east_m = {east}"]
    config = tmp_path / "pad.toml"
    config.write_text("\n".join(lines) + "\n")
    out = tmp_path / "x.png"
    # WHEN quadd prints it at 200 dpi
    run = subprocess.run(
        [str(QUADD), "pad", "--config", str(config), "--out", str(out), "--dpi", str(DPI)],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 0, run.stderr
    # THEN OpenCV-Python finds every configured id, each side size_m * dpi / 0.0254 px (±1),
    gray = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert gray is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pad.toml", "x.png"], "no temporary file"
    found = _detect(gray, dictionary)
    assert sorted(found) == sorted(m[0] for m in markers)
    ppm = DPI / 0.0254
    centres = {}
    for mid, size, north, east in markers:
        c = found[mid]
        sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
        assert np.all(np.abs(sides - size * ppm) <= 1.0), (mid, sides, size * ppm)
        # upright: ArUco's first corner is the printed marker's top-left (pad north is up)
        centre = c.mean(axis=0)
        assert c[0][0] < centre[0] and c[0][1] < centre[1], (mid, c)
        centres[mid] = (centre, north, east)
    # AND the markers sit where the pad puts them relative to each other (east right, north up).
    (ca, na, ea), (cb, nb, eb) = (centres[m[0]] for m in markers)
    expected = np.array([(eb - ea) * ppm, -(nb - na) * ppm])
    assert np.all(np.abs((cb - ca) - expected) <= 1.5), (cb - ca, expected)


def test_quadd_pad_refuses_an_unknown_extension_and_a_bad_dpi(tmp_path: Path) -> None:
    if not QUADD.exists():
        pytest.fail(f"{QUADD} is missing: build it first (make build)")
    for args, what in [
        (["--out", str(tmp_path / "x.jpg")], ".svg, .pdf or .png"),
        (["--out", str(tmp_path / "x.png"), "--dpi", "50"], "[72, 2400]"),
    ]:
        run = subprocess.run([str(QUADD), "pad", *args], capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, run.stderr
        assert what in run.stderr
    assert list(tmp_path.iterdir()) == []
