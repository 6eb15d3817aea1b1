"""What every part of the monitor stands on: its start-up arguments and the mission it measures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import structlog

from uavsearch.methods import get_method

from ..config import REAL_HOST, Host, ProcessConfig, mission_params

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
    quiescence_s: float = 30.0  # mission seconds after `stop` before the final reports (any protocol)
    report_timeout_s: float = 8.0  # wall: waiting for the agents' final reports
    causal_timeout_s: float = 120.0  # wall: longest an adoption waits for an owner whose telemetry stopped
    causal_margin_s: float = 10.0  # mission s the owner's telemetry must pass an adoption without its yield
    rejoin_s: float = 20.0  # wall: how long an agent whose token vanished has to come back before it is lost


class MonitorBase:
    """The scene, the mission parameters and the team size, checked against each other."""

    def __init__(self, cfg: MonitorConfig, host: Host = REAL_HOST) -> None:
        self.cfg = cfg
        self.host = host
        self.clock = host.clock.monotonic  # the monitor reads time only through its host's clock
        self.scene = host.load_scene(cfg)
        self.params = mission_params(self.scene, cfg.params_json)
        if cfg.agents != len(self.scene.starts):
            raise ValueError(f"--agents {cfg.agents}: the scene has {len(self.scene.starts)} UAVs")
        self.spec = self.scene.mission_spec(self.params)  # what the agents start from
        self.k = cfg.agents
        self.cfg_dsf = get_method(cfg.method).dsf
        self.grid = self.scene.grid_size
