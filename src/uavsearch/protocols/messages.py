"""Application-layer messages between brains (DSF records, region negotiation) and their wire form.

The paper protocol (`SearchParams.protocol = "paper"`) uses `DsfMessage`, `RegionRequest` and
`RegionGrant` in their plain wire forms. The robust protocol (`uavsearch.protocols.robust_dsf`,
`uavsearch.protocols.handoff`) adds optional fields that appear on the wire only when set (`DsfMessage.mid`,
`RegionGrant.tid` and `.epochs`) and two small acknowledgement kinds, `DsfAck` and `RegionAck`.

Bodies are pydantic models; `to_wire()` gives the compact msgpack-ready structure that both runtimes
send (the Zenoh runtime wraps it in an envelope, see `uavsearch.transport.wire`), and the lockstep simulator
counts `payload_bytes` (msgpack-encoded size) and `payload_values` (scalar count) from the same form.

Wire keys: one key, one meaning, across every kind: `r` records, `n` a request nonce, `q` a
position, `t` a transfer id, `e` epochs, `l` lives, `h` a DSF hop, `m` a DSF message id, `i` record
ids, `a` acknowledged message ids, `w` wanted ids, `c` requested cells, `y` yielded cells, `k`
accepted, `j` a cycle counter, `s` a map's shape, `u` a map's values, `p` a path, `b` auction
claims, `f` finished tasks, `d` deaths, `o` re-admissions, `g` a held-cells mask, `v` the shares
held, `z` the life known dead, `x` the life voided, `rn` the life renewed, `st` a resync status,
`lf` the life a resync reply names.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Literal

import msgpack
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveInt,
    model_validator,
)

Cell = tuple[int, int]
RecordId = tuple[int, int]  # (origin UAV, origin sequence)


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
    def id(self) -> RecordId:
        return (self.origin, self.seq)

    def to_wire(self) -> list[Any]:
        return [self.origin, self.seq, self.cell[0], self.cell[1], self.z, self.pd, self.pf]

    @classmethod
    def from_wire(cls, v: Any) -> Record:
        if not isinstance(v, (list, tuple)) or len(v) != 7:
            raise ValueError("record must be a list of 7 values")
        o, s, i, j, z, pd, pf = v
        return cls(origin=o, seq=s, cell=(i, j), z=z, pd=pd, pf=pf)


#: The `dst` of a broadcast kind's message: every UAV that hears it (on the wire: no destination).
EVERYONE = 65535


class _Body(BaseModel, ABC):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    kind: ClassVar[str]
    broadcast: ClassVar[bool] = False  # sent once to every UAV that hears it (dst EVERYONE)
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


def _flat_ids(ids: tuple[RecordId, ...]) -> list[int]:
    return [x for rid in ids for x in rid]


def _ids_from_flat(v: Any) -> tuple[RecordId, ...]:
    if not isinstance(v, (list, tuple)) or len(v) % 2:
        raise ValueError("record ids must be a flat list of (origin, seq) pairs")
    return tuple((v[k], v[k + 1]) for k in range(0, len(v), 2))


class DsfMessage(_Body):
    """Algorithm 2: positive records sent to one neighbour; `hop` is the round / hop number (1-based).

    Robust protocol (`uavsearch.protocols.robust_dsf`): `mid` is the sender's per-link message id, answered by
    a `DsfAck`; `ids` advertises records the sender holds and the receiver may lack (it pulls the
    ones it lacks with `DsfAck.want`). The robust flood has no hop budget, so the wire carries `m` in
    place of `h`, and omits empty `r` and `i`."""

    kind: ClassVar[str] = "dsf"
    hop: int = Field(1, ge=1)
    records: tuple[Record, ...]
    mid: int | None = Field(None, ge=0, description="robust: per-link message id, acknowledged by DsfAck")
    ids: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = Field(
        (), description="robust: ids of records the sender holds, offered for pulling"
    )

    @model_validator(mode="after")
    def _check_robust(self) -> DsfMessage:
        if self.ids and self.mid is None:
            raise ValueError("record ids are advertised only in robust messages (with a mid)")
        return self

    def to_wire(self) -> dict[str, Any]:
        if self.mid is None:
            return {"h": self.hop, "r": [r.to_wire() for r in self.records]}
        out: dict[str, Any] = {"m": self.mid}
        if self.records:
            out["r"] = [r.to_wire() for r in self.records]
        if self.ids:
            out["i"] = _flat_ids(self.ids)
        return out

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> DsfMessage:
        records = tuple(Record.from_wire(r) for r in v.get("r", ()))
        if "m" in v:
            return cls(src=src, dst=dst, mid=v["m"], records=records, ids=_ids_from_flat(v.get("i", ())))
        return cls(src=src, dst=dst, hop=v["h"], records=records)


class DsfAck(_Body):
    """Robust DSF: the per-link ids of the `DsfMessage`s received from `dst` (duplicates included),
    and the advertised records the receiver lacks and pulls (`want`)."""

    kind: ClassVar[str] = "dsf_ack"
    mids: tuple[NonNegativeInt, ...] = Field(min_length=1)
    want: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()

    def to_wire(self) -> dict[str, Any]:
        out: dict[str, Any] = {"a": list(self.mids)}
        if self.want:
            out["w"] = _flat_ids(self.want)
        return out

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> DsfAck:
        return cls(src=src, dst=dst, mids=tuple(v["a"]), want=_ids_from_flat(v.get("w", ())))


class RegionRequest(_Body):
    """(35)/(41): the request set B_req and the requester's position q_k, sent to one neighbour."""

    kind: ClassVar[str] = "region_request"
    position: tuple[float, float]
    cells: tuple[Cell, ...]
    nonce: int = Field(0, ge=0, description="requester's negotiation counter, echoed by the grant")

    @model_validator(mode="after")
    def _distinct_cells(self) -> RegionRequest:
        if len(set(self.cells)) != len(self.cells):
            raise ValueError("a request names each cell once")
        return self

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
    """(47)-(48): cells yielded by the owner to the requester and the returned historical records.

    Robust protocol: a grant that yields cells is an *offer* with a transfer id `tid` and the cells'
    new ownership epochs, answered by a `RegionAck`; a grant without cells is the paper's."""

    kind: ClassVar[str] = "region_grant"
    yielded: tuple[Cell, ...]
    records: tuple[Record, ...]
    nonce: int = Field(0, ge=0)
    tid: int | None = Field(None, ge=0, description="robust: the owner's transfer id, echoed by RegionAck")
    epochs: tuple[NonNegativeInt, ...] | None = Field(
        None, description="robust: each yielded cell's new epoch"
    )

    @model_validator(mode="after")
    def _check_offer(self) -> RegionGrant:
        if len(set(self.yielded)) != len(self.yielded):
            raise ValueError("a grant yields each cell once")
        if (self.tid is None) != (self.epochs is None):
            raise ValueError("tid and epochs come together (a robust offer) or not at all")
        if self.epochs is not None and len(self.epochs) != len(self.yielded):
            raise ValueError(f"{len(self.epochs)} epochs for {len(self.yielded)} yielded cells")
        if self.epochs is not None and min(self.epochs, default=1) < 1:
            raise ValueError("epochs of offered cells are >= 1")
        return self

    def to_wire(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "y": [[i, j] for i, j in self.yielded],
            "r": [r.to_wire() for r in self.records],
            "n": self.nonce,
        }
        if self.tid is not None:
            out["t"] = self.tid
            out["e"] = list(self.epochs or ())
        return out

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> RegionGrant:
        return cls(
            src=src,
            dst=dst,
            yielded=tuple((c[0], c[1]) for c in v["y"]),
            records=tuple(Record.from_wire(r) for r in v["r"]),
            nonce=v["n"],
            tid=v.get("t"),
            epochs=tuple(v["e"]) if "e" in v else None,
        )


