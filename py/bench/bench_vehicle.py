"""The figures of "your vehicle, your camera, your pad", measured — a benchmark, not a test.

Seeds: the campaign seed 2300 (the tests use seeds below 100); each case flies n seeded
landings (start offsets up to 1 m, no wind) through the same configuration path `quadd --sim
--config` reads (`quadrs.monte_carlo(..., config=...)`), so every figure is of the vehicle,
camera and pad written in the TOML below.

Run (about 10 minutes on 2 cores with the rendered camera):

    nice .venv/bin/python py/bench/bench_vehicle.py [--n 100] [--seed 2300] [--camera rendered]
        [--cases x_frame,camera,pad,robustness] [--json out.json] [--figure robustness.png]

* ``x_frame``: a heavier X-frame vehicle (m 1.4 kg, l 0.22 m, J = [0.015, 0.016, 0.028], b 5.5e-7,
  d 1.1e-8, rotors 900-3300 rad/s, motor lag 30 ms): target >= 99 % land, p95 <= 5 cm;
* ``camera``: the camera 10 cm ahead of the centre of mass, turned 90 deg about its optical axis,
  fx = fy = 600 px, k1 = -0.1, over a pad whose small marker sits at the camera's spot at
  touchdown (pad north 0.10 m): target >= 99 %, p95 <= 5 cm; ``camera_default_pad``: the same
  camera over the default pad, whose small marker it looks past at touchdown (reported);
* ``pad``: a pad of two other markers from another dictionary (DICT_5X5_100 ids 7 and 42):
  target >= 99 %, p95 <= 5 cm;
* ``robustness``: the truth against the design — mass +-20 %, inertia +-30 %, thrust factor
  +-15 %, motor lag 0-50 ms, camera latency 30-120 ms, each alone and the eight corners of
  mass x inertia x thrust factor: success and p95 per cell (goal: >= 95 %, p95 <= 10 cm in every
  cell of the mass/inertia/thrust box), plus a ``quadrs.sweep`` over truth.m x truth.b for the
  figure.

"Landed" is the summary's ``success`` (landed on the pad, no land-in-place, no estimator
failsafe); the error is ``touchdown_error_m`` (relative to the pad at touchdown).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import quadrs

X_FRAME = {
    "vehicle": {
        "m": 1.4, "l": 0.22, "jx": 0.015, "jy": 0.016, "jz": 0.028, "b": 5.5e-7, "d": 1.1e-8,
        "rotor_speed_min_rad_s": 900.0, "rotor_speed_max_rad_s": 3300.0,
        "motor_time_constant_s": 0.03, "frame": "x",
    }
}
CAMERA_DEFAULT_PAD = {
    "camera": {
        "fx_px": 600.0, "fy_px": 600.0, "distortion": [-0.1, 0.0, 0.0, 0.0, 0.0],
        "mount_position_m": [0.10, 0.0, 0.05], "mount_rpy_rad": [0.0, 0.0, float(np.pi / 2)],
    }
}
# The same camera over a pad made for it (docs/vehicle.md): the small marker at the camera's
# spot at touchdown, pad north 0.10 m, so the end of the descent keeps a fix.
CAMERA = {
    **CAMERA_DEFAULT_PAD,
    "pad": {
        "dictionary": "DICT_4X4_50",
        "markers": [
            {"id": 0, "size_m": 0.32, "north_m": 0.40, "east_m": 0.0},
            {"id": 1, "size_m": 0.08, "north_m": 0.10, "east_m": 0.0},
        ],
    },
}
PAD = {
    "pad": {
        "dictionary": "DICT_5X5_100",
        "markers": [
            {"id": 42, "size_m": 0.30, "north_m": 0.0, "east_m": 0.30},
            {"id": 7, "size_m": 0.08, "north_m": 0.0, "east_m": 0.0},
        ],
    }
}

# Table 1's md4-200 (the default [vehicle]) the truth is varied about.
NOMINAL = {"m": 0.8, "jx": 0.0078, "jy": 0.0080, "jz": 0.034, "b": 2.88e-7}


def arrays(r):
    return r if isinstance(r, dict) else {k: r[k].to_numpy() for k in r.columns}


def stats(r: dict) -> dict:
    ok = r["success"].astype(bool)
    err = r["touchdown_error_m"]

    def pct(q):
        return float(np.nanpercentile(err[ok], q)) if ok.any() else float("nan")

    return {
        "runs": int(len(ok)),
        "success": int(ok.sum()),
        "success_pct": 100.0 * float(ok.mean()),
        "error_p50_m": pct(50),
        "error_p95_m": pct(95),
        "error_max_m": float(np.nanmax(err[ok])) if ok.any() else float("nan"),
        "failed_seeds": [int(s) for s in r["seed"][~ok]],
    }


def truth(mass=1.0, inertia=1.0, thrust=1.0, lag_s=None, latency_s=None) -> dict:
    """A [truth] section scaling the nominal vehicle (the design stays nominal)."""
    t = {}
    if mass != 1.0:
        t["m"] = NOMINAL["m"] * mass
    if inertia != 1.0:
        for k in ("jx", "jy", "jz"):
            t[k] = NOMINAL[k] * inertia
    if thrust != 1.0:
        t["b"] = NOMINAL["b"] * thrust
    if lag_s is not None:
        t["motor_time_constant_s"] = lag_s
    if latency_s is not None:
        t["camera_latency_s"] = latency_s
    return {"truth": t} if t else {}


def robustness_cells() -> list[tuple[str, dict]]:
    cells = [("nominal", {})]
    for s in (0.8, 1.2):
        cells.append((f"mass x{s:.2f}", truth(mass=s)))
    for s in (0.7, 1.3):
        cells.append((f"inertia x{s:.2f}", truth(inertia=s)))
    for s in (0.85, 1.15):
        cells.append((f"thrust factor x{s:.2f}", truth(thrust=s)))
    for lag in (0.0, 0.05):
        cells.append((f"motor lag {1e3 * lag:.0f} ms", truth(lag_s=lag)))
    for lat in (0.03, 0.12):
        cells.append((f"camera latency {1e3 * lat:.0f} ms", truth(latency_s=lat)))
    for m in (0.8, 1.2):
        for j in (0.7, 1.3):
            for b in (0.85, 1.15):
                cells.append((f"corner mass x{m:.2f} inertia x{j:.2f} thrust x{b:.2f}", truth(m, j, b)))
    return cells


def run_case(config: dict, n: int, seed: int, camera: str) -> dict:
    t0 = time.perf_counter()
    r = arrays(quadrs.monte_carlo("landing", n, seed=seed, config=config, camera=camera))
    s = stats(r)
    s["wall_s"] = time.perf_counter() - t0
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2300)
    ap.add_argument("--camera", default="rendered", choices=["rendered", "projected"])
    ap.add_argument("--cases", default="x_frame,camera_default_pad,camera,pad,robustness")
    ap.add_argument("--robustness-camera", default=None, choices=["rendered", "projected"],
                    help="camera of the robustness table (default: --camera)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--figure", default=None, help="PNG of the truth.m x truth.b sweep")
    a = ap.parse_args()
    cases = a.cases.split(",")
    out: dict = {"n": a.n, "seed": a.seed, "camera": a.camera}
    for name, cfg in (("x_frame", X_FRAME), ("camera_default_pad", CAMERA_DEFAULT_PAD), ("camera", CAMERA),
                      ("pad", PAD)):
        if name in cases:
            s = run_case(cfg, a.n, a.seed, a.camera)
            out[name] = s
            print(f"{name:10s} {s['success']}/{s['runs']} landed, p50 {100 * s['error_p50_m']:.2f} cm, "
                  f"p95 {100 * s['error_p95_m']:.2f} cm, max {100 * s['error_max_m']:.2f} cm "
                  f"({s['wall_s']:.0f} s) failed seeds {s['failed_seeds']}", flush=True)
    if "robustness" in cases:
        cam = a.robustness_camera or a.camera
        out["robustness_camera"] = cam
        rows = []
        print(f"\nrobustness, {cam} camera, n = {a.n} per cell:")
        print("| truth against the design | landed | p50 [cm] | p95 [cm] | max [cm] |")
        print("| --- | --- | --- | --- | --- |")
        for label, cfg in robustness_cells():
            s = run_case(cfg, a.n, a.seed, cam)
            s["cell"] = label
            s["truth"] = cfg.get("truth", {})
            rows.append(s)
            print(f"| {label} | {s['success']}/{s['runs']} | {100 * s['error_p50_m']:.2f} | "
                  f"{100 * s['error_p95_m']:.2f} | {100 * s['error_max_m']:.2f} |", flush=True)
        out["robustness"] = rows
        # The figure: a quadrs.sweep over the true mass and thrust factor (dotted config keys).
        masses = [NOMINAL["m"] * s for s in (0.8, 0.9, 1.0, 1.1, 1.2)]
        thrusts = [NOMINAL["b"] * s for s in (0.85, 1.0, 1.15)]
        df = quadrs.sweep("landing", {"truth.m": masses, "truth.b": thrusts}, max(10, a.n // 4),
                          seed=a.seed, camera=cam)
        grid = []
        for m in masses:
            for b in thrusts:
                sel = df[(df["truth.m"] == m) & (df["truth.b"] == b)]
                ok = sel["success"].to_numpy().astype(bool)
                err = sel["touchdown_error_m"].to_numpy()
                p95 = float(np.nanpercentile(err[ok], 95)) if ok.any() else float("nan")
                grid.append({"m": m, "b": b, "success_pct": 100.0 * ok.mean(), "p95_m": p95})
        out["sweep_m_b"] = grid
        if a.figure:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
            for ax, key, title, fmt in ((axes[0], "success_pct", "landed [%]", "{:.0f}"),
                                        (axes[1], "p95_m", "touchdown error p95 [cm]", "{:.1f}")):
                z = np.array([[g[key] * (100.0 if key == "p95_m" else 1.0) for g in grid
                               if g["m"] == m] for m in masses])
                lim = {"vmin": 0.0, "vmax": 100.0} if key == "success_pct" else {}
                im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", **lim)
                ax.set_xticks(range(len(thrusts)), [f"{b / NOMINAL['b']:.2f}" for b in thrusts])
                ax.set_yticks(range(len(masses)), [f"{m / NOMINAL['m']:.2f}" for m in masses])
                ax.set_xlabel("true thrust factor / design")
                ax.set_ylabel("true mass / design")
                ax.set_title(title)
                for i in range(z.shape[0]):
                    for j in range(z.shape[1]):
                        ax.text(j, i, fmt.format(z[i, j]), ha="center", va="center", color="w")
                fig.colorbar(im, ax=ax)
            fig.suptitle(f"Landing with a model error (quadrs.sweep, {cam} camera, n = {max(10, a.n // 4)} per cell)")
            fig.savefig(a.figure, dpi=120)
            print(f"wrote {a.figure}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
