"""Monte Carlo sweeps (`uavsearch.sim.sweep`): on worker processes and on a real Dask cluster the
trials return exactly what the serial run returns, in the same order; an unusable `--cluster` is one
line and exit code 2, in bounded time; `simulate` flies generated scene designs."""

from __future__ import annotations

import json
import operator
import signal
import sys
import time
from collections.abc import Iterator
from typing import Any

import pytest

from uavsearch.cli import main
from uavsearch.cli.compare import run_comparison
from uavsearch.model.params import SearchParams
from uavsearch.sim import sweep
from uavsearch.sim.lockstep import run_experiment
from uavsearch.sim.sweep import ClusterError, TrialJob, map_ordered, run_job, run_jobs

pytestmark = pytest.mark.processes  # every test here launches OS processes

METHODS = ("proposed", "static-voronoi")


def _dumps(trials: list) -> list[dict]:
    return [t.model_dump() for t in trials]


@pytest.fixture
def python_ctrl_c() -> Iterator[None]:
    """SIGINT as Python sets it up when started from a terminal, whatever this run inherited (a
    background job of a non-interactive shell starts with Ctrl-C ignored, and a sweep leaves an
    ignored SIGINT ignored); the run's own disposition afterwards."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_workers_return_the_serial_results_in_job_order(python_ctrl_c: None) -> None:
    p = SearchParams()
    jobs = [TrialJob(m, "A", s, p) for m in METHODS for s in (5, 6, 7)]
    seen: list[tuple[int, int]] = []
    serial = run_jobs(jobs, workers=1)
    parallel = map_ordered(
        run_job, jobs, workers=2, chunksize=2, progress=lambda d, n, i, _t: seen.append((d, i))
    )
    assert _dumps(parallel) == _dumps(serial)
    assert [t.scene_seed for t in parallel] == [5, 6, 7, 5, 6, 7]
    assert [d for d, _ in seen] == list(range(1, 7)) and sorted(i for _, i in seen) == list(range(6))
    # the pool's own Ctrl-C and SIGTERM handlers are gone with it
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    # and the serial sweep is the lockstep reference run
    assert _dumps(serial[:3]) == _dumps(run_experiment("proposed", "A", 3, 5, p))


def test_a_failing_item_raises_here() -> None:
    with pytest.raises(ValueError, match="'x'"):
        map_ordered(int, ["1", "x", "3"], workers=2)
    assert map_ordered(operator.neg, [1, 2, 3], workers=1) == [-1, -2, -3]
    with pytest.raises(ValueError, match="workers"):
        map_ordered(operator.neg, [1], workers=0)


@pytest.fixture(scope="module")
def cluster_address():
    """A real Dask scheduler on a loopback tcp port, with two workers (threads of this process: the
    tasks still travel pickled through the scheduler's tcp address, as to a remote cluster)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        host="127.0.0.1",
        protocol="tcp",
        dashboard_address="127.0.0.1:0",  # loopback, any free port (never a fixed 8787)
    ) as lc:
        assert lc.scheduler_address.startswith("tcp://127.0.0.1:")
        yield lc.scheduler_address


def test_the_cluster_returns_the_serial_results(cluster_address: str) -> None:
    p = SearchParams()
    serial = run_comparison(["A"], 2, 7, list(METHODS), p, workers=1)
    remote = run_comparison(["A"], 2, 7, list(METHODS), p, workers=None, cluster=cluster_address)
    assert remote == serial


def test_simulate_on_the_cluster_equals_in_process(cluster_address: str, capsys) -> None:
    args = ["simulate", "--agents", "6", "--grid", "50x50", "--scenes", "2", "--seed", "3", "--quiet"]
    assert main([*args, "--workers", "1", "--json", "-"]) == 0
    here = json.loads(capsys.readouterr().out)
    assert main([*args, "--cluster", cluster_address, "--json", "-"]) == 0
    there = json.loads(capsys.readouterr().out)
    assert there["trials"] == here["trials"] and len(here["trials"]) == 2


