"""The plant bindings against independent numpy computations."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import quadrs
from conftest import paper_deriv


def random_state(rng: np.random.Generator) -> np.ndarray:
    s = rng.normal(size=12)
    s[6:9] = rng.uniform(-1.2, 1.2, size=3)
    return s


def test_params_defaults_are_table_1() -> None:
    p = quadrs.Params()
    assert (p.m, p.l, p.jx, p.jy, p.jz) == (0.8, 0.27, 0.0078, 0.0080, 0.034)
    assert (p.b, p.d, p.g) == (2.88e-7, 8.64e-9, 9.81)


def test_params_overrides_and_pickle() -> None:
    p = quadrs.Params(m=1.2, ground_effect=True)
    assert p.m == 1.2 and p.ground_effect
    q = pickle.loads(pickle.dumps(p))
    assert q == p and q.to_dict() == p.to_dict()
    assert p.replace(m=2.0).m == 2.0 and p.m == 1.2


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"m": -1.0}, "`m`"),
        ({"jy": 0.0}, "`jy`"),
        ({"rotor_speed_min_rad_s": 5000.0}, "rotor_speed_min_rad_s"),
        ({"mass": 1.0}, "valid names"),
        ({"m": "heavy"}, "expected a number"),
    ],
)
def test_params_errors_name_the_field(kwargs: dict, needle: str) -> None:
    with pytest.raises(quadrs.ParameterError, match=needle):
        quadrs.Params(**kwargs)


def test_params_frame_defaults_to_plus_and_accepts_x() -> None:
    assert quadrs.Params().frame == "plus"
    p = quadrs.Params(frame="x")
    assert p.frame == "x" and p.to_dict()["frame"] == "x"
    q = pickle.loads(pickle.dumps(p))
    assert q == p and q.frame == "x"
    assert p.replace(frame="plus").frame == "plus" and p != quadrs.Params()
    p.frame = "plus"
    assert p == quadrs.Params()


@pytest.mark.parametrize("bad", ["X", "cross", "", 1, None])
def test_params_frame_rejects_other_values_naming_the_accepted_ones(bad: object) -> None:
    with pytest.raises(quadrs.ParameterError, match=r'Params\.frame: expected one of "plus", "x"'):
        quadrs.Params(frame=bad)
    p = quadrs.Params()
    with pytest.raises(quadrs.ParameterError, match='"plus", "x"'):
        p.frame = bad  # type: ignore[assignment]


def test_deriv_matches_independent_numpy_model(rng: np.random.Generator) -> None:
    p = quadrs.Params()
    for _ in range(200):
        s = random_state(rng)
        u = rng.uniform(0.0, 15.0)
        m = rng.normal(scale=0.1, size=3)
        got = quadrs.deriv(s, u, m)
        want = paper_deriv(s, u, m, p)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_deriv_accepts_lists_and_other_params() -> None:
    p = quadrs.Params(m=2.0)
    d = quadrs.deriv([0.0] * 12, 2.0 * 9.81, [0.0, 0.0, 0.0], params=p)
    assert d.shape == (12,) and d.dtype == np.float64
    np.testing.assert_allclose(d, 0.0, atol=1e-15)


def test_linearize_matches_numpy_central_differences() -> None:
    p = quadrs.Params()
    A, B = quadrs.linearize()
    assert A.shape == (12, 12) and B.shape == (12, 4)
    h = 1e-6
    x0 = np.zeros(12)

    def f(x: np.ndarray, mu: np.ndarray) -> np.ndarray:
        return quadrs.deriv(x, p.m * p.g - p.m * mu[0], mu[1:])

    An = np.column_stack([(f(x0 + h * e, np.zeros(4)) - f(x0 - h * e, np.zeros(4))) / (2 * h) for e in np.eye(12)])
    Bn = np.column_stack([(f(x0, h * e) - f(x0, -h * e)) / (2 * h) for e in np.eye(4)])
    np.testing.assert_allclose(A, An, atol=1e-6)
    np.testing.assert_allclose(B, Bn, atol=1e-6)
    # The J^-1 the paper's eq. (26) omits.
    assert B[9, 1] == pytest.approx(1.0 / p.jx)


def test_lqr_satisfies_the_riccati_equation_in_numpy() -> None:
    A, B = quadrs.linearize()
    Q, R = np.eye(12), np.eye(4)
    K = quadrs.lqr(A, B, Q, R)
    assert K.shape == (4, 12)
    # Recover P from K = R^-1 B^T P on the controllable part: solve the CARE residual with the
    # P implied by the closed loop's Lyapunov equation (A-BK)^T P + P (A-BK) = -(Q + K^T R K).
    Acl = A - B @ K
    n = 12
    lhs = np.kron(np.eye(n), Acl.T) + np.kron(Acl.T, np.eye(n))
    P = np.linalg.solve(lhs, -(Q + K.T @ R @ K).reshape(-1, order="F")).reshape(n, n, order="F")
    residual = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.linalg.norm(residual) <= 1e-8 * max(1.0, np.linalg.norm(P))
    np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ P), atol=1e-7)
    assert np.all(np.linalg.eigvals(Acl).real < 0)


def test_lqr_scalar_analytic() -> None:
    # x' = a x + b u, q, r: p = r (a + sqrt(a^2 + b^2 q / r)) / b^2, k = b p / r.
    a, b, q, r = 1.5, 2.0, 3.0, 0.5
    K = quadrs.lqr([[a]], [[b]], [[q]], [[r]])
    p = r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b)
    assert K[0, 0] == pytest.approx(b * p / r, rel=1e-10)
    # The stub's names are the keywords, in any order.
    Kw = quadrs.lqr(R=[[r]], Q=[[q]], B=[[b]], A=[[a]])
    assert Kw[0, 0] == K[0, 0]


def test_simulator_hover_and_free_fall() -> None:
    p = quadrs.Params()
    sim = quadrs.Simulator(dt=1e-3)
    sim.reset(np.zeros(12))
    for _ in range(1000):
        s = sim.step(0.0, np.zeros(3))
    assert sim.t == pytest.approx(1.0)
    assert s[2] == pytest.approx(0.5 * p.g, rel=1e-12)
    sim.reset(np.zeros(12))
    for _ in range(1000):
        sim.step(p.m * p.g, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(sim.state, 0.0, atol=1e-12)


def test_simulator_matches_numpy_rk4(rng: np.random.Generator) -> None:
    p = quadrs.Params()
    dt = 1e-3
    s0 = random_state(rng) * 0.3
    u, m = 7.0, np.array([0.01, -0.02, 0.003])
    sim = quadrs.Simulator(dt=dt)
    sim.reset(s0)
    x = s0.copy()
    for _ in range(100):
        k1 = paper_deriv(x, u, m, p)
        k2 = paper_deriv(x + 0.5 * dt * k1, u, m, p)
        k3 = paper_deriv(x + 0.5 * dt * k2, u, m, p)
        k4 = paper_deriv(x + dt * k3, u, m, p)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        got = sim.step(u, m)
    np.testing.assert_allclose(got, x, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    ("call", "exc", "needle"),
    [
        (lambda: quadrs.deriv(np.zeros(11), 1.0, np.zeros(3)), quadrs.ShapeError, r"shape \(12,\)"),
        (lambda: quadrs.deriv(np.zeros((12, 1)), 1.0, np.zeros(3)), quadrs.ShapeError, "1-D"),
        (lambda: quadrs.deriv(np.zeros(12), 1.0, np.zeros(4)), quadrs.ShapeError, r"moments must have shape \(3,\)"),
        (lambda: quadrs.deriv(np.full(12, np.nan), 1.0, np.zeros(3)), quadrs.NonFiniteError, "NaN"),
        (lambda: quadrs.deriv(np.zeros(12), float("inf"), np.zeros(3)), quadrs.NonFiniteError, "u must be finite"),
        (lambda: quadrs.deriv(np.zeros(12), "x", np.zeros(3)), quadrs.ShapeError, "real number"),
        (lambda: quadrs.deriv(["a"] * 12, 1.0, np.zeros(3)), quadrs.ShapeError, "float64"),
        (
            lambda: quadrs.deriv(np.array([0, 0, 0, 0, 0, 0, 0, np.pi / 2, 0, 0, 0, 0]), 1.0, np.zeros(3)),
            quadrs.SingularityError,
            "singularity",
        ),
        (lambda: quadrs.lqr(np.eye(3), np.ones((2, 1)), np.eye(3), np.eye(1)), quadrs.ShapeError, r"B must have shape \(3, n\)"),
        (lambda: quadrs.lqr(np.ones((3, 2)), np.ones((3, 1)), np.eye(3), np.eye(1)), quadrs.ShapeError, "square"),
        (lambda: quadrs.lqr(np.eye(2), np.zeros((2, 1)), np.eye(2), np.eye(1)), quadrs.SolverError, "CARE"),
        (lambda: quadrs.Simulator(dt=0.0), quadrs.ParameterError, "dt must be"),
    ],
)
def test_error_paths(call, exc, needle: str) -> None:
    with pytest.raises(exc, match=needle):
        call()
    assert issubclass(exc, ValueError)
