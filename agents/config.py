"""Start-up arguments of the mission processes (agent, monitor) and the mission parameters they derive."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavsearch.params import SearchParams
from uavsearch.sim.scenes import Scene

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_MISSION = "m1"


@dataclass(frozen=True, kw_only=True)
class ProcessConfig:
    """Start-up arguments every mission process (agent, monitor) takes: the scene, the Zenoh
    endpoints and mode, the mission id, the method, the fault profile and the speed-up."""

    scene: Path
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    mode: str = "peer"
    zenoh_config: Path | None = None
    mission: str = DEFAULT_MISSION
    method: str = "proposed"
    profile: str = "ideal"
    speed: float = 1.0
    params_json: str | None = None


def mission_params(scene: Scene, overrides: str | None = None) -> SearchParams:
    """Table 3 defaults fitted to the scene (grid, UAV count), with JSON overrides from the launcher."""
    values: dict[str, Any] = json.loads(overrides) if overrides else {}
    values.setdefault("grid_size", tuple(scene.grid_size))
    values.setdefault("n_uavs", len(scene.starts))
    return SearchParams(**values)
