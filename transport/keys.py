"""The key-expression schema: the only module that builds or parses Zenoh keys of the project.

Every key is `uavsearch/<mission>/` followed by:

| rest of the key                     | who puts                | who subscribes             | faulted |
|-------------------------------------|-------------------------|----------------------------|---------|
| `pose/<src>`                        | every agent (beacon)    | every agent                | yes     |
| `team/<src>`                        | a self-starting agent   | every self-starting agent  | yes     |
| `dsf/<src>/<dst>`                   | DSF sender              | `dst`                      | yes     |
| `region/request/<src>/<dst>`        | requester               | owner `dst`                | yes     |
| `region/grant/<src>/<dst>`          | owner                   | requester `dst`            | yes     |
| `<channel>/<src>[/<dst>]`           | any other agent channel | `dst`, or all if broadcast | yes     |
| `telemetry/<src>`                   | agents                  | monitor                    | no      |
| `control/<src>[/<dst>]`             | monitor / launcher      | agents                     | no      |
| `alive/<uav>`                       | liveliness token        | liveliness subscribers     | —       |

A channel is one or more chunks `[a-z][a-z0-9_-]*` (so `region/request` is one channel); `src` and
`dst` are decimal UAV indices, which is what makes the key unambiguous to parse: the first all-digit
chunk after the mission is `src`. A receiver subscribes to `<channel>/*` (broadcasts) and
`<channel>/*/<me>` (messages addressed to it). `alive` is reserved and is not a channel.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from uavsearch.transport.wire import TELEMETRY_PLANE_CHANNELS

ROOT = "uavsearch"
ALIVE = "alive"

POSE = "pose"
DSF = "dsf"
REGION_REQUEST = "region/request"
REGION_GRANT = "region/grant"
FUSION = "fusion"  # Hollinger-TRO: belief maps and planned paths
AUCTION = "auction"  # Hou: task-auction bids
SUCCESSION = "region/estate"  # robust: takeover shares of a UAV gone for good, resync of one back
COVERAGE = "coverage"  # local termination: coverage gossip and the team's stop decision
TEAM = "team"  # assembly without a coordinator: hellos (`uavsearch.protocols.assembly`)
TELEMETRY = "telemetry"
CONTROL = "control"
MONITOR_ID = 9999  # the ground station's (monitor's) id in key expressions: no UAV index reaches it
AGENT_CHANNELS = (POSE, DSF, REGION_REQUEST, REGION_GRANT, FUSION, AUCTION, SUCCESSION, COVERAGE)
#: every faulted channel an agent may put on: its brain's and its runtime's, the team's hellos among them
AGENT_PUT_CHANNELS = (*AGENT_CHANNELS, TEAM)
UNFAULTED_CHANNELS = TELEMETRY_PLANE_CHANNELS

_MISSION = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_CHUNK = re.compile(r"^[a-z][a-z0-9_-]*$")


@dataclass(frozen=True, slots=True)
class KeyParts:
    mission: str
    channel: str
    src: int
    dst: int | None


def check_mission(mission: str) -> str:
    if not _MISSION.match(mission) or mission in (".", ".."):
        raise ValueError(f"mission {mission!r} must match [A-Za-z0-9_.-]{{1,64}}")
    return mission


def check_channel(channel: str) -> str:
    chunks = channel.split("/")
    if not channel or not all(_CHUNK.match(c) for c in chunks) or chunks[0] == ALIVE:
        raise ValueError(
            f"channel {channel!r} must be '/'-separated chunks [a-z][a-z0-9_-]* and not start with 'alive'"
        )
    return channel


def _check_uav(uav: int) -> int:
    if not isinstance(uav, int) or isinstance(uav, bool) or uav < 0:
        raise ValueError(f"UAV index must be a non-negative int, got {uav!r}")
    return uav


def data_key(mission: str, channel: str, src: int, dst: int | None = None) -> str:
    """`uavsearch/<mission>/<channel>/<src>[/<dst>]`."""
    key = f"{ROOT}/{check_mission(mission)}/{check_channel(channel)}/{_check_uav(src)}"
    return key if dst is None else f"{key}/{_check_uav(dst)}"


def broadcast_selector(mission: str, channel: str) -> str:
    """What a receiver subscribes to for broadcasts on a channel: `.../<channel>/*`."""
    return f"{ROOT}/{check_mission(mission)}/{check_channel(channel)}/*"


def addressed_selector(mission: str, channel: str, me: int) -> str:
    """What a receiver subscribes to for messages addressed to it: `.../<channel>/*/<me>`."""
    return f"{ROOT}/{check_mission(mission)}/{check_channel(channel)}/*/{_check_uav(me)}"


def any_selector(mission: str, channel: str) -> str:
    """Every message on a channel, broadcast or addressed (for the monitor): `.../<channel>/**`."""
    return f"{ROOT}/{check_mission(mission)}/{check_channel(channel)}/**"


def alive_key(mission: str, uav: int) -> str:
    return f"{ROOT}/{check_mission(mission)}/{ALIVE}/{_check_uav(uav)}"


def alive_selector(mission: str) -> str:
    return f"{ROOT}/{check_mission(mission)}/{ALIVE}/*"


def parse_alive_key(key: str) -> tuple[str, int] | None:
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[2] != ALIVE or not parts[3].isdigit():
        return None
    return parts[1], int(parts[3])


def parse_data_key(key: str) -> KeyParts | None:
    """Split a data key into its parts; None when it does not follow the schema."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != ROOT or not _MISSION.match(parts[1]):
        return None
    i = 2
    while i < len(parts) and not parts[i].isdigit():
        if not _CHUNK.match(parts[i]):
            return None
        i += 1
    if i == 2 or i >= len(parts) or parts[2] == ALIVE:
        return None
    rest = parts[i:]
    if len(rest) > 2 or not all(p.isdigit() and p.isascii() for p in rest):
        return None
    channel = "/".join(parts[2:i])
    return KeyParts(parts[1], channel, int(rest[0]), int(rest[1]) if len(rest) == 2 else None)


def is_faulted(channel: str) -> bool:
    """Whether the fault shim applies to a channel (everything but the telemetry plane)."""
    return channel not in UNFAULTED_CHANNELS
