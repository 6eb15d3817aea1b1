"""Message bodies of the runtime that are not brain messages: pose beacons, telemetry, control, self-test
probes.

They follow the same interface as the brain bodies of `uavsearch.protocols.messages` (a `kind` class variable,
`to_wire()` giving a compact msgpack-ready structure, `from_wire(src, dst, v)` rebuilding the model) so
that `uavsearch.transport.wire` can carry every body through one registry.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple, TypeVar

from pydantic import BaseModel, ConfigDict, Field, field_validator

_SCALARS = (str, int, float, bool, type(None))
_LEAVES = frozenset({str, int, bool, type(None)})  # exact built-in scalar types, plain as they are
_CONTAINERS = frozenset({dict, list, tuple})  # exact built-in containers: plain when empty
_MAX_DEPTH = 8
#: `tuple.__new__`: builds a NamedTuple from a sequence of its fields in one C call (a NamedTuple's
#: own constructor is a Python function); the send and receive paths build several per message
new_tuple = tuple.__new__


def _check_plain(v: Any, depth: int = 0) -> None:
    """Telemetry and control payloads must be plain msgpack data (no bytes, no ext types, no NaN keys).

    The rules: string keys, finite floats, scalars of `_SCALARS`, at most `_MAX_DEPTH` levels. A member
    of a container that is a scalar of an exact built-in type, or an empty built-in container, is
    checked in the container's loop rather than by a call of its own (a stats report carries a
    hundred of them, and mostly empty maps): the same rules, without the cost of a call per value.
    """
    if depth > _MAX_DEPTH:
        raise ValueError("nested too deeply")
    deep = depth + 1 > _MAX_DEPTH  # then every member, scalar or not, is refused by its own call
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                raise ValueError("map keys must be strings")
            t = type(x)
            plain = t in _LEAVES or (t is float and math.isfinite(x)) or (t in _CONTAINERS and not x)
            if deep or not plain:
                _check_plain(x, depth + 1)
    elif isinstance(v, (list, tuple)):
        for x in v:
            t = type(x)
            plain = t in _LEAVES or (t is float and math.isfinite(x)) or (t in _CONTAINERS and not x)
            if deep or not plain:
                _check_plain(x, depth + 1)
    elif isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("floats must be finite")
    elif not isinstance(v, _SCALARS):
        raise ValueError(f"unsupported value type {type(v).__name__}")


class _RuntimeBody(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    kind: ClassVar[str]
    src: int = Field(ge=0)
    dst: int | None = Field(None, ge=0)


_B = TypeVar("_B", bound=BaseModel)


class PoseBeacon(_RuntimeBody):
    """Periodic broadcast of a UAV's planar position q and heading psi; neighbours are derived from it."""

    kind: ClassVar[str] = "pose"
    position: tuple[float, float]
    heading: float
    speed: float = Field(0.0, ge=0.0)

    def to_wire(self) -> list[Any]:
        return [self.position[0], self.position[1], self.heading, self.speed]

    @staticmethod
    def outgoing(position: tuple[float, float], heading: float, speed: float) -> Outgoing:
        """What `PoseBeacon(src=..., position=position, heading=heading, speed=speed)` puts on the
        wire (its `to_wire()`: the same floats), without building the model, refusing what the model
        refuses of them (ValueError): a number that is not finite, a negative speed. Every receiver
        validates the beacon as it validates everything it takes (`from_wire`)."""
        x, y, h, s = float(position[0]), float(position[1]), float(heading), float(speed)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(h) and math.isfinite(s)) or s < 0.0:
            raise ValueError(f"pose beacon: not finite, or a negative speed: {(x, y, h, s)}")
        return new_tuple(Outgoing, ("pose", [x, y, h, s]))  # `Outgoing(...)` in one C call

    @classmethod
    def from_wire(cls, src: int, dst: int | None, v: Any) -> PoseBeacon:
        if not isinstance(v, list) or len(v) != 4:
            raise ValueError("pose body must be a list of 4 numbers")
        x, y, h, s = v
        if (  # every value of the type the wire carries, within the model's rules: the fast path
            type(x) is float
            and type(y) is float
            and type(h) is float
            and type(s) is float
            and math.isfinite(x + y + h + s)  # NaN or an infinity anywhere (or a sum that overflows)
            and s >= 0.0
            and type(src) is int
            and src >= 0
            and (dst is None or (type(dst) is int and dst >= 0))
        ):
            return _built(cls, {"src": src, "dst": dst, "position": (x, y), "heading": h, "speed": s})
        # anything else (ints, bools, strings, refusals) is the model's to judge, as it always is
        return cls(src=src, dst=dst, position=(x, y), heading=h, speed=s)


