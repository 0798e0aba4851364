"""Shared fixtures (a seeded generator, SIGINT that raises) and an independent numpy model of
the paper's eq. (13)."""

from __future__ import annotations

import signal
from collections.abc import Iterator

import numpy as np
import pytest


def paper_deriv(state: np.ndarray, u: float, moments: np.ndarray, p) -> np.ndarray:
    """eq. (13) written out from the paper, independently of the Rust code."""
    x, y, z, vx, vy, vz, phi, th, psi, wp, wq, wr = state
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(th), np.sin(th)
    cp, sp = np.cos(psi), np.sin(psi)
    acc = np.array(
        [
            -cp * st * cf - sf * sp,
            sf * cp - st * cf * sp,
            -ct * cf,
        ]
    ) * (u / p.m) + np.array([0.0, 0.0, p.g])
    L = np.array(
        [
            [1.0, sf * np.tan(th), cf * np.tan(th)],
            [0.0, cf, -sf],
            [0.0, sf / ct, cf / ct],
        ]
    )
    w = np.array([wp, wq, wr])
    J = np.diag([p.jx, p.jy, p.jz])
    Jw = J @ w
    S = np.array([[0.0, -Jw[2], Jw[1]], [Jw[2], 0.0, -Jw[0]], [-Jw[1], Jw[0], 0.0]])
    wdot = np.linalg.solve(J, S @ w + moments)
    return np.concatenate([[vx, vy, vz], acc, L @ w, wdot])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


@pytest.fixture
def sigint_raises() -> Iterator[None]:
    """SIGINT raises KeyboardInterrupt during the test, whatever this process inherited.

    A process started with SIGINT ignored (a background job of a non-interactive shell,
    ``nohup``, some CI runners) keeps it ignored, and Python then installs no handler: a test
    that interrupts itself with ``os.kill(os.getpid(), SIGINT)`` would wait for a
    KeyboardInterrupt that never comes. The handler before the test is put back after it.
    """
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)
