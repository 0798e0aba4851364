"""quadrs.BatchSimulator: n vehicles of eq. (13) in one call, each row exactly Simulator's step."""

from __future__ import annotations

import numpy as np
import pytest

import quadrs

N = 37  # not a multiple of the kernel's lane width (8)


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States well inside the envelope (|theta| <= 1, |omega| <= 1 rad/s), large yaw angles."""
    s = np.empty((n, 12))
    s[:, 0:6] = rng.uniform(-20.0, 20.0, (n, 6))
    s[:, 6] = rng.uniform(-3.2, 3.2, n)
    s[:, 7] = rng.uniform(-1.0, 1.0, n)
    s[:, 8] = rng.uniform(-40.0, 40.0, n)
    s[:, 9:12] = rng.uniform(-1.0, 1.0, (n, 3))
    return s


def random_inputs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(0.0, 25.0, n), rng.uniform(-0.05, 0.05, (n, 3))


def bits(a: np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns (so that -0.0 and 0.0 differ)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def numpy_rk4_step(x: np.ndarray, u: np.ndarray, m: np.ndarray, p: quadrs.Params, dt: float) -> np.ndarray:
    """One RK4 step of eq. (13) for every row, written from the paper with full matrices:
    R(xi) of eq. (6), L_ib of eq. (8), J^-1 (S(J w) w + M) of eq. (9)-(10)."""

    def f(s: np.ndarray) -> np.ndarray:
        phi, th, psi = s[:, 6], s[:, 7], s[:, 8]
        cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
        n = len(s)
        rot = np.empty((n, 3, 3))
        rot[:, 0] = np.stack([ct * cp, cp * st * sf - cf * sp, cp * st * cf + sf * sp], 1)
        rot[:, 1] = np.stack([ct * sp, cf * cp + st * sf * sp, -sf * cp + st * cf * sp], 1)
        rot[:, 2] = np.stack([-st, ct * sf, ct * cf], 1)
        thrust_body = np.zeros((n, 3))
        thrust_body[:, 2] = -u
        acc = np.einsum("nij,nj->ni", rot, thrust_body) / p.m + np.array([0.0, 0.0, p.g])
        lib = np.zeros((n, 3, 3))
        lib[:, 0] = np.stack([np.ones(n), sf * np.tan(th), cf * np.tan(th)], 1)
        lib[:, 1] = np.stack([np.zeros(n), cf, -sf], 1)
        lib[:, 2] = np.stack([np.zeros(n), sf / ct, cf / ct], 1)
        w = s[:, 9:12]
        j = np.array([p.jx, p.jy, p.jz])
        wdot = (np.cross(j * w, w) + m) / j
        return np.concatenate([s[:, 3:6], acc, np.einsum("nij,nj->ni", lib, w), wdot], axis=1)

    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def test_rows_equal_simulator_bit_for_bit_over_100_steps(rng: np.random.Generator) -> None:
    p = quadrs.Params(m=1.3, jx=0.011, jy=0.013, jz=0.029)
    x0 = random_states(rng, N)
    batch = quadrs.BatchSimulator(N, params=p, dt=1e-3)
    batch.reset(x0)
    sims = []
    for row in x0:
        s = quadrs.Simulator(params=p, dt=1e-3)
        s.reset(row)
        sims.append(s)
    for step in range(100):
        u, m = random_inputs(rng, N)
        out = batch.step(u, m)
        want = np.array([s.step(u[i], m[i]) for i, s in enumerate(sims)])
        assert out.shape == (N, 12) and out.dtype == np.float64
        mismatch = np.argwhere(bits(out) != bits(want))
        assert mismatch.size == 0, f"step {step}: first differing (row, entry) {mismatch[0]}"
        assert np.array_equal(bits(batch.state), bits(want))
    assert batch.t == sims[0].t


def test_rows_equal_simulator_bit_for_bit_at_signed_zeros_and_large_angles(rng: np.random.Generator) -> None:
    x0 = random_states(rng, N)
    x0[:5] = -0.0
    x0[5:10, 6] = rng.uniform(-1e4, 1e4, 5)
    x0[5:10, 8] = rng.uniform(-1e6, 1e6, 5)
    u, m = random_inputs(rng, N)
    u[:5] = -0.0
    m[:5] = -0.0
    batch = quadrs.BatchSimulator(N)
    batch.reset(x0)
    out = batch.step(u, m)
    for i in range(N):
        s = quadrs.Simulator()
        s.reset(x0[i])
        assert np.array_equal(bits(out[i]), bits(s.step(u[i], m[i]))), f"row {i}"


def test_thread_count_does_not_change_any_bit(rng: np.random.Generator) -> None:
    n = 3000
    x0 = random_states(rng, n)
    one = quadrs.BatchSimulator(n, threads=1)
    two = quadrs.BatchSimulator(n, threads=2)
    one.reset(x0)
    two.reset(x0)
    for _ in range(5):
        u, m = random_inputs(rng, n)
        assert np.array_equal(bits(one.step(u, m)), bits(two.step(u, m)))


def test_two_threads_one_step_per_call_equal_simulator_bit_for_bit(rng: np.random.Generator) -> None:
    # The benchmark's case (n = 4096 on 2 threads, steps=1): the returned array (written during
    # the step, not zeroed first) and the state are Simulator's rows, whether the next call
    # comes at once (the worker still spinning) or after a pause (the worker parked).
    import time

    n = 4096
    x0 = random_states(rng, n)
    batch = quadrs.BatchSimulator(n, threads=2)
    batch.reset(x0)
    sims = []
    for row in x0:
        s = quadrs.Simulator()
        s.reset(row)
        sims.append(s)
    for call in range(6):
        u, m = random_inputs(rng, n)
        want = np.array([s.step(u[i], m[i]) for i, s in enumerate(sims)])
        if call % 2:
            time.sleep(0.002)
        out = batch.step(u, m)
        assert np.array_equal(bits(out), bits(want)), f"call {call}"
        assert np.array_equal(bits(batch.state), bits(want)), f"call {call}"


def test_agrees_with_an_independent_numpy_rk4(rng: np.random.Generator) -> None:
    p = quadrs.Params()
    x = random_states(rng, N)
    batch = quadrs.BatchSimulator(N, params=p)
    batch.reset(x)
    for _ in range(100):
        u, m = random_inputs(rng, N)
        x = numpy_rk4_step(x, u, m, p, 1e-3)
        out = batch.step(u, m)
        np.testing.assert_allclose(out, x, rtol=1e-12, atol=1e-12)


def test_hover_stays_put() -> None:
    p = quadrs.Params()
    hover = np.zeros((N, 12))
    hover[:, 2] = -np.linspace(1.0, 5.0, N)
    hover[:, 8] = np.linspace(-3.0, 3.0, N)
    batch = quadrs.BatchSimulator(N, params=p)
    batch.reset(hover)
    u = np.full(N, p.m * p.g)
    for _ in range(1000):
        batch.step(u, np.zeros((N, 3)))
    np.testing.assert_allclose(batch.state, hover, rtol=0.0, atol=1e-12)
    assert batch.t == pytest.approx(1.0, abs=1e-12)


def test_properties_and_defaults() -> None:
    batch = quadrs.BatchSimulator(5, dt=2e-3)
    assert (batch.n, batch.dt, batch.t, len(batch)) == (5, 2e-3, 0.0, 5)
    assert batch.state.shape == (5, 12) and not batch.state.any()
    assert batch.threads == 1
    assert quadrs.BatchSimulator(5, threads=None).threads >= 1
    with pytest.raises(quadrs.ParameterError, match=r"threads \(or None: all cores\) must be an integer in \[1, 4096\]"):
        quadrs.BatchSimulator(5, threads=0)
    batch.step(np.zeros(5), np.zeros((5, 3)))
    assert batch.t == 2e-3
    batch.reset(np.zeros((5, 12)))
    assert batch.t == 0.0


@pytest.mark.parametrize("n", [0, -1, 10**8 + 1, 10**30, 2.5, True, "4"])
def test_absurd_batch_sizes_are_value_errors(n: object) -> None:
    with pytest.raises(ValueError, match=r"n must be an integer in 1\.\.=100000000"):
        quadrs.BatchSimulator(n)  # type: ignore[arg-type]


def test_bad_dt_is_a_value_error() -> None:
    with pytest.raises(quadrs.ParameterError, match="dt must be a finite number > 0"):
        quadrs.BatchSimulator(3, dt=0.0)


@pytest.mark.parametrize(
    ("states", "u", "moments", "message"),
    [
        ((N - 1, 12), (N,), (N, 3), r"states must have shape \(37, 12\), got \(36, 12\)"),
        ((N, 11), (N,), (N, 3), r"states must have shape \(37, 12\), got \(37, 11\)"),
        ((N * 12,), (N,), (N, 3), r"states must have shape \(37, 12\), got \(444,\)"),
        ((N, 12), (N + 1,), (N, 3), r"u must have shape \(37,\), got \(38,\)"),
        ((N, 12), (N, 1), (N, 3), r"u must have shape \(37,\), got \(37, 1\)"),
        ((N, 12), (N,), (3, N), r"moments must have shape \(37, 3\), got \(3, 37\)"),
        ((N, 12), (N,), (N,), r"moments must have shape \(37, 3\), got \(37,\)"),
    ],
)
def test_wrong_shapes_name_expected_and_got(states, u, moments, message) -> None:
    batch = quadrs.BatchSimulator(N)
    with pytest.raises(quadrs.ShapeError, match=message) as err:
        batch.reset(np.zeros(states))
        batch.step(np.zeros(u), np.zeros(moments))
    assert isinstance(err.value, ValueError)


def test_non_finite_inputs_name_the_row() -> None:
    batch = quadrs.BatchSimulator(N)
    states = np.zeros((N, 12))
    states[5, 3] = np.nan
    with pytest.raises(quadrs.NonFiniteError, match="states row 5 contains NaN"):
        batch.reset(states)
    u = np.zeros(N)
    u[4] = np.inf
    with pytest.raises(quadrs.NonFiniteError, match=r"u\[4\] must be finite"):
        batch.step(u, np.zeros((N, 3)))
    m = np.zeros((N, 3))
    m[9, 2] = -np.inf
    with pytest.raises(quadrs.NonFiniteError, match="moments row 9 contains NaN"):
        batch.step(np.zeros(N), m)
    assert batch.t == 0.0


def test_singularity_names_the_row_as_the_scalar_simulator_fails() -> None:
    states = np.zeros((N, 12))
    states[13, 7] = np.pi / 2
    states[30, 7] = -np.pi / 2
    batch = quadrs.BatchSimulator(N)
    batch.reset(states)
    with pytest.raises(quadrs.SingularityError, match=r"^row 13: Euler singularity") as err:
        batch.step(np.ones(N), np.zeros((N, 3)))
    scalar = quadrs.Simulator()
    scalar.reset(states[13])
    with pytest.raises(quadrs.SingularityError) as scalar_err:
        scalar.step(1.0, np.zeros(3))
    assert str(err.value) == f"row 13: {scalar_err.value}"
    # A failed step changes nothing.
    assert batch.t == 0.0
    assert np.array_equal(bits(batch.state), bits(states))


# ---- step(..., steps=k): k plant steps per call with the inputs held (zero-order hold) ----


@pytest.mark.parametrize(("n", "threads"), [(N, 1), (3000, 2)])
def test_held_steps_equal_single_steps_and_simulator_bit_for_bit(rng: np.random.Generator, n: int, threads: int) -> None:
    p = quadrs.Params(m=1.3, jx=0.011, jy=0.013, jz=0.029)
    x0 = random_states(rng, n)
    held = quadrs.BatchSimulator(n, params=p, threads=threads)
    single = quadrs.BatchSimulator(n, params=p, threads=threads)
    held.reset(x0)
    single.reset(x0)
    check = range(0, n, max(1, n // 40))  # the scalar Simulator on a spread of rows
    sims = {}
    for i in check:
        sims[i] = quadrs.Simulator(params=p)
        sims[i].reset(x0[i])
    for steps in (5, 1, 3):
        u, m = random_inputs(rng, n)
        out = held.step(u, m, steps=steps)
        for _ in range(steps):
            want = single.step(u, m)
        assert np.array_equal(bits(out), bits(want))
        assert np.array_equal(bits(held.state), bits(want))
        for i, s in sims.items():
            for _ in range(steps):
                row = s.step(u[i], m[i])
            assert np.array_equal(bits(out[i]), bits(row)), f"row {i}"
    assert held.t == single.t == sims[0].t  # 9 steps of dt, summed one by one


def test_held_steps_read_strided_and_fortran_ordered_inputs_alike(rng: np.random.Generator) -> None:
    x0 = random_states(rng, N)
    u, m = random_inputs(rng, N)
    u_strided = np.repeat(u, 2)[::2]  # a non-contiguous view with the same values
    m_fortran = np.asfortranarray(m)
    assert not u_strided.flags.c_contiguous and not m_fortran.flags.c_contiguous
    a = quadrs.BatchSimulator(N)
    b = quadrs.BatchSimulator(N)
    a.reset(x0)
    b.reset(x0)
    assert np.array_equal(bits(a.step(u, m, steps=4)), bits(b.step(u_strided, m_fortran, steps=4)))
    u_strided[7] = np.nan
    with pytest.raises(quadrs.NonFiniteError, match=r"u\[7\] must be finite"):
        b.step(u_strided, m, steps=2)
    m_fortran[11, 1] = np.inf
    with pytest.raises(quadrs.NonFiniteError, match="moments row 11 contains NaN or infinity"):
        b.step(u, m_fortran, steps=2)


def fails_in_step(j: int) -> np.ndarray:
    """A state that steps into the Euler singularity in exactly step j (0-based) of 1 ms: theta
    climbs at q = 10 rad/s (phi = p = r = 0 keep q constant), and the last RK4 stage of step j is
    the first beyond the limit pi/2 - 1e-4."""
    s = np.zeros(12)
    s[10] = 10.0
    s[7] = (np.pi / 2 - 1e-4) - 10.0 * 1e-3 * (j + 0.5)
    return s


def test_held_step_error_is_the_one_single_steps_meet_first_and_changes_nothing() -> None:
    states = np.zeros((N, 12))
    states[3] = fails_in_step(3)  # lower row, later sub-step
    states[20] = fails_in_step(1)  # higher row, earlier: single steps meet this one first
    batch = quadrs.BatchSimulator(N)
    batch.reset(states)
    scalar = quadrs.Simulator()
    scalar.reset(states[20])
    scalar.step(0.0, np.zeros(3))
    with pytest.raises(quadrs.SingularityError) as scalar_err:
        scalar.step(0.0, np.zeros(3))
    with pytest.raises(quadrs.SingularityError) as err:
        batch.step(np.zeros(N), np.zeros((N, 3)), steps=6)
    assert str(err.value) == f"row 20 at sub-step 2 of the call: {scalar_err.value}"
    assert batch.t == 0.0
    assert np.array_equal(bits(batch.state), bits(states))
    # The same inputs one step at a time: the first step succeeds, the second names row 20.
    batch.step(np.zeros(N), np.zeros((N, 3)))
    with pytest.raises(quadrs.SingularityError, match=r"^row 20: Euler singularity"):
        batch.step(np.zeros(N), np.zeros((N, 3)))


@pytest.mark.parametrize("steps", [0, -1, 2.5, True, "3", 10**30, 10**12, 10**7 + 1])
def test_bad_step_counts_are_value_errors(steps: object) -> None:
    batch = quadrs.BatchSimulator(N)
    with pytest.raises(quadrs.ParameterError, match=r"steps must be an integer >= 1") as err:
        batch.step(np.zeros(N), np.zeros((N, 3)), steps=steps)  # type: ignore[arg-type]
    assert isinstance(err.value, ValueError)
    assert batch.t == 0.0


def _step_in_child(batch: quadrs.BatchSimulator, u: np.ndarray, m: np.ndarray, conn) -> None:
    conn.send(batch.step(u, m, steps=3))
    conn.close()


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_a_forked_child_steps_a_multithreaded_batch_without_hanging(rng: np.random.Generator) -> None:
    # A fork copies the batch but not its parked worker threads: the child must start its own
    # instead of waiting for workers that do not exist there.
    import multiprocessing

    n = 3000
    x0 = random_states(rng, n)
    u, m = random_inputs(rng, n)
    batch = quadrs.BatchSimulator(n, threads=2)
    batch.reset(x0)
    batch.step(u, m)  # starts the worker
    ctx = multiprocessing.get_context("fork")
    parent_end, child_end = ctx.Pipe()
    child = ctx.Process(target=_step_in_child, args=(batch, u, m, child_end))
    child.start()
    try:
        assert parent_end.poll(60.0), "the forked child did not answer within 60 s"
        got = parent_end.recv()
    finally:
        child.join(5.0)
        if child.is_alive():
            child.kill()
    want = batch.step(u, m, steps=3)
    assert np.array_equal(bits(got), bits(want))


# ---- bounded, interruptible calls ----------------------------------------------------------


def test_a_step_count_above_the_cap_is_refused_naming_the_cap() -> None:
    # 10**12 steps would be about 13 days of computing: refused at once, naming the cap.
    assert quadrs.BatchSimulator.MAX_STEPS == 10_000_000
    batch = quadrs.BatchSimulator(N)
    with pytest.raises(quadrs.ParameterError, match=r"at most BatchSimulator\.MAX_STEPS = 10000000 .* got 1000000000000$"):
        batch.step(np.zeros(N), np.zeros((N, 3)), steps=10**12)
    assert batch.t == 0.0


def test_a_long_call_equals_shorter_calls_bit_for_bit(rng: np.random.Generator) -> None:
    # A call of many steps is stepped in blocks with Ctrl-C checks between them: the same
    # sub-steps in the same order as calls of any length (here 4 calls of 5000, each one
    # block, against one call of 20 000 = three blocks for 37 vehicles).
    x0 = random_states(rng, N)
    x0[:, 9:12] *= 0.01
    long, short = quadrs.BatchSimulator(N), quadrs.BatchSimulator(N)
    long.reset(x0)
    short.reset(x0)
    u, m = np.full(N, 9.0), np.zeros((N, 3))
    out = long.step(u, m, steps=20_000)
    for _ in range(4):
        want = short.step(u, m, steps=5_000)
    assert np.array_equal(bits(out), bits(want)) and np.array_equal(bits(long.state), bits(want))
    assert long.t == short.t


def test_a_failing_block_of_a_long_call_names_its_sub_step_and_changes_nothing() -> None:
    # GIVEN row 20 pitching at 0.1 rad/s (theta reaches the singularity after ~15.7 s),
    states = np.zeros((N, 12))
    states[20, 10] = 0.1
    u, m = np.zeros(N), np.zeros((N, 3))
    # the sub-step where single steps meet it (found in calls of 1000, then one by one),
    probe = quadrs.BatchSimulator(N)
    probe.reset(states)
    done = 0
    while True:
        before = probe.state
        try:
            probe.step(u, m, steps=1000)
        except quadrs.SingularityError:
            break
        done += 1000
    probe.reset(before)
    while True:
        try:
            probe.step(u, m)
        except quadrs.SingularityError as e:
            scalar_message = str(e)
            break
        done += 1
    assert 10_000 < done < 20_000
    # WHEN one call of 20 000 steps (several blocks) meets it,
    batch = quadrs.BatchSimulator(N)
    batch.reset(states)
    with pytest.raises(quadrs.SingularityError) as err:
        batch.step(u, m, steps=20_000)
    # THEN the error names that sub-step of the call, and nothing changed.
    assert str(err.value) == scalar_message.replace("row 20:", f"row 20 at sub-step {done + 1} of the call:")
    assert batch.t == 0.0
    assert np.array_equal(bits(batch.state), bits(states))


@pytest.mark.usefixtures("sigint_raises")
def test_ctrl_c_interrupts_a_long_held_step_and_changes_nothing(rng: np.random.Generator) -> None:
    import os
    import signal
    import threading

    # GIVEN a call of hours (1000 vehicles x 10**7 steps) and Ctrl-C shortly after it starts,
    n = 1000
    x0 = random_states(rng, n)
    x0[:, 9:12] *= 0.01
    batch = quadrs.BatchSimulator(n)
    batch.reset(x0)
    u = np.full(n, 9.0)
    stop = threading.Event()

    def interrupt() -> None:
        # Until the call is over: the first SIGINT may arrive before it has begun.
        while not stop.wait(0.2):
            os.kill(os.getpid(), signal.SIGINT)

    killer = threading.Thread(target=interrupt)
    killer.start()
    try:
        # WHEN it runs, THEN KeyboardInterrupt ends it (between two blocks of steps),
        with pytest.raises(KeyboardInterrupt):
            while True:
                batch.step(u, np.zeros((n, 3)), steps=10_000_000)
    finally:
        stop.set()
        killer.join()
    # and, as for an error, nothing changed (the loop's first call never returned).
    assert batch.t == 0.0
    assert np.array_equal(bits(batch.state), bits(x0))


def test_one_batch_stepped_from_8_threads_steps_once_per_call(rng: np.random.Generator) -> None:
    # GIVEN one batch and 8 threads stepping it with the same inputs (and reading it),
    from concurrent.futures import ThreadPoolExecutor

    n, calls = 3000, 25
    x0 = random_states(rng, n)
    x0[:, 9:12] *= 0.01
    u, m = random_inputs(rng, n)
    shared = quadrs.BatchSimulator(n, threads=2)
    shared.reset(x0)

    def work(_: int) -> int:
        for _ in range(calls):
            assert shared.step(u, m, steps=2).shape == (n, 12)
            assert shared.state.shape == (n, 12) and shared.t > 0.0
        return calls

    # WHEN they all run, THEN no call fails ("Already borrowed" before) ...
    with ThreadPoolExecutor(8) as pool:
        assert sum(pool.map(work, range(8))) == 8 * calls
    # ... and each call was one whole step of 2: the state is 8 x 25 such calls in one thread.
    alone = quadrs.BatchSimulator(n)
    alone.reset(x0)
    for _ in range(8 * calls):
        want = alone.step(u, m, steps=2)
    assert np.array_equal(bits(shared.state), bits(want))
    assert shared.t == alone.t


@pytest.mark.parametrize("threads", [-1, 0, 2**40, 2**70, True, 1.5, "2"])
def test_bad_thread_counts_are_parameter_errors(threads: object) -> None:
    with pytest.raises(quadrs.ParameterError, match=r"^threads \(or None: all cores\) must be an integer in \[1, 4096\], got"):
        quadrs.BatchSimulator(10, threads=threads)  # type: ignore[arg-type]
    assert quadrs.BatchSimulator(10, threads=4096).threads == quadrs.BatchSimulator.MAX_THREADS
