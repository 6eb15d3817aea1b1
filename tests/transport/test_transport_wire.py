"""The envelope codec: round trips for every kind, each rejection reason, and garbage that never raises."""

from __future__ import annotations

import os

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uavsearch.protocols.messages import DsfMessage, Record, RegionGrant, RegionRequest
from uavsearch.transport import keys, wire
from uavsearch.transport.wire_kinds import Control, PoseBeacon, SelftestProbe, Telemetry

REC = Record(origin=1, seq=4, cell=(3, 5), z=1, pd=0.9, pf=0.03)
BODIES = [
    ("dsf", DsfMessage(src=1, dst=2, hop=1, records=(REC,)), 2),
    (
        "region/request",
        RegionRequest(src=1, dst=2, position=(3.5, 4.0), cells=((1, 2), (3, 4)), nonce=7),
        2,
    ),
    ("region/grant", RegionGrant(src=1, dst=2, yielded=((1, 2),), records=(REC,), nonce=7), 2),
    ("pose", PoseBeacon(src=1, position=(1.0, 2.0), heading=0.5, speed=1.0), None),
    ("telemetry", Telemetry(src=1, event="coverage", data={"c": 0.5, "cells": [[1, 2]]}), None),
    ("control", Control(src=1, command="stop", args={"why": "t_end"}), None),
    ("dsf", SelftestProbe(src=1, dst=2, index=3, t_send_ns=10**15, pad=b"xy"), 2),
]


def pk(obj) -> bytes:
    """msgpack + the CRC trailer: garbage that passes the checksum reaches the deeper checks."""
    return wire.seal(msgpack.packb(obj, use_bin_type=True))


def unpk(data: bytes):
    return msgpack.unpackb(data[:-4])


def enc(channel="dsf", body=None, src=1, dst=2, seq=0, epoch=0, mission="m1", **kw):
    body = body or DsfMessage(src=src, dst=dst if dst is not None else 0, hop=1, records=(REC,))
    return wire.encode_message(
        mission=mission, channel=channel, src=src, dst=dst, seq=seq, epoch=epoch, body=body, **kw
    )


@pytest.mark.parametrize("channel, body, dst", BODIES, ids=[b[1].kind for b in BODIES])
def test_round_trip_every_kind(channel, body, dst):
    data = enc(channel, body, dst=dst, seq=9, epoch=5, t=12.5, pos=(3.0, 4.0))
    res = wire.decode(data, mission="m1", channel=channel, src=1, dst=dst)
    assert isinstance(res, wire.Decoded), res
    assert res.body == body
    env = res.envelope
    assert (env.seq, env.epoch, env.t, env.pos, env.kind) == (9, 5, 12.5, (3.0, 4.0), body.kind)


def test_brain_bodies_payload_matches_simulator_count():
    # the envelope carries exactly the body's to_wire() form that the simulator counts
    _, body, dst = BODIES[0]
    raw = unpk(enc("dsf", body, dst=dst))
    assert len(msgpack.packb(raw[10], use_bin_type=True)) == body.payload_bytes()


