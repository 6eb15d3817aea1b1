"""How `make test` shares the suite between pytest-xdist workers (`-n auto --dist loadgroup`).

Tests that fly real Zenoh sessions or processes run on wall-clock time: leases, heartbeats and
mission speeds are real seconds, so two of them at once on a small machine would starve each
other. They all go into one group, `zenoh`, which one worker runs in order, as the serial suite
did. Every other test (the deterministic core, the simulator, the CLI in process) runs on
whichever worker is free, one module at a time, so that a module's fixtures are built once.

A test marked `timing` asserts a wall-clock latency, or a fidelity that CPU starvation moves (a
speed-50 mission against the simulator), so it runs with the machine to itself: under xdist no other
test runs on another worker while it runs. Every test holds a lock file shared by the workers for
as long as it runs (its fixtures' set-up and teardown included), exclusive for a `timing` test and
shared for any other. On the way in every test passes a second file, a gate, which a `timing` test
keeps shut from the moment it asks: a waiting `timing` test waits for the tests running then, not
for every test another worker could start before it (flock(2) gives a waiting exclusive lock no
priority over a new shared one). Keeping only the process-pool tests away, as the suite first did,
was not enough: a CI run's fidelity test still had two of its three scenes at +0.15 of C_all over
the simulator, where the idle machine gives +0.00 in the median.

The `zenoh` group runs its `timing` tests first: each waits for the test running on the other
worker when it asks, and early in the run that is a short one, not a minute's campaign.

The wait is bounded: twice the longest timeout of the run (the ini's or a test's own). A test that
waited that long fails, naming the lock (a test on another worker held it past every timeout: look
there), and its worker takes no lock for the rest of the run, so one stuck test never stalls the
other worker's queue for good. The wait is not counted against the waiting test's own timeout.

Without xdist (`pytest` alone, or `-n 0`) nothing here has any effect.
"""

from __future__ import annotations

import fcntl
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest

# the modules whose tests fly real Zenoh sessions or processes (the rest of a listed module goes
# with them: its tests share fixtures and helpers); tests/testing/test_suite_layout.py finds the
# usual ways of flying Zenoh in every test module and fails for one missing here
WALL_CLOCK_MODULES = frozenset(
    {
        "tests/agents/test_agents_attack.py",
        "tests/agents/test_agents_chaos_router.py",
        "tests/agents/test_agents_mission.py",
        "tests/agents/test_agents_netns.py",
        "tests/agents/test_agents_secure.py",
        "tests/agents/test_agents_sync_vs_async.py",
        "tests/agents/test_view.py",
        "tests/cli/test_bench.py",
        "tests/testing/test_plugin.py",
        "tests/transport/test_transport_zenoh.py",
        "examples/spiral-method/tests/test_spiral_method.py",
    }
)
# fixtures that open Zenoh sessions or launch processes, wherever a test asks for them
WALL_CLOCK_FIXTURES = frozenset({"cleanup_launched", "uavsearch_zenoh_team"})


def wall_clock(item: pytest.Item) -> bool:
    module = item.nodeid.split("::", 1)[0]
    if module in WALL_CLOCK_MODULES:
        return True
    fixtures = set(getattr(item, "fixturenames", ()))
    if fixtures & WALL_CLOCK_FIXTURES:
        return True
    callspec = getattr(item, "callspec", None)  # the memory|zenoh backend switch
    return callspec is not None and callspec.params.get("backend") == "zenoh"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.pluginmanager.hasplugin("xdist"):
        return
    # the `zenoh` group's `timing` tests first (a stable sort: the rest keep their order). Each
    # waits for the tests running on the other worker, then has the machine to itself: at the
    # start those are short ones; later it could be a minute's campaign, this worker idle all along
    if hasattr(config, "workerinput"):  # (an xdist worker: `pytest` alone keeps the file order)
        items.sort(key=lambda it: not (it.get_closest_marker("timing") is not None and wall_clock(it)))
    for item in items:
        group = "zenoh" if wall_clock(item) else item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))
    config.stash[LOCK_WAIT] = 2.0 * longest_timeout(config, items)


LOCK_WAIT = pytest.StashKey[float]()  # seconds a test may wait for the run's lock
LOCK_GIVEN_UP = pytest.StashKey[bool]()  # this worker waited LOCK_WAIT once: it locks no more
POLL_S = 0.02


def longest_timeout(config: pytest.Config, items: Iterable[pytest.Item]) -> float:
    """The longest time any collected test may run: the ini's `timeout` or a test's own marker (0:
    none; with no timeout at all, 10 minutes, the suite's own limit)."""
    try:
        ini = float(config.getini("timeout") or 0)
    except ValueError:  # no pytest-timeout
        ini = 0.0
    own = [float(m.args[0]) for it in items for m in it.iter_markers("timeout") if m.args]
    return max([ini, *own]) or 600.0


def cores_lock_mode(item: pytest.Item) -> int:
    """The lock a test holds while it runs under xdist."""
    return fcntl.LOCK_EX if item.get_closest_marker("timing") is not None else fcntl.LOCK_SH


def cores_lock_path(config: pytest.Config) -> Path | None:
    """The run's lock file, in the controller's base temp that every worker's own is in (xdist gives
    each worker `<base>/popen-gwN`); None outside an xdist worker (a nested pytest inherits
    PYTEST_XDIST_WORKER, not `workerinput`), and once this worker has given up waiting. The gate
    is beside it."""
    if not hasattr(config, "workerinput") or not config.option.basetemp:
        return None
    if config.stash.get(LOCK_GIVEN_UP, False):
        return None
    return Path(config.option.basetemp).parent / "cores.lock"


def _take(f: Any, mode: int, deadline: float) -> bool:
    while True:
        try:
            fcntl.flock(f, mode | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(POLL_S)


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    # outside pytest-timeout's own wrapper: the wait for the lock is not counted against the
    # test's timeout (the holder's own timeout bounds it, and a dead holder's lock is released)
    path = cores_lock_path(item.config)
    if path is None:
        yield
        return
    mode, wait = cores_lock_mode(item), item.config.stash[LOCK_WAIT]  # (set at collection)
    with open(path.with_suffix(".gate"), "a") as gate, open(path, "a") as lock:
        deadline = time.monotonic() + wait
        if _take(gate, mode, deadline) and _take(lock, mode, deadline):
            if mode == fcntl.LOCK_SH:
                fcntl.flock(gate, fcntl.LOCK_UN)  # an ordinary test only passes the gate
        else:
            item.config.stash[LOCK_GIVEN_UP] = True
            message = (
                f"waited {wait:g} s for {path} (twice the run's longest timeout): a test on another "
                "worker held it all that time; this worker takes no lock for the rest of the run"
            )
            item.runtest = lambda: pytest.fail(message, pytrace=False)  # type: ignore[method-assign]
        yield  # both released when the files close