class RegionAck(_Body):
    """Robust hand-off: the requester's answer to offer `tid`, the same for every copy of it."""

    kind: ClassVar[str] = "region_ack"
    tid: int = Field(ge=0)
    accepted: bool

    def to_wire(self) -> dict[str, Any]:
        return {"t": self.tid, "k": self.accepted}

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> RegionAck:
        return cls(src=src, dst=dst, tid=v["t"], accepted=v["k"])


class BeliefShare(_Body):
    """Hollinger-TRO (`uavsearch.methods.hollinger`): the sender's complete "not yet found" map, row-major,
    and the positions of its planned path, sent to every neighbour each cycle. `step` is the sender's
    cycle counter (a receiver keeps the newest path of each neighbour)."""

    kind: ClassVar[str] = "belief_share"
    step: int = Field(ge=0)
    shape: tuple[int, int]
    values: tuple[float, ...]
    path: tuple[tuple[float, float], ...] = ()

    @model_validator(mode="after")
    def _check_map(self) -> BeliefShare:
        m, n = self.shape
        if m < 1 or n < 1 or len(self.values) != m * n:
            raise ValueError(
                f"a {self.shape} map needs {max(m, 0) * max(n, 0)} values, got {len(self.values)}"
            )
        if not all(0.0 <= v <= 1.0 for v in self.values):
            raise ValueError("map values must be probabilities in [0, 1]")
        return self

    def to_wire(self) -> dict[str, Any]:
        return {
            "j": self.step,
            "s": list(self.shape),
            "u": list(self.values),
            "p": [x for q in self.path for x in q],
        }

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> BeliefShare:
        flat = v.get("p", ())
        if not isinstance(flat, (list, tuple)) or len(flat) % 2:
            raise ValueError("path must be a flat list of (x, y) pairs")
        path = tuple((flat[k], flat[k + 1]) for k in range(0, len(flat), 2))
        return cls(src=src, dst=dst, step=v["j"], shape=tuple(v["s"]), values=tuple(v["u"]), path=path)


