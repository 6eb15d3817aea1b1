"""The pytest plugin `uavsearch.testing` (entry point `pytest11`, name `uavsearch`).

Fixtures:

- `uavsearch_sim`: `run_simulated`, which flies one mission of a team in the deterministic
  simulation and returns its `MissionResult`;
- `uavsearch_zenoh_team`: a callable that flies one mission as real processes on a free loopback
  port and returns its `MissionResult` (`.start(...)` returns the running `ZenohTeam` instead); on
  teardown every process it started that still runs is stopped, and a process left behind fails
  the test.

Tests that use `uavsearch_zenoh_team` get the marker `uavsearch_zenoh` (deselect them with
`-m "not uavsearch_zenoh"`); `--uavsearch-zenoh-timeout` sets the wall seconds a Zenoh mission may
take before its monitor gives up. `-p no:uavsearch` disables the plugin.

This module imports neither Zenoh nor the agents: pytest loads it in every session.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from uavsearch.testing.results import MissionResult
from uavsearch.testing.simulated import run_simulated
from uavsearch.testing.team import ZenohTeam, launch_team

MARKER = "uavsearch_zenoh"
ZENOH_FIXTURE = "uavsearch_zenoh_team"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("uavsearch", "uavsearch missions (uavsearch.testing)")
    group.addoption(
        "--uavsearch-zenoh-timeout",
        type=float,
        default=120.0,
        metavar="SECONDS",
        help="wall seconds a Zenoh mission of uavsearch_zenoh_team may fly (default 120)",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", f"{MARKER}: the test flies real Zenoh processes (the {ZENOH_FIXTURE} fixture)"
    )


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if ZENOH_FIXTURE in getattr(item, "fixturenames", ()):
            item.add_marker(MARKER)


class TeamLauncher:
    """What `uavsearch_zenoh_team` returns: call it to fly a mission and get its result, or
    `start` it to get the running team (its `wait()` gives the result)."""

    def __init__(self, base: Path, timeout_s: float) -> None:
        self.base = base
        self.timeout_s = timeout_s
        self.teams: list[ZenohTeam] = []

    def start(self, method: Any = "proposed", **kwargs: Any) -> ZenohTeam:
        """`uavsearch.testing.launch_team` with its files under the test's temporary folder."""
        kwargs.setdefault("timeout_s", self.timeout_s)
        team = launch_team(self.base / f"team-{len(self.teams)}", method, **kwargs)
        self.teams.append(team)
        return team

    def __call__(self, method: Any = "proposed", **kwargs: Any) -> MissionResult:
        return self.start(method, **kwargs).wait()

    def stop_all(self) -> list[int]:
        return [pid for team in self.teams for pid in team.stop()]


@pytest.fixture
def uavsearch_sim() -> Callable[..., MissionResult]:
    """`uavsearch.testing.run_simulated`: fly one mission in the deterministic simulation."""
    return run_simulated


@pytest.fixture
def uavsearch_zenoh_team(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[TeamLauncher]:
    """A launcher of real Zenoh missions (see `TeamLauncher`); stops what they left on teardown."""
    launcher = TeamLauncher(tmp_path, float(request.config.getoption("--uavsearch-zenoh-timeout")))
    yield launcher
    left = launcher.stop_all()
    if left:
        pytest.fail(f"mission processes still alive after teardown: pids {left}", pytrace=False)