@pytest.mark.parametrize(
    "data_fn, reason",
    [
        (lambda: b"\x00" * (wire.DEFAULT_MAX_BYTES + 1), "oversized"),
        (lambda: wire.seal(b"\xc1garbage"), "malformed"),
        (lambda: b"\x01\x02", "malformed"),
        (lambda: enc()[:-1] + bytes([enc()[-1] ^ 1]), "checksum"),
        (lambda: bytes([enc()[0] ^ 0x10]) + enc()[1:], "checksum"),
        (lambda: pk({"a": 1}), "malformed"),
        (lambda: pk([2] + unpk(enc())[1:]), "bad_version"),
        (lambda: pk([1, "m1", "dsf", -1, 2, 0, 0, 0.0, None, "dsf", {}]), "bad_envelope"),
        (lambda: pk([1, "m1", "dsf", 1, 2, 0, 0, "t", None, "dsf", {}]), "bad_envelope"),
        (
            lambda: pk([1, "m1", "dsf", 1, 2, 0, 0, 0.0, [float("nan"), 0.0], "dsf", {}]),
            "bad_envelope",
        ),
        (lambda: pk([1, "m1", "dsf", 1, 2, 0, 0, 0.0, None, "zzz", {}]), "unknown_kind"),
        (lambda: pk([1, "m1", "dsf", 1, 2, 0, 0, 0.0, None, "dsf", {"h": 0, "r": []}]), "bad_body"),
        (lambda: pk([1, "m1", "dsf", 1, 2, 0, 0, 0.0, None, "dsf", [1]]), "bad_body"),
        (
            lambda: pk([1, "m1", "dsf", 1, None, 0, 0, 0.0, None, "dsf", {"h": 1, "r": []}]),
            "bad_envelope",
        ),
        (lambda: enc("telemetry", dst=None), "kind_not_allowed"),
        (lambda: enc("dsf", Telemetry(src=1, event="x"), dst=None), "kind_not_allowed"),
        (lambda: enc(mission="other"), "wrong_mission"),
        (
            lambda: enc("pose", PoseBeacon(src=1, position=(0.0, 0.0), heading=0.0), dst=None),
            "wrong_channel",
        ),
        (lambda: enc(src=3, body=DsfMessage(src=3, dst=2, hop=1, records=())), "spoofed"),
        (lambda: enc(dst=4, body=DsfMessage(src=1, dst=4, hop=1, records=())), "wrong_dst"),
    ],
)
def test_rejection_reasons(data_fn, reason):
    # the key checks only where the case is about them, so that each case hits its own reason
    expect = {"mission": "m1", "src": 1}
    if reason == "wrong_channel":
        expect["channel"] = "dsf"
    if reason == "wrong_dst":
        expect["dst"] = 2
    res = wire.decode(data_fn(), **expect)
    assert isinstance(res, wire.Rejection)
    assert res.reason == reason, res
    assert res.reason in wire.REJECT_REASONS


def test_replay_guard():
    g = wire.ReplayGuard(window=8)
    assert g.check(1, "dsf", 5, 0) is None
    assert g.check(1, "dsf", 5, 0) == "replayed"
    assert g.check(1, "dsf", 5, 3) is None
    assert g.check(1, "dsf", 5, 2) is None  # reordered inside the window: accepted once
    assert g.check(1, "dsf", 5, 2) == "replayed"
    assert g.check(1, "pose", 5, 0) is None  # per channel
    assert g.check(2, "dsf", 5, 0) is None  # per sender
    assert g.check(1, "dsf", 5, 20) is None
    assert g.check(1, "dsf", 5, 12) == "stale"  # fell out of the window
    assert g.check(1, "dsf", 5, 13) is None
    assert g.check(1, "dsf", 4, 100) == "stale"  # older incarnation
    assert g.check(1, "dsf", 6, 0) is None  # the sender restarted
    g.forget(1)  # its token vanished: the link broke, or it died
    assert g.check(1, "dsf", 6, 0) == "replayed"  # what it sent before is still refused
    assert g.check(1, "dsf", 1, 0) == "stale"
    assert g.check(1, "dsf", 7, 0) is None  # its next incarnation is believed at once


def test_make_envelope_refuses_unknown_kind():
    class Weird:
        kind = "weird"

        def to_wire(self):
            return []

    with pytest.raises(ValueError, match="unknown"):
        wire.make_envelope(mission="m", channel="dsf", src=0, seq=0, body=Weird())


# ----------------------------------------------------------------------------- garbage

GARBAGE = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _check(res):
    assert isinstance(res, (wire.Decoded, wire.Rejection))
    if isinstance(res, wire.Rejection):
        assert res.reason in wire.REJECT_REASONS


@GARBAGE
@given(st.binary(max_size=512))
def test_random_bytes_never_raise(data):
    _check(wire.decode(data, mission="m1", channel="dsf", src=1, dst=2))


msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=20,
)


@GARBAGE
@given(st.lists(msgpack_values, min_size=11, max_size=11), st.booleans())
def test_structured_garbage_never_raises(fields, keep_header):
    if keep_header:  # a plausible header with a garbage body reaches the body models
        fields[:4] = [1, "m1", "dsf", 1]
        fields[9] = "dsf"
    _check(wire.decode(pk(fields), mission="m1", channel="dsf", src=1, dst=2))


@GARBAGE
@given(st.sampled_from(range(len(BODIES))), st.data(), st.booleans())
def test_flipped_bytes_never_raise(i, data, reseal):
    channel, body, dst = BODIES[i]
    raw = bytearray(enc(channel, body, dst=dst, pos=(1.0, 2.0))[:-4])
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, len(raw) - 1))
        raw[pos] ^= data.draw(st.integers(1, 255))
    if reseal:  # as if the flip happened before the checksum: the decoder's own checks must hold
        res = wire.decode(wire.seal(bytes(raw)), mission="m1", channel=channel, src=1, dst=dst)
        _check(res)
    else:  # flipped in flight: always caught by the CRC
        good = enc(channel, body, dst=dst, pos=(1.0, 2.0))
        res = wire.decode(bytes(raw) + good[-4:], mission="m1", channel=channel, src=1, dst=dst)
        if bytes(raw) != good[:-4]:  # flips at one position can cancel out
            assert isinstance(res, wire.Rejection) and res.reason == "checksum"


@GARBAGE
@given(st.binary(max_size=64))
def test_truncated_envelopes_never_raise(suffix):
    raw = enc(pos=(1.0, 2.0))[:-4]
    for cut in range(0, len(raw), 7):
        _check(wire.decode(raw[:cut] + suffix, mission="m1", channel="dsf", src=1, dst=2))
        _check(wire.decode(wire.seal(raw[:cut] + suffix), mission="m1", channel="dsf", src=1, dst=2))


# ----------------------------------------------------------------------------- keys


def test_keys_round_trip_and_refuse_bad_parts():
    k = keys.data_key("m1", keys.REGION_REQUEST, 3, 7)
    assert k == "uavsearch/m1/region/request/3/7"
    assert keys.parse_data_key(k) == keys.KeyParts("m1", "region/request", 3, 7)
    assert keys.parse_data_key(keys.data_key("m1", "pose", 2)) == keys.KeyParts("m1", "pose", 2, None)
    for bad in [
        "uavsearch/m1/dsf",
        "uavsearch/m1/3/4",
        "uavsearch/m1/dsf/1/2/3",
        "other/m1/dsf/1",
        "uavsearch/m1/alive/1",
        "uavsearch/m1/DSF/1",
        "uavsearch/m 1/dsf/1",
        "uavsearch/m1/dsf/١",
    ]:
        assert keys.parse_data_key(bad) is None, bad
    assert keys.broadcast_selector("m1", "dsf") == "uavsearch/m1/dsf/*"
    assert keys.addressed_selector("m1", "dsf", 4) == "uavsearch/m1/dsf/*/4"
    assert keys.parse_alive_key(keys.alive_key("m1", 3)) == ("m1", 3)
    for bad_call in (
        lambda: keys.data_key("m/1", "dsf", 1),
        lambda: keys.data_key("m1", "alive", 1),
        lambda: keys.data_key("m1", "dsf/*", 1),
        lambda: keys.data_key("m1", "dsf", -1),
        lambda: keys.data_key("m1", "dsf", True),
    ):
        with pytest.raises(ValueError):
            bad_call()
    assert not keys.is_faulted("telemetry") and not keys.is_faulted("control")
    assert all(keys.is_faulted(c) for c in keys.AGENT_CHANNELS)


