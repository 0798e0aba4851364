"""Scenario runs (``run_scenario``) and parallel Monte Carlo (``monte_carlo``)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _quadrs


@dataclass(frozen=True)
class Trace:
    """A sampled trajectory: every physics step (``loop.physics_step_s``, 1e-3 s by default).

    Row i holds the truth at ``t[i]`` and the command of the tick that flew the step ending
    there (so the sample at a mode switch is the last of the old mode).

    Arrays: ``t`` (N,) [s], ``state`` (N, 12) pinned order, ``u`` (N,) thrust [N], ``moments``
    (N, 3) [N m], ``mode`` (N,) 1 or 2, ``omega`` (N, 4) rotor speeds [rad/s]. Vision scenarios
    (``hover``, ``landing``) also carry ``estimate`` (N, 12) and ``marker_visible`` (N,), the
    estimate's position 1σ ``estimate_std`` (N, 3), the mission ``phase`` (N,) indexing
    ``phase_names``, and ``metrics`` (touchdown, landed, hover_std_m, transitions, ...); the
    paper examples use full state feedback and leave them empty.
    """

    scenario: str
    t: np.ndarray
    state: np.ndarray
    u: np.ndarray
    moments: np.ndarray
    mode: np.ndarray
    omega: np.ndarray
    estimate: np.ndarray | None = None
    marker_visible: np.ndarray | None = None
    integrator: dict[str, int] = field(default_factory=dict)
    estimate_std: np.ndarray | None = None
    phase: np.ndarray | None = None
    phase_names: list[str] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    def column(self, name: str) -> np.ndarray:
        """One state column by name (``"x"``, ``"theta"``, ...)."""
        try:
            i = _quadrs.STATE_NAMES.index(name)
        except ValueError:
            raise _quadrs.ParameterError(f"no state named {name!r}; valid: {', '.join(_quadrs.STATE_NAMES)}") from None
        return self.state[:, i]

    @property
    def final_state(self) -> np.ndarray:
        """The last state, shape (12,)."""
        return self.state[-1]


def run_scenario(name: str, config: Any = None, **overrides: Any) -> Trace:
    """Runs a scenario by name (``quadrs.SCENARIO_NAMES``) and returns its :class:`Trace`.

    ``config``: a quadd TOML file (path) or a dict of its sections
    (``{"sim": {"seed": 3, "gusts": True}, "loop": {"rate_hz": 400}}``). The run is then the
    one ``quadd --sim --config FILE`` flies — same seed, start, faults, loop rate, and for the
    paper examples the same ``[mission]`` definition, gains and integrator — so its touchdown
    (or final state) equals the daemon's bit for bit; the keyword overrides apply on top.
    Without it the defaults fly (the paper-like profile, seed 0).

    Paper examples (``example1..3``): ``duration`` [s], ``seed``, ``switch_time`` [s] (mode 2
    from then on, or None), ``params`` (:class:`Params`), ``rtol`` (sets ``sim.rtol``, and
    ``sim.atol`` to 1e-3 of it), and
    the random perturbations ``initial_attitude_std`` [rad], ``initial_rate_std`` [rad/s],
    ``initial_position_std`` [m], ``torque_std`` [N m] drawn from ``seed`` (the pinned
    scenarios themselves are noise-free).

    Vision scenarios (``hover``, ``landing``; flight profile with the paper-like sensors):
    ``duration`` [s], ``seed`` (sensor noise, start offset, gusts), ``gusts`` (bool),
    ``start_offset_max`` [m] (landing, default 1), ``start`` (north, east) [m],
    ``occlusion_after_descent`` and ``occlusion_duration`` [s] (cover the marker during the
    descent), ``hover_settle`` [s], ``accel_fault`` (3 numbers, body FRD m/s^2: the
    accelerometer reads off by that from ``accel_fault_after_hover`` [s, default 1] into the
    hover hold, to exercise the estimator failsafe; ``metrics["estimator_fault"]`` then says
    when and why the estimate was declared invalid). The run releases the GIL.
    """
    d = _quadrs._run_scenario(name, config=config, **overrides)
    return Trace(
        scenario=name,
        t=d["t"],
        state=d["state"],
        u=d["u"],
        moments=d["moments"],
        mode=d["mode"],
        omega=d["omega"],
        estimate=d.get("estimate"),
        marker_visible=d.get("marker_visible"),
        integrator=d.get("integrator", {}),
        estimate_std=d.get("estimate_std"),
        phase=d.get("phase"),
        phase_names=list(d.get("phase_names", [])),
        metrics=d.get("metrics", {}),
    )


def _want_progress(progress: bool | None) -> bool:
    if progress is not None:
        return progress
    return sys.stderr.isatty()


def monte_carlo(
    scenario: str,
    n: int,
    seed: int = 0,
    workers: int | None = None,
    progress: bool | None = None,
    config: Any = None,
    **perturbations: Any,
) -> Any:
    """Runs ``n`` seeded, perturbed copies of ``scenario`` in parallel in Rust.

    Run ``i`` draws its perturbations from ``(seed, i)`` alone, so the results are the same for
    any ``workers`` (default: all cores). ``perturbations`` are those of :func:`run_scenario`.
    Returns per-run metrics as a pandas DataFrame when pandas is installed, else a dict of numpy
    arrays. Paper examples: ``final_x``, ``final_y``, ``final_z`` [m],
    ``final_position_error_m``, ``final_attitude_rad``, ``max_tilt_rad``,
    ``max_horizontal_error_m``, ``success``, ``completed``. Vision scenarios (run ``i`` seeded
    from ``(seed, i)``): ``touchdown_x``, ``touchdown_y`` [m, marker-relative],
    ``touchdown_error_m``, ``touchdown_speed`` [m/s], ``time`` [s], ``hover_std_x/y/z`` [m],
    ``success`` (landed, or held the hover), ``completed``. A progress bar (tqdm, if installed) shows when ``progress`` is true, or by
    default when stderr is a terminal. ``config`` is :func:`run_scenario`'s (run ``i`` still
    draws its seed from ``(seed, i)``). A run that fails has ``completed`` false and NaN
    figures. Ctrl-C cancels the job and raises ``KeyboardInterrupt``.
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise _quadrs.ParameterError(f"n must be a positive integer, got {n!r}")
    job = _quadrs.MonteCarloJob(scenario, n, seed=seed, workers=workers, config=config, **perturbations)
    bar = None
    if _want_progress(progress):
        try:
            from tqdm import tqdm

            bar = tqdm(total=n, desc=f"monte_carlo({scenario})", unit="run")
        except ImportError:
            bar = None
    try:
        if bar is not None:
            shown = 0
            while shown < n:
                done = job.done()
                if done > shown:
                    bar.update(done - shown)
                    shown = done
                if shown < n:
                    time.sleep(0.05)
        out = job.join()
    except KeyboardInterrupt:
        job.cancel()
        raise
    finally:
        if bar is not None:
            bar.close()
    arrays = {k: np.asarray(v, dtype=np.uint64 if k == "seed" else None) for k, v in out.items()}
    arrays["run"] = arrays["run"].astype(np.int64)
    try:
        import pandas as pd
    except ImportError:
        return arrays
    return pd.DataFrame(arrays)
