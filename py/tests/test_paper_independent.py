"""Example 3 against an independent stiff solver of the paper's equations.

The paper's closed loop is written out here from the paper alone — eq. (13) (``paper_deriv`` in
``conftest``), Lemma 1's attitude law (eq. 15) with Table 1's K = 180 I, B = 240 I, Lemma 2's
altitude law (eq. 19) with α = β = 4, and from t = 8 s mode 2 with the paper's hard switch:
μ = −K ζ, u = m g − m u₁, where K is the LQR gain (Q = I₁₂, R = I₄, the pinned default) of the
hover linearization computed here by central differences of ``paper_deriv`` and scipy's CARE
solver — and integrated by scipy's Radau (an implicit Runge–Kutta method for stiff systems, as
Table 1's gains make this loop) at rtol 1e-9. None of quadrs' code takes part in the reference.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

import quadrs
from conftest import paper_deriv

K_ATT, B_ATT, ALPHA, BETA = 180.0, 240.0, 4.0, 4.0
TORQUE = np.array([2.0, 2.0, 0.0])


def _hover_lqr(p) -> np.ndarray:
    def f(x: np.ndarray, mu: np.ndarray) -> np.ndarray:
        return paper_deriv(x, p.m * p.g - p.m * mu[0], mu[1:], p)

    h = 1e-6
    x0, m0 = np.zeros(12), np.zeros(4)
    a = np.column_stack([(f(x0 + h * e, m0) - f(x0 - h * e, m0)) / (2 * h) for e in np.eye(12)])
    b = np.column_stack([(f(x0, h * e) - f(x0, -h * e)) / (2 * h) for e in np.eye(4)])
    s = solve_continuous_are(a, b, np.eye(12), np.eye(4))
    return b.T @ s


def _closed_loop(p, k_lqr: np.ndarray, mode: int, torque: np.ndarray):
    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        phi, th = x[6], x[7]
        if mode == 1:
            l_ib = np.array(
                [
                    [1.0, np.sin(phi) * np.tan(th), np.cos(phi) * np.tan(th)],
                    [0.0, np.cos(phi), -np.sin(phi)],
                    [0.0, np.sin(phi) / np.cos(th), np.cos(phi) / np.cos(th)],
                ]
            )
            moments = -(l_ib.T @ (K_ATT * x[6:9]) + B_ATT * x[9:12])
            u = p.m * (p.g + ALPHA * x[2] + BETA * x[5]) / (np.cos(th) * np.cos(phi))
        else:
            mu = -k_lqr @ x
            u, moments = p.m * p.g - p.m * mu[0], mu[1:]
        return paper_deriv(x, u, moments + torque, p)

    return rhs


def test_example3_matches_an_independent_radau_solution() -> None:
    p = quadrs.Params()
    k_lqr = _hover_lqr(p)
    tr = quadrs.run_scenario("example3")
    # Segments split at the pulse edges and the switch (the right-hand side jumps there).
    x = np.zeros(12)
    ref_t, ref_x = [], []
    for t0, t1, mode, torque in [
        (0.0, 5.0, 1, np.zeros(3)),
        (5.0, 7.0, 1, TORQUE),
        (7.0, 8.0, 1, np.zeros(3)),
        (8.0, 20.0, 2, np.zeros(3)),
    ]:
        ts = tr.t[(tr.t >= t0 - 1e-12) & (tr.t <= t1 + 1e-12)]
        sol = solve_ivp(_closed_loop(p, k_lqr, mode, torque), (t0, t1), x, method="Radau",
                        t_eval=ts, rtol=1e-9, atol=1e-12)
        assert sol.success, sol.message
        ref_t.append(sol.t)
        ref_x.append(sol.y.T)
        x = sol.y[:, -1]
    # Samples at a segment boundary appear twice (end of one, start of the next): keep one.
    t = np.concatenate(ref_t)
    xs = np.concatenate(ref_x)
    _, first = np.unique(np.round(t * 1e6).astype(np.int64), return_index=True)
    t, xs = t[first], xs[first]
    np.testing.assert_allclose(t, tr.t, atol=1e-12)
    dpos = np.abs(tr.state[:, 0:3] - xs[:, 0:3]).max()
    dang = np.abs(tr.state[:, 6:9] - xs[:, 6:9]).max()
    print(f"example3 vs Radau: position {dpos:.3e} m, angles {dang:.3e} rad")
    assert dpos <= 1e-3 and dang <= 1e-5, (dpos, dang)
    # The reference really is Example 3: a drift before the switch that mode 2 removes.
    i8 = np.searchsorted(t, 8.0)
    assert np.hypot(xs[i8, 0], xs[i8, 1]) > 0.05
    assert np.abs(xs[-1, 0:3]).max() < 0.01
