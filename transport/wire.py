"""The wire envelope: pure msgpack encode/decode of every runtime message, with counted rejection reasons.

An envelope is a msgpack array, version first so that a future version can change the rest,
followed by the big-endian CRC-32 of the array's bytes:

    msgpack([version, mission, channel, src, dst|nil, seq, epoch, t, [x, y]|nil, kind, body]) + crc32

- `seq` is the sender's sequence number per channel (one counter for all destinations);
- `epoch` identifies the sender's incarnation (e.g. its start time in ns, chosen by the caller) so that
  a restarted sender is not mistaken for a replay;
- `t` is the send time in the sender's mission clock (seconds), `pos` its planar position when sent
  (radio-range gating uses it);
- `body` is the body's `to_wire()` form; `kind` selects the model that validates it;
- the CRC stands for the link-layer checksum real radios have: the fault shim's byte flips are
  then refused as `checksum` instead of passing as plausible messages whose corrupted `seq` or `epoch`
  would poison the receiver's replay window for that sender.

With a mission key (`key=`, 32 random bytes that every process of a mission shares, given by the
launcher), a 16-byte HMAC-SHA256 tag of the msgpack bytes sits between them and the CRC:

    msgpack([...]) + hmac16 + crc32

and a receiver with the key refuses a message without the right tag as `unauthenticated`: whoever
does not hold the key cannot put a message that any process of the mission accepts (README, "threat
model"). The CRC still comes first, so a corrupted frame is counted as `checksum`, not as an attack.

Nothing here does I/O, reads a clock or draws randomness. `decode` never raises: every failure
returns a `Rejection` whose `reason` is one of `REJECT_REASONS`, so callers can count reasons.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
import threading
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import msgpack
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from uavsearch.protocols.messages import BRAIN_MESSAGE_KINDS
from uavsearch.transport.wire_kinds import RUNTIME_MESSAGE_KINDS, new_tuple

WIRE_VERSION = 1
DEFAULT_MAX_BYTES = 64 * 1024
REPLAY_WINDOW = 4096

#: Every body kind the envelope can carry, brain messages and runtime messages alike.
MESSAGE_KINDS: dict[str, Any] = {**BRAIN_MESSAGE_KINDS, **RUNTIME_MESSAGE_KINDS}

#: Channels of the telemetry plane (the monitor's instrument; the fault shim never touches them).
TELEMETRY_PLANE_CHANNELS = frozenset({"telemetry", "control"})
#: Kinds that may travel on the telemetry plane, and only there, so that no agent message can use the
#: unfaulted plane to bypass the shim.
TELEMETRY_PLANE_KINDS = frozenset({"telemetry", "control"})
#: Brain kinds need a destination (they are addressed to one neighbour), except the broadcast ones.
_NEEDS_DST = frozenset(k for k, m in BRAIN_MESSAGE_KINDS.items() if not m.broadcast)

REJECT_REASONS = (
    "oversized",  # more bytes than max_bytes, refused before unpacking
    "checksum",  # the CRC-32 trailer does not match (corrupted in flight)
    "malformed",  # not msgpack, or not an array of the envelope's arity
    "bad_version",  # version field is not WIRE_VERSION
    "bad_envelope",  # an envelope field has the wrong type or range
    "unknown_kind",  # kind not in MESSAGE_KINDS
    "bad_body",  # body does not validate against its kind's model
    "kind_not_allowed",  # telemetry-plane kind off the plane, or agent kind on the plane
    "wrong_mission",  # mission differs from the key's / the receiver's
    "wrong_channel",  # channel differs from the key's
    "spoofed",  # src in the payload differs from the src in the key
    "wrong_dst",  # dst differs from the key's dst
    "replayed",  # (src, channel, epoch, seq) already accepted
    "stale",  # seq older than the replay window, or an older epoch of the sender
    "unauthenticated",  # the mission key's HMAC tag is missing or wrong
    "future_epoch",  # an epoch (a start time in wall-clock ns) far ahead of the receiver's clock
    "epoch_conflict",  # a newer epoch while the sender's current one is still talking
)
MAC_BYTES = 16
MAX_EPOCH_AHEAD_NS = 60 * 10**9  # an epoch this far ahead of the receiver's wall clock is not believed
EPOCH_QUIET_S = 3.0  # a sender's epoch may advance only after this long without a message from it


class EnvelopeModel(BaseModel):
    """The envelope header's schema as a pydantic model (strict types, ranges, finite floats).

    `header_error` applies exactly these rules without building a model, because it runs on every
    message on the latency path (pydantic construction costs more than the rest of the decode);
    a property test checks that the two agree. Bodies are validated by their own pydantic models.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    version: int = Field(WIRE_VERSION, ge=WIRE_VERSION, le=WIRE_VERSION)
    mission: str = Field(min_length=1, max_length=64)
    channel: str = Field(min_length=1, max_length=64)
    src: int = Field(ge=0, lt=2**31)
    dst: int | None = Field(None, ge=0, lt=2**31)
    seq: int = Field(ge=0, lt=2**63)
    epoch: int = Field(0, ge=0, lt=2**63)
    t: float = 0.0
    pos: tuple[float, float] | None = None
    kind: str = Field(min_length=1, max_length=32)
    body: Any = None


