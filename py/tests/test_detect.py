"""detect_markers through OpenCV on images of the synthetic camera, against the known pose."""

from __future__ import annotations

import numpy as np
import pytest

import quadrs

FX = FY = 525.0
CX, CY = 319.5, 239.5
# Default pad: the 0.32 m marker (id 0) 0.30 m north of the pad origin, the 0.08 m one (id 1)
# at the origin. Default mount: camera x = body y (east), camera y = -body x (south), camera z
# = body z (down), optical centre 5 cm below the centre of mass.


@pytest.mark.parametrize(("north", "east", "height"), [(0.3, 0.0, 1.5), (0.1, -0.2, 1.0), (0.5, 0.3, 2.0)])
def test_large_marker_position_in_the_camera_frame(north: float, east: float, height: float) -> None:
    s = np.zeros(12)
    s[0], s[1], s[2] = north, east, -height
    img = quadrs.render_camera(s, seed=1)
    assert img.shape == (480, 640) and img.dtype == np.uint8
    found = {m["id"]: m for m in quadrs.detect_markers(img, FX, FY, CX, CY, 0.32)}
    assert 0 in found
    m = found[0]
    # Marker centre relative to the camera: NED (0.30 - north, -east, cam height) mapped to the
    # camera axes (x = east, y = -north, z = down).
    cam_z = height - 0.05
    want = np.array([0.0 - east, -(0.30 - north), cam_z])
    rng = np.linalg.norm(want)
    assert np.linalg.norm(m["position"] - want) <= 0.01 * rng + 0.005, (m["position"], want)
    assert m["corners"].shape == (4, 2)
    assert m["reprojection_error_px"] < 1.0


def test_no_marker_on_bare_ground_and_bad_inputs() -> None:
    ground = np.full((480, 640), 110, dtype=np.uint8)
    assert quadrs.detect_markers(ground, FX, FY, CX, CY, 0.32) == []
    with pytest.raises(quadrs.ShapeError, match="uint8"):
        quadrs.detect_markers(ground.astype(np.float64), FX, FY, CX, CY, 0.32)
    with pytest.raises(quadrs.ShapeError, match="2-D"):
        quadrs.detect_markers(np.zeros((4, 4, 3), dtype=np.uint8), FX, FY, CX, CY, 0.32)
    with pytest.raises(quadrs.ParameterError, match="marker_size"):
        quadrs.detect_markers(ground, FX, FY, CX, CY, -1.0)
    with pytest.raises(quadrs.ParameterError, match="dictionary|DICT|4X4_7"):
        quadrs.detect_markers(ground, FX, FY, CX, CY, 0.32, dictionary="4X4_7")
