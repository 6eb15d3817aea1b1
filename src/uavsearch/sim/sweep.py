"""Monte Carlo sweeps: the same trials, and the same results, in this process, on every core, or on
a Dask distributed cluster. Each trial is a pure function of its job (method, scene, parameters), so
where it runs cannot change what it returns; `map_ordered` only decides where, and puts the results
back in job order.

- `workers=1`: in this process, one job after the other (the serial reference);
- `workers=N`: N spawned worker processes (spawn, never fork: a host may hold a Zenoh session, and
  numba's compiled kernels are shared through its on-disk cache, not through a forked image);
- `cluster="tcp://HOST:PORT"`: the jobs go to an existing Dask scheduler (`dask scheduler`, with
  `dask worker` processes that have uavsearch installed) through `distributed.Client`, imported only
  then. An address that is malformed, a scheduler that does not answer within `connect_timeout`, one
  without workers, or a missing `distributed` package is one `ClusterError` naming the address.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, TypeVar

from uavsearch.model.params import SearchParams
from uavsearch.sim.designs import SceneDesign
from uavsearch.sim.exits import EXIT_SIGTERM  # as an interrupted mission exits
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.metrics import TrialMetrics
from uavsearch.sim.scenes import Scene, design_scene, generate_scene

T = TypeVar("T")
R = TypeVar("R")

CONNECT_TIMEOUT_S = 10.0
"""How long `--cluster` waits for the scheduler to answer, and then for a worker to be there."""


class ClusterError(RuntimeError):
    """`--cluster ADDRESS` cannot be used; the message is one line and starts with the address."""


# ------------------------------------------------------------------------------------------ trials


@dataclass(frozen=True)
class TrialJob:
    """One lockstep trial: `method` on scene `scene_seed` of `panel`, or of `design` when given (then
    `params` must fit the design: see `design_params`)."""

    method: str
    panel: str
    scene_seed: int
    params: SearchParams
    design: SceneDesign | None = None

    def scene(self) -> Scene:
        if self.design is not None:
            return design_scene(self.design, self.scene_seed, self.params)
        return generate_scene(self.panel, self.scene_seed, self.params)  # type: ignore[arg-type]


def design_params(design: SceneDesign, overrides: Mapping[str, Any] | None = None) -> SearchParams:
    """The parameters of a generated scene: Table 3 defaults, the design's own values (e.g. the 60x60
    case's d_com), the overrides, and the design's grid, team size and target count (which no
    override may change: the scene fixes them), as `uavsearch scene` and `mission` build them."""
    values = {**design.params, **(overrides or {})}
    values.update(grid_size=design.grid, n_uavs=design.agents, n_targets=design.targets)
    return SearchParams(**values)


def run_job(job: TrialJob) -> TrialMetrics:
    return run_trial(job.scene(), job.method, job.params)


def default_workers() -> int:
    return os.cpu_count() or 1


def run_jobs(
    jobs: Sequence[TrialJob],
    workers: int | None = None,
    progress: Callable[[int, int, TrialJob, TrialMetrics], None] | None = None,
    *,
    cluster: str | None = None,
) -> list[TrialMetrics]:
    """Every job (see `map_ordered` for where), results in job order. `progress(done, total, job,
    metrics)` is called as trials finish."""
    report = None if progress is None else (lambda d, n, i, t: progress(d, n, jobs[i], t))
    return map_ordered(run_job, jobs, workers=workers, cluster=cluster, progress=report)


# ------------------------------------------------------------------------------------- ordered map


def map_ordered(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int | None = None,
    cluster: str | None = None,
    progress: Callable[[int, int, int, R], None] | None = None,
    initializer: Callable[[], None] | None = None,
    chunksize: int = 1,
    connect_timeout: float | None = None,
) -> list[R]:
    """`[fn(x) for x in items]`, computed in this process (`workers=1`), on `workers` spawned
    processes (default every core), or on the Dask scheduler at `cluster` (then `workers` is not
    used). `fn` and the items must pickle (a module-level function and plain data).

    `progress(done, total, index, result)` is called in this process as results arrive (index: the
    item's position). `initializer` runs once in each worker process before its first item (not in
    this process). `chunksize` items travel as one task, which saves the per-task round trip when
    items are tiny (each chunk reports its items when it ends). A failing item raises its exception
    here, after the items not yet started are cancelled."""
    todo = list(items)
    n = len(todo)
    if chunksize < 1:
        raise ValueError(f"chunksize must be >= 1, got {chunksize}")
    out: list[Any] = [None] * n
    count = 0

    def finished(start: int, results: Sequence[R]) -> None:
        nonlocal count
        for k, r in enumerate(results):
            out[start + k] = r
            count += 1
            if progress is not None:
                progress(count, n, start + k, r)

    chunks = [(i, todo[i : i + chunksize]) for i in range(0, n, chunksize)]
    if cluster is not None and chunks:
        timeout = CONNECT_TIMEOUT_S if connect_timeout is None else connect_timeout
        _on_cluster(fn, chunks, cluster, initializer, finished, timeout)
        return out
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1 or n <= 1:
        for i, item in enumerate(todo):
            finished(i, [fn(item)])
        return out
    with _signals_for_the_pool() as unwinding, ProcessPoolExecutor(min(workers, len(chunks)),
                             mp_context=get_context("spawn"), initializer=initializer) as pool:  # fmt: skip
        try:
            futures = {pool.submit(_run_chunk, fn, chunk): start for start, chunk in chunks}
            _collect(futures, as_completed(futures), finished, cancel=lambda: [f.cancel() for f in futures])
        except BaseException:  # (also while submitting: then `_collect` has not started)
            unwinding()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return out


@contextlib.contextmanager
def _signals_for_the_pool() -> Iterator[Callable[[], None]]:
    """While worker processes run: SIGTERM unwinds like Ctrl-C (the items not started are cancelled,
    the running ones end, the workers exit), then the process exits with 143. By default SIGTERM
    ended this process at once and left its spawned workers blocked forever on their task queue
    (each holds the queue's write end, so none sees it close).

    Yields `unwinding`, called when the pool starts to shut down on an error, and by the handlers of
    Ctrl-C and SIGTERM as they raise: from then until the pool is gone, further SIGINTs and SIGTERMs
    are ignored. A second Ctrl-C 50 ms after the first interrupted the shutdown's join and left the
    process hung for good with one worker alive; the workers, in this process group, still get
    every Ctrl-C and end their items.

    A SIGTERM handler someone else installed is left alone, as is a pool started off the main
    thread (signals reach only the main thread, and only it may set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    ours = [signal.SIGINT] if saved[signal.SIGINT] is not None else []  # None: not set from Python
    if saved[signal.SIGTERM] is signal.SIG_DFL:  # (someone else's SIGTERM handler is not ours to touch)
        ours.append(signal.SIGTERM)

    def unwinding() -> None:
        for sig in ours:
            signal.signal(sig, signal.SIG_IGN)

    def stop(signum: int, frame: object) -> None:
        unwinding()
        raise SystemExit(EXIT_SIGTERM)

    def interrupt(signum: int, frame: object) -> None:  # Python's Ctrl-C, ignoring the next ones
        unwinding()
        raise KeyboardInterrupt

    if signal.SIGTERM in ours:
        signal.signal(signal.SIGTERM, stop)
    if saved[signal.SIGINT] is signal.default_int_handler:
        signal.signal(signal.SIGINT, interrupt)
    try:
        yield unwinding
    finally:
        # blocked while they are put back: one arriving in between would find half of them restored
        # (and `stop` could ignore both again); it is delivered to its own handler once both are back
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, ours)
        try:
            for sig in ours:
                signal.signal(sig, saved[sig])
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _run_chunk(
    fn: Callable[[T], R], chunk: Sequence[T], initializer: Callable[[], None] | None = None
) -> list[R]:
    """The task a worker runs: `fn` over one chunk (after `initializer`, once per process)."""
    if initializer is not None:
        name = f"{initializer.__module__}.{initializer.__qualname__}"
        if name not in _INITIALIZED:
            initializer()
            _INITIALIZED.add(name)
    return [fn(x) for x in chunk]


_INITIALIZED: set[str] = set()  # the initializers this (worker) process has run, by name


def _collect(
    futures: Mapping[Any, int],
    arriving: Iterable[Any],
    finished: Callable[[int, Sequence[Any]], None],
    cancel: Callable[[], object],
) -> None:
    """Hand each finished chunk to `finished`; on a failure (or Ctrl-C), cancel what has not started
    so the error surfaces now, not after every remaining trial has run."""
    try:
        for fut in arriving:
            finished(futures[fut], fut.result())
    except BaseException:
        cancel()
        raise


# ----------------------------------------------------------------------------------------- cluster


def check_cluster_address(address: str) -> str:
    """The scheduler address as Dask reads it (`tcp://HOST:PORT`, `tls://HOST:PORT`, or `HOST:PORT`
    for tcp); a ClusterError naming it otherwise. Checked before any connection, so a typo costs no
    timeout."""
    try:
        from distributed.comm import parse_address
        from distributed.comm.addressing import parse_host_port
    except ImportError:
        raise ClusterError(
            f"--cluster {address}: needs the Dask 'distributed' package (pip install 'uavsearch[cluster]')"
        ) from None
    try:
        scheme, loc = parse_address(address)
        host, _port = parse_host_port(loc) if scheme in ("tcp", "tls") else (loc, None)
    except (ValueError, TypeError) as exc:
        raise ClusterError(
            f"--cluster {address}: not a scheduler address ({exc}); give tcp://HOST:PORT"
        ) from None
    if not host:
        raise ClusterError(f"--cluster {address}: no host; give tcp://HOST:PORT")
    return address


def _on_cluster(
    fn: Callable[[Any], Any],
    chunks: Sequence[tuple[int, Sequence[Any]]],
    address: str,
    initializer: Callable[[], None] | None,
    finished: Callable[[int, Sequence[Any]], None],
    timeout: float,
) -> None:
    """The chunks as tasks of the Dask scheduler at `address`, collected as they finish."""
    check_cluster_address(address)
    import distributed

    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError):
        raise ClusterError(f"--cluster {address}: no Dask scheduler answered within {timeout:g} s") from None
    with client:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError):
            raise ClusterError(
                f"--cluster {address}: the scheduler has no workers after {timeout:g} s "
                f"(start some with `dask worker {address}`)"
            ) from None
        futures: dict[distributed.Future, int] = {
            client.submit(_run_chunk, fn, chunk, initializer, pure=False): start for start, chunk in chunks
        }
        _collect(
            futures,
            distributed.as_completed(list(futures), loop=client.loop),
            finished,
            cancel=lambda: client.cancel(list(futures)),
        )
