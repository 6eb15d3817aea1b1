"""The Bus over the fake network: shim on every agent path, telemetry plane exempt, counters, bounds,
close."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import pytest
from structlog.testing import capture_logs

from tests.helpers import async_wait_until, prof, recv_n
from uavsearch.protocols.messages import DsfMessage, Record
from uavsearch.transport import keys, wire
from uavsearch.transport.bus import Bus
from uavsearch.transport.clock import Clock
from uavsearch.transport.wire_kinds import Control, PoseBeacon, Telemetry

M = "m1"
SEED = 1
REC = Record(origin=0, seq=1, cell=(2, 3), z=1, pd=0.8, pf=0.03)


def dsf(src: int, dst: int) -> DsfMessage:
    return DsfMessage(src=src, dst=dst, hop=1, records=(REC,))


def manual_clock(read: Callable[[], float]) -> Clock:
    """A clock whose mission time is what `read` returns (a test sets it by hand)."""
    clock = Clock(monotonic=read)
    clock.start(read())
    return clock


async def test_ideal_unicast_and_broadcast(fake_net):
    async with (
        Bus(fake_net.session(), mission=M, me=0, position=lambda: (1.0, 2.0)) as a,
        Bus(fake_net.session(), mission=M, me=1) as b,
    ):
        sub_b = b.subscribe([keys.DSF, keys.POSE])
        sub_a = a.subscribe([keys.POSE])
        a.send(keys.DSF, dsf(0, 1), dst=1)
        a.send(keys.POSE, PoseBeacon(src=0, position=(1.0, 2.0), heading=0.0))
        got = await recv_n(sub_b, 2)
        assert {m.channel for m in got} == {keys.DSF, keys.POSE}
        m = next(m for m in got if m.channel == keys.DSF)
        assert (m.src, m.dst, m.seq, m.pos, m.body) == (0, 1, 0, (1.0, 2.0), dsf(0, 1))
        fake_net.drain()
        assert sub_a.get_nowait() is None  # own broadcast is not a message to self
        assert a.counters()[keys.DSF]["sent"] == 1
        assert b.counters()[keys.DSF]["delivered"] == 1


async def test_loss_applies_on_every_agent_channel_but_not_telemetry_plane(fake_net):
    drop_all = prof('[[rule]]\nloss={model="bernoulli", p=1.0}', SEED)
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(fake_net.session(), mission=M, me=1, profile=drop_all) as b,
    ):
        agent = b.subscribe(list(keys.AGENT_CHANNELS))
        plane = b.subscribe([keys.CONTROL, keys.TELEMETRY], everything=True)
        for _ in range(5):
            a.send(keys.DSF, dsf(0, 1), dst=1)
            a.send(keys.POSE, PoseBeacon(src=0, position=(0.0, 0.0), heading=0.0))
            a.send("region/request", dsf(0, 1), dst=1)  # any faulted channel, even an odd one
        a.send_control(Control(src=0, command="go"), dst=1)
        a.send_telemetry(Telemetry(src=0, event="x"))
        got = await recv_n(plane, 2)
        assert {m.channel for m in got} == {keys.CONTROL, keys.TELEMETRY}
        fake_net.drain()
        await async_wait_until(
            lambda: all(
                b.counters().get(ch, {}).get("arrived", 0) >= 5
                for ch in (keys.DSF, keys.POSE, keys.REGION_REQUEST)
            )
        )
        assert agent.get_nowait() is None
        c = b.counters()
        for ch in (keys.DSF, keys.POSE, keys.REGION_REQUEST):
            assert c[ch]["dropped"] == {"loss:bernoulli": 5}
        with pytest.raises(ValueError, match="telemetry plane"):
            a.send(keys.TELEMETRY, Telemetry(src=0, event="x"))
        with pytest.raises(ValueError):
            b.subscribe([keys.DSF], everything=True)


async def test_apply_shim_false_is_the_same_path_without_faults(fake_net):
    # the self-test's A/B path: identical receive code, no shim (no loss, no radio gate)
    drop_all = prof('[[rule]]\nloss={model="bernoulli", p=1.0}\n[radio]\nd_com=1.0', SEED)
    async with (
        Bus(fake_net.session(), mission=M, me=0, position=lambda: (50.0, 0.0)) as a,
        Bus(
            fake_net.session(),
            mission=M,
            me=1,
            profile=drop_all,
            apply_shim=False,
            position=lambda: (0.0, 0.0),
        ) as b,
    ):
        sub = b.subscribe([keys.DSF])
        for _ in range(3):
            a.send(keys.DSF, dsf(0, 1), dst=1)
        got = await recv_n(sub, 3)
        assert [m.seq for m in got] == [0, 1, 2]
        assert b.counters()[keys.DSF]["dropped"] == {}


async def test_brain_body_on_telemetry_plane_is_refused(fake_net):
    async with Bus(fake_net.session(), mission=M, me=1) as b:
        plane = b.subscribe([keys.CONTROL])
        data = wire.encode_message(mission=M, channel=keys.CONTROL, src=0, dst=1, seq=0, body=dsf(0, 1))
        fake_net.put(keys.data_key(M, keys.CONTROL, 0, 1), data)
        await async_wait_until(lambda: b.counters().get(keys.CONTROL, {}).get("rejected"))
        assert b.counters()[keys.CONTROL]["rejected"] == {"kind_not_allowed": 1}
        assert plane.get_nowait() is None


async def test_spoofed_garbage_and_replayed_are_counted_and_logged(fake_net):
    async with Bus(fake_net.session(), mission=M, me=1) as b:
        sub = b.subscribe([keys.DSF])
        good = wire.encode_message(mission=M, channel=keys.DSF, src=0, dst=1, seq=0, body=dsf(0, 1))
        with capture_logs() as logs:
            fake_net.put(keys.data_key(M, keys.DSF, 3, 1), good)  # key says 3, payload says 0
            fake_net.put(keys.data_key(M, keys.DSF, 0, 1), wire.seal(b"\x93garbage"))
            fake_net.put(keys.data_key(M, keys.DSF, 0, 1), good)
            fake_net.put(keys.data_key(M, keys.DSF, 0, 1), good)  # replay
            await recv_n(sub, 1)
            await async_wait_until(lambda: sum(b.counters()[keys.DSF]["rejected"].values()) == 3)
        assert b.counters()[keys.DSF]["rejected"] == {"spoofed": 1, "malformed": 1, "replayed": 1}
        reasons = {e["reason"] for e in logs if e["event"] == "message_rejected"}
        assert reasons == {"spoofed", "malformed", "replayed"}


async def test_corruption_exercises_the_decoder_and_never_raises(fake_net):
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(
            fake_net.session(),
            mission=M,
            me=1,
            profile=prof("[[rule]]\ncorrupt=1.0\ncorrupt_bytes=4", SEED),
        ) as b,
    ):
        b.subscribe([keys.DSF])
        n = 200
        for _ in range(n):
            a.send(keys.DSF, dsf(0, 1), dst=1)

        def c() -> dict:
            return b.counters().get(keys.DSF, {})

        await async_wait_until(lambda: c().get("arrived", 0) == n)
        await async_wait_until(lambda: c()["delivered"] + sum(c()["rejected"].values()) == n)
        assert c()["rejected"] == {"checksum": n}  # every flip is caught, none poisons replay state
        a.send(keys.DSF, dsf(0, 1), dst=1)
        await async_wait_until(lambda: c().get("arrived", 0) == n + 1)


async def test_duplicates_are_counted_and_refused_by_the_replay_guard(fake_net):
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(fake_net.session(), mission=M, me=1, profile=prof("[[rule]]\nduplicate=1.0", SEED)) as b,
    ):
        sub = b.subscribe([keys.DSF])
        for _ in range(20):
            a.send(keys.DSF, dsf(0, 1), dst=1)
        got = await recv_n(sub, 20)
        assert [m.seq for m in got] == list(range(20))
        await async_wait_until(lambda: b.counters()[keys.DSF]["rejected"].get("replayed") == 20)
        assert b.counters()[keys.DSF]["duplicated"] == 20


async def test_delay_holds_messages_on_the_loop(fake_net):
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(
            fake_net.session(),
            mission=M,
            me=1,
            profile=prof('[[rule]]\ndelay={base_ms=80, distribution="constant"}', SEED),
        ) as b,
    ):
        sub = b.subscribe([keys.DSF])
        t0 = time.monotonic()
        a.send(keys.DSF, dsf(0, 1), dst=1)
        await async_wait_until(lambda: b.pending_deliveries() == 1)
        (m,) = await recv_n(sub, 1)
        assert time.monotonic() - t0 >= 0.079
        assert b.pending_deliveries() == 0 and m.seq == 0


async def test_radio_range_uses_the_receivers_position(fake_net):
    where = {"b": (0.0, 0.0)}
    async with (
        Bus(fake_net.session(), mission=M, me=0, position=lambda: (20.0, 0.0)) as a,
        Bus(
            fake_net.session(),
            mission=M,
            me=1,
            position=lambda: where["b"],
            profile=prof("[radio]\nd_com=15.0", SEED),
        ) as b,
    ):
        sub = b.subscribe([keys.POSE])
        beacon = PoseBeacon(src=0, position=(20.0, 0.0), heading=0.0)
        a.send(keys.POSE, beacon)  # 20 apart: out of range
        await async_wait_until(lambda: b.counters().get(keys.POSE, {}).get("dropped"))
        assert b.counters()[keys.POSE]["dropped"] == {"out_of_range": 1}
        where["b"] = (6.0, 0.0)  # the receiver flew closer: 14 apart
        a.send(keys.POSE, beacon)
        (m,) = await recv_n(sub, 1)
        assert m.seq == 1


async def test_partition_uses_the_injected_mission_clock(fake_net):
    now = {"t": 0.0}
    part = prof("[[partition]]\nstart_s=5\nend_s=10\ngroups=[[0],[1]]", SEED)
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(fake_net.session(), mission=M, me=1, profile=part, clock=manual_clock(lambda: now["t"])) as b,
    ):
        sub = b.subscribe([keys.DSF])
        for i, t in enumerate((1.0, 6.0, 9.9, 10.0)):
            now["t"] = t  # the receiver's mission clock decides, when the sample reaches its loop
            a.send(keys.DSF, dsf(0, 1), dst=1)
            await async_wait_until(lambda i=i: b.counters().get(keys.DSF, {}).get("arrived") == i + 1)
        got = await recv_n(sub, 2)
        assert [m.seq for m in got] == [0, 3]
        assert b.counters()[keys.DSF]["dropped"] == {"partition": 2}


async def test_intake_and_queue_overflow_are_bounded_and_counted(fake_net):
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(fake_net.session(), mission=M, me=1, intake_limit=5) as b,
    ):
        b.subscribe([keys.DSF], maxsize=3)
        for _ in range(30):
            a.send(keys.DSF, dsf(0, 1), dst=1)
        fake_net.drain()  # the loop has not run: the Zenoh-side thread must not block on it
        await async_wait_until(lambda: b.counters()[keys.DSF]["delivered"] == 3)
        c = b.counters()[keys.DSF]
        assert c["overflow"] == {"intake_overflow": 25, "queue_full": 2}


async def test_close_ends_iteration_and_stops_delivery(fake_net):
    b = Bus(fake_net.session(), mission=M, me=1, profile=prof("[[rule]]\ndelay={base_ms=500}", SEED))
    async with b:
        sub = b.subscribe([keys.DSF])
        a = Bus(fake_net.session(), mission=M, me=0)
        a.send(keys.DSF, dsf(0, 1), dst=1)
        await async_wait_until(lambda: b.pending_deliveries() == 1)

        started = asyncio.Event()

        async def drain():
            started.set()  # no await before the iteration: the task is parked in it when this wakes us
            return [m async for m in sub]

        task = asyncio.create_task(drain())
        await asyncio.wait_for(started.wait(), 2)
    assert await asyncio.wait_for(task, 2) == []
    assert b.pending_deliveries() == 0
    assert fake_net.subscriber_count() == 0  # every subscriber undeclared
    with pytest.raises(ConnectionError):
        b.send(keys.DSF, dsf(1, 0), dst=0)


async def test_restarted_sender_is_not_a_replay(fake_net):
    """A newer epoch is a restart once the old incarnation fell silent (or its token vanished); while
    the old one still talks it is an `epoch_conflict`, so one forged packet cannot stale a sender."""
    now = [0.0]
    async with Bus(fake_net.session(), mission=M, me=1, clock=manual_clock(lambda: now[0])) as b:
        sub = b.subscribe([keys.DSF])
        Bus(fake_net.session(), mission=M, me=0, epoch=1).send(keys.DSF, dsf(0, 1), dst=1)
        assert [m.seq for m in await recv_n(sub, 1)] == [0]
        now[0] = 1.0
        Bus(fake_net.session(), mission=M, me=0, epoch=2).send(keys.DSF, dsf(0, 1), dst=1)
        await async_wait_until(lambda: b.counters()["dsf"]["rejected"].get("epoch_conflict") == 1, 2.0)
        now[0] = 1.0 + wire.EPOCH_QUIET_S
        Bus(fake_net.session(), mission=M, me=0, epoch=3).send(keys.DSF, dsf(0, 1), dst=1)
        assert [m.seq for m in await recv_n(sub, 1)] == [0]


async def test_a_channel_is_subscribed_once(fake_net):
    async with Bus(fake_net.session(), mission=M, me=1) as b:
        b.subscribe([keys.DSF, keys.POSE])
        with pytest.raises(ValueError, match="already subscribed"):
            b.subscribe([keys.DSF])
        with pytest.raises(ValueError, match="already subscribed"):
            b.subscribe([keys.CONTROL, keys.CONTROL])


async def test_a_flooding_sender_is_rate_limited_after_the_checks(fake_net):
    """Per (sender, channel) a token bucket passes at most `burst` messages at once; it counts only
    messages that passed every check, so garbage under UAV 0's key costs UAV 0 nothing."""
    async with Bus(
        fake_net.session(), mission=M, me=1, clock=manual_clock(lambda: 0.0), rate_limit=(10.0, 50.0)
    ) as b:
        sub = b.subscribe([keys.DSF, keys.TELEMETRY], maxsize=1000)
        raw = fake_net.session()
        for _ in range(100):  # garbage under UAV 0's key: rejected before the limiter
            raw.put(keys.data_key(M, keys.DSF, 0, 1), b"\\x00garbage!")
        sender = Bus(fake_net.session(), mission=M, me=0, epoch=1)
        for _ in range(80):
            sender.send(keys.DSF, dsf(0, 1), dst=1)
        got = await recv_n(sub, 50)
        dsf_counts = lambda: b.counters()["dsf"]  # noqa: E731
        await async_wait_until(lambda: dsf_counts()["dropped"].get("rate_limited", 0) == 30, 2.0)
        assert len(got) == 50 and dsf_counts()["rejected"] == {"checksum": 100}
        for _ in range(80):  # the telemetry plane is never limited
            sender.send_telemetry(Telemetry(src=0, event="x"))
        assert len(await recv_n(sub, 80)) == 80


