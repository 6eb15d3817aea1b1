"""The agent-monitor telemetry protocol: telemetry events, control commands and the
compact region encoding.

Telemetry events (channel `telemetry`, unfaulted; body `uavsearch.transport.wire_kinds.Telemetry`):

| event       | when                                  | data                                               |
|-------------|---------------------------------------|----------------------------------------------------|
| `ready`     | subscriptions declared, waiting       | pid, host, position, heading                       |
| `started`   | the `start` command arrived           | t (mission s)                                      |
| `sense`     | one completed sensing action          | t, cell, z, attempt, seq (record seq), pos         |
| `move`      | a flight starts (FlyTo)               | t, frm, to, heading, distance                      |
| `arrive`    | a flight ends (early: aborted, short)  | t, pos [, aborted, short (distance not flown)]     |
| `state`     | loiter entered / left                 | t, loiter (bool), reason                           |
| `region`    | the responsibility region changed     | t, region (hex bitmap), cause {type,peer,nonce,tid} |
| `msg_sent`  | a brain message was put on the wire   | t, kind, channel, dst, body (its `to_wire()`)      |
| `msg_recv`  | (no longer sent: `brain_recv` counts) | t, kind, channel, src (read in older logs)         |
| `error`     | a ProtocolError or a crash            | t, what, detail                                    |
| `stats`     | every 0.5 s (K/16 s for K > 8 UAVs)   | t, counters (Bus.counters()), brain stats, brain_recv|
| `final`     | after the `report` command            | everything of `stats`, region, dsf_records, pos    |

A region cause's type is initial, yield, adopt or reclaim (robust: an offered cell came back).

Control commands (channel `control`, from the monitor): `start`, `stop` {reason}, `report`, `exit`.
"""

from __future__ import annotations

import numpy as np

from uavsearch.transport import keys

#: The monitor's node index on the telemetry plane (keys need an integer src; no UAV has it).
MONITOR_ID = keys.MONITOR_ID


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
