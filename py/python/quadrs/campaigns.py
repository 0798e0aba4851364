"""Monte Carlo campaigns and parameter sweeps, in process or on any executor.

A campaign is ``n`` runs of one scenario; run ``i`` draws everything random from ``(seed, i)``
alone, so a run's row is the same whichever process computes it, in whatever order, with any
number of workers or chunks. In process, the runs go to Rust threads (``MonteCarloJob``). With
an ``executor`` — anything with concurrent.futures' ``submit(fn, *args)``: a
``ProcessPoolExecutor``, a ``dask.distributed.Client``, :func:`ray_executor` — the runs are cut
into picklable :class:`Chunk` s (scenario, config as a dict of TOML sections, overrides, seed, a
range of run indices), each of which a worker runs through the same Rust path
(:func:`run_chunk`). The scheduling is the executor's; this module only submits, waits, retries
a failed chunk once, and stitches the rows back together in run order.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import math
import os
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, Union

import numpy as np

from . import _quadrs

#: A progress report: ``progress(done_runs, total_runs)``, called in the calling thread.
ProgressCallback = Callable[[int, int], None]
Progress = Union[bool, ProgressCallback, None]

#: Runs per chunk at most by default (a landing is ~2 s, so a lost chunk costs < 40 s).
MAX_DEFAULT_CHUNK = 16
#: Chunks per campaign (per sweep point) aimed at by default, for load balance.
DEFAULT_CHUNKS = 64


class SubmitExecutor(Protocol):
    """What ``executor=`` needs: concurrent.futures' ``submit`` returning a future with
    ``done()``, ``result()`` and ``cancel()`` (concurrent.futures, Dask and Ray futures all do),
    whose result is what :func:`run_chunk` returned. A future with ``add_done_callback`` (all
    three have it) is waited for without polling."""

    def submit(self, fn: Callable[..., Any], /, *args: Any) -> Any: ...


@dataclass(frozen=True)
class Chunk:
    """Runs ``[first, first + count)`` of one campaign (one sweep point): everything a worker
    needs, picklable. ``attempt`` counts re-submissions (it also keeps a re-submitted chunk's
    Dask key distinct from the failed one's)."""

    scenario: str
    first: int
    count: int
    seed: int
    config: dict[str, Any] | None
    overrides: dict[str, Any] = field(default_factory=dict)
    threads: int | None = 1
    point: int = 0
    attempt: int = 0

    @property
    def runs(self) -> range:
        return range(self.first, self.first + self.count)


def _columns(d: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """A job's rows (dict of lists) as typed numpy columns."""
    out: dict[str, np.ndarray] = {}
    for k, v in d.items():
        if k == "seed":
            out[k] = np.asarray(v, dtype=np.uint64)
        elif k == "run":
            out[k] = np.asarray(v, dtype=np.int64)
        elif k == "reason":
            out[k] = np.asarray(v, dtype=object)
        elif k in ("success", "completed"):
            out[k] = np.asarray(v, dtype=bool)
        else:
            out[k] = np.asarray(v, dtype=np.float64)
    return out


def run_chunk(chunk: Chunk) -> dict[str, np.ndarray]:
    """Runs one chunk in this process (on ``chunk.threads`` Rust threads) and returns its rows
    as numpy columns. This is the function executors run; it is importable, so it pickles by
    reference."""
    job = _quadrs.MonteCarloJob(
        chunk.scenario,
        chunk.count,
        seed=chunk.seed,
        workers=chunk.threads,
        config=chunk.config,
        first=chunk.first,
        **chunk.overrides,
    )
    return _columns(job.join())


def _failed_chunk(chunk: Chunk, reason: str) -> dict[str, np.ndarray]:
    return _columns(_quadrs._failed_runs(chunk.scenario, chunk.first, chunk.count, chunk.seed, reason))


def _portable_config(config: Any) -> dict[str, Any] | None:
    """``config=`` as a picklable dict of TOML sections: a dict as it is, a file read here (the
    workers need not see the file)."""
    if config is None or isinstance(config, dict):
        return config
    if isinstance(config, (str, os.PathLike)):
        try:
            import tomllib
        except ImportError:  # Python < 3.11
            try:
                import tomli as tomllib  # type: ignore[no-redef]
            except ImportError:
                raise _quadrs.ParameterError(
                    "a config file with executor= needs Python >= 3.11 (tomllib) or tomli; pass a dict instead"
                ) from None
        with open(config, "rb") as f:
            return tomllib.load(f)
    raise _quadrs.ParameterError(f"config must be a path to a quadd TOML file or a dict of its sections, got {config!r}")


def _check_int(what: str, v: Any, lo: int, hi: int) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        raise _quadrs.ParameterError(f"{what} must be an integer in [{lo}, {hi}], got {v!r}")
    return v


def _check_executor(executor: Any) -> None:
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise _quadrs.ParameterError(
            "executor must have a submit(fn, *args) method (concurrent.futures.Executor, "
            f"dask.distributed.Client, quadrs.ray_executor()), got {executor!r}"
        )


class _Reporter:
    """Progress as a tqdm bar (``progress=True``, or by default on a terminal), a callback, or
    nothing."""

    def __init__(self, progress: Progress, total: int, desc: str) -> None:
        self.total = total
        self.done = 0
        self._callback: ProgressCallback | None = None
        self._bar: Any = None
        if callable(progress) and not isinstance(progress, bool):
            self._callback = progress
        elif progress or (progress is None and sys.stderr.isatty()):
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total, desc=desc, unit="run")
            except ImportError:
                self._bar = None

    def update(self, done: int) -> None:
        if done <= self.done:
            return
        if self._bar is not None:
            self._bar.update(done - self.done)
        self.done = done
        if self._callback is not None:
            self._callback(done, self.total)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


@dataclass
class _Outcome:
    """The rows of every finished chunk (keyed by (point, first)), and how the campaign went."""

    rows: dict[tuple[int, int], dict[str, np.ndarray]] = field(default_factory=dict)
    interrupted: bool = False
    resubmitted: int = 0
    failed_chunks: int = 0


#: The longest a campaign waits before it reports progress (and, on an executor, before it
#: checks futures that cannot call back) [s]; a finished job or future wakes it at once.
PROGRESS_INTERVAL = 0.05


def _run_in_process(chunks: Sequence[Chunk], reporter: _Reporter) -> _Outcome:
    """One Rust job per chunk, one after the other, each on all its threads. Each job is
    waited for in Rust (GIL released), which returns the moment it ends, or every 50 ms to
    report progress and let Ctrl-C through."""
    out = _Outcome()
    before = 0
    for c in chunks:
        job = _quadrs.MonteCarloJob(
            c.scenario, c.count, seed=c.seed, workers=c.threads, config=c.config, first=c.first, **c.overrides
        )
        try:
            while not job.wait(PROGRESS_INTERVAL):
                reporter.update(before + job.done())
            rows = job.join()
        except KeyboardInterrupt:
            job.cancel()
            out.rows[(c.point, c.first)] = _columns(job.join(partial=True))
            out.interrupted = True
            return out
        out.rows[(c.point, c.first)] = _columns(rows)
        before += c.count
        reporter.update(before)
    return out


class _Wakeup:
    """Wakes the collecting thread when a future finishes: each future gets a done-callback
    that sets one event (concurrent.futures and Ray futures call it in the thread that
    finishes them, Dask futures in the client's thread) — the waiting of
    ``concurrent.futures.wait``, for any future that has ``add_done_callback``."""

    def __init__(self) -> None:
        self._event = threading.Event()
        #: Whether some future has no ``add_done_callback``: then the wait is a poll.
        self.polls = False

    def watch(self, future: Any) -> None:
        add = getattr(future, "add_done_callback", None)
        if not callable(add):
            self.polls = True
            return
        try:
            add(self._notify)
        except Exception:  # noqa: BLE001 - a future that refuses callbacks is polled instead
            self.polls = True

    def _notify(self, _future: Any) -> None:
        self._event.set()

    def arm(self) -> None:
        """Forget earlier wake-ups; call before looking at the futures, so that one finishing
        after the look wakes the next :meth:`wait`."""
        self._event.clear()

    def wait(self) -> None:
        """Until a future finishes, or the progress interval (a short poll for futures that
        cannot call back) has passed; Ctrl-C interrupts it."""
        self._event.wait(0.02 if self.polls else PROGRESS_INTERVAL)


def _future_or_error(executor: SubmitExecutor, f: Any) -> Any:
    """``f`` if it is a future (``done()``, ``result()``, ``cancel()``), else the executor is
    not one ``monte_carlo`` can use: a ParameterError naming it."""
    if all(callable(getattr(f, m, None)) for m in ("done", "result", "cancel")):
        return f
    raise _quadrs.ParameterError(
        f"executor {executor!r}: submit(fn, *args) returned {f!r}, which is not a future "
        "(it needs done(), result() and cancel(), as concurrent.futures.Future has)"
    )


def _submit(executor: SubmitExecutor, chunk: Chunk) -> Any:
    """``executor.submit(run_chunk, chunk)``; a submit that raises (a broken pool) becomes a
    failed future, so it is retried or reported like a chunk whose worker died. A submit that
    returns something other than a future is a ParameterError."""
    try:
        f = executor.submit(run_chunk, chunk)
    except Exception as e:  # noqa: BLE001 - any executor's failure is the chunk's failure
        failed: concurrent.futures.Future[Any] = concurrent.futures.Future()
        failed.set_exception(e)
        return failed
    return _future_or_error(executor, f)


def _rows_or_error(executor: SubmitExecutor, c: Chunk, rows: Any, columns: frozenset[str]) -> dict[str, np.ndarray]:
    """A future's result if it is what :func:`run_chunk` returns for ``c`` (its columns, each
    an array of ``c.count`` rows, the runs of ``c``), else a ParameterError naming the
    executor: it did not run ``fn(*args)`` as submitted."""
    why = None
    if not isinstance(rows, Mapping):
        why = f"a {type(rows).__name__}: {rows!r:.80}"
    elif set(rows) != columns:
        why = f"columns {sorted(map(str, rows))}, expected {sorted(columns)}"
    else:
        bad = [k for k, v in rows.items() if not isinstance(v, np.ndarray) or v.shape != (c.count,)]
        if bad:
            why = f"columns {bad} that are not arrays of {c.count} rows"
        elif not np.array_equal(rows["run"], np.arange(c.first, c.first + c.count)):
            why = f"runs {[int(r) for r in rows['run'][:8]]}, expected [{c.first}, {c.first + c.count})"
    if why is None:
        return dict(rows)
    raise _quadrs.ParameterError(
        f"executor {executor!r}: the future of runs [{c.first}, {c.first + c.count}) returned {why}; "
        "an executor's future must return what fn(*args) returned, for the fn and args given to submit()"
    )


def _cancel_all(pending: Mapping[Any, tuple[Any, Chunk]]) -> None:
    for f, _ in pending.values():
        try:
            f.cancel()
        except Exception:  # noqa: BLE001, S110 - best effort: the campaign ends anyway
            pass


def _run_on_executor(executor: SubmitExecutor, chunks: Sequence[Chunk], reporter: _Reporter) -> _Outcome:
    """Submits every chunk, then collects them as they finish (woken by the futures'
    done-callbacks). A chunk whose future raises is submitted once more; if that fails too
    its runs are reported failed with the reason. Ctrl-C (KeyboardInterrupt, also from a
    progress callback) cancels what is pending and returns what finished. An executor that
    returns something other than futures of :func:`run_chunk`'s rows is a ParameterError
    (what is pending is cancelled)."""
    out = _Outcome()
    pending: dict[tuple[int, int], tuple[Any, Chunk]] = {}
    done_runs = 0
    wakeup = _Wakeup()
    columns = frozenset(_quadrs._failed_runs(chunks[0].scenario, 0, 0, 0, "")) if chunks else frozenset()
    try:
        for c in chunks:
            f = _submit(executor, c)
            pending[(c.point, c.first)] = (f, c)
            wakeup.watch(f)
        while pending:
            wakeup.arm()
            ready = [k for k, (f, _) in pending.items() if f.done()]
            if not ready:
                wakeup.wait()
                continue
            for k in ready:
                f, c = pending.pop(k)
                try:
                    result = f.result()
                except Exception as e:  # noqa: BLE001 - a worker's failure of any kind
                    if c.attempt == 0:
                        out.resubmitted += 1
                        retry = replace(c, attempt=1)
                        f = _submit(executor, retry)
                        pending[k] = (f, retry)
                        wakeup.watch(f)
                        continue
                    out.failed_chunks += 1
                    why = f"runs [{c.first}, {c.first + c.count}) failed twice on the executor: {type(e).__name__}: {e}"
                    rows = _failed_chunk(c, why)
                else:
                    rows = _rows_or_error(executor, c, result, columns)
                out.rows[k] = rows
                done_runs += c.count
                reporter.update(done_runs)
    except KeyboardInterrupt:
        out.interrupted = True
        _cancel_all(pending)
    except BaseException:
        _cancel_all(pending)
        raise
    return out


def _chunks(
    scenario: str,
    points: Sequence[dict[str, Any]],
    n: int,
    seed: int,
    config: dict[str, Any] | None,
    threads: int | None,
    chunk_size: int,
) -> list[Chunk]:
    return [
        Chunk(scenario, first, min(chunk_size, n - first), seed, config, dict(ov), threads, point)
        for point, ov in enumerate(points)
        for first in range(0, n, chunk_size)
    ]


def _campaign(
    scenario: str,
    points: Sequence[dict[str, Any]],
    n: int,
    seed: int,
    workers: int | None,
    executor: Any,
    config: Any,
    progress: Progress,
    chunk_size: int | None,
    points_checked: bool = False,
) -> tuple[dict[str, np.ndarray], np.ndarray, _Outcome]:
    """Runs ``n`` runs at each point (overrides); returns the rows in (point, run) order, the
    point index of each row, and the outcome. ``points_checked``: the caller has checked every
    point with ``_check_scenario`` already (a sweep does, to name the bad point)."""
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 1_000_000:
        raise _quadrs.ParameterError(f"n must be a positive integer (at most 1 000 000), got {n!r}")
    _check_int("seed", seed, 0, 2**64 - 1)
    _check_executor(executor)
    if workers is not None:
        _check_int("workers", workers, 1, 4096)
    if chunk_size is not None:
        _check_int("chunk_size", chunk_size, 1, 1_000_000)
    if not points_checked:
        for ov in points:
            _quadrs._check_scenario(scenario, config=config, **ov)
    reporter = _Reporter(progress, n * len(points), f"monte_carlo({scenario})")
    try:
        if executor is None:
            # In process: one job per point over all its runs, on `workers` threads (None: all cores).
            chunks = _chunks(scenario, points, n, seed, config, workers, n)
            outcome = _run_in_process(chunks, reporter)
        else:
            size = chunk_size or max(1, min(MAX_DEFAULT_CHUNK, math.ceil(n / DEFAULT_CHUNKS)))
            chunks = _chunks(scenario, points, n, seed, _portable_config(config), workers or 1, size)
            outcome = _run_on_executor(executor, chunks, reporter)
    finally:
        reporter.close()
    keys = sorted(outcome.rows)
    parts = [outcome.rows[k] for k in keys]
    if not parts:
        empty = _columns(_quadrs._failed_runs(scenario, 0, 0, seed, ""))
        return empty, np.zeros(0, dtype=np.int64), outcome
    columns = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    point_of_row = np.concatenate([np.full(len(p["run"]), k[0], dtype=np.int64) for k, p in zip(keys, parts)])
    return columns, point_of_row, outcome


def _frame(columns: dict[str, np.ndarray], outcome: _Outcome, n: int) -> Any:
    import pandas as pd

    df = pd.DataFrame(columns)
    df.attrs["interrupted"] = outcome.interrupted
    df.attrs["runs_requested"] = n
    df.attrs["resubmitted_chunks"] = outcome.resubmitted
    df.attrs["failed_chunks"] = outcome.failed_chunks
    return df


def monte_carlo(
    scenario: str,
    n: int,
    seed: int = 0,
    workers: int | None = None,
    executor: SubmitExecutor | None = None,
    config: Any = None,
    progress: Progress = None,
    chunk_size: int | None = None,
    **overrides: Any,
) -> Any:
    """Runs ``n`` seeded, perturbed copies of ``scenario``; one row per run, in run order.

    Run ``i`` draws its perturbations (vision scenarios: its seed) from ``(seed, i)`` alone, so
    the rows are the same in process and on any ``executor``, for any ``workers`` and
    ``chunk_size``. ``overrides`` are those of :func:`run_scenario`; ``config`` is
    :func:`run_scenario`'s (a TOML path or dict; with an executor a file is read here and sent
    as a dict).

    In process (``executor=None``) the runs share ``workers`` Rust threads (default: all
    cores). With ``executor`` (anything with concurrent.futures' ``submit()``:
    ``ProcessPoolExecutor``, ``dask.distributed.Client``, :func:`ray_executor`) the runs are cut
    into chunks of ``chunk_size`` runs (default ``ceil(n / 64)``, at most 16), each run in a
    worker on ``workers`` threads (default 1). A chunk whose future raises (its worker died) is
    submitted once more; if it fails again its runs get NaN figures, ``completed`` false and
    the error in ``reason``.

    Returns a pandas DataFrame (pandas is a dependency of quadrs). Columns:
    ``run``; paper examples ``final_x``, ``final_y``, ``final_z`` [m],
    ``final_position_error_m``, ``final_attitude_rad``, ``max_tilt_rad``,
    ``max_horizontal_error_m``; vision scenarios ``touchdown_x``, ``touchdown_y`` [m,
    relative to the pad at touchdown], ``touchdown_error_m``, ``touchdown_speed`` [m/s,
    relative to the pad], ``time`` [s], ``hover_std_x/y/z`` [m], ``touchdown_yaw_error_rad``
    [rad, vehicle minus pad heading in [-pi, pi]], ``seed`` (the run's own seed: ``run_scenario(name, seed=...)``
    replays it); then ``success``, ``completed`` and ``reason`` (empty unless the run failed).

    ``progress``: a tqdm bar when true (default: when stderr is a terminal), or a callable
    ``progress(done_runs, total_runs)``. Ctrl-C (KeyboardInterrupt, also raised from a
    progress callback) stops the campaign and returns the rows of the runs that finished, with
    ``df.attrs["interrupted"] = True`` (False otherwise); ``df.attrs`` also has
    ``runs_requested``, ``resubmitted_chunks`` and ``failed_chunks``.
    """
    columns, _, outcome = _campaign(scenario, [overrides], n, seed, workers, executor, config, progress, chunk_size)
    return _frame(columns, outcome, n)


def sweep(
    scenario: str,
    grid: Mapping[str, Sequence[Any]],
    n: int,
    seed: int = 0,
    workers: int | None = None,
    executor: SubmitExecutor | None = None,
    config: Any = None,
    progress: Progress = None,
    chunk_size: int | None = None,
    **overrides: Any,
) -> Any:
    """Runs :func:`monte_carlo`'s ``n`` seeded runs at every point of ``grid`` (the Cartesian
    product of its override lists, e.g. ``{"gust_peak": [0, 2, 4], "start_offset_max": [0.5,
    1.0]}``) and returns one tidy pandas DataFrame: one row per run, the grid columns first.

    Every point uses the same ``seed``, so run ``i`` of each point draws the same random
    numbers (common random numbers: differences between points are the grid's, not the
    noise's). ``overrides`` apply at every point; ``executor``, ``workers``, ``config``,
    ``progress`` and ``chunk_size`` are :func:`monte_carlo`'s, and the chunks of all points go
    to the executor at once. ``df.attrs`` has ``interrupted`` (Ctrl-C: the finished runs are
    returned), ``grid``, ``runs_requested``, ``resubmitted_chunks`` and ``failed_chunks``.
    """
    import pandas as pd

    if not isinstance(grid, Mapping) or not grid:
        raise _quadrs.ParameterError(f"grid must be a non-empty dict of override -> list of values, got {grid!r}")
    keys = list(grid)
    values: list[list[Any]] = []
    for k in keys:
        if not isinstance(k, str):
            raise _quadrs.ParameterError(f"grid keys must be override names (str), got {k!r}")
        if k == "seed":
            raise _quadrs.ParameterError("seed cannot be a grid key: it is sweep's own argument (run i draws from (seed, i))")
        if k in overrides:
            raise _quadrs.ParameterError(f"grid key {k!r} is also given as an override; give it in one place")
        v = grid[k]
        if isinstance(v, (str, bytes)) or not isinstance(v, Sequence):
            raise _quadrs.ParameterError(f"grid[{k!r}] must be a list of values, got {v!r}")
        if len(v) == 0:
            raise _quadrs.ParameterError(f"grid[{k!r}] is empty: give at least one value")
        values.append(list(v))
    points = [dict(zip(keys, combo)) for combo in itertools.product(*values)]
    for p in points:
        try:
            _quadrs._check_scenario(scenario, config=config, **overrides, **p)
        except _quadrs.ParameterError as e:
            raise _quadrs.ParameterError(f"sweep grid point {p}: {e}") from None
    pts = [{**overrides, **p} for p in points]
    columns, point_of_row, outcome = _campaign(
        scenario, pts, n, seed, workers, executor, config, progress, chunk_size, points_checked=True
    )
    clash = [k for k in keys if k in columns]
    if clash:
        raise _quadrs.ParameterError(f"grid keys {clash} clash with result columns")
    grid_cols = {k: pd.Series([points[i][k] for i in point_of_row]) for k in keys}
    df = pd.concat([pd.DataFrame(grid_cols), pd.DataFrame(columns)], axis=1)
    df.attrs["interrupted"] = outcome.interrupted
    df.attrs["grid"] = {k: list(v) for k, v in zip(keys, values)}
    df.attrs["runs_requested"] = n * len(points)
    df.attrs["resubmitted_chunks"] = outcome.resubmitted
    df.attrs["failed_chunks"] = outcome.failed_chunks
    return df


class RayExecutor:
    """A ``submit()`` interface over Ray tasks: ``submit(fn, *args)`` runs
    ``ray.remote(fn).remote(*args)`` and returns the ``ObjectRef``'s concurrent.futures
    future. ``remote_options`` (``num_cpus=1``, ``max_retries=...``) go to ``ray.remote``."""

    def __init__(self, **remote_options: Any) -> None:
        import ray

        self._ray = ray
        self._options = remote_options
        self._remotes: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> concurrent.futures.Future[Any]:
        remote = self._remotes.get(fn)
        if remote is None:
            remote = self._ray.remote(**self._options)(fn) if self._options else self._ray.remote(fn)
            self._remotes[fn] = remote
        return remote.remote(*args, **kwargs).future()


def ray_executor(**remote_options: Any) -> RayExecutor:
    """An executor for ``monte_carlo``/``sweep`` on a Ray cluster (needs ``pip install ray``).
    Connect first (``ray.init()`` or ``ray.init(address="auto")``); each chunk becomes one Ray
    task. ``remote_options`` go to ``ray.remote`` (default: one CPU per task)."""
    try:
        return RayExecutor(**remote_options)
    except ImportError:
        raise ImportError("quadrs.ray_executor needs Ray: pip install ray") from None
