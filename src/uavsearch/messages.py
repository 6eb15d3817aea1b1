"""Application-layer messages between brains (DSF records, region negotiation) and their wire form.

Bodies are pydantic models; `to_wire()` gives the compact msgpack-ready structure that both runtimes
send (the Zenoh runtime wraps it in an envelope, see `uavsearch.transport.wire`), and the lockstep simulator
counts `payload_bytes` (msgpack-encoded size) and `payload_values` (scalar count) from the same form.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Literal

import msgpack
from pydantic import BaseModel, ConfigDict, Field

Cell = tuple[int, int]


class Record(BaseModel):
    """One detection event e = (cell, z, P_D, P_F) with a unique id (origin UAV, origin sequence)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    origin: int = Field(ge=0)
    seq: int = Field(ge=0)
    cell: Cell
    z: Literal[0, 1]
    pd: float = Field(ge=0.0, le=1.0)
    pf: float = Field(gt=0.0, lt=1.0, description="0 < P_F < 1 keeps every update of Algorithm 1 finite")

    @property
    def id(self) -> tuple[int, int]:
        return (self.origin, self.seq)

    def to_wire(self) -> list[Any]:
        return [self.origin, self.seq, self.cell[0], self.cell[1], self.z, self.pd, self.pf]

    @classmethod
    def from_wire(cls, v: Any) -> Record:
        if not isinstance(v, (list, tuple)) or len(v) != 7:
            raise ValueError("record must be a list of 7 values")
        o, s, i, j, z, pd, pf = v
        return cls(origin=o, seq=s, cell=(i, j), z=z, pd=pd, pf=pf)


class _Body(BaseModel, ABC):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    kind: ClassVar[str]
    src: int = Field(ge=0)
    dst: int = Field(ge=0)

    @abstractmethod
    def to_wire(self) -> dict[str, Any]:
        """The compact msgpack-ready form of the body (routing src/dst excluded)."""

    def payload_bytes(self) -> int:
        """Application-layer payload as actually msgpack-encoded (routing src/dst excluded)."""
        return len(msgpack.packb(self.to_wire(), use_bin_type=True))

    def payload_values(self) -> int:
        """Number of scalar values carried (the paper counts payload in values, 8 bytes each)."""
        return _count_scalars(self.to_wire())


class DsfMessage(_Body):
    """Algorithm 2: positive records sent to one neighbour; `hop` is the round / hop number (1-based)."""

    kind: ClassVar[str] = "dsf"
    hop: int = Field(ge=1)
    records: tuple[Record, ...]

    def to_wire(self) -> dict[str, Any]:
        return {"h": self.hop, "r": [r.to_wire() for r in self.records]}

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> DsfMessage:
        return cls(src=src, dst=dst, hop=v["h"], records=tuple(Record.from_wire(r) for r in v["r"]))


class RegionRequest(_Body):
    """(35)/(41): the request set B_req and the requester's position q_k, sent to one neighbour."""

    kind: ClassVar[str] = "region_request"
    position: tuple[float, float]
    cells: tuple[Cell, ...]
    nonce: int = Field(0, ge=0, description="requester's negotiation counter, echoed by the grant")

    def to_wire(self) -> dict[str, Any]:
        return {
            "q": [self.position[0], self.position[1]],
            "c": [[i, j] for i, j in self.cells],
            "n": self.nonce,
        }

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> RegionRequest:
        return cls(
            src=src,
            dst=dst,
            position=tuple(v["q"]),
            cells=tuple((c[0], c[1]) for c in v["c"]),
            nonce=v["n"],
        )


class RegionGrant(_Body):
    """(47)-(48): cells yielded by the owner to the requester and the returned historical records."""

    kind: ClassVar[str] = "region_grant"
    yielded: tuple[Cell, ...]
    records: tuple[Record, ...]
    nonce: int = Field(0, ge=0)

    def to_wire(self) -> dict[str, Any]:
        return {
            "y": [[i, j] for i, j in self.yielded],
            "r": [r.to_wire() for r in self.records],
            "n": self.nonce,
        }

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> RegionGrant:
        return cls(
            src=src,
            dst=dst,
            yielded=tuple((c[0], c[1]) for c in v["y"]),
            records=tuple(Record.from_wire(r) for r in v["r"]),
            nonce=v["n"],
        )


BrainMessage = DsfMessage | RegionRequest | RegionGrant
BRAIN_MESSAGE_KINDS: dict[str, type[_Body]] = {m.kind: m for m in (DsfMessage, RegionRequest, RegionGrant)}


def _count_scalars(v: Any) -> int:
    if isinstance(v, dict):
        return sum(_count_scalars(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return sum(_count_scalars(x) for x in v)
    return 1
