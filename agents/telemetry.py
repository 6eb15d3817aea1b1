"""The agent-monitor telemetry protocol: one pydantic model per telemetry event, the registry of
their kinds, the decoder of a received body, control commands and the compact region encoding.

Telemetry events (channel `telemetry`, unfaulted; body `uavsearch.transport.wire_kinds.Telemetry`,
whose `event` is the kind and `data` the model's fields; every event carries `t`, mission s):

| kind (model)                 | when                                   | data                              |
|------------------------------|----------------------------------------|-----------------------------------|
| `ready` (`Ready`)            | subscriptions declared, waiting        | pid, host, position, heading, ... |
| `started` (`Started`)        | the `start` command arrived            | t                                 |
| `sense` (`Sense`)            | one completed sensing action           | cell, z, attempt, seq, pos        |
| `batch`                      | a search cycle's sense, move and       | e: [[event, data], ...]; a sense's|
|                              | arrive events (`telemetry_batch`)      | data [t, cx, cy, z, attempt, seq, |
|                              |                                        | px, py]                           |
| `move` (`Move`)              | a flight starts (FlyTo)                | frm, to, heading, distance        |
| `arrive` (`Arrive`)          | a flight ends (early: aborted, short)  | pos [, aborted, short]            |
| `loiter` (`Loiter`)          | loiter entered / left                  | loiter (bool), reason             |
| `resync` (`Resync`)          | robust: suspended (woke from a freeze, | reason                            |
|                              | restarted from its journal)            |                                   |
| `resumed` (`Resumed`)        | robust: searching again after a resync | life, voided                      |
| `declared_dead`              | robust: this UAV judged a peer dead    | peer (`DeclaredDead`)             |
| `team_stop` (`TeamStopped`)  | local termination: it stops on the     | by, at, estimate                  |
|                              | team's decision (its own or heard)     |                                   |
| `region` (`Region`)          | the responsibility region changed      | region (hex bitmap), cause        |
| `msg_sent` (`MsgSent`)       | a brain message was put on the wire    | kind, channel, dst, body          |
| `msg_recv` (`MsgRecv`)       | not sent (`brain_recv` counts them)    | kind, channel, src                |
| `error` (`Error`)            | a ProtocolError or a crash             | what, detail                      |
| `stats` (`Stats`)            | every 0.5 s (K/16 s for K > 8 UAVs)    | counters, brain, agent, brain_recv |
|                              | (recorded: also belief, drops)         |                                   |
| `final` (`Final`)            | after the `report` command             | `stats`' and region, dsf_records  |

An agent sends its sense, move and arrive events in batches (`batch`, `AgentConfig.telemetry_batch`
events at most): a batch goes when it is full, at the end of each detection phase, and before any
other event of the agent, so that a UAV's telemetry keeps its order; the monitor takes each item as
the event it stands for. So a search cycle (fly, arrive, sense) is one message.
A sense's seq is its record's; an aborted arrival's short is the distance not flown; a message's
body is its `to_wire()`; stats' counters are `Bus.counters()`; a final report also names
rss_mb_max and stop_reason. A region's cause is {type, peer, nonce, tid, dead}; its type is initial,
yield, adopt, reclaim (robust: an offered cell came back), takeover or void (robust succession).
`decode` also reads `state`, a kind that combines loiter, resync, resumed and declared_dead in one
event: as the kind its fields name.

Control commands (channel `control`, from the monitor): `start`, `stop` {reason}, `report`, `exit`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import structlog
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from uavsearch.transport import keys
from uavsearch.transport.wire_kinds import _built

if TYPE_CHECKING:
    from uavsearch.brain import RegionChanged

log = structlog.get_logger("uavsearch.monitor")
_isfinite = math.isfinite

#: The monitor's node index on the telemetry plane (keys need an integer src; no UAV has it).
MONITOR_ID = keys.MONITOR_ID

Point = tuple[float, float]


class TelemetryEvent(BaseModel):
    """What every telemetry event carries: its mission time. An event of a kind the registry does not
    know is decoded as this base model: it only advances the mission clock."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    event: ClassVar[str] = ""  # its kind: the `event` of the `Telemetry` body that carries it
    t: float = Field(default=0.0, allow_inf_nan=False)


class Ready(TelemetryEvent):
    """An agent's subscriptions are declared; it waits for `start` (announced until it comes)."""

    event: ClassVar[str] = "ready"
    pid: int | None = None
    host: str | None = None
    position: Point | None = None
    heading: float | None = None
    method: str | None = None
    profile: str | None = None
    netns: int | None = None
    restored: int = 0  # journal entries this incarnation carried on from (0: a fresh start)
    startup_s: float | None = None  # wall seconds from the start of the process (None when simulated)
    region: str | None = None