class AuctionBids(_Body):
    """Hou CVT-Auction-RHPC (`uavsearch.methods.hou`): the sender's view of the task auction - for every
    claimed subtask (task, winner, winning bid), and the subtasks known to be done. Merged by max
    consensus (higher bid wins, ties to the lower UAV index; done is final)."""

    kind: ClassVar[str] = "auction"
    claims: tuple[tuple[NonNegativeInt, NonNegativeInt, float], ...] = ()
    done: tuple[NonNegativeInt, ...] = ()

    def to_wire(self) -> dict[str, Any]:
        return {"b": [x for c in self.claims for x in c], "f": list(self.done)}

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> AuctionBids:
        flat = v.get("b", ())
        if not isinstance(flat, (list, tuple)) or len(flat) % 3:
            raise ValueError("claims must be a flat list of (task, winner, bid) triples")
        claims = tuple((flat[k], flat[k + 1], flat[k + 2]) for k in range(0, len(flat), 3))
        return cls(src=src, dst=dst, claims=claims, done=tuple(v.get("f", ())))


class EstateShare(_Body):
    """Robust succession (`uavsearch.protocols.succession`): the sender's part of one takeover round. The
    round's key is the sender's view: `lives` (every UAV's life), `dead` (every (uav, life) ever
    declared dead) and `readmitted` (the deaths whose UAV gave that life's region up). `held` is the
    sender's MINE mask at the moment it locked for the round (row-major, `numpy.packbits`);
    `offers` its offers then awaiting an ack, (peer, tid, cells), and `accepted` every offer it
    had accepted, (owner, tid): an OFFERED cell is held only while its receiver has not accepted it
    (swarm seed 2216); `position` decides which survivor takes which cell; `epoch_hi` is the highest
    cell epoch the sender knows; `have` lists the UAVs whose share of this round the sender holds
    (a peer missing from it is sent the share again)."""

    kind: ClassVar[str] = "estate"
    lives: tuple[NonNegativeInt, ...] = Field(min_length=1)
    dead: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()
    readmitted: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()
    held: bytes
    position: tuple[float, float]
    epoch_hi: NonNegativeInt = 0
    have: tuple[NonNegativeInt, ...] = ()
    offers: tuple[
        tuple[NonNegativeInt, NonNegativeInt, tuple[tuple[NonNegativeInt, NonNegativeInt], ...]], ...
    ] = ()
    accepted: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()

    @model_validator(mode="after")
    def _check_dead(self) -> EstateShare:
        _check_pairs(self.dead, self.readmitted)
        return self

    def to_wire(self) -> dict[str, Any]:
        return {
            "l": list(self.lives),
            "d": [x for pair in self.dead for x in pair],
            "o": [x for pair in self.readmitted for x in pair],
            "g": self.held,
            "q": [self.position[0], self.position[1]],
            "e": self.epoch_hi,
            "v": list(self.have),
            "f": [[peer, tid, [x for c in cells for x in c]] for peer, tid, cells in self.offers],
            "a": [x for pair in self.accepted for x in pair],
        }

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> EstateShare:
        dead = _pairs(v["d"], "dead")
        readmitted = _pairs(v.get("o", ()), "readmitted")
        held = v["g"]
        if isinstance(held, str):  # a JSON log of the wire form writes bytes as hex
            held = bytes.fromhex(held)
        return cls(
            src=src,
            dst=dst,
            lives=tuple(v["l"]),
            dead=dead,
            readmitted=readmitted,
            held=held,
            position=tuple(v["q"]),
            epoch_hi=v["e"],
            have=tuple(v["v"]),
            offers=tuple(_offer(x) for x in v.get("f", ())),
            accepted=_pairs(v.get("a", ()), "accepted"),
        )


