"""Scenario runs (``run_scenario``); campaigns of them are in :mod:`quadrs.campaigns`."""

from __future__ import annotations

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
