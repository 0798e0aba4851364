"""Marker pose accuracy on images quadrs did not render: quadrs against OpenCV-Python's detector.

    python py/bench/bench_detector_opencv.py [--build before=OLD/py/python --build after=py/python]
        [--poses 12] [--seed 9100] [--json FILE]

Frames are rendered with OpenCV-Python and numpy alone (never quadrs' renderer): a 20 cm
``DICT_4X4_50`` marker (id 7) with a one-cell white quiet zone on a mid-grey ground, seen by an
undistorted 640×480 pinhole camera with f = 520 px and the principal point at the image centre
(OpenCV convention: pixel centres at integer coordinates), at range 0.4, 1, 1.5 and 2.5 m, tilted
by up to 15° about a random axis, at a random yaw and a random place in the view. Renderings:

* ``point``  — ``warpPerspective`` of a 1000 px texture straight to 640×480 (each pixel samples the
  texture at its centre: no pre-filter, aliased);
* ``area``   — warped at 4× (``K`` scaled about the pixel-centre convention), then ``INTER_AREA``;
* ``blur``   — ``area`` + Gaussian blur σ 0.8 px;
* ``jpeg``   — ``area`` encoded as JPEG quality 60 and decoded;
* ``noisy``  — ``area`` with noise σ 6 DN instead of 2;
* ``motion`` — ``area`` convolved with a 5 px linear streak in a random direction (centred, so the
  streak's mean is the mid-exposure pose).

All get Gaussian noise σ 2 DN (``noisy``: 6 DN) and are rounded to 8 bits. On the same images it
runs ``quadrs.detect_markers`` of each build (each in its own interpreter, ``PYTHONPATH`` = the
build's package directory) and OpenCV's ``cv2.aruco.ArucoDetector`` with CORNER_REFINE_APRILTAG
and CORNER_REFINE_SUBPIX, each followed by ``cv2.solvePnP(SOLVEPNP_IPPE_SQUARE)`` on the object
points (−h, h), (h, h), (h, −h), (−h, −h). The error is the distance between the estimated and
the true marker centre in the camera frame [mm]; the bound is 1 % of range + 5 mm. A missed frame
counts as an infinite error. Per-frame times are the median wall time of one detection call
(quadrs: the whole ``detect_markers`` call, pose included).

Without ``--build`` it runs the ``quadrs`` importable here as the one build ``quadrs``. The
default seed (9100) is not used by the tests (``py/tests/test_detect_opencv_renders.py`` uses
seeds below 100).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

import cv2
import numpy as np

W, H = 640, 480
F = 520.0
CX, CY = (W - 1) / 2.0, (H - 1) / 2.0
MARKER_M = 0.20
MARKER_ID = 7
RENDERINGS = ("point", "area", "blur", "jpeg", "noisy", "motion")
RANGES = (0.4, 1.0, 1.5, 2.5)
TEX_CELLS = 8  # 4×4 bits + 1-cell black border each side = 6 cells, + 1-cell white zone each side
TEX_PX = 1000  # texture side (8 cells of 125 px)
BLACK, WHITE, GROUND = 25.0, 215.0, 120.0


def camera_matrix(scale: int = 1) -> np.ndarray:
    """Intrinsics of the camera rendered at `scale`× resolution. Pixel x of the 1× image covers
    [x − ½, x + ½]; at `scale` s that span is s pixels, and 1× coordinate u is s·(u + ½) − ½ there
    (so INTER_AREA's s × s block means land on the 1× pixel centres)."""
    c = lambda v: scale * (v + 0.5) - 0.5  # noqa: E731
    return np.array([[F * scale, 0, c(CX)], [0, F * scale, c(CY)], [0, 0, 1.0]])


def texture() -> np.ndarray:
    """The marker with its white quiet zone, `TEX_PX` square, float grey levels."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    cell = TEX_PX // TEX_CELLS
    m = cv2.aruco.generateImageMarker(d, MARKER_ID, 6 * cell, borderBits=1)
    t = np.full((TEX_PX, TEX_PX), 255, np.uint8)
    t[cell : cell + 6 * cell, cell : cell + 6 * cell] = m
    return np.where(t > 127, WHITE, BLACK).astype(np.float32)


def tex_to_marker() -> np.ndarray:
    """Texture pixel (u, v, 1) → marker plane (x right, y up, 1) [m], pixel centres at integers:
    the marker (the black square) spans texture pixels [cell − ½, 7·cell − ½]."""
    cell = TEX_PX // TEX_CELLS
    s = MARKER_M / (6 * cell)  # m per texture pixel
    # x = (u + ½ − cell) s − h,  y = h − (v + ½ − cell) s
    h = MARKER_M / 2
    return np.array([[s, 0, (0.5 - cell) * s - h], [0, -s, h - (0.5 - cell) * s], [0, 0, 1.0]])


def rodrigues(axis: np.ndarray, ang: float) -> np.ndarray:
    r, _ = cv2.Rodrigues((axis / np.linalg.norm(axis) * ang).reshape(3, 1))
    return r


def random_pose(rng: np.random.Generator, range_m: float) -> tuple[np.ndarray, np.ndarray]:
    """R (marker → camera), t (marker centre in the camera frame) [m]: the marker faces the
    camera (its z axis towards −z_cam), tilted ≤ 15°, random yaw, fully in view with a margin."""
    k = camera_matrix()
    h = MARKER_M / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    for _ in range(1000):
        yaw = rng.uniform(-np.pi, np.pi)
        tilt = np.deg2rad(rng.uniform(0.0, 15.0))
        ax = rng.normal(size=3)
        ax[2] = 0.0
        # Facing the camera: marker x = cam x, marker y = −cam y, marker z = −cam z.
        r = rodrigues(ax, tilt) @ np.diag([1.0, -1.0, -1.0]) @ rodrigues(np.array([0, 0, 1.0]), yaw)
        d = np.array([rng.uniform(-0.6, 0.6) * CX / F, rng.uniform(-0.6, 0.6) * CY / F, 1.0])
        t = d / np.linalg.norm(d) * range_m
        p = (r @ obj.T).T + t
        uv = (k @ p.T).T
        uv = uv[:, :2] / uv[:, 2:]
        m = 0.08 * np.min(np.linalg.norm(uv - np.roll(uv, 1, 0), axis=1)) + 4
        u, v = uv[:, 0], uv[:, 1]
        if np.all(u > m) and np.all(u < W - 1 - m) and np.all(v > m) and np.all(v < H - 1 - m):
            return r, t
    raise RuntimeError(f"no pose in view at {range_m} m")


def warp(tex: np.ndarray, r: np.ndarray, t: np.ndarray, scale: int) -> np.ndarray:
    k = camera_matrix(scale)
    hom = k @ np.column_stack([r[:, 0], r[:, 1], t]) @ tex_to_marker()
    return cv2.warpPerspective(
        tex, hom, (W * scale, H * scale), flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT, borderValue=GROUND,
    )


def render(
    kind: str, tex: np.ndarray, r: np.ndarray, t: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """One 8-bit frame of rendering `kind` (module docs)."""
    if kind == "point":
        img = warp(tex, r, t, 1)
    else:
        img = cv2.resize(warp(tex, r, t, 4), (W, H), interpolation=cv2.INTER_AREA)
    if kind == "blur":
        img = cv2.GaussianBlur(img, (0, 0), 0.8)
    if kind == "motion":
        n = 5
        ker = np.zeros((n, n), np.float32)
        a = rng.uniform(0, np.pi)
        for s in np.linspace(-(n - 1) / 2, (n - 1) / 2, 4 * n):
            x, y = (n - 1) / 2 + s * np.cos(a), (n - 1) / 2 + s * np.sin(a)
            x0, y0 = int(np.floor(x)), int(np.floor(y))
            fx, fy = x - x0, y - y0
            taps = ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy))
            for dx, dy, wgt in taps:
                if 0 <= x0 + dx < n and 0 <= y0 + dy < n:
                    ker[y0 + dy, x0 + dx] += wgt
        ker /= ker.sum()
        img = cv2.filter2D(img, -1, ker, borderType=cv2.BORDER_REPLICATE)
    sigma = 6.0 if kind == "noisy" else 2.0
    img = np.clip(np.rint(img + rng.normal(0.0, sigma, img.shape)), 0, 255).astype(np.uint8)
    if kind == "jpeg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 60])
        assert ok
        img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return img


def frames(seed: int, poses: int, kinds=RENDERINGS, ranges=RANGES):
    """(kind, range, truth t [m], image) for every rendering × range × pose, deterministic in
    `seed`; every rendering sees the same poses."""
    tex = texture()
    out = []
    for ri, rg in enumerate(ranges):
        prng = np.random.default_rng([seed, ri])
        ps = [random_pose(prng, rg) for _ in range(poses)]
        for ki, kind in enumerate(kinds):
            nrng = np.random.default_rng([seed, ri, ki + 1])
            for r, t in ps:
                out.append((kind, rg, t, render(kind, tex, r, t, nrng)))
    return out


def opencv_detector(refine: int) -> Any:
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = refine
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), p)


def opencv_pose(det: Any, img: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Marker centre [m] from OpenCV's detector + IPPE-square, and the call's wall time [s]."""
    h = MARKER_M / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
    t0 = time.perf_counter()
    corners, ids, _ = det.detectMarkers(img)
    pos = None
    if ids is not None:
        for c, i in zip(corners, ids.ravel()):
            if i == MARKER_ID:
                img_pts = c.reshape(4, 2).astype(np.float64)
                ok, _, tv = cv2.solvePnP(obj, img_pts, camera_matrix(), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
                if ok:
                    pos = tv.ravel()
                break
    return pos, time.perf_counter() - t0


def quadrs_pose(quadrs: Any, img: np.ndarray) -> tuple[np.ndarray | None, float]:
    t0 = time.perf_counter()
    ms = quadrs.detect_markers(img, F, F, CX, CY, MARKER_M, "4X4_50")
    dt = time.perf_counter() - t0
    for m in ms:
        if m["id"] == MARKER_ID:
            return np.asarray(m["position"]), dt
    return None, dt


CHILD = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import bench_detector_opencv as b
import quadrs
d = np.load(sys.argv[2])
res = []
for img in d["images"]:
    p, dt = b.quadrs_pose(quadrs, img)
    res.append({"pos": None if p is None else p.tolist(), "dt": dt})
json.dump({"module": quadrs.__file__, "res": res}, open(sys.argv[3], "w"))
"""


def run_build(path: str, images: np.ndarray) -> tuple[str, list[dict[str, Any]]]:
    with tempfile.TemporaryDirectory() as td:
        npz, out = os.path.join(td, "img.npz"), os.path.join(td, "out.json")
        np.savez(npz, images=images)
        env = dict(os.environ, PYTHONPATH=os.path.abspath(path))
        here = os.path.dirname(os.path.abspath(__file__))
        subprocess.run([sys.executable, "-c", CHILD, here, npz, out], env=env, check=True)
        with open(out) as f:
            r = json.load(f)
    return r["module"], r["res"]


def errors_mm(pos: list[np.ndarray | None], truth: list[np.ndarray]) -> np.ndarray:
    return np.array(
        [np.inf if p is None else 1e3 * float(np.linalg.norm(np.asarray(p) - t)) for p, t in zip(pos, truth)]
    )


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--build", action="append", default=[], help="NAME=PYTHONPATH (repeatable)")
    ap.add_argument("--poses", type=int, default=12, help="poses per range (default 12)")
    ap.add_argument("--seed", type=int, default=9100)
    ap.add_argument("--json", help="write the figures here too")
    args = ap.parse_args()
    load0 = open("/proc/loadavg").read().split()[:3]
    fr = frames(args.seed, args.poses)
    images = np.stack([f[3] for f in fr])
    truth = [f[2] for f in fr]
    pos: dict[str, list[Any]] = {}
    times: dict[str, list[float]] = {}
    modules: dict[str, str] = {}
    if args.build:
        for name, path in (b.split("=", 1) for b in args.build):
            modules[name], res = run_build(path, images)
            pos[name] = [r["pos"] for r in res]
            times[name] = [r["dt"] for r in res]
    else:
        import quadrs

        modules["quadrs"] = quadrs.__file__
        rs = [quadrs_pose(quadrs, im) for im in images]
        pos["quadrs"], times["quadrs"] = [r[0] for r in rs], [r[1] for r in rs]
    for name, refine in (
        ("opencv_apriltag", cv2.aruco.CORNER_REFINE_APRILTAG),
        ("opencv_subpix", cv2.aruco.CORNER_REFINE_SUBPIX),
    ):
        det = opencv_detector(refine)
        rs = [opencv_pose(det, im) for im in images]
        pos[name], times[name] = [r[0] for r in rs], [r[1] for r in rs]
    load1 = open("/proc/loadavg").read().split()[:3]
    err = {k: errors_mm(v, truth) for k, v in pos.items()}
    names = list(pos)
    print(f"seed {args.seed}, {args.poses} poses per range and rendering; OpenCV {cv2.__version__}")
    for k, m in modules.items():
        print(f"  {k}: {m}")
    print(f"load average before {' '.join(load0)}, after {' '.join(load1)}\n")
    print("error = |estimated − true marker centre| [mm], median / max; bound = 1 % of range + 5 mm\n")
    print("| rendering | range m | bound mm | " + " | ".join(names) + " |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in names) + " |")
    table = []
    kinds = [f[0] for f in fr]
    rngs = [f[1] for f in fr]
    for kind in RENDERINGS:
        for rg in RANGES:
            sel = np.array([k == kind and r == rg for k, r in zip(kinds, rngs)])
            bound = 10.0 * rg + 5.0
            row = {"rendering": kind, "range_m": rg, "bound_mm": bound}
            cells = []
            for n in names:
                e = err[n][sel]
                med, mx = float(np.median(e)), float(np.max(e))
                row[n] = {"median_mm": med, "max_mm": mx, "within": bool(mx <= bound)}
                flag = "" if mx <= bound else " ✗"
                cells.append(f"{med:.1f} / {mx:.1f}{flag}")
            table.append(row)
            print(f"| {kind} | {rg:g} | {bound:.0f} | " + " | ".join(cells) + " |")
    per_frame = ", ".join(f"{n} {1e3 * statistics.median(times[n]):.2f}" for n in names)
    print(f"\nper-frame time, median over all frames [ms]: {per_frame}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "seed": args.seed, "poses": args.poses, "load": [load0, load1], "modules": modules,
                    "table": table, "time_ms": {n: 1e3 * statistics.median(times[n]) for n in names},
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
