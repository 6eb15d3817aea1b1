"""What the agent, the monitor and the launcher agree on: telemetry events, control commands, the
compact region encoding, mission parameters from start-up arguments and process hygiene.

Telemetry events (channel `telemetry`, unfaulted; body `uavsearch.wire_kinds.Telemetry`):

| event       | when                                  | data                                               |
|-------------|---------------------------------------|----------------------------------------------------|
| `ready`     | subscriptions declared, waiting       | pid, host, position, heading                       |
| `started`   | the `start` command arrived           | t (mission s)                                      |
| `sense`     | one completed sensing action          | t, cell, z, attempt, seq (record seq), pos         |
| `move`      | a flight starts (FlyTo)               | t, frm, to, heading, distance                      |
| `arrive`    | a flight ends                          | t, pos                                             |
| `state`     | loiter entered / left                 | t, loiter (bool), reason                           |
| `region`    | the responsibility region changed     | t, region (hex bitmap), cause {type, peer, nonce}  |
| `msg_sent`  | a brain message was put on the wire   | t, kind, channel, dst, body (its `to_wire()`)      |
| `msg_recv`  | a brain message reached the brain     | t, kind, channel, src                              |
| `error`     | a ProtocolError or a crash            | t, what, detail                                    |
| `stats`     | periodically                          | t, counters (Bus.counters()), brain stats          |
| `final`     | after the `report` command            | everything of `stats`, region, dsf_records, pos    |

Control commands (channel `control`, from the monitor): `start`, `stop` {reason}, `report`, `exit`.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from uavsearch.params import SearchParams
from uavsearch.scenes import Scene

#: The monitor's node index on the telemetry plane (keys need an integer src; no UAV has it).
MONITOR_ID = 9999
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

EV_READY = "ready"
EV_STARTED = "started"
EV_SENSE = "sense"
EV_MOVE = "move"
EV_ARRIVE = "arrive"
EV_STATE = "state"
EV_REGION = "region"
EV_MSG_SENT = "msg_sent"
EV_MSG_RECV = "msg_recv"
EV_ERROR = "error"
EV_STATS = "stats"
EV_FINAL = "final"

CMD_START = "start"
CMD_STOP = "stop"
CMD_REPORT = "report"
CMD_EXIT = "exit"


def region_to_hex(region: np.ndarray) -> str:
    """A boolean M x N region as the hex of its packed bits (row-major): 400 characters for 40 x 40."""
    return np.packbits(region.astype(bool).ravel()).tobytes().hex()


def region_from_hex(text: str, grid_size: tuple[int, int]) -> np.ndarray:
    m, n = grid_size
    bits = np.unpackbits(np.frombuffer(bytes.fromhex(text), dtype=np.uint8))[: m * n]
    return bits.reshape(m, n).astype(bool)


def mission_params(scene: Scene, overrides: str | None = None) -> SearchParams:
    """Table 3 defaults fitted to the scene (grid, UAV count), with JSON overrides from the launcher."""
    values: dict[str, Any] = json.loads(overrides) if overrides else {}
    values.setdefault("grid_size", tuple(scene.grid_size))
    values.setdefault("n_uavs", len(scene.starts))
    return SearchParams(**values)


def configure_logging(level: str = "warning") -> None:
    """structlog to stderr: JSON when stderr is not a TTY (agents under the launcher), else console."""
    lvl = getattr(logging, level.upper(), logging.WARNING)
    renderer: Any = (
        structlog.dev.ConsoleRenderer(colors=False) if sys.stderr.isatty() else structlog.processors.JSONRenderer()
    )
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso"),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(lvl),
        logger_factory=structlog.PrintLoggerFactory(sys.stderr),
        cache_logger_on_first_use=True,
    )


PARENT_ENV = "UAVSEARCH_PARENT_PID"


def die_with_parent() -> None:
    """When started by the launcher, ask Linux to SIGTERM this process if the launcher dies
    (PR_SET_PDEATHSIG), so that even a SIGKILLed launcher leaves no agent behind."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except OSError:
        return
    if os.getppid() != int(parent):  # the launcher died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)