class Envelope(NamedTuple):
    """A checked envelope: the routing header (see EnvelopeModel) and the body in wire form.

    A NamedTuple in wire order, so that decoding builds it in one C call from the unpacked array
    (`new_tuple`).
    """

    version: int
    mission: str
    channel: str
    src: int
    dst: int | None
    seq: int
    epoch: int
    t: float
    pos: tuple[float, float] | None
    kind: str
    body: Any

    def to_list(self) -> list[Any]:
        out = list(self)
        if self.pos is not None:
            out[8] = [self.pos[0], self.pos[1]]
        return out


_FIELDS = (
    "version",
    "mission",
    "channel",
    "src",
    "dst",
    "seq",
    "epoch",
    "t",
    "pos",
    "kind",
    "body",
)


class Decoded(NamedTuple):
    """An accepted message: the envelope and the validated body model."""

    envelope: Envelope
    body: Any


@dataclass(frozen=True, slots=True)
class Rejection:
    """A refused message; `reason` is one of REJECT_REASONS, `detail` is for the log line."""

    reason: str
    detail: str = ""


def make_envelope(
    *,
    mission: str,
    channel: str,
    src: int,
    seq: int,
    body: Any,
    dst: int | None = None,
    epoch: int = 0,
    t: float = 0.0,
    pos: tuple[float, float] | None = None,
) -> Envelope:
    """Wrap a body model (anything with `kind` and `to_wire()`) in a checked envelope.

    Raises ValueError naming the field when the header breaks EnvelopeModel's rules (a caller bug).
    """
    return envelope_of(mission, channel, src, dst, seq, epoch, t, pos, body)


def envelope_of(
    mission: str,
    channel: str,
    src: int,
    dst: int | None,
    seq: int,
    epoch: int,
    t: float,
    pos: tuple[float, float] | None,
    body: Any,
) -> Envelope:
    """`make_envelope` with its arguments in wire order (the Bus's send path: no keywords to parse)."""
    kind = body.kind
    if kind not in MESSAGE_KINDS:
        raise ValueError(f"unknown message kind {kind!r}")
    env = new_tuple(
        Envelope,
        (
            WIRE_VERSION,
            mission,
            channel,
            src,
            dst,
            seq,
            epoch,
            float(t),
            None if pos is None else (float(pos[0]), float(pos[1])),
            kind,
            body.to_wire(),
        ),
    )
    err = header_error(env)
    if err is not None:
        raise ValueError(f"bad envelope field {err}: {getattr(env, err)!r}")
    return env


_I_MISSION, _I_CHANNEL, _I_SRC, _I_DST, _I_SEQ, _I_EPOCH, _I_T, _I_POS, _I_KIND = range(1, 10)
_U31, _U63 = 2**31, 2**63


_isfinite = math.isfinite


def _is_point(x: Any) -> bool:
    """A tuple of two numbers (pydantic's strict float: a finite float, or an int, never a bool)."""
    if type(x) is not tuple or len(x) != 2:
        return False
    a, b = x
    return (type(a) is int or (type(a) is float and _isfinite(a))) and (
        type(b) is int or (type(b) is float and _isfinite(b))
    )


def header_error(f: Sequence[Any]) -> str | None:
    """The name of the first header field (in wire order `f`) that breaks EnvelopeModel's rules, or None.

    The same rules as the pydantic model `EnvelopeModel` (strict types, ranges, finite floats), written
    out because this runs on every message on the latency path; a property test checks they agree.
    """
    v = f[0]
    if type(v) is not int or v != WIRE_VERSION:
        return "version"
    x = f[_I_MISSION]
    if type(x) is not str or not 1 <= len(x) <= 64:
        return "mission"
    x = f[_I_CHANNEL]
    if type(x) is not str or not 1 <= len(x) <= 64:
        return "channel"
    x = f[_I_SRC]
    if type(x) is not int or not 0 <= x < _U31:
        return "src"
    x = f[_I_DST]
    if x is not None and (type(x) is not int or not 0 <= x < _U31):
        return "dst"
    x = f[_I_SEQ]
    if type(x) is not int or not 0 <= x < _U63:
        return "seq"
    x = f[_I_EPOCH]
    if type(x) is not int or not 0 <= x < _U63:
        return "epoch"
    x = f[_I_T]  # a number: pydantic's strict float (a finite float, or an int, never a bool)
    if not (type(x) is int or (type(x) is float and _isfinite(x))):
        return "t"
    x = f[_I_POS]
    if x is not None and not _is_point(x):
        return "pos"
    x = f[_I_KIND]
    if type(x) is not str or not 1 <= len(x) <= 32:
        return "kind"
    return None