async def test_a_bus_does_not_hear_itself_and_a_broadcast_is_decoded_once_for_all(fake_net, monkeypatch):
    """Publishers send to remote sessions only (`Locality.REMOTE`: no echo to receive and drop), and
    the receivers of one broadcast in one process share its decode; a copy under another key (a
    spoofed sender) is decoded again, and refused."""
    decodes: list[int] = []
    real = wire.decode_as  # the Bus's entry: (data, max_bytes, mission, channel, src, dst, key)

    def counting(data, *args):  # type: ignore[no-untyped-def]
        decodes.append(args[3])
        return real(data, *args)

    monkeypatch.setattr(wire, "decode_as", counting)
    async with (
        Bus(fake_net.session(), mission=M, me=0) as a,
        Bus(fake_net.session(), mission=M, me=1) as b,
        Bus(fake_net.session(), mission=M, me=2) as c,
    ):
        subs = [x.subscribe([keys.POSE]) for x in (a, b, c)]
        a.send(keys.POSE, PoseBeacon(src=0, position=(1.0, 2.0), heading=0.0))
        got = [await recv_n(s, 1) for s in subs[1:]]
        assert all(g[0].body.position == (1.0, 2.0) for g in got)
        fake_net.drain()
        await asyncio.sleep(0.05)
        assert a.counters()[keys.POSE]["arrived"] == 0 and subs[0].get_nowait() is None  # no echo
        assert decodes == [0]  # b and c: one decode
        data = wire.encode_message(
            mission=M,
            channel=keys.POSE,
            src=0,
            seq=1,
            epoch=a.epoch,
            body=PoseBeacon(src=0, position=(1.0, 2.0), heading=0.0),
        )
        fake_net.put(keys.data_key(M, keys.POSE, 0), data)
        fake_net.put(keys.data_key(M, keys.POSE, 3), data)  # the same bytes under another sender's key
        await async_wait_until(lambda: b.counters()[keys.POSE]["rejected"].get("spoofed") == 1)
        assert decodes.count(3) >= 1 and b.counters()[keys.POSE]["delivered"] == 2
