"""What every part of the monitor stands on: its start-up arguments and the mission it measures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import structlog

from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import Scene

from ..config import Host, ProcessConfig, mission_params

log = structlog.get_logger("uavsearch.monitor")


@dataclass(frozen=True, kw_only=True)
class MonitorConfig(ProcessConfig):
    agents: int
    out: Path | None = None
    figures: bool = True
    progress: bool = True
    startup_timeout_s: float = 120.0  # wall: every agent ready
    mission_timeout_s: float = 600.0  # wall: from start to the stop command
    idle_s: float = 10.0  # mission seconds with every UAV loitering and no region change -> end
    min_wall_s: float = 0.5  # floor of the idle period in wall seconds
    # how often the monitor looks at a running mission (its end, failures, restarted agents, progress):
    # every `poll_s` mission seconds, and never more often than every `poll_min_wall_s` wall seconds
    poll_s: float = 0.25
    poll_min_wall_s: float = 0.05
    quiescence_s: float = 30.0  # mission seconds after `stop` before the final reports (any protocol)
    report_timeout_s: float = 8.0  # wall: waiting for the agents' final reports
    causal_timeout_s: float = 120.0  # wall: longest an adoption waits for an owner whose telemetry stopped
    causal_margin_s: float = 10.0  # mission s the owner's telemetry must pass an adoption without its yield
    rejoin_s: float = 20.0  # wall: how long an agent whose token vanished has to come back before it is lost
    # a campaign's phases (`uavsearch swarm`), in mission seconds after the start: stop the mission at
    # `stop_at_s` if it has not ended before (the heal), and ask for the final reports no earlier than
    # `hold_until_s` (the end of the liveness phase); None: neither
    rejoin_poll_s: float = 0.5  # wall: how often the quiescence looks for an agent restarted after the stop
    # wall: robust, after the quiescence, how long the team may still settle (a takeover, a resync, an
    # agent gone and not yet back or lost: `rejoin_s` plus a takeover round) before the final reports
    settle_timeout_s: float = 60.0
    stop_at_s: float | None = None
    hold_until_s: float | None = None
    # the team starts by itself (`uavsearch.agents.standalone`): the monitor sends no `start`, it
    # waits for the agents' own `started` and counts mission time from their origin
    observe: bool = False
    # only listen (a team with no monitor, `mission --no-monitor`, recorded): no liveliness token and
    # no command, so the team cannot tell it is there; it ends when every agent sent its final
    # report (or on SIGTERM). Implies `observe`
    passive: bool = False
    # a Rerun recording of the mission (`uavsearch.agents.view`): to this `.rrd`, and live to the
    # view server at `view_url`; nothing when Rerun is not installed
    record: Path | None = None
    view_url: str | None = None


@dataclass(frozen=True)
class MissionSetup:
    """The scene, the mission parameters and the team size, checked against each other."""

    scene: Scene
    params: SearchParams
    k: int  # the team size
    dsf: bool  # whether the method floods records (DSF), so the agents report the records they hold
    initial_owner: np.ndarray  # the partition the agents start from
    starts: tuple[tuple[float, float], ...]

    @classmethod
    def load(cls, cfg: MonitorConfig, host: Host) -> MissionSetup:
        scene = host.load_scene(cfg)
        params = mission_params(scene, cfg.params_json)
        if cfg.agents != len(scene.starts):
            raise ValueError(f"--agents {cfg.agents}: the scene has {len(scene.starts)} UAVs")
        spec = scene.mission_spec(params)  # what the agents start from
        return cls(
            scene=scene,
            params=params,
            k=cfg.agents,
            dsf=get_method(cfg.method).dsf,
            initial_owner=spec.initial_owner.copy(),
            starts=tuple(spec.starts),
        )

    @property
    def grid(self) -> tuple[int, int]:
        return self.scene.grid_size