class Resync(_Body):
    """Robust succession: a UAV that may have been declared dead (restarted, or woken after its
    session lease expired) asks a peer what it knows. `known_dead`: the life the sender has learnt
    it was declared dead in (so a peer that had not heard joins the takeover); `voided`: that life's
    region has been given up, re-admit the sender; `renew`: nobody holds the sender dead in that
    life, which ends now (a takeover of it still in flight is refused from now on)."""

    kind: ClassVar[str] = "resync"
    known_dead: NonNegativeInt | None = None
    voided: NonNegativeInt | None = None
    renew: NonNegativeInt | None = None

    def to_wire(self) -> dict[str, Any]:
        return {"z": self.known_dead, "x": self.voided, "rn": self.renew}

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> Resync:
        return cls(src=src, dst=dst, known_dead=v.get("z"), voided=v.get("x"), renew=v.get("rn"))


class ResyncReply(_Body):
    """Robust succession: what the sender knows of the receiver: "alive" in life `life`, or declared
    dead in life `life` with the takeover still under way here ("dead") or finished here ("done");
    and the sender's whole view (`lives`, `dead`, `readmitted`, as in `EstateShare`), which the
    receiver merges: a UAV that resumes carries the view of the peers that let it."""

    kind: ClassVar[str] = "resync_reply"
    status: Literal["alive", "dead", "done"]
    life: NonNegativeInt
    lives: tuple[NonNegativeInt, ...] = ()
    dead: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()
    readmitted: tuple[tuple[NonNegativeInt, NonNegativeInt], ...] = ()

    @model_validator(mode="after")
    def _check_view(self) -> ResyncReply:
        _check_pairs(self.dead, self.readmitted)
        return self

    def to_wire(self) -> dict[str, Any]:
        return {
            "st": self.status,
            "lf": self.life,
            "l": list(self.lives),
            "d": [x for pair in self.dead for x in pair],
            "o": [x for pair in self.readmitted for x in pair],
        }

    @classmethod
    def from_wire(cls, src: int, dst: int, v: dict[str, Any]) -> ResyncReply:
        return cls(
            src=src,
            dst=dst,
            status=v["st"],
            life=v["lf"],
            lives=tuple(v.get("l", ())),
            dead=_pairs(v.get("d", ()), "dead"),
            readmitted=_pairs(v.get("o", ()), "readmitted"),
        )


def _pairs(flat: Any, name: str) -> tuple[tuple[Any, Any], ...]:
    """Pairs ((uav, life), (owner, tid), cells) from their flat wire form."""
    if not isinstance(flat, (list, tuple)) or len(flat) % 2:
        raise ValueError(f"{name} must be a flat list of pairs")
    return tuple((flat[k], flat[k + 1]) for k in range(0, len(flat), 2))


def _offer(v: Any) -> tuple[Any, Any, tuple[tuple[Any, Any], ...]]:
    """(peer, tid, cells) of an estate share's pending offer from its wire form."""
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ValueError("an offer must be [peer, tid, flat cells]")
    return v[0], v[1], _pairs(v[2], "offered cells")


def _check_pairs(dead: tuple[tuple[int, int], ...], readmitted: tuple[tuple[int, int], ...]) -> None:
    for name, pairs in (("dead", dead), ("readmitted", readmitted)):
        if len(set(pairs)) != len(pairs) or list(pairs) != sorted(pairs):
            raise ValueError(f"{name} names each (uav, life) once, sorted")
    if not set(readmitted) <= set(dead):
        raise ValueError("only a death can be re-admitted")


#: A set of cells as a box and its bitmap: (first row, first column, height, width, bits), the bits
#: of the box's cells in row-major order, least significant bit first, ceil(height * width / 8) bytes.
CellBox = tuple[NonNegativeInt, NonNegativeInt, PositiveInt, PositiveInt, bytes]


def _box(v: Any, what: str) -> CellBox:
    if not isinstance(v, (list, tuple)) or len(v) != 5:
        raise ValueError(f"{what} must be [row, col, height, width, bits]")
    r, c, h, w, bits = v
    if isinstance(bits, str):  # a JSON log of the wire form writes bytes as hex
        bits = bytes.fromhex(bits)
    return (r, c, h, w, bits)