class Started(TelemetryEvent):
    """The `start` command arrived, or the team assembled by itself on `origin` (a time of day)."""

    event: ClassVar[str] = "started"
    origin: float | None = None


class Sense(TelemetryEvent):
    """One completed sensing action: the cell, its outcome z and the record's seq."""

    event: ClassVar[str] = "sense"
    cell: tuple[int, int]
    z: int
    seq: int
    attempt: int = 0
    pos: Point | None = None


class Move(TelemetryEvent):
    """A flight to a waypoint starts (the brain's FlyTo)."""

    event: ClassVar[str] = "move"
    frm: Point | None = None
    to: Point
    heading: float | None = None
    distance: float


class Arrive(TelemetryEvent):
    """A flight ended; `aborted` when a new record ended it early, `short` the distance left unflown."""

    event: ClassVar[str] = "arrive"
    pos: Point
    aborted: bool = False
    short: float = 0.0  # an aborted flight: the distance not flown


class Loiter(TelemetryEvent):
    """Loitering entered (`loiter`) or left."""

    event: ClassVar[str] = "loiter"
    loiter: bool
    reason: str = ""


class Resync(TelemetryEvent):
    """Robust: the agent suspended itself (woke from a freeze, restarted from its journal)."""

    event: ClassVar[str] = "resync"
    reason: str = ""


class Resumed(TelemetryEvent):
    """Robust: a suspended agent searches again, in life `life` (`voided`: it gave its region up)."""

    event: ClassVar[str] = "resumed"
    life: int
    voided: bool


class TeamStopped(TelemetryEvent):
    """Local termination: the agent stops searching on the team's decision, made at mission time
    `at` by UAV `by` (this one when its own estimate crossed); `estimate` is its coverage estimate
    then. The event's `t` is when it stopped."""

    event: ClassVar[str] = "team_stop"
    by: int
    at: float
    estimate: float


class DeclaredDead(TelemetryEvent):
    """Robust: this agent judged `peer` dead (gone longer than the takeover timeout)."""

    event: ClassVar[str] = "declared_dead"
    peer: int


def _hex(v: str) -> str:
    bytes.fromhex(v)  # ValueError: not a region bitmap
    return v


class RegionCause(BaseModel):
    """Why a region changed; an adoption names the hand-off it completes (owner `peer`, `nonce`)."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    type: str | None = None
    peer: int | None = None
    nonce: int | None = None
    tid: int | None = None
    dead: tuple[tuple[int, int], ...] = ()  # takeover: the round's (uav, life) pairs; void: ours


class Region(TelemetryEvent):
    """The responsibility region changed, and why."""

    event: ClassVar[str] = "region"
    region: str
    cause: RegionCause = RegionCause()

    _region_hex = field_validator("region")(_hex)

    @field_validator("cause", mode="before")
    @classmethod
    def _no_cause(cls, v: Any) -> Any:
        return v or {}


class MsgSent(TelemetryEvent):
    """A brain message was put on the wire to `dst`."""

    event: ClassVar[str] = "msg_sent"
    kind: str  # the brain message's (`uavsearch.protocols.messages.BRAIN_MESSAGE_KINDS`)
    channel: str
    dst: int
    body: dict[str, Any]


class MsgRecv(TelemetryEvent):
    """A brain message reached the brain; the agents count those in `Stats.brain_recv` and do not send it."""

    event: ClassVar[str] = "msg_recv"
    kind: str = ""
    channel: str
    src: int | None = None


class Error(TelemetryEvent):
    """A ProtocolError or the crash of the agent."""

    event: ClassVar[str] = "error"
    what: str = ""  # "protocol" (a ProtocolError, counted), or the crash of its process
    detail: str = ""


def belief_to_hex(belief: np.ndarray, clip: float) -> tuple[str, tuple[int, int]]:
    """A belief map for the view: max-pooled by the smallest factor that brings it to at most
    32 x 32, then log10(b) from log10(clip) to 0 as one byte a cell; (hex, (rows, columns))."""
    m, n = belief.shape
    f = max(1, -(-max(m, n) // 32))
    pad = np.full((-(-m // f) * f, -(-n // f) * f), clip)
    pad[:m, :n] = belief
    pooled = pad.reshape(pad.shape[0] // f, f, pad.shape[1] // f, f).max(axis=(1, 3))
    lo = np.log10(max(clip, 1e-12))
    q = np.clip((np.log10(np.maximum(pooled, 1e-12)) - lo) / -lo, 0.0, 1.0)
    return (np.round(q * 255).astype(np.uint8).tobytes().hex(), (int(pooled.shape[0]), int(pooled.shape[1])))


def belief_from_hex(text: str, shape: tuple[int, int]) -> np.ndarray:
    """`belief_to_hex`'s bytes back as a (rows, columns) uint8 array (0: clip, 255: certain)."""
    return np.frombuffer(bytes.fromhex(text), dtype=np.uint8)[: shape[0] * shape[1]].reshape(shape)