_CRC = struct.Struct(">I")


_HMAC_BLOCK = 64  # SHA-256's block size
_MAC_PADS: dict[bytes, tuple[Any, Any]] = {}  # key -> SHA-256 states after its inner and outer pad


def _pads(key: bytes) -> tuple[Any, Any]:
    key = bytes(key)
    pads = _MAC_PADS.get(key)
    if pads is None:
        k = hashlib.sha256(key).digest() if len(key) > _HMAC_BLOCK else key
        k = k.ljust(_HMAC_BLOCK, b"\0")
        inner = hashlib.sha256(bytes(b ^ 0x36 for b in k))
        outer = hashlib.sha256(bytes(b ^ 0x5C for b in k))
        if len(_MAC_PADS) >= 16:  # a process holds one mission key; bound the cache anyway
            _MAC_PADS.clear()
        pads = _MAC_PADS[key] = (inner, outer)
    return pads


def mac(key: bytes, packed: bytes) -> bytes:
    """The 16-byte HMAC-SHA256 tag of msgpack bytes under the mission key.

    RFC 2104 from the two SHA-256 states after the key's pads, kept per key: `hmac.new` would hash
    the pads again for every message (a test checks the tags against `hmac.new`)."""
    pads = _MAC_PADS.get(key) if type(key) is bytes else None
    inner, outer = pads if pads is not None else _pads(key)
    h = inner.copy()
    h.update(packed)
    o = outer.copy()
    o.update(h.digest())
    return o.digest()[:MAC_BYTES]


def seal(packed: bytes, key: bytes | None = None) -> bytes:
    """Append the trailer to msgpack bytes: the mission key's tag (with a key), then the CRC-32."""
    framed = packed + mac(key, packed) if key else packed
    return framed + _CRC.pack(zlib.crc32(framed))


_PACKERS = threading.local()  # a msgpack Packer per thread (a Packer is not thread-safe)


def _packer() -> Any:
    try:
        return _PACKERS.packer
    except AttributeError:
        packer = _PACKERS.packer = msgpack.Packer(use_bin_type=True)
        return packer


def encode(envelope: Envelope, key: bytes | None = None) -> bytes:
    """The envelope's wire bytes: msgpack (a tuple packs as an array, no copy) [+ tag] + CRC-32.

    `msgpack.packb(envelope, use_bin_type=True)`'s bytes, from this thread's Packer instead of a new
    one per message (a Packer resets itself after each `pack`, and after a failed one)."""
    return seal(_packer().pack(envelope), key)


def encode_message(key: bytes | None = None, **kwargs: Any) -> bytes:
    """`encode(make_envelope(**kwargs), key)`."""
    return encode(make_envelope(**kwargs), key)


def decode(
    data: bytes,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    mission: str | None = None,
    channel: str | None = None,
    src: int | None = None,
    dst: int | None | object = ...,
    key: bytes | None = None,
) -> Decoded | Rejection:
    """Decode and validate one envelope; never raises.

    The keyword arguments, when given, are what the transport read from the key expression (or what
    the receiver expects); a mismatch is a rejection (`src` mismatch is `spoofed`). `dst=...` (the
    default) skips the destination check; `dst=None` requires a broadcast. With `key`, the mission
    key's tag must be there and right (`unauthenticated`).
    """
    return decode_as(data, max_bytes, mission, channel, src, dst, key)