def _built(cls: type[_B], values: dict[str, Any]) -> _B:
    """The instance the model's validation makes of `values`, which are already of their fields'
    types and within their rules (what `model_construct` does, without its per-field loop): pose
    beacons and telemetry are the most frequent bodies on the receive path, and a pose beacon's
    validation was a third of its decode. Property tests check it equals the validated model."""
    o = object.__new__(cls)
    object.__setattr__(o, "__dict__", values)
    object.__setattr__(o, "__pydantic_fields_set__", set(values))
    object.__setattr__(o, "__pydantic_extra__", None)
    object.__setattr__(o, "__pydantic_private__", None)
    return o


class Outgoing(NamedTuple):
    """A body this process made of its own plain values, already in its wire form: sent without a
    model's validation (every receiver validates it as it validates everything it takes)."""

    kind: str
    wire: Any

    def to_wire(self) -> Any:
        return self.wire


class Telemetry(_RuntimeBody):
    """One observation for the monitor (telemetry plane, never faulted): an event name and plain data."""

    kind: ClassVar[str] = "telemetry"
    event: str = Field(min_length=1, max_length=64)
    data: dict[str, Any] = Field(default_factory=dict)

    @field_validator("data")
    @classmethod
    def _plain(cls, v: dict[str, Any]) -> dict[str, Any]:
        _check_plain(v)
        return v

    def to_wire(self) -> dict[str, Any]:
        return {"e": self.event, "d": self.data}

    @staticmethod
    def outgoing(event: str, data: dict[str, Any]) -> Outgoing:
        """What `Telemetry(event=event, data=data)` puts on the wire, without building the model."""
        return new_tuple(Outgoing, ("telemetry", {"e": event, "d": data}))  # `Outgoing(...)`, one C call

    @classmethod
    def from_wire(cls, src: int, dst: int | None, v: Any) -> Telemetry:
        if not isinstance(v, dict):
            raise ValueError("telemetry body must be a map")
        event, data = v["e"], v["d"]
        if (  # every value of the type the wire carries, within the model's rules: the fast path
            type(event) is str
            and 1 <= len(event) <= 64
            and type(data) is dict
            and type(src) is int
            and src >= 0
            and (dst is None or (type(dst) is int and dst >= 0))
        ):
            try:
                _check_plain(data)  # the model's own rule for `data`
            except ValueError:
                pass  # (a key that is not a string, say): the model's to judge, as it always is
            else:
                return _built(cls, {"src": src, "dst": dst, "event": event, "data": data})
        return cls(src=src, dst=dst, event=event, data=data)


class Control(_RuntimeBody):
    """A command on the control plane (start, stop, T_end announcement, self-test end marker)."""

    kind: ClassVar[str] = "control"
    command: str = Field(min_length=1, max_length=64)
    args: dict[str, Any] = Field(default_factory=dict)

    @field_validator("args")
    @classmethod
    def _plain(cls, v: dict[str, Any]) -> dict[str, Any]:
        _check_plain(v)
        return v

    def to_wire(self) -> dict[str, Any]:
        return {"c": self.command, "a": self.args}

    @classmethod
    def from_wire(cls, src: int, dst: int | None, v: Any) -> Control:
        if not isinstance(v, dict):
            raise ValueError("control body must be a map")
        return cls(src=src, dst=dst, command=v["c"], args=v["a"])


class SelftestProbe(_RuntimeBody):
    """A numbered probe of the transport self-test; `t_send_ns` is the sender's monotonic clock."""

    kind: ClassVar[str] = "probe"
    index: int = Field(ge=0)
    t_send_ns: int = Field(ge=0)
    pad: bytes = b""

    def to_wire(self) -> list[Any]:
        return [self.index, self.t_send_ns, self.pad]

    @classmethod
    def from_wire(cls, src: int, dst: int | None, v: Any) -> SelftestProbe:
        if not isinstance(v, list) or len(v) != 3:
            raise ValueError("probe body must be a list of 3 values")
        i, t, pad = v
        return cls(src=src, dst=dst, index=i, t_send_ns=t, pad=pad)


class Hello(_RuntimeBody):
    """Team assembly without a coordinator (`uavsearch.protocols.assembly`): every proposed time
    origin the sender knows (its own and those it heard, relayed so that they cross a team out of
    one another's radio range) and, once it started, the origin it started on (times of day, s)."""

    kind: ClassVar[str] = "hello"
    proposals: tuple[tuple[int, float], ...] = Field(max_length=4096)
    origin: float | None = None

    def to_wire(self) -> list[Any]:
        return [[list(p) for p in self.proposals], self.origin]

    @classmethod
    def from_wire(cls, src: int, dst: int | None, v: Any) -> Hello:
        if not isinstance(v, list) or len(v) != 2 or not isinstance(v[0], list):
            raise ValueError("hello body must be [[[uav, proposal], ...], origin]")
        return cls(src=src, dst=dst, proposals=tuple(tuple(p) for p in v[0]), origin=v[1])


RUNTIME_MESSAGE_KINDS: dict[str, type[_RuntimeBody]] = {
    m.kind: m for m in (PoseBeacon, Telemetry, Control, SelftestProbe, Hello)
}