header_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**64), 2**64),
    st.floats(),
    st.text(max_size=70),
    st.tuples(st.floats(), st.floats()),
    st.tuples(st.integers(-(2**64), 2**64), st.floats()),
    st.tuples(st.booleans(), st.floats()),
    st.lists(st.floats(), max_size=3).map(tuple),
    st.just(""),
    st.just("x" * 64),
    st.just("x" * 65),
    st.just(2**31),
    st.just(2**63),
)
VALID_HEADER = [1, "m1", "dsf", 1, 2, 3, 4, 5.0, (1.0, 2.0), "dsf"]
# examples of each fast-path-against-the-model test: 400 in `make test` (1500 took 30 s of a suite
# over its 10 minutes); UAVSEARCH_WIRE_EXAMPLES=5000 for the long run after a change to `wire.py`,
# `wire_kinds.py` or the models
AGREEMENT = int(os.environ.get("UAVSEARCH_WIRE_EXAMPLES", "400"))


@settings(max_examples=AGREEMENT, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 9), header_values), min_size=1, max_size=2))
def test_fast_header_check_agrees_with_the_pydantic_model(mutations):
    # a valid header with one or two fields replaced, so that each field's rule is exercised alone
    from pydantic import ValidationError

    values = list(VALID_HEADER)
    for i, v in mutations:
        values[i] = v
    fields = dict(zip(wire._FIELDS[:10], values, strict=True))
    try:
        wire.EnvelopeModel(**fields, body=None)
        model_ok = True
    except ValidationError:
        model_ok = False
    assert (wire.header_error(values + [None]) is None) == model_ok, fields


pose_values = st.one_of(
    st.floats(),
    st.floats(-1e308, 1e308),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
    st.just("1.5"),
    st.just(-0.0),
)


@settings(max_examples=AGREEMENT, deadline=None)
@given(
    st.lists(pose_values, min_size=4, max_size=4),
    st.one_of(st.integers(-2, 2**31), st.booleans()),
    st.one_of(st.none(), st.integers(-2, 5), st.booleans()),
)
def test_a_pose_beacon_from_the_wire_is_the_model_validation_would_make(v, src, dst):
    # the fast path of `PoseBeacon.from_wire` (floats within the rules: no validation call) must
    # refuse what the model refuses and build what the model builds, field types and all
    from pydantic import ValidationError

    x, y, h, s = v
    try:
        want = PoseBeacon(src=src, dst=dst, position=(x, y), heading=h, speed=s)
    except ValidationError:
        want = None
    try:
        got = PoseBeacon.from_wire(src, dst, list(v))
    except ValidationError:
        got = None
    if want is None:
        assert got is None, (v, src, dst)
        return
    assert got is not None, (v, src, dst)
    assert got == want and hash(got) == hash(want) and repr(got) == repr(want)
    assert got.model_fields_set == want.model_fields_set
    assert [type(a) for a in (*got.position, got.heading, got.speed)] == [float] * 4
    assert got.model_dump() == want.model_dump()
    with pytest.raises(ValidationError):
        got.speed = 1.0  # frozen, as the model


telemetry_leaves = st.one_of(
    st.floats(),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.none(),
    st.text(max_size=3),
    st.binary(max_size=2),
)
telemetry_keys = st.one_of(st.text(max_size=3), st.binary(max_size=2), st.integers(-2, 2))
telemetry_data = st.recursive(
    telemetry_leaves,
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.lists(inner, max_size=3).map(tuple),
        st.dictionaries(telemetry_keys, inner, max_size=3),
    ),
    max_leaves=12,
)


def _nested(depth: int) -> dict:
    d: dict = {"x": 1.0}
    for _ in range(depth):
        d = {"n": d}
    return d