def decode_as(
    data: bytes,
    max_bytes: int,
    mission: str | None,
    channel: str | None,
    src: int | None,
    dst: int | None | object,
    key: bytes | None,
) -> Decoded | Rejection:
    """`decode` with its arguments in order (the Bus's receive path: no keywords to parse).

    The pipeline: frame (size, CRC, tag) -> array -> header -> routing (vs the key expression) ->
    kind -> body. Each step returns a `Rejection` or passes its result on; the first rejection wins."""
    try:  # (the pipeline is written out here, not called: one call fewer per message)
        packed = _unseal(data, max_bytes, key)
        if isinstance(packed, Rejection):
            return packed
        raw = _unpack(packed)
        if isinstance(raw, Rejection):
            return raw
        rejection = _header_rejection(raw)
        if rejection is not None:
            return rejection
        env = new_tuple(Envelope, raw)  # (its arity was checked by `_unpack`)
        rejection = _routing_rejection(env, mission, channel, src, dst) or _kind_rejection(env)
        if rejection is not None:
            return rejection
        return _decode_body(env)
    except Exception as exc:  # the contract is that nothing escapes
        return Rejection("malformed", f"{type(exc).__name__}: {exc}"[:200])


def _unseal(data: bytes, max_bytes: int, key: bytes | None = None) -> bytes | Rejection:
    """The msgpack bytes under the trailer, once type, size, checksum (and tag, with a key) are right."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return Rejection("malformed", f"payload is {type(data).__name__}, not bytes")
    n = len(data)
    if n > max_bytes:
        return Rejection("oversized", f"{n} bytes > {max_bytes}")
    if type(data) is not bytes:
        data = bytes(data)
        n = len(data)
    if n < 5:
        return Rejection("malformed", f"{n} bytes is too short")
    packed = data[:-4]
    if zlib.crc32(packed) != _CRC.unpack_from(data, n - 4)[0]:
        return Rejection("checksum", "CRC-32 mismatch")
    if key:
        packed, tag = packed[:-MAC_BYTES], packed[-MAC_BYTES:]
        if len(packed) < 1 or not hmac.compare_digest(tag, mac(key, packed)):
            return Rejection("unauthenticated", "no valid mission-key tag")
    return packed


def _unpack(packed: bytes) -> list[Any] | Rejection:
    """The envelope array of the envelope's arity and version."""
    try:
        # the size check of `_unseal` bounds every msgpack length limit (they default to len(data))
        raw = msgpack.unpackb(packed, raw=False, use_list=True, strict_map_key=True)
    except Exception as exc:  # msgpack raises many types on garbage
        return Rejection("malformed", f"msgpack: {type(exc).__name__}")
    if not isinstance(raw, list) or len(raw) != len(_FIELDS):
        return Rejection("malformed", "not an envelope array")
    if raw[0] != WIRE_VERSION or type(raw[0]) is not int:
        return Rejection("bad_version", f"version {raw[0]!r}")
    return raw


def _header_rejection(raw: list[Any]) -> Rejection | None:
    """Check the header fields (`header_error`) and make `t` and `pos` floats, in place."""
    pos = raw[_I_POS]
    if type(pos) is list:
        raw[_I_POS] = pos = tuple(pos)
    err = header_error(raw)
    if err is not None:
        return Rejection("bad_envelope", f"{err}: {raw[_FIELDS.index(err)]!r}"[:200])
    try:  # ints are valid numbers (as in pydantic); the envelope holds floats
        if type(raw[_I_T]) is int:
            raw[_I_T] = float(raw[_I_T])
        if pos is not None and (type(pos[0]) is int or type(pos[1]) is int):
            raw[_I_POS] = (float(pos[0]), float(pos[1]))
    except OverflowError:
        return Rejection("bad_envelope", "number too large for a float")
    return None


def _routing_rejection(
    env: Envelope,
    mission: str | None,
    channel: str | None,
    src: int | None,
    dst: int | None | object,
) -> Rejection | None:
    """The header against what the key expression (or the receiver) says."""
    if mission is not None and env.mission != mission:
        return Rejection("wrong_mission", f"{env.mission!r} != {mission!r}")
    if channel is not None and env.channel != channel:
        return Rejection("wrong_channel", f"{env.channel!r} != {channel!r}")
    if src is not None and env.src != src:
        return Rejection("spoofed", f"payload src {env.src} != key src {src}")
    if dst is not ... and env.dst != dst:
        return Rejection("wrong_dst", f"payload dst {env.dst} != key dst {dst}")
    return None


def _kind_rejection(env: Envelope) -> Rejection | None:
    """A known kind, on its plane (telemetry or agent), with a destination when it needs one."""
    if env.kind not in MESSAGE_KINDS:
        return Rejection("unknown_kind", f"kind {env.kind!r}")
    on_plane = env.channel in TELEMETRY_PLANE_CHANNELS
    if on_plane != (env.kind in TELEMETRY_PLANE_KINDS):
        return Rejection("kind_not_allowed", f"kind {env.kind!r} on channel {env.channel!r}")
    if env.kind in _NEEDS_DST and env.dst is None:
        return Rejection("bad_envelope", f"kind {env.kind!r} needs a dst")
    return None


