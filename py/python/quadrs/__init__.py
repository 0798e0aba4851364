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
from .logs import LogError, read_log
from .scenarios import Trace, monte_carlo, run_scenario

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
    "run_scenario",
    "LogError",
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
