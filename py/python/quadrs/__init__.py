"""quadrs: the quadd quadrotor simulator and controllers for analysis with numpy.

Implements Zohar, Ailon & Guterman, "A simple controller for the nonlinear model of quadrotor
helicopters and its application to vision-based landing". Units are SI, the inertial frame is NED
(z down), the body frame FRD, and states use the pinned order
``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]`` (``quadrs.STATE_NAMES``).

Errors derive from :class:`QuadrsError`, a :class:`ValueError`.
"""

from __future__ import annotations

from ._quadrs import (
    STATE_NAMES,
    AltitudeLaw,
    AttitudeLaw,
    BatchSimulator,
    Controller,
    Mixer,
    detect_markers,
    place_poles,
    render_camera,
    NonFiniteError,
    ParameterError,
    Params,
    QuadrsError,
    ShapeError,
    Simulator,
    SingularityError,
    SolverError,
    deriv,
    linearize,
    lqr,
)
from ._quadrs import SCENARIO_NAMES
from .logs import LogCorruptedError, LogData, LogError, read_log
from .campaigns import Chunk, RayExecutor, monte_carlo, ray_executor, run_chunk, sweep
from .scenarios import Trace, run_scenario

__all__ = [
    "AltitudeLaw",
    "AttitudeLaw",
    "BatchSimulator",
    "Controller",
    "Mixer",
    "detect_markers",
    "place_poles",
    "render_camera",
    "SCENARIO_NAMES",
    "Trace",
    "monte_carlo",
    "sweep",
    "ray_executor",
    "RayExecutor",
    "Chunk",
    "run_chunk",
    "run_scenario",
    "LogError",
    "LogCorruptedError",
    "LogData",
    "read_log",
    "STATE_NAMES",
    "NonFiniteError",
    "ParameterError",
    "Params",
    "QuadrsError",
    "ShapeError",
    "Simulator",
    "SingularityError",
    "SolverError",
    "deriv",
    "linearize",
    "lqr",
]