def _decode_body(env: Envelope) -> Decoded | Rejection:
    """The body validated by its kind's model."""
    try:
        body = MESSAGE_KINDS[env.kind].from_wire(env.src, env.dst, env.body)
    except ValidationError as exc:
        return Rejection("bad_body", _first_error(exc))
    except Exception as exc:  # from_wire unpacks untrusted shapes
        return Rejection("bad_body", f"{type(exc).__name__}: {exc}"[:200])
    return new_tuple(Decoded, (env, body))


def _first_error(exc: ValidationError) -> str:
    err = exc.errors(include_url=False)[0]
    loc = ".".join(str(x) for x in err.get("loc", ()))
    return f"{loc}: {err.get('msg', '')}"[:200]


def distance(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class ReplayGuard:
    """Rejects replayed and stale envelopes, IPsec-style sliding window, and unbelievable epochs.

    Per sender it keeps its current epoch and when it last heard from it (any channel); per (src,
    channel) the highest accepted sequence number and a bitmask of the `window` numbers below it.
    Reordered messages inside the window are accepted once. An epoch is the sender's start time in
    wall-clock ns, so:
    - an epoch more than `max_ahead_ns` ahead of the receiver's wall clock (`now_ns`) is not believed
      (`future_epoch`);
    - an older epoch than the sender's current one is `stale`;
    - a newer one is believed only when the current one has been silent for `quiet_s` (the old
      incarnation is gone) or the sender was `forget`-ten (its liveliness token vanished); else it is
      an `epoch_conflict`, so that one forged packet with a newer epoch cannot make a live sender's
      traffic look stale. A new epoch resets the sender's windows.
    Time comes in as arguments (`now_ns` wall ns, `now_s` the receiver's clock); None skips a rule.
    """

    def __init__(
        self,
        window: int = REPLAY_WINDOW,
        max_ahead_ns: int = MAX_EPOCH_AHEAD_NS,
        quiet_s: float = EPOCH_QUIET_S,
    ) -> None:
        if window < 1:
            raise ValueError("window must be >= 1")
        self.window = window
        self.max_ahead_ns = max_ahead_ns
        self.quiet_s = quiet_s
        self._epoch: dict[int, list[Any]] = {}  # src -> [epoch, last heard (now_s) or None]
        self._state: dict[tuple[int, str], list[int]] = {}  # (src, channel) -> [highest, mask]

    def check(
        self,
        src: int,
        channel: str,
        epoch: int,
        seq: int,
        now_ns: int | None = None,
        now_s: float | None = None,
    ) -> str | None:
        """Record the message if acceptable and return None, else return the rejection reason."""
        if now_ns is not None and epoch > now_ns + self.max_ahead_ns:
            return "future_epoch"
        cur = self._epoch.get(src)
        if cur is None or epoch > cur[0]:
            if cur is not None and not self._quiet(cur[1], now_s):
                return "epoch_conflict"
            self._epoch[src] = cur = [epoch, now_s]
            for k in [k for k in self._state if k[0] == src]:
                del self._state[k]
        elif epoch < cur[0]:
            return "stale"
        reason = self._window(src, channel, seq)
        if reason is None:
            cur[1] = now_s
        return reason

    def _quiet(self, last_s: float | None, now_s: float | None) -> bool:
        return last_s is None or now_s is None or now_s - last_s >= self.quiet_s

    def _window(self, src: int, channel: str, seq: int) -> str | None:
        key = (src, channel)
        st = self._state.get(key)
        if st is None:
            self._state[key] = [seq, 1]
            return None
        high, mask = st
        if seq > high:
            shift = seq - high
            mask = ((mask << shift) | 1) & ((1 << self.window) - 1) if shift < self.window else 1
            st[0], st[1] = seq, mask
            return None
        offset = high - seq
        if offset >= self.window:
            return "stale"
        bit = 1 << offset
        if mask & bit:
            return "replayed"
        st[1] = mask | bit
        return None

    def forget(self, src: int) -> None:
        """A sender's incarnation may be gone (its liveliness token disappeared): its next epoch is
        believed at once. Its current epoch and windows stay, so that what it sent before is still
        refused when an outsider replays it (a token also vanishes when only the link broke)."""
        cur = self._epoch.get(src)
        if cur is not None:
            cur[1] = None


def kinds_summary() -> Mapping[str, str]:
    """kind -> model class name, for documentation and the CLI."""
    return {k: v.__name__ for k, v in MESSAGE_KINDS.items()}