class CoverageGossip(_Body):
    """Local termination (`uavsearch.protocols.coverage`), broadcast to every UAV that hears it
    (`dst` is `EVERYONE`):

    - `batch`: the sender's cells sensed since its last batch, (its number `seq`, the number `prev`
      of the batch before it, -1 for none; the cells);
    - `full`: answers to peers that lack cells, (origin, the origin's last batch they cover, every
      cell of that origin's log the sender holds);
    - `digest`: for each UAV, the last batch of its log up to which the sender holds every one (-1:
      none), sent now and then and with `want`;
    - `want`: the UAVs whose log the sender holds with a gap;
    - `stop`: the earliest stop decision the sender knows (mission time, deciding UAV)."""

    kind: ClassVar[str] = "coverage"
    broadcast: ClassVar[bool] = True
    batch: tuple[NonNegativeInt, int, CellBox] | None = None
    full: tuple[tuple[NonNegativeInt, int, CellBox], ...] = ()
    digest: tuple[int, ...] | None = None
    want: tuple[NonNegativeInt, ...] = ()
    stop: tuple[NonNegativeFloat, NonNegativeInt] | None = None

    @model_validator(mode="after")
    def _check(self) -> CoverageGossip:
        boxes = ([] if self.batch is None else [self.batch[2]]) + [f[2] for f in self.full]
        for _, _, h, w, bits in boxes:
            if len(bits) != (h * w + 7) // 8:
                raise ValueError(f"a {h} x {w} box needs {(h * w + 7) // 8} bytes of bits, got {len(bits)}")
        if self.batch is not None and not -1 <= self.batch[1] < self.batch[0]:
            raise ValueError("a batch's prev must be -1 or an earlier batch")
        if any(u < -1 for u in (*(self.digest or ()), *(f[1] for f in self.full))):
            raise ValueError("a batch number is -1 (none) or more")
        return self

    def to_wire(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.batch is not None:
            seq, prev, box = self.batch
            out["b"] = [seq, seq - prev, *box]  # the step back to prev is small on the wire
        if self.full:
            out["f"] = [[o, upto, *box] for o, upto, box in self.full]
        if self.digest is not None:
            out["d"] = list(self.digest)
        if self.want:
            out["w"] = list(self.want)
        if self.stop is not None:
            out["s"] = [self.stop[0], self.stop[1]]
        return out

    @classmethod
    def from_wire(cls, src: int, dst: int | None, v: dict[str, Any]) -> CoverageGossip:
        batch = None
        if (b := v.get("b")) is not None:
            if not isinstance(b, (list, tuple)) or len(b) != 7:
                raise ValueError("a batch must be [seq, seq - prev, row, col, height, width, bits]")
            batch = (b[0], b[0] - b[1], _box(b[2:], "a batch's cells"))
        full = []
        for f in v.get("f", ()):
            if not isinstance(f, (list, tuple)) or len(f) != 7:
                raise ValueError("an answer must be [origin, upto, row, col, height, width, bits]")
            full.append((f[0], f[1], _box(f[2:], "an answer's cells")))
        digest, stop = v.get("d"), v.get("s")
        return cls(
            src=src,
            dst=EVERYONE if dst is None else dst,
            batch=batch,
            full=tuple(full),
            digest=None if digest is None else tuple(digest),
            want=tuple(v.get("w", ())),
            stop=None if stop is None else tuple(stop),
        )


BrainMessage = (
    DsfMessage
    | RegionRequest
    | RegionGrant
    | DsfAck
    | RegionAck
    | BeliefShare
    | AuctionBids
    | EstateShare
    | Resync
    | ResyncReply
    | CoverageGossip
)
BRAIN_MESSAGE_KINDS: dict[str, type[_Body]] = {
    m.kind: m
    for m in (
        DsfMessage,
        RegionRequest,
        RegionGrant,
        DsfAck,
        RegionAck,
        BeliefShare,
        AuctionBids,
        EstateShare,
        Resync,
        ResyncReply,
        CoverageGossip,
    )
}


_NESTED = (list, tuple, dict)


def _count_scalars(v: Any) -> int:
    """The scalar values in `v`: 1 for a scalar; for a list, tuple or dict, those of its items (a
    dict's values), an empty container counting none. Iterative (a message body nests a list per
    record or cell: a call per level was the monitor's largest cost per message)."""
    if not isinstance(v, _NESTED):
        return 1
    n = 0
    todo = [v]
    pop, push = todo.pop, todo.append
    while todo:
        c = pop()
        for x in c.values() if type(c) is dict else c:
            if isinstance(x, _NESTED):
                push(x)
            else:
                n += 1
    return n