def test_a_cluster_nobody_answers_is_one_line_and_exit_2(monkeypatch, capfd) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT_S", 1.0)
    address = "tcp://127.0.0.1:1"  # nothing listens on port 1
    t0 = time.monotonic()
    assert main(["compare", "--scenes", "1", "--out", "", "--quiet", "--cluster", address]) == 2
    assert time.monotonic() - t0 < 8.0
    err = capfd.readouterr().err.strip().splitlines()  # the file descriptor: dask's own logging too
    assert len(err) == 1 and address in err[0] and "no Dask scheduler answered" in err[0], err
    assert main(["simulate", "--scenes", "1", "--quiet", "--cluster", "nonsense"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cluster nonsense" in err[0], err
    with pytest.raises(ClusterError, match="no host"):
        sweep.check_cluster_address("tcp://:8786")
    with pytest.raises(SystemExit) as exc:  # one place decides where: not both
        main(["compare", "--scenes", "1", "--out", "", "--workers", "2", "--cluster", address])
    assert exc.value.code == 2 and "not allowed with" in capfd.readouterr().err
    monkeypatch.setitem(sys.modules, "distributed.comm", None)  # as if the package were not installed
    with pytest.raises(ClusterError, match=r"needs the Dask 'distributed' package"):
        map_ordered(operator.neg, [1], cluster=address)


def test_a_scheduler_without_workers_is_refused() -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=0, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address="127.0.0.1:0"
    ) as lc:
        with pytest.raises(ClusterError, match="no workers"):
            map_ordered(operator.neg, [1, 2], cluster=lc.scheduler_address, connect_timeout=0.5)


def test_simulate_flies_a_design_and_refuses_a_bad_one(capsys) -> None:
    args = ["simulate", "--agents", "6", "--grid", "50x50", "--scenes", "1", "--seed", "4", "--quiet"]
    assert main([*args, "--workers", "1", "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["design"]["agents"] == 6 and doc["design"]["grid"] == [50, 50]
    assert [t["scene_seed"] for t in doc["trials"]] == [4]
    assert main(["simulate", "--agents", "6", "--starts", "corners", "--scenes", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--starts corners places 4 UAVs, not 6" in err[0], err
    assert main([*args, "--set", "grid_size=60x60"]) == 2
    assert "--grid" in capsys.readouterr().err
    assert main(["simulate", "--case", "table8:K=7", "--scenes", "1"]) == 2
    assert "table8:K=7" in capsys.readouterr().err


NAPPER = """
import os, sys, time
from uavsearch.sim.sweep import map_ordered

def nap(x):
    time.sleep(x)
    return os.getpid()

def seen(done, total, i, pid):
    print(pid, flush=True)

if __name__ == "__main__":
    map_ordered(nap, [0.2] * 200, workers=2, progress=seen)
    print("finished", flush=True)
"""


def test_sigterm_ends_a_sweep_and_its_workers(tmp_path) -> None:
    """SIGTERM used to end the parent at once and leave its spawned workers blocked forever; two in a
    row must end it as one does."""
    import signal
    import subprocess

    from tests.helpers import pid_alive, wait_until

    script = tmp_path / "napper.py"
    script.write_text(NAPPER, encoding="utf-8")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    children: list[int] = []
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # a result: the workers are up (bounded by the test's timeout)
        assert first.strip().isdigit(), first
        children = _children(proc.pid)
        assert len(children) >= 2, children  # the two workers (and the resource tracker)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.05)  # an impatient second one, while the pool shuts down (it hung the unwinding)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == sweep.EXIT_SIGTERM
        assert "finished" not in proc.stdout.read()  # it stopped; it did not run the other items
        wait_until(lambda: not any(pid_alive(c) for c in children), 15, 0.05, "no worker left")
    finally:
        _end_what_is_left(proc, children)


SLOW_ITEMS = """
import signal
import time
from uavsearch.sim.sweep import map_ordered

# Python's Ctrl-C, as from a terminal (a background job of a non-interactive shell, which may be
# running this suite, starts its children with SIGINT ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)

def slow(x):
    t = time.monotonic()
    while time.monotonic() - t < 3.0:
        time.sleep(0.01)
    return x

if __name__ == "__main__":
    print("start", flush=True)
    map_ordered(slow, list(range(8)), workers=2)
    print("finished", flush=True)
"""


def test_two_ctrl_c_end_a_sweep_and_its_workers(tmp_path) -> None:
    """A second Ctrl-C 50 ms after the first could interrupt the pool's shutdown while it joined its
    manager thread, and the process then hung for good with a worker alive (2 of 14 runs of this
    sequence on the code before the fix; 0 of 26 after it: a race, so this test catches the old
    code only sometimes). Ctrl-C reaches the whole process group, as a terminal sends it."""
    import os
    import signal
    import subprocess

    from tests.helpers import pid_alive, wait_until

    script = tmp_path / "slow.py"
    script.write_text(SLOW_ITEMS, encoding="utf-8")
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        start_new_session=True,
    )  # fmt: skip
    children: list[int] = []
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "start"
        wait_until(lambda: len(_children(proc.pid)) >= 3, 60, 0.05, "two workers and the tracker")
        children = _children(proc.pid)
        time.sleep(0.5)  # the workers are inside their first items
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=30) == -signal.SIGINT  # KeyboardInterrupt, as Python ends on Ctrl-C
        assert "finished" not in proc.stdout.read()
        wait_until(lambda: not any(pid_alive(c) for c in children), 15, 0.05, "no worker left")
    finally:
        _end_what_is_left(proc, children)


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(c) for c in f.read().split()]


def _end_what_is_left(proc: Any, children: list[int]) -> None:
    """Only on a failure: end the processes the test started, by pid."""
    import os
    import signal

    from tests.helpers import pid_alive

    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    for c in children:
        if pid_alive(c):
            os.kill(c, signal.SIGKILL)