@settings(max_examples=AGREEMENT, deadline=None)
@given(
    st.one_of(st.text(max_size=70), st.just("sense"), st.integers(), st.none()),
    st.one_of(
        st.dictionaries(telemetry_keys, telemetry_data, max_size=4),
        st.integers(6, 10).map(_nested),  # around the depth limit
        telemetry_data,
    ),
    st.one_of(st.integers(-2, 2**31), st.booleans()),
    st.one_of(st.none(), st.integers(-2, 5), st.booleans()),
)
def test_a_telemetry_body_from_the_wire_is_the_model_validation_would_make(event, data, src, dst):
    # the fast path of `Telemetry.from_wire` (plain data of the wire's own types: no validation
    # call) must refuse what the model refuses and build what the model builds
    from pydantic import ValidationError

    try:
        want = Telemetry(src=src, dst=dst, event=event, data=data)
    except ValidationError:
        want = None
    try:
        got = Telemetry.from_wire(src, dst, {"e": event, "d": data})
    except ValidationError:
        got = None
    if want is None:
        assert got is None, (event, data, src, dst)
        return
    assert got is not None, (event, data, src, dst)
    assert got == want and repr(got) == repr(want)
    assert got.model_fields_set == want.model_fields_set
    assert got.model_dump() == want.model_dump()
    with pytest.raises(ValidationError):
        got.event = "other"  # frozen, as the model


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.none() | st.integers(0, 2**31 - 1),
    st.integers(0, 2**63 - 1),
    st.floats(allow_nan=False, allow_infinity=False),
    st.none() | st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)),
)
def test_header_round_trip(src, dst, seq, t, pos):
    body = SelftestProbe(src=src, dst=dst, index=1, t_send_ns=2)
    data = wire.encode_message(mission="m", channel="dsf", src=src, dst=dst, seq=seq, t=t, pos=pos, body=body)
    res = wire.decode(data, mission="m", channel="dsf", src=src, dst=dst)
    assert isinstance(res, wire.Decoded)
    assert (res.envelope.seq, res.envelope.t, res.envelope.pos) == (seq, t, pos)


KEY = bytes(range(32))


def test_the_mission_key_tags_every_message_and_refuses_what_it_did_not_tag():
    data = enc(key=KEY)
    ok = wire.decode(data, key=KEY)
    assert isinstance(ok, wire.Decoded) and ok.envelope.src == 1
    assert wire.decode(enc(), key=KEY).reason == "unauthenticated"  # untagged
    assert wire.decode(enc(key=bytes(32)), key=KEY).reason == "unauthenticated"  # another key
    forged = bytearray(data)
    forged[10] ^= 0x01  # a changed byte, then a recomputed CRC: what an attacker can do
    assert wire.decode(wire.seal(bytes(forged[: -4 - wire.MAC_BYTES])), key=KEY).reason == "unauthenticated"
    flipped = bytearray(data)
    flipped[10] ^= 0x01  # a byte flipped in flight (CRC not recomputed) is a checksum error
    assert wire.decode(bytes(flipped), key=KEY).reason == "checksum"
    assert wire.decode(data).reason == "malformed"  # a receiver without the key cannot read it


def test_epochs_are_believed_only_when_plausible():
    g = wire.ReplayGuard(quiet_s=3.0)
    now_ns = 10**18
    assert g.check(1, "dsf", now_ns + 10**12, 0, now_ns, 0.0) == "future_epoch"  # 1000 s ahead
    assert g.check(1, "dsf", now_ns - 10**9, 0, now_ns, 0.0) is None
    assert g.check(1, "pose", now_ns - 10**9, 0, now_ns, 0.5) is None
    # a forged newer epoch while the sender talks: refused, and its traffic goes on being accepted
    assert g.check(1, "pose", now_ns, 5, now_ns, 1.0) == "epoch_conflict"
    assert g.check(1, "pose", now_ns - 10**9, 1, now_ns, 1.1) is None
    assert g.check(1, "dsf", now_ns - 10**9, 1, now_ns, 1.2) is None
    # silent for quiet_s: a new incarnation (a restart) is believed, and the old one is stale
    assert g.check(1, "dsf", now_ns, 0, now_ns, 4.3) is None
    assert g.check(1, "pose", now_ns - 10**9, 2, now_ns, 4.4) == "stale"
    # a vanished liveliness token (forget) makes the next epoch believable at once
    g.forget(1)
    assert g.check(1, "pose", now_ns + 5, 0, now_ns, 4.5) is None