class Stats(TelemetryEvent):
    """The agent's periodic counters: transport, brain, agent, brain messages received per channel."""

    event: ClassVar[str] = "stats"
    counters: dict[str, dict[str, Any]] = {}
    brain: dict[str, Any] = {}
    agent: dict[str, Any] = {}
    brain_recv: dict[str, int] = {}
    pos: Point | None = None
    belief: str | None = None  # with `belief_telemetry`: `belief_to_hex` of the UAV's belief map
    belief_shape: tuple[int, int] | None = None
    # with `belief_telemetry`: the region requests and grants its shim dropped since the last
    # report, one by one (mission t, channel, sender, reason)
    drops: tuple[tuple[float, str, int, str], ...] = ()


class Final(Stats):
    """The report after `report`: the last stats, the final region and the DSF records held."""

    event: ClassVar[str] = "final"
    region: str
    dsf_records: tuple[tuple[int, int], ...] = ()
    rss_mb_max: float | None = None
    cpu_s: float | None = None  # the agent process's CPU time (user + system) at its final report
    stop_reason: str | None = None

    _region_hex = field_validator("region")(_hex)


#: Every telemetry kind (the `event` of a `Telemetry` body) and its model.
TELEMETRY_KINDS: dict[str, type[TelemetryEvent]] = {
    m.event: m
    for m in (
        Ready,
        Started,
        Sense,
        Move,
        Arrive,
        Loiter,
        Resync,
        Resumed,
        TeamStopped,
        DeclaredDead,
        Region,
        MsgSent,
        MsgRecv,
        Error,
        Stats,
        Final,
    )
}

EV_READY = Ready.event
EV_STARTED = Started.event
EV_SENSE = Sense.event
EV_MOVE = Move.event
EV_ARRIVE = Arrive.event
EV_LOITER = Loiter.event
EV_RESYNC = Resync.event
EV_RESUMED = Resumed.event
EV_TEAM_STOP = TeamStopped.event
EV_DECLARED_DEAD = DeclaredDead.event
EV_REGION = Region.event
EV_MSG_SENT = MsgSent.event
EV_MSG_RECV = MsgRecv.event
EV_ERROR = Error.event
EV_STATS = Stats.event
EV_FINAL = Final.event

#: The combined kind of loiter, resync, resumed and declared_dead that logs may hold (`decode`).
EV_STATE = "state"

#: A batch of events (`batch_item`, `decode_batch`): one telemetry message for a search cycle's
#: sensing actions and its flight (see the module docstring).
EV_BATCH = "batch"
#: The events an agent batches; any other event sends the batch first, then goes at once.
BATCHED = frozenset({"sense", "move", "arrive"})
#: The fields of a sensing action in a batch, in order (a `Sense`'s, cell and position unpacked).
SENSE_ITEM = ("t", "cx", "cy", "z", "attempt", "seq", "px", "py")


def batch_item(event: str, data: Mapping[str, Any]) -> list[Any]:
    """One event of a batch: [event, data], a sensing action's data as its `SENSE_ITEM` list."""
    if event != "sense":
        return [event, data]
    cell, pos = data["cell"], data.get("pos")
    px, py = (None, None) if pos is None else pos
    return [event, [data["t"], cell[0], cell[1], data["z"], data.get("attempt", 0), data["seq"], px, py]]


def _fast_sense(item: Any) -> Sense | None:
    """The `Sense` that validating a batch's sensing action makes, when every value already has the
    type the model gives it (what an agent sends: see `batch_item`); None for anything else, which
    is the model's to judge. The fields are set as pydantic sets them (`model_construct`'s dict),
    without its per-field loop; a property test checks it equals the validated model."""
    if type(item) is not list or len(item) != 8:
        return None
    t, cx, cy, z, attempt, seq, px, py = item
    if not (
        type(t) is float
        and _isfinite(t)
        and type(cx) is int
        and type(cy) is int
        and type(z) is int
        and type(attempt) is int
        and type(seq) is int
    ):
        return None
    if px is None and py is None:
        pos = None
    elif type(px) is float and type(py) is float:  # (the model allows any float here: NaN too)
        pos = (px, py)
    else:
        return None
    return _built(Sense, {"t": t, "cell": (cx, cy), "z": z, "seq": seq, "attempt": attempt, "pos": pos})


def _sense_fields(item: Any) -> dict[str, Any] | None:
    """A batch's sensing action as the data of a `sense` event (None: not a list of its fields)."""
    if type(item) is not list or len(item) != len(SENSE_ITEM):
        return None
    t, cx, cy, z, attempt, seq, px, py = item
    pos = None if px is None and py is None else [px, py]
    return {"t": t, "cell": [cx, cy], "z": z, "attempt": attempt, "seq": seq, "pos": pos}


