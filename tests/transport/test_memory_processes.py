"""The in-memory network's simulated processes: a stopped process receives nothing until it
continues, a cut-off one (its lease expired) loses what is sent and its token, a severed one (killed)
is gone; all on the virtual loop, in one deterministic schedule."""

from __future__ import annotations

import asyncio
from typing import Any

import zenoh

from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import VirtualClockLoop, in_process, run_virtual


class Node:
    """A process's session: what it received (data and liveliness), stamped with the loop time."""

    def __init__(self, net: MemoryNetwork, name: str) -> None:
        self.name = name
        self.got: list[tuple[float, str]] = []
        self.alive: list[tuple[float, str, bool]] = []
        self.session = net.session()
        loop = asyncio.get_running_loop()
        self.session.declare_subscriber(
            "data/**", lambda s: self.got.append((loop.time(), s.payload.to_bytes().decode()))
        )
        live = self.session.liveliness()
        live.declare_subscriber(
            "alive/*",
            lambda s: self.alive.append((loop.time(), str(s.key_expr), s.kind == zenoh.SampleKind.PUT)),
            history=True,
        )
        live.declare_token(f"alive/{name}")


async def _in(name: str, net: MemoryNetwork, nodes: dict[str, Node]) -> None:
    nodes[name] = Node(net, name)
    await asyncio.Event().wait()


async def _scenario(act: str) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    assert isinstance(loop, VirtualClockLoop)
    net = MemoryNetwork(loop=loop, processes=True)
    nodes: dict[str, Node] = {}
    tasks = [in_process(n, _in(n, net, nodes)) for n in ("a", "b")]
    await asyncio.sleep(1.0)
    if act in ("stop", "cut"):
        loop.stop_process("b")
    if act == "sever":
        loop.kill_process("b")
        net.sever("b")
    nodes["a"].session.put("data/1", b"while-away")
    await asyncio.sleep(1.0)
    if act == "cut":
        net.cut("b")
        nodes["a"].session.put("data/2", b"after-the-lease")
        await asyncio.sleep(1.0)
        net.rejoin("b")
    if act in ("stop", "cut"):
        loop.continue_process("b")
    await asyncio.sleep(1.0)
    nodes["a"].session.put("data/3", b"back")
    await asyncio.sleep(1.0)
    for t in tasks:
        t.cancel()
    loop.reap_process("b", [tasks[1]])
    await asyncio.gather(*tasks, return_exceptions=True)
    return {n: (node.got, node.alive) for n, node in nodes.items()}


def test_a_stopped_process_gets_what_was_sent_when_it_continues() -> None:
    out = run_virtual(_scenario("stop"), processes=True)
    got_b = out["b"][0]
    assert [m for _, m in got_b] == ["while-away", "back"]
    assert got_b[0][0] == 2.0  # held until the continue, not delivered at 1 s


def test_a_cut_off_process_loses_what_was_sent_after_its_lease_and_its_token_blinks() -> None:
    out = run_virtual(_scenario("cut"), processes=True)
    assert [m for _, m in out["b"][0]] == ["while-away", "back"]  # after-the-lease is lost
    a_saw_b = [(t, up) for t, k, up in out["a"][1] if k == "alive/b"]
    assert a_saw_b == [(0.0, True), (2.0, False), (3.0, True)]  # vanished at the cut, back at rejoin
    b_saw_a = [up for _, k, up in out["b"][1] if k == "alive/a"]
    assert b_saw_a == [True, False, True]  # and it heard of everyone vanishing, then coming back


def test_a_severed_process_is_gone_for_everyone_at_once() -> None:
    out = run_virtual(_scenario("sever"), processes=True)
    assert [m for _, m in out["b"][0]] == []
    assert [(t, up) for t, k, up in out["a"][1] if k == "alive/b"] == [(0.0, True), (1.0, False)]


def test_a_put_on_a_closed_session_is_a_connection_error() -> None:
    """What the Bus's sends promise (a task of a process killed while it was due to send ends, it
    does not fail its agent with an error a real process never had)."""

    async def scenario() -> None:
        net = MemoryNetwork(loop=asyncio.get_running_loop())
        session = net.session()
        pub = session.declare_publisher("uavsearch/m/pose/0")
        session.close()
        for put in (lambda: pub.put(b"x"), lambda: session.put("uavsearch/m/pose/0", b"x")):
            try:
                put()
            except ConnectionError:
                continue
            raise AssertionError("a put on a closed session went through")

    run_virtual(scenario())


async def _late_subscriber() -> list[list[str]]:
    """Puts to one key while a second subscriber of another process comes and goes."""
    net = MemoryNetwork(loop=asyncio.get_running_loop(), processes=True)
    nodes: dict[str, Node] = {}
    in_process("a", _in("a", net, nodes))
    await asyncio.sleep(0.5)
    nodes["a"].session.put("data/x", b"1")  # routed (and the route remembered) with no one else there
    await asyncio.sleep(0.5)
    in_process("b", _in("b", net, nodes))
    await asyncio.sleep(0.5)
    nodes["a"].session.put("data/x", b"2")
    await asyncio.sleep(0.5)
    extra: list[str] = []
    handle = nodes["b"].session.declare_subscriber(
        "data/x", lambda s: extra.append(s.payload.to_bytes().decode())
    )
    nodes["a"].session.put("data/x", b"3")
    await asyncio.sleep(0.5)
    handle.undeclare()
    nodes["a"].session.put("data/x", b"4")
    await asyncio.sleep(0.5)
    return [[m for _, m in nodes["b"].got], extra]


def test_a_subscriber_that_comes_or_goes_after_a_key_was_routed_is_heard_or_left_out():
    """The network remembers each key's matching subscribers; one declared or undeclared later
    must change that (a restarted agent subscribes again on keys that were routed before it)."""
    got, extra = run_virtual(_late_subscriber())
    assert got == ["2", "3", "4"]
    assert extra == ["3"]