def test_rate_limiter_bounds_each_key():
    from uavsearch.transport.bus import RateLimiter

    lim = RateLimiter(rate=10.0, burst=5.0)
    assert [lim.allow("a", 0.0) for _ in range(7)] == [True] * 5 + [False] * 2
    assert lim.allow("b", 0.0)  # another key has its own bucket
    assert not lim.allow("a", 0.05) and lim.allow("a", 0.15)  # 10 per second refill
    with pytest.raises(ValueError, match="rate limit"):
        RateLimiter(rate=0, burst=1)


# ----------------------------------------------------------------------------- fast checks


def _plain_reference(v, depth=0):
    """The plain-data rules of telemetry and control payloads, one call per value (what
    `wire_kinds._check_plain` must accept and refuse exactly, with the same first error)."""
    import math

    if depth > 8:
        raise ValueError("nested too deeply")
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                raise ValueError("map keys must be strings")
            _plain_reference(x, depth + 1)
    elif isinstance(v, (list, tuple)):
        for x in v:
            _plain_reference(x, depth + 1)
    elif isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError("floats must be finite")
    elif not isinstance(v, (str, int, float, bool, type(None))):
        raise ValueError(f"unsupported value type {type(v).__name__}")


class _Str(str):
    pass


class _Float(float):
    pass


plain_leaves = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats()
    | st.floats().map(_Float)
    | st.text(max_size=4)
    | st.text(max_size=4).map(_Str)
    | st.binary(max_size=4)
    | st.just(msgpack.ExtType(1, b"x"))
)
plain_values = st.recursive(
    plain_leaves,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.lists(inner, max_size=3).map(tuple)
        | st.dictionaries(st.text(max_size=3) | st.integers(0, 3) | st.binary(max_size=2), inner, max_size=3)
        | st.just([]).map(lambda e: [[[[[[[[[e]]]]]]]]])
    ),  # nine levels: at and beyond the depth limit
    max_leaves=30,
)


def _outcome(check, v):
    try:
        check(v)
    except ValueError as exc:
        return str(exc)
    return None


@settings(max_examples=AGREEMENT, deadline=None)
@given(plain_values)
def test_fast_plain_check_agrees_with_the_one_call_per_value_rules(v):
    from uavsearch.transport.wire_kinds import _check_plain

    assert _outcome(_check_plain, v) == _outcome(_plain_reference, v)


@settings(max_examples=500, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=3), plain_values, max_size=4))
def test_telemetry_and_control_models_accept_exactly_the_plain_maps(data):
    from pydantic import ValidationError

    plain = _outcome(_plain_reference, data) is None
    for make in (
        lambda: Telemetry(src=1, event="e", data=data),
        lambda: Control(src=1, command="c", args=data),
        lambda: Telemetry.from_wire(1, None, {"e": "e", "d": data}),
    ):
        try:
            make()
            accepted = True
        except ValidationError:
            accepted = False
        assert accepted == plain, data


def test_plain_check_refuses_every_rule_at_every_place():
    from uavsearch.transport.wire_kinds import _check_plain

    deep: list = []
    inner = deep
    for _ in range(8):
        inner.append([])
        inner = inner[0]
    _check_plain(deep)  # eight levels of containers, the last one empty: plain
    inner.append(1)  # a scalar at the ninth
    for bad in (deep, {"a": {"b": float("nan")}}, [1, (2, b"x")], {"a": {1: 2}}, [{"x": [float("inf")]}]):
        with pytest.raises(ValueError):
            _check_plain(bad)
        assert _outcome(_check_plain, bad) == _outcome(_plain_reference, bad)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), st.binary(max_size=80))
def test_mission_key_tags_are_hmac_sha256(key, packed):
    import hashlib
    import hmac

    assert wire.mac(key, packed) == hmac.new(key, packed, hashlib.sha256).digest()[: wire.MAC_BYTES]
