"""`MissionResult`: one flown mission as a test sees it, with its metrics document and its seeds;
`fly`, which simulates a mission of the deterministic runtime into one."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uavsearch.agents.simulate import SimulatedMission
    from uavsearch.sim.scenes import Scene


@dataclass(frozen=True)
class MissionResult:
    """One mission of a team: how it was flown and the monitor's metrics document (`doc`).

    `doc` is what `uavsearch simulate --runtime async --json` and `uavsearch mission --json` write
    per mission (C_first, C_all, success, double_owned_max, orphan_cells_end, dsf_consistency,
    messages, end_reason, failure, ...). A mission of the deterministic simulation (`runtime`
    "async") replays bit for bit from (`scene`, `method`, `profile`, `protocol`, `run_seed`,
    `params`): `replay()` flies it again. A Zenoh mission (`runtime` "zenoh") is a measurement: its
    files are in `out`, and `exit_code` is the launcher's (0: a clean mission)."""

    runtime: str  # "async" (the deterministic simulation) or "zenoh" (real processes)
    method: str
    profile: str
    protocol: str
    scene: Scene
    doc: dict[str, Any]
    run_seed: int | None = None  # the fault streams' seed (async); None for a Zenoh mission
    params: Mapping[str, Any] = field(default_factory=dict)  # SearchParams overrides
    exit_code: int = 0
    out: Path | None = None  # a Zenoh mission's folder (metrics.json, telemetry.jsonl, logs)
    mission: SimulatedMission | None = None  # the simulated mission flown (async)

    @property
    def scene_seed(self) -> int:
        return self.scene.seed

    @property
    def seeds(self) -> dict[str, int | None]:
        """What decides the mission's randomness: the scene's seed and the fault streams' seed."""
        return {"scene_seed": self.scene.seed, "run_seed": self.run_seed}

    @property
    def label(self) -> str:
        """The mission in one line, as the assertion helpers name it."""
        seeds = f"scene_seed={self.scene.seed}"
        if self.run_seed is not None:
            seeds += f" run_seed={self.run_seed}"
        return (
            f"{self.runtime} mission method={self.method} profile={self.profile} "
            f"protocol={self.protocol} {seeds}"
        )

    def __getitem__(self, key: str) -> Any:
        return self.doc[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.doc.get(key, default)

    def replay(self) -> MissionResult:
        """Fly the same mission of the deterministic simulation again (its document equals this one
        but for `cpu_s` and `sim_wall_s`); ValueError for a Zenoh mission."""
        if self.mission is None:
            raise ValueError(f"{self.label}: only missions of the deterministic simulation replay")
        return fly(self.mission, self.protocol)


def fly(mission: SimulatedMission, protocol: str) -> MissionResult:
    """Simulate `mission` (flown with `protocol`) and wrap its metrics document."""
    from uavsearch.agents.simulate import simulate_mission
    from uavsearch.transport.logs import configure_logging

    configure_logging("error")  # the fault shim's expected rejections would flood the test output
    doc = simulate_mission(mission)
    return MissionResult(
        runtime="async",
        method=mission.method,
        profile=mission.profile,
        protocol=protocol,
        scene=mission.scene,
        doc=doc,
        run_seed=mission.run_seed,
        params=dict(mission.params),
        mission=mission,
    )
