"""The control laws from Python, against the paper's formulas written in numpy."""

from __future__ import annotations

import numpy as np
import pytest

import quadrs
from conftest import paper_deriv


def L_ib(phi: float, th: float) -> np.ndarray:
    return np.array(
        [
            [1.0, np.sin(phi) * np.tan(th), np.cos(phi) * np.tan(th)],
            [0.0, np.cos(phi), -np.sin(phi)],
            [0.0, np.sin(phi) / np.cos(th), np.cos(phi) / np.cos(th)],
        ]
    )


def test_attitude_law_is_eq_15(rng: np.random.Generator) -> None:
    law = quadrs.AttitudeLaw()
    for _ in range(50):
        s = rng.normal(scale=0.3, size=12)
        xi, w = s[6:9], s[9:12]
        want = -(L_ib(xi[0], xi[1]).T @ (180.0 * xi) + 240.0 * w)
        np.testing.assert_allclose(law.moments(s), want, rtol=1e-12, atol=1e-12)


def test_altitude_law_is_eq_19() -> None:
    p = quadrs.Params()
    law = quadrs.AltitudeLaw()
    s = np.zeros(12)
    s[2], s[5], s[6], s[7] = -9.0, 0.3, 0.2, -0.1
    want = p.m * (p.g + 4.0 * (s[2] + 10.0) + 4.0 * s[5]) / (np.cos(0.2) * np.cos(-0.1))
    assert law.thrust(s, -10.0) == pytest.approx(want, rel=1e-12)


def test_lyapunov_decreases_along_a_closed_loop_step() -> None:
    p = quadrs.Params()
    law = quadrs.AttitudeLaw()
    s = np.zeros(12)
    s[6:9] = [np.pi / 6, -np.pi / 6, 0.0]
    s[9:12] = [0.5, -0.2, 0.1]
    v0 = law.lyapunov(s, params=p)
    # dV/dt = −ωᵀ B ω (eq. 17) for the attitude subsystem.
    d = paper_deriv(s, p.m * p.g, law.moments(s), p)
    J = np.diag([p.jx, p.jy, p.jz])
    vdot = 180.0 * s[6:9] @ d[6:9] + s[9:12] @ J @ d[9:12]
    assert vdot == pytest.approx(-240.0 * s[9:12] @ s[9:12], rel=1e-9)
    assert v0 > 0


def test_mixer_h_and_allocation() -> None:
    p = quadrs.Params()
    mx = quadrs.Mixer()
    np.testing.assert_allclose(mx.H @ mx.H_inv, np.eye(4), atol=1e-9)
    assert np.linalg.det(mx.H) == pytest.approx(8 * p.b**3 * p.d * p.l**2, rel=1e-9)
    a = mx.allocate(p.m * p.g, [0.01, -0.01, 0.001])
    u, m = mx.wrench(a["omega"])
    assert u == pytest.approx(p.m * p.g, rel=1e-9)
    np.testing.assert_allclose(m, [0.01, -0.01, 0.001], atol=1e-9)
    sat = mx.allocate(100.0, [0.0, 0.0, 0.0])
    assert sat["thrust_change_n"] < 0
    assert np.all(sat["omega"] <= p.rotor_speed_max_rad_s + 1e-9)


def test_place_poles_gives_the_requested_poles() -> None:
    A, B = quadrs.linearize()
    px = [-1.0, -2.0, -3.0 + 1j, -3.0 - 1j]
    py = [-1.5, -2.5, -4.0, -5.0]
    pz = [-2.0, -3.0]
    ppsi = [-1.0 + 0.5j, -1.0 - 0.5j]
    K = quadrs.place_poles(A, B, px, py, pz, ppsi)
    got = list(np.linalg.eigvals(A - B @ K))
    for w in px + py + pz + ppsi:
        i = int(np.argmin([abs(g - w) for g in got]))
        assert abs(got.pop(i) - w) < 1e-6, (w, got)
    assert got == []
    with pytest.raises(quadrs.ShapeError, match="4 poles"):
        quadrs.place_poles(A, B, px[:3], py, pz, ppsi)


def fly(ctrl: quadrs.Controller, s0: np.ndarray, duration: float, dt: float) -> tuple[np.ndarray, set]:
    sim = quadrs.Simulator(dt=dt)
    sim.reset(s0)
    modes = set()
    for k in range(round(duration / dt)):
        c = ctrl.step(k * dt, sim.state)
        modes.add(c["mode"])
        sim.step(c["u"], c["moments"])
    return sim.state, modes


def test_controller_profiles_fly_a_python_loop() -> None:
    s0 = np.zeros(12)
    s0[6] = 0.1
    # The paper gains are stiff (B/J = 3e4 1/s): a zero-order hold is stable only for
    # dt < 2 J/B = 6.7e-5 s, so these loops hold for 2e-5 s.
    end, modes = fly(quadrs.Controller("paper"), s0, 1.0, 2e-5)
    assert modes == {1}
    # Lemma 1's slow attitude pole is K/B = 0.75 1/s: φ(1 s) ≈ 0.1 e^(−0.75) = 0.047.
    assert end[6] == pytest.approx(0.1 * np.exp(-0.75), rel=0.02)
    _, modes = fly(quadrs.Controller("paper", switch_time=0.5), s0, 0.6, 2e-5)
    assert modes == {1, 2}
    info = quadrs.Controller("flight").info()
    assert info["profile"] == "flight"
    assert 0.9 < info["mode1_spectral_radius"] < 1.0
    assert 0.9 < info["mode2_spectral_radius"] < 1.0
    assert info["mode2_K"].shape == (4, 12)
    with pytest.raises(quadrs.ParameterError, match="paper.*flight"):
        quadrs.Controller("sport")
