"""Campaigns on any executor: identical rows in process, on a process pool, on Dask (and Ray);
retried chunks, failed runs with reasons, Ctrl-C with partial results, sweeps."""

from __future__ import annotations

import concurrent.futures
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

import quadrs  # noqa: E402
from quadrs.campaigns import Chunk, run_chunk  # noqa: E402

#: A paper example with perturbations: each run is a fraction of a second.
PAPER = {"torque_std": 0.5, "initial_attitude_std": 0.02}


def same(a: Any, b: Any) -> None:
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_exact=True)


@pytest.fixture(scope="module")
def pool() -> Iterator[ProcessPoolExecutor]:
    with ProcessPoolExecutor(2) as ex:
        yield ex


@pytest.fixture(scope="module")
def dask_client() -> Iterator[Any]:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0"
    ) as cluster, distributed.Client(cluster) as client:
        yield client


@pytest.fixture(scope="module")
def paper_reference() -> Any:
    return quadrs.monte_carlo("example2", 6, seed=3, progress=False, **PAPER)


# --- identical rows whatever runs them ----------------------------------------------------


def test_paper_rows_identical_in_process_on_a_process_pool_and_on_dask(
    paper_reference: Any, pool: ProcessPoolExecutor, dask_client: Any
) -> None:
    ref = paper_reference
    assert list(ref["run"]) == list(range(6)) and ref["completed"].all()
    # The perturbations really vary per run (identical rows across executors mean something).
    assert ref["final_x"].nunique() == 6
    on_pool = quadrs.monte_carlo("example2", 6, seed=3, executor=pool, chunk_size=2, progress=False, **PAPER)
    on_dask = quadrs.monte_carlo("example2", 6, seed=3, executor=dask_client, chunk_size=1, progress=False, **PAPER)
    same(ref, on_pool)
    same(ref, on_dask)
    assert on_dask.attrs == {"interrupted": False, "runs_requested": 6, "resubmitted_chunks": 0, "failed_chunks": 0}
    other_seed = quadrs.monte_carlo("example2", 6, seed=4, executor=pool, progress=False, **PAPER)
    assert not np.array_equal(other_seed["final_x"], ref["final_x"])


def test_vision_rows_identical_in_process_on_a_process_pool_and_on_dask(
    pool: ProcessPoolExecutor, dask_client: Any
) -> None:
    kw = {"duration": 10.0, "hover_settle": 0.2, "gusts": True}
    ref = quadrs.monte_carlo("hover", 2, seed=5, workers=1, progress=False, **kw)
    # (A run whose start offset is larger has not reached its hover hold in 10 s.)
    assert ref["completed"].all() and np.isfinite(ref["hover_std_x"]).any()
    assert ref["seed"].nunique() == 2
    same(ref, quadrs.monte_carlo("hover", 2, seed=5, executor=pool, chunk_size=1, progress=False, **kw))
    same(ref, quadrs.monte_carlo("hover", 2, seed=5, executor=dask_client, chunk_size=2, progress=False, **kw))


def test_projected_camera_rows_identical_in_process_on_a_process_pool_and_on_dask(
    pool: ProcessPoolExecutor, dask_client: Any
) -> None:
    kw = {"camera": "projected"}
    ref = quadrs.monte_carlo("landing", 4, seed=11, workers=1, progress=False, **kw)
    assert ref["completed"].all() and ref["success"].sum() >= 3
    # Every run is its own seeded landing (identical rows across executors mean something).
    assert ref["touchdown_error_m"].nunique() == 4
    same(ref, quadrs.monte_carlo("landing", 4, seed=11, executor=pool, chunk_size=1, progress=False, **kw))
    same(ref, quadrs.monte_carlo("landing", 4, seed=11, executor=dask_client, chunk_size=2, progress=False, **kw))
    # The config key sim.camera and the override are one option.
    by_config = quadrs.monte_carlo(
        "landing", 4, seed=11, config={"sim": {"camera": "projected"}}, executor=dask_client, progress=False
    )
    same(ref, by_config)


def test_a_bad_camera_name_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="camera must be one of rendered, projected"):
        quadrs.run_scenario("landing", camera="pinhole")
    with pytest.raises(ValueError, match="camera"):
        quadrs.run_scenario("landing", config={"sim": {"camera": "pinhole"}})


def test_a_chunk_gives_the_campaigns_rows_for_its_runs(paper_reference: Any) -> None:
    # Runs [3, 5) alone, in this process, are rows 3 and 4 of the whole campaign: a run draws
    # from (seed, i) alone, not from its chunk or from the runs before it.
    rows = run_chunk(Chunk("example2", 3, 2, 3, None, dict(PAPER)))
    same(pd.DataFrame(rows), paper_reference.iloc[3:5])