def decode_events(
    event: str, data: Any, rejected: Counter[str], src: int | None = None
) -> list[tuple[str, TelemetryEvent]]:
    """(event, model) of one received telemetry body: the events of a `batch` (`decode_batch`), or
    the one event (`decode`); what does not validate is counted in `rejected` and left out."""
    if event == EV_BATCH:
        return decode_batch(data, rejected, src)
    ev = decode(event, data, rejected, src)
    return [] if ev is None else [(event, ev)]


def decode_batch(
    data: Mapping[str, Any], rejected: Counter[str], src: int | None = None
) -> list[tuple[str, TelemetryEvent]]:
    """(event, model) of each event of a `batch`, in order. A batch that is not one is dropped,
    counted under `batch`; an event that does not validate is dropped, counted under its own name
    (as if it had come alone), and the others are kept. Never raises."""
    items = data.get("e") if isinstance(data, Mapping) else None
    if type(items) is not list:
        rejected[EV_BATCH] += 1
        log.warning("bad_telemetry", src=src, telemetry_event=EV_BATCH, error="no list of events 'e'")
        return []
    out: list[tuple[str, TelemetryEvent]] = []
    for item in items:
        if type(item) is not list or len(item) != 2 or type(item[0]) is not str or item[0] not in BATCHED:
            rejected[EV_BATCH] += 1
            log.warning("bad_telemetry", src=src, telemetry_event=EV_BATCH, error="not a batched event")
            continue
        event, body = item
        ev: TelemetryEvent | None
        if event == EV_SENSE:
            ev = _fast_sense(body)
            if ev is None:
                fields = _sense_fields(body)
                if fields is None:
                    rejected[EV_SENSE] += 1
                    log.warning("bad_telemetry", src=src, telemetry_event=EV_SENSE, error="not a batch item")
                    continue
                ev = decode(EV_SENSE, fields, rejected, src)
        elif isinstance(body, Mapping):
            ev = decode(event, body, rejected, src)
        else:
            rejected[event] += 1
            log.warning("bad_telemetry", src=src, telemetry_event=event, error="data is not a map")
            continue
        if ev is not None:
            out.append((event, ev))
    return out


CMD_START = "start"
CMD_STOP = "stop"
CMD_REPORT = "report"
CMD_EXIT = "exit"


def _state_kind(data: Mapping[str, Any]) -> str | None:
    """The kind a `state` event's fields name (None: they name none, the event only carries `t`)."""
    if "loiter" in data:
        return EV_LOITER
    if "declared_dead" in data:
        return EV_DECLARED_DEAD
    if data.get("resync") is True:
        return EV_RESYNC
    if "life" in data:
        return EV_RESUMED
    return None


def decode(
    event: str, data: Mapping[str, Any], rejected: Counter[str], src: int | None = None
) -> TelemetryEvent | None:
    """The model of one received telemetry body (`Telemetry.event`, `Telemetry.data`); an unknown
    kind as the base `TelemetryEvent` (its mission time only). A body that does not validate is
    dropped: counted in `rejected` under its event name and logged, never raised."""
    model: type[TelemetryEvent] = TELEMETRY_KINDS.get(event, TelemetryEvent)
    if event == EV_STATE:
        kind = _state_kind(data)
        model = TelemetryEvent if kind is None else TELEMETRY_KINDS[kind]
        if kind == EV_DECLARED_DEAD:
            data = {**data, "peer": data["declared_dead"]}
    try:
        return model.model_validate(data)
    except (ValidationError, ValueError, TypeError) as exc:
        rejected[event] += 1
        log.warning(
            "bad_telemetry", src=src, telemetry_event=event, error=f"{type(exc).__name__}: {exc}"[:200]
        )
        return None


def region_cause(ev: RegionChanged) -> dict[str, Any]:
    """A region event's cause from the brain's `RegionChanged` notice."""
    cause: dict[str, Any] = {"type": ev.cause, "peer": ev.peer, "nonce": ev.nonce, "tid": ev.tid}
    if ev.dead:
        cause["dead"] = [list(p) for p in ev.dead]
    return cause


def region_to_hex(region: np.ndarray) -> str:
    """A boolean M x N region as the hex of its packed bits (row-major): 400 characters for 40 x 40."""
    return np.packbits(region.astype(bool).ravel()).tobytes().hex()


def region_from_hex(text: str, grid_size: tuple[int, int]) -> np.ndarray:
    m, n = grid_size
    bits = np.unpackbits(np.frombuffer(bytes.fromhex(text), dtype=np.uint8))[: m * n]
    return bits.reshape(m, n).astype(bool)
