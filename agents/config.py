"""Start-up arguments of the mission processes (agent, monitor) and the mission parameters they derive."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import Scene
from uavsearch.transport.clock import Clock
from uavsearch.transport.faults import Profile, load_profile

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_SECURE_ENDPOINT = "tls/127.0.0.1:7447"
DEFAULT_MISSION = "m1"


KEY_ENV = "UAVSEARCH_MISSION_KEY"  # the launcher hands the mission key to its children in this variable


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
    mission_key: str | None = None  # hex of the mission key (see `uavsearch.transport.wire`); None: no tags
    zenoh_extra: str = "{}"  # JSON: Zenoh config paths -> values set last (--secure's TLS settings)

    @property
    def key(self) -> bytes | None:
        return bytes.fromhex(self.mission_key) if self.mission_key else None


def mission_params(scene: Scene, overrides: str | None = None) -> SearchParams:
    """Table 3 defaults fitted to the scene (grid, UAV count, a generated case's own values such as
    the 60x60 case's d_com), with JSON overrides from the launcher."""
    values: dict[str, Any] = json.loads(overrides) if overrides else {}
    for name, value in scene.params_defaults().items():
        values.setdefault(name, value)
    return SearchParams(**values)


@dataclass(frozen=True)
class Host:
    """What a mission process takes from whatever hosts it: its clock, its network and its scene.

    The defaults are the real ones: the real `Clock`, a Zenoh session built from the process's
    `ProcessConfig`, the scene file named there. The deterministic simulation
    (`uavsearch.agents.simulate`) hands the same agent and monitor code a virtual clock
    (`uavsearch.transport.clock.virtual_clock`), sessions of a loop-scheduled in-memory network and
    a scene already loaded. Agent and monitor code read time only through `clock`: its monotonic
    clock for timeouts, and its time of day (the clock every process of a mission shares) only to
    agree on when the mission started.
    """

    clock: Clock = field(default_factory=Clock)
    open_session: Callable[[], Any] | None = None  # None: Zenoh, from the ProcessConfig
    scene: Scene | None = None  # None: loaded from ProcessConfig.scene
    epoch: int | None = None  # the Bus's incarnation id; None: wall time in ns
    profile: Profile | None = None  # None: ProcessConfig.profile loaded by name or path

    def load_profile(self, cfg: ProcessConfig) -> Profile:
        return self.profile if self.profile is not None else load_profile(cfg.profile)

    def load_scene(self, cfg: ProcessConfig) -> Scene:
        return self.scene if self.scene is not None else Scene.load(cfg.scene)


REAL_HOST = Host()