class ReversingExecutor:
    """Holds every submitted chunk and runs them in reverse order when the first is waited for:
    chunks finish in the opposite order to their runs."""

    def __init__(self) -> None:
        self.held: list[tuple[Future[Any], Callable[..., Any], tuple[Any, ...]]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Future[Any]:
        f: Future[Any] = _LazyFuture(self)
        self.held.append((f, fn, args))
        return f

    def run_all(self) -> None:
        while self.held:
            f, fn, args = self.held.pop()
            f.set_result(fn(*args))


class _LazyFuture(Future):  # type: ignore[type-arg]
    def __init__(self, ex: ReversingExecutor) -> None:
        super().__init__()
        self._ex = ex

    def done(self) -> bool:
        self._ex.run_all()
        return super().done()


def test_rows_do_not_depend_on_the_order_chunks_finish_in(paper_reference: Any) -> None:
    ex = ReversingExecutor()
    same(paper_reference, quadrs.monte_carlo("example2", 6, seed=3, executor=ex, chunk_size=1, progress=False, **PAPER))


def test_a_config_file_reaches_the_workers_as_its_contents(tmp_path: Path, pool: ProcessPoolExecutor) -> None:
    cfg = tmp_path / "quadd.toml"
    cfg.write_text("[sim]\nrtol = 1e-6\natol = 1e-9\n")
    ref = quadrs.monte_carlo("example2", 2, seed=1, config=cfg, progress=False, **PAPER)
    default = quadrs.monte_carlo("example2", 2, seed=1, progress=False, **PAPER)
    assert not np.array_equal(ref["final_x"], default["final_x"]), "the config must matter for this test"
    same(ref, quadrs.monte_carlo("example2", 2, seed=1, config=str(cfg), executor=pool, progress=False, **PAPER))


# --- failures -------------------------------------------------------------------------------


def test_a_run_that_fails_has_nan_figures_and_a_reason() -> None:
    # A large initial attitude puts some runs at the Euler singularity.
    df = quadrs.monte_carlo("example1", 8, seed=1, initial_attitude_std=1.2, progress=False)
    bad = df[~df["completed"]]
    good = df[df["completed"]]
    assert len(bad) > 0 and len(good) > 0
    assert bad["final_x"].isna().all() and not bad["success"].any()
    assert bad["reason"].str.contains("singular", case=False).all()
    assert (good["reason"] == "").all() and good["final_x"].notna().all()


class FlakyExecutor:
    """Delegates to a real executor, except that the futures of the chunks in ``fail`` raise
    (as a future whose worker died does), ``times`` times each."""

    def __init__(self, inner: Any, fail: set[int], times: int = 1) -> None:
        self.inner = inner
        self.left = {first: times for first in fail}
        self.submitted: list[tuple[int, int]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Any:
        chunk = args[0]
        self.submitted.append((chunk.first, chunk.attempt))
        if self.left.get(chunk.first, 0) > 0:
            self.left[chunk.first] -= 1
            f: Future[Any] = Future()
            f.set_exception(concurrent.futures.process.BrokenProcessPool("worker 1234 died (test)"))
            return f
        return self.inner.submit(fn, *args)


def test_a_chunk_whose_worker_dies_is_run_again(paper_reference: Any, pool: ProcessPoolExecutor) -> None:
    ex = FlakyExecutor(pool, fail={2})
    df = quadrs.monte_carlo("example2", 6, seed=3, executor=ex, chunk_size=2, progress=False, **PAPER)
    same(paper_reference, df)
    assert sorted(ex.submitted) == [(0, 0), (2, 0), (2, 1), (4, 0)]
    assert df.attrs["resubmitted_chunks"] == 1 and df.attrs["failed_chunks"] == 0


def test_a_chunk_that_fails_twice_reports_its_runs_failed(paper_reference: Any, pool: ProcessPoolExecutor) -> None:
    ex = FlakyExecutor(pool, fail={2}, times=2)
    df = quadrs.monte_carlo("example2", 6, seed=3, executor=ex, chunk_size=2, progress=False, **PAPER)
    assert list(df["run"]) == list(range(6))
    lost = df[df["run"].isin([2, 3])]
    assert not lost["completed"].any() and not lost["success"].any()
    assert lost["final_x"].isna().all()
    assert lost["reason"].str.contains("runs \\[2, 4\\) failed twice").all()
    assert lost["reason"].str.contains("worker 1234 died").all()
    same(df[~df["run"].isin([2, 3])], paper_reference[~paper_reference["run"].isin([2, 3])])
    assert df.attrs["failed_chunks"] == 1


def test_failed_vision_runs_keep_their_seeds() -> None:
    # Lost chunks' rows name the seeds the runs would have used, so they can be re-run.
    ok = quadrs.monte_carlo("hover", 2, seed=9, duration=1.0, workers=1, progress=False)
    lost = pd.DataFrame(quadrs.campaigns._failed_chunk(Chunk("hover", 0, 2, 9, None), "lost"))
    assert list(lost["seed"]) == list(ok["seed"])
    assert lost["touchdown_error_m"].isna().all() and list(lost["reason"]) == ["lost", "lost"]



def die_once_then_run(marker: str, chunk: Chunk) -> Any:
    """Kills its worker process the first time it runs (no exception, no cleanup), then runs
    the chunk."""
    if not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os._exit(13)
    return run_chunk(chunk)


class KillFirstChunk:
    """Sends the first chunk to :func:`die_once_then_run`."""

    def __init__(self, client: Any, marker: Path) -> None:
        self.client = client
        self.marker = str(marker)
        self.first = True

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Any:
        if self.first:
            self.first = False
            return self.client.submit(die_once_then_run, self.marker, *args)
        return self.client.submit(fn, *args)


def test_rows_survive_a_dask_worker_that_dies(paper_reference: Any, dask_client: Any, tmp_path: Path) -> None:
    import cloudpickle

    # The worker processes cannot import this test module: ship the function by value.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        marker = tmp_path / "died"
        df = quadrs.monte_carlo(
            "example2", 6, seed=3, executor=KillFirstChunk(dask_client, marker), chunk_size=3, progress=False, **PAPER
        )
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists(), "a worker must have died for this test to mean anything"
    same(paper_reference, df)


# --- Ctrl-C ---------------------------------------------------------------------------------


def interrupt_on_first_progress() -> Callable[[int, int], None]:
    """A progress callback that sends this process SIGINT (Ctrl-C) once some runs are done."""
    sent = []

    def progress(done: int, total: int) -> None:
        if done > 0 and not sent:
            sent.append(done)
            os.kill(os.getpid(), signal.SIGINT)

    return progress


@pytest.mark.usefixtures("sigint_raises")
def test_ctrl_c_in_process_returns_the_finished_runs(paper_reference: Any) -> None:
    n = 400
    df = quadrs.monte_carlo(
        "example2", n, seed=3, workers=1, progress=interrupt_on_first_progress(), **PAPER
    )
    assert df.attrs["interrupted"] is True and df.attrs["runs_requested"] == n
    assert 1 <= len(df) < n
    # One worker runs in order: the finished runs are the first ones, with the campaign's rows.
    assert list(df["run"]) == list(range(len(df)))
    k = min(len(df), len(paper_reference))
    same(df.iloc[:k], paper_reference.iloc[:k])


class FirstChunksOnly:
    """Runs the chunks starting before ``upto`` at once; the others never finish (a cluster
    that hangs) until cancelled."""

    def __init__(self, upto: int) -> None:
        self.upto = upto
        self.hanging: list[Future[Any]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Future[Any]:
        f: Future[Any] = Future()
        if args[0].first < self.upto:
            f.set_result(fn(*args))
        else:
            self.hanging.append(f)
        return f


@pytest.mark.usefixtures("sigint_raises")
def test_ctrl_c_on_an_executor_returns_the_finished_chunks_and_cancels_the_rest(paper_reference: Any) -> None:
    ex = FirstChunksOnly(upto=4)
    df = quadrs.monte_carlo(
        "example2", 6, seed=3, executor=ex, chunk_size=2, progress=interrupt_on_first_progress(), **PAPER
    )
    assert df.attrs["interrupted"] is True
    # The interrupt came after the first chunk; the second had finished too; the third hangs.
    assert set(df["run"]) <= {0, 1, 2, 3} and {0, 1} <= set(df["run"])
    same(df, paper_reference.iloc[: len(df)])
    assert ex.hanging and all(f.cancelled() for f in ex.hanging)


def test_sigint_raises_even_when_this_process_was_started_ignoring_it(sigint_raises: None) -> None:
    # The fixture's promise, which the Ctrl-C tests above rely on: with SIGINT ignored (as in
    # a background job) they would wait for a KeyboardInterrupt that never comes.
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5.0)  # the handler raises at the latest when the sleep ends


# --- waiting for the work -------------------------------------------------------------------


def test_a_job_wait_returns_true_once_the_runs_are_done_and_false_on_timeout() -> None:
    # GIVEN a job of two short runs, WHEN waited for without a limit, THEN it has ended.
    job = quadrs._quadrs.MonteCarloJob("example2", 2, seed=3, workers=1, **PAPER)
    assert job.wait() is True and job.done() == 2
    assert job.wait(0.0) is True  # and stays ended
    assert list(job.join()["run"]) == [0, 1]
    # GIVEN an hour-long run, WHEN waited for 0 s, THEN it has not ended (and cancel ends it).
    long = quadrs._quadrs.MonteCarloJob("hover", 1, duration=3600.0)
    try:
        assert long.wait(0.0) is False and long.done() == 0
    finally:
        long.cancel()
    with pytest.raises(quadrs.ParameterError, match="timeout must be a finite number >= 0"):
        long.wait(-1.0)
    with pytest.raises(quadrs.ParameterError, match="timeout \\[s\\] must be a real number"):
        long.wait("soon")


class BareFuture:
    """A future with only done(), result() and cancel() (no add_done_callback): polled."""

    def __init__(self, inner: Future[Any]) -> None:
        self.inner = inner

    def done(self) -> bool:
        return self.inner.done()

    def result(self) -> Any:
        return self.inner.result()

    def cancel(self) -> bool:
        return self.inner.cancel()


class BareFutures:
    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> BareFuture:
        return BareFuture(self.inner.submit(fn, *args))


def test_futures_without_done_callbacks_are_polled(paper_reference: Any, pool: ProcessPoolExecutor) -> None:
    df = quadrs.monte_carlo("example2", 6, seed=3, executor=BareFutures(pool), chunk_size=2, progress=False, **PAPER)
    same(paper_reference, df)


class Returning:
    """An executor whose submit returns ``what`` instead of a future."""

    def __init__(self, what: Any) -> None:
        self.what = what

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Any:
        return self.what

    def __repr__(self) -> str:
        return f"Returning({self.what!r})"


@pytest.mark.parametrize("what", [None, 42])
def test_an_executor_whose_submit_returns_no_future_is_a_parameter_error(what: Any) -> None:
    with pytest.raises(quadrs.ParameterError, match=rf"executor Returning\({what}\): submit\(fn, \*args\) returned {what}, which is not a future"):
        quadrs.monte_carlo("example2", 4, executor=Returning(what), chunk_size=2, progress=False)


class ResultOf:
    """An executor whose futures return ``what`` instead of the chunk's rows; it records the
    futures it made."""

    def __init__(self, what: Any) -> None:
        self.what = what
        self.futures: list[Future[Any]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Future[Any]:
        f: Future[Any] = Future()
        if not self.futures:
            f.set_result(self.what)
        self.futures.append(f)
        return f

    def __repr__(self) -> str:
        return "ResultOf()"


@pytest.mark.parametrize(
    ("what", "message"),
    [
        (None, "returned a NoneType: None"),
        ({}, "returned columns \\[\\], expected \\[.*'final_x'"),
        ({"run": 1}, "returned columns \\['run'\\], expected"),
        (42, "returned a int: 42"),
    ],
)
def test_an_executor_whose_futures_return_no_rows_is_a_parameter_error(what: Any, message: str) -> None:
    ex = ResultOf(what)
    with pytest.raises(quadrs.ParameterError, match=rf"^executor ResultOf\(\): the future of runs \[0, 2\) {message}"):
        quadrs.monte_carlo("example2", 6, executor=ex, chunk_size=2, progress=False)
    # What was still pending is cancelled.
    assert len(ex.futures) == 3 and all(f.cancelled() for f in ex.futures[1:])


def test_an_executor_whose_futures_return_other_runs_is_a_parameter_error() -> None:
    wrong = run_chunk(Chunk("example2", 4, 2, 3, None))

    class OtherRuns:
        def submit(self, fn: Callable[..., Any], /, *args: Any) -> Future[Any]:
            f: Future[Any] = Future()
            f.set_result(wrong)
            return f

    with pytest.raises(quadrs.ParameterError, match=r"the future of runs \[0, 2\) returned runs \[4, 5\], expected \[0, 2\)"):
        quadrs.monte_carlo("example2", 2, seed=3, executor=OtherRuns(), chunk_size=2, progress=False)


# --- sweeps ---------------------------------------------------------------------------------


def test_sweep_is_one_tidy_row_per_run_with_the_grid_columns(pool: ProcessPoolExecutor) -> None:
    grid = {"torque_std": [0.0, 0.5], "initial_attitude_std": [0.0, 0.01, 0.02]}
    df = quadrs.sweep("example2", grid, n=2, seed=3, progress=False)
    assert len(df) == 2 * 3 * 2
    assert list(df.columns[:3]) == ["torque_std", "initial_attitude_std", "run"]
    assert {"final_x", "success", "completed", "reason"} <= set(df.columns)
    points = df.groupby(["torque_std", "initial_attitude_std"]).size()
    assert len(points) == 6 and (points == 2).all()
    # Each point is exactly monte_carlo with that override, same seed (common random numbers).
    one = df[(df["torque_std"] == 0.5) & (df["initial_attitude_std"] == 0.02)].drop(columns=list(grid))
    same(one, quadrs.monte_carlo("example2", 2, seed=3, progress=False, **PAPER))
    # The zero-perturbation point is the pinned Example 2 in every run.
    zero = df[(df["torque_std"] == 0.0) & (df["initial_attitude_std"] == 0.0)]
    assert zero["final_x"].nunique() == 1
    # The same sweep on an executor gives the same frame.
    same(df, quadrs.sweep("example2", grid, n=2, seed=3, executor=pool, chunk_size=1, progress=False))
    assert df.attrs["grid"] == grid and df.attrs["runs_requested"] == 12 and df.attrs["interrupted"] is False


def test_sweep_of_landings_has_gust_columns(dask_client: Any) -> None:
    df = quadrs.sweep("hover", {"gust_peak": [0.0, 2.0]}, n=1, seed=2, duration=3.0, executor=dask_client, progress=False)
    assert list(df["gust_peak"]) == [0.0, 2.0] and list(df["run"]) == [0, 0]
    assert df["seed"].nunique() == 1  # the same run seed at every gust peak


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ({"gust_peek": [1.0]}, "gust_peek"),
        ({"gust_peak": []}, "grid\\['gust_peak'\\] is empty"),
        ({}, "non-empty"),
        ({"seed": [1, 2]}, "seed cannot be a grid key"),
        ({"gust_peak": 2.0}, "must be a list"),
        ({"gust_peak": [1.0, -1.0]}, "gust_peak must be >= 0"),
    ],
)
def test_sweep_rejects_a_bad_grid(grid: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        quadrs.sweep("hover", grid, n=1, progress=False)


def test_campaigns_reject_bad_arguments() -> None:
    with pytest.raises(quadrs.ParameterError, match="executor must have a submit"):
        quadrs.monte_carlo("example2", 2, executor=object(), progress=False)
    with pytest.raises(quadrs.ParameterError, match="chunk_size"):
        quadrs.monte_carlo("example2", 2, executor=ReversingExecutor(), chunk_size=0, progress=False)
    with pytest.raises(quadrs.ParameterError, match="seed"):
        quadrs.monte_carlo("example2", 2, seed=-1, progress=False)
    with pytest.raises(quadrs.ParameterError, match="given as an override"):
        quadrs.sweep("hover", {"gust_peak": [1.0]}, n=1, gust_peak=2.0, progress=False)
    with pytest.raises(quadrs.ParameterError, match="unknown scenario option \"nope\""):
        quadrs.monte_carlo("example2", 2, executor=ReversingExecutor(), nope=1.0, progress=False)


# --- the wind figure -------------------------------------------------------------------------


def test_wind_stats_are_percentiles_of_the_touchdowns_and_the_success_rate() -> None:
    from quadrs import figures

    df = pd.DataFrame(
        {
            "gust_peak": [0.0] * 4 + [2.0] * 4,
            "touchdown_error_m": [0.01, 0.02, 0.03, 0.04, 0.1, np.nan, 0.3, 0.2],
            "success": [True, True, True, False, True, False, True, False],
        }
    )
    s = figures.wind_stats(df)
    assert list(s["gust_peak"]) == [0.0, 2.0]
    assert list(s["runs"]) == [4, 4] and list(s["touchdowns"]) == [4, 3]
    assert list(s["success_rate"]) == [0.75, 0.5]
    assert s["p50_m"].iloc[0] == pytest.approx(0.025) and s["p50_m"].iloc[1] == pytest.approx(0.2)
    assert s["p95_m"].iloc[1] == pytest.approx(np.percentile([0.1, 0.3, 0.2], 95))


# --- Ray --------------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_rows_identical_on_ray(paper_reference: Any) -> None:
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install ray)")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        df = quadrs.monte_carlo(
            "example2", 6, seed=3, executor=quadrs.ray_executor(), chunk_size=2, progress=False, **PAPER
        )
    finally:
        ray.shutdown()
    same(paper_reference, df)
