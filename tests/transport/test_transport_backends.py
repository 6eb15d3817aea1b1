"""One Bus suite, two backends (anyio-style): the in-memory network and real Zenoh on loopback.

Readiness is backend-neutral: a receiver subscribes, then declares its liveliness token; a sender that
has seen the token knows the subscriptions have propagated (declared earlier on the same session).
"""

from __future__ import annotations

import asyncio
import time
import weakref

import pytest

from tests.helpers import async_wait_until, next_item, prof, recv_n
from uavsearch.protocols.messages import DsfMessage
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus
from uavsearch.transport.session import close_session
from uavsearch.transport.wire_kinds import Control, PoseBeacon, Telemetry

M = "be"
SEED = 3
T = 10.0  # seconds: real Zenoh on loopback needs more slack than the in-memory network

_WATCHES: weakref.WeakKeyDictionary[Bus, asyncio.Queue] = weakref.WeakKeyDictionary()


async def alive(bus: Bus, uav: int, up: bool = True, timeout: float = T) -> None:
    """Wait for a liveliness change seen by `bus` (one watch per Bus, kept across calls)."""
    q = _WATCHES.get(bus)
    if q is None:
        q = _WATCHES[bus] = bus.watch_alive()
    await next_item(q, (uav, up), timeout)


async def test_unicast_broadcast_and_liveliness(backend):
    sa, sb = backend.session(), backend.session()
    async with (
        Bus(sa, mission=M, me=0, position=lambda: (2.0, 3.0)) as a,
        Bus(sb, mission=M, me=1) as b,
    ):
        sub = b.subscribe([keys.DSF, keys.POSE])
        b.declare_alive()
        await alive(a, 1)
        a.send(keys.DSF, DsfMessage(src=0, dst=1, hop=2, records=()), dst=1)
        a.send(keys.DSF, DsfMessage(src=0, dst=2, hop=2, records=()), dst=2)  # not for b
        a_pose = a.subscribe([keys.POSE])
        a.send(keys.POSE, PoseBeacon(src=0, position=(2.0, 3.0), heading=1.0))
        got = await recv_n(sub, 2, T)
        assert sorted((m.channel, m.dst) for m in got) == [(keys.DSF, 1), (keys.POSE, None)]
        assert all(m.pos == (2.0, 3.0) for m in got)
        # a sender's session does not hand its own broadcast back to it (a local echo is delivered
        # before any remote copy, so it would be here by now)
        assert a.counters().get(keys.POSE, {}).get("arrived", 0) == 0 and a_pose.get_nowait() is None
        b.close()
        close_session(sb)
        await alive(a, 1, up=False, timeout=15)


async def test_faults_on_agent_channels_only(backend):
    sa, sb = backend.session(), backend.session()
    drop = prof(
        '[[rule]]\nchannels=["dsf"]\nloss={model="bernoulli", p=1.0}\n'
        '[[rule]]\nchannels=["pose"]\ndelay={base_ms=60, distribution="constant"}',
        SEED,
    )
    async with Bus(sa, mission=M, me=0) as a, Bus(sb, mission=M, me=1, profile=drop) as b:
        agent = b.subscribe([keys.DSF, keys.POSE])
        plane = b.subscribe([keys.CONTROL, keys.TELEMETRY], everything=True)
        b.declare_alive()
        await alive(a, 1)
        for _ in range(10):
            a.send(keys.DSF, DsfMessage(src=0, dst=1, hop=1, records=()), dst=1)
        t0 = time.monotonic()
        a.send(keys.POSE, PoseBeacon(src=0, position=(0.0, 0.0), heading=0.0))
        a.send_control(Control(src=0, command="go"), dst=1)
        a.send_telemetry(Telemetry(src=0, event="e"))
        (pose,) = await recv_n(agent, 1, T)
        assert pose.channel == keys.POSE and time.monotonic() - t0 >= 0.059
        assert {m.channel for m in await recv_n(plane, 2, T)} == {keys.CONTROL, keys.TELEMETRY}
        await async_wait_until(lambda: b.counters()[keys.DSF]["dropped"].get("loss:bernoulli") == 10, T)
        assert agent.get_nowait() is None


async def test_radio_range_between_two_agents(backend):
    sa, sb = backend.session(), backend.session()
    pos_a = {"p": (0.0, 0.0)}
    async with (
        Bus(sa, mission=M, me=0, position=lambda: pos_a["p"]) as a,
        Bus(sb, mission=M, me=1, position=lambda: (0.0, 0.0), profile=prof("[radio]\nd_com=15", SEED)) as b,
    ):
        sub = b.subscribe([keys.POSE])
        b.declare_alive()
        await alive(a, 1)
        pos_a["p"] = (16.0, 0.0)
        a.send(keys.POSE, PoseBeacon(src=0, position=pos_a["p"], heading=0.0))
        await async_wait_until(
            lambda: b.counters().get(keys.POSE, {}).get("dropped", {}).get("out_of_range") == 1, T
        )
        pos_a["p"] = (14.0, 0.0)
        a.send(keys.POSE, PoseBeacon(src=0, position=pos_a["p"], heading=0.0))
        (m,) = await recv_n(sub, 1, T)
        assert m.pos == (14.0, 0.0)


@pytest.mark.parametrize("n", [300])
async def test_bernoulli_rate_through_the_bus(backend, n):
    # the Bus applies the same per-link draws whatever the backend: identical counts on both
    sa, sb = backend.session(), backend.session()
    async with (
        Bus(sa, mission=M, me=0) as a,
        Bus(sb, mission=M, me=1, profile=prof('[[rule]]\nloss={model="bernoulli", p=0.3}', SEED)) as b,
    ):
        b.subscribe([keys.DSF])
        b.declare_alive()
        await alive(a, 1)
        for _ in range(n):
            a.send(keys.DSF, DsfMessage(src=0, dst=1, hop=1, records=()), dst=1)

        def c() -> dict:
            return b.counters().get(keys.DSF, {})

        await async_wait_until(lambda: c().get("arrived") == n, T)
        # seed 3, link dsf 0->1: the number is fixed by the seed, not by the backend or timing
        from uavsearch.transport.faults import LinkShim

        ref = LinkShim(b.shim.profile, keys.DSF, 0, 1)
        expected = sum(ref.decide(0).drop is not None for _ in range(n))
        assert c()["dropped"] == {"loss:bernoulli": expected}
        assert c()["delivered"] == n - expected
