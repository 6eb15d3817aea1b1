"""Transport self-test and benchmark: a sender and a receiver process over real Zenoh on loopback.

Paths measured in one run, same processes, same pacing (interleaved when paced, see below):
1. raw: zenoh-python put -> subscriber callback, payload of the same size as a probe envelope,
   no codec, no shim, no asyncio. `raw_zenoh_latency_ms` is taken in the callback;
   `raw_asyncio_latency_ms` when the same sample reaches the receiver's event loop through
   `call_soon_threadsafe` (what any asyncio program pays).
2. shim: `Bus.send` of `SelftestProbe` bodies on a faulted channel (default `dsf`, so profiles written
   for agent channels apply) to the receiver's `Bus`, which applies the profile; latency is taken when
   the receiving task gets the message from its subscription.
3. bridge (optional, `bridge=True`; the benchmark uses it): the Bus's work without the shim — encode,
   put, callback hand-off, key parse, decode, replay guard, queue, task — so that the shim's own share
   of the overhead can be told apart from the codec's and asyncio's.

Latency = receiver's `time.monotonic_ns()` minus the sender's stamp; CLOCK_MONOTONIC is system-wide
on Linux, so this is valid between two processes of one host. The receiver reports (see
`summarize`): distinct probe indices received over those sent, maximal runs of consecutive missing
indices, duplicates (copies refused by the replay guard plus any repeats the application saw),
reordered arrivals (an index below one seen before), latency quantiles and throughput.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing as mp
import struct
import time
from collections.abc import Sequence
from typing import Any

SCHEMA = {
    "profile": "profile name or path",
    "sent": "probes sent through the shim",
    "received": "probes delivered to the receiving task (after codec and replay guard)",
    "delivered_fraction": "distinct probe indices received / sent",
    "loss_runs": {"count": "maximal runs of missing indices", "mean_length": "their mean length"},
    "duplicates": "extra copies that reached the receiver (refused as replays or seen twice)",
    "reordered": "probes that arrived after a higher index",
    "latency_ms": {"p50": "", "p99": "", "mean": ""},
    "raw_zenoh_latency_ms": {"p50": "", "p99": "", "mean": ""},
    "raw_asyncio_latency_ms": {"p50": "", "p99": "", "mean": ""},
    "bridge_latency_ms": "codec + asyncio bridge without the shim (only with bridge=True)",
    "overhead_ratio_p50": "latency_ms.p50 / raw_zenoh_latency_ms.p50",
    "throughput_msgs_per_s": "shim phase, first to last receipt",
    "raw_throughput_msgs_per_s": "raw phase, first to last receipt",
    "counters": "receiving Bus counters per channel",
    "elapsed_s": "wall time of the whole self-test",
}

MISSION = "selftest"
BRIDGE_CHANNEL = "bridge"
SENDER, RECEIVER = 0, 1
_RAW = struct.Struct("<QQ")


def percentile(xs: Sequence[float], q: float) -> float:
    """Linear-interpolated quantile q in [0, 1] (NaN for no data)."""
    if not xs:
        return math.nan
    s = sorted(xs)
    pos = q * (len(s) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def latency_summary(ms: Sequence[float]) -> dict[str, float]:
    return {
        "p50": round(percentile(ms, 0.50), 4),
        "p99": round(percentile(ms, 0.99), 4),
        "mean": round(sum(ms) / len(ms), 4) if ms else math.nan,
    }


def summarize(indices: Sequence[int], sent: int) -> dict[str, Any]:
    """Delivery statistics of the probe indices in arrival order, out of `sent` (0..sent-1)."""
    seen: set[int] = set()
    repeats = reordered = 0
    high = -1
    for i in indices:
        if i in seen:
            repeats += 1
            continue
        seen.add(i)
        if i < high:
            reordered += 1
        high = max(high, i)
    runs: list[int] = []
    run = 0
    for i in range(sent):
        if i in seen:
            if run:
                runs.append(run)
            run = 0
        else:
            run += 1
    if run:
        runs.append(run)
    distinct = len([i for i in seen if 0 <= i < sent])
    return {
        "received": len(indices),
        "delivered_fraction": distinct / sent if sent else math.nan,
        "loss_runs": {
            "count": len(runs),
            "mean_length": sum(runs) / len(runs) if runs else 0.0,
        },
        "repeats": repeats,
        "reordered": reordered,
    }


# ------------------------------------------------------------------------------- processes
#
# Paced runs interleave the two paths: slot i (period 1/rate) carries shim probe i at its start and
# raw probe i half a period later, so both see the same machine load and neither queues behind the
# other. Unpaced runs (throughput) send all raw probes, then, after a handshake, all shim probes.


def _sleep_until(t: float) -> None:
    # time.sleep has ~0.1 ms resolution, asyncio's timers only 1 ms: the sender blocks its loop
    # while pacing, which is harmless (it only has control messages to read, afterwards).
    d = t - time.monotonic()
    if d > 0:
        time.sleep(d)


async def _wait_for(pred: Any, timeout: float, what: str, step: float = 0.005) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        await asyncio.sleep(step)


async def _next_control(sub: Any, command: str, timeout: float) -> Any:
    async def get() -> Any:
        while True:
            msg = await sub.recv()
            if msg.body.command == command:
                return msg.body

    return await asyncio.wait_for(get(), timeout)


async def _receiver(cfg: dict[str, Any]) -> dict[str, Any]:
    import zenoh
    from uavsearch.transport import keys
    from uavsearch.transport.faults import load_profile
    from uavsearch.transport.runtime import open_bus
    from uavsearch.transport.session import SessionSpec

    from uavsearch import wire
    from uavsearch.wire_kinds import Control

    profile = load_profile(cfg["profile"])
    spec = SessionSpec(listen=(f"tcp/127.0.0.1:{cfg['port']}",), connect=())
    rpos = tuple(cfg["receiver_pos"])
    async with open_bus(
        spec,
        mission=MISSION,
        me=RECEIVER,
        profile=profile,
        position=lambda: rpos,
        intake_limit=max(10_000, cfg["messages"] + cfg["raw_messages"] + 100),
    ) as bus:
        loop = asyncio.get_running_loop()
        raw_cb: list[float] = []
        raw_loop: list[float] = []
        raw_t: list[int] = []

        def raw_on_loop(t_cb: int, data: bytes) -> None:
            now = time.monotonic_ns()
            _, t_send = _RAW.unpack_from(data)
            raw_cb.append((t_cb - t_send) / 1e6)
            raw_loop.append((now - t_send) / 1e6)
            raw_t.append(t_cb)

        def raw_callback(sample: zenoh.Sample) -> None:  # Zenoh thread: stamp and hand over
            t = time.monotonic_ns()
            data = sample.payload.to_bytes()
            loop.call_soon_threadsafe(raw_on_loop, t, data)

        raw_sub = bus.session.declare_subscriber(
            keys.data_key(MISSION, "raw", SENDER, RECEIVER), raw_callback
        )

        # "bridge": what the Bus does minus the shim (key parse, codec, replay guard, queue, task)
        bridge_q: asyncio.Queue[Any] = asyncio.Queue()
        bridge_guard = wire.ReplayGuard()
        bridge_lat: list[float] = []

        def bridge_on_loop(key: str, data: bytes) -> None:
            parts = keys.parse_data_key(key)
            if parts is None:
                return
            res = wire.decode(data, mission=MISSION, channel=parts.channel, src=parts.src, dst=parts.dst)
            if isinstance(res, wire.Decoded):
                env = res.envelope
                if bridge_guard.check(env.src, env.channel, env.epoch, env.seq) is None:
                    bridge_q.put_nowait(res.body)

        def bridge_callback(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(bridge_on_loop, str(sample.key_expr), sample.payload.to_bytes())

        async def bridge_consume() -> None:
            while True:
                body = await bridge_q.get()
                bridge_lat.append((time.monotonic_ns() - body.t_send_ns) / 1e6)

        bridge_sub = bus.session.declare_subscriber(
            keys.data_key(MISSION, BRIDGE_CHANNEL, SENDER, RECEIVER), bridge_callback
        )
        bridge_task = asyncio.create_task(bridge_consume())
        probes = bus.subscribe([cfg["channel"]], maxsize=cfg["messages"] + 16)
        control = bus.subscribe([keys.CONTROL])
        bus.declare_alive()

        indices: list[int] = []
        lat: list[float] = []
        t_recv: list[int] = []

        async def consume() -> None:
            async for msg in probes:
                now = time.monotonic_ns()
                indices.append(msg.body.index)
                lat.append((now - msg.body.t_send_ns) / 1e6)
                t_recv.append(now)

        consumer = asyncio.create_task(consume())
        try:
            if not cfg["rate"]:
                n_raw = (await _next_control(control, "raw_done", cfg["timeout"])).args["n"]
                await _wait_for(lambda: len(raw_cb) >= n_raw, 10.0, "raw samples")
                bus.send_control(Control(src=RECEIVER, command="go"), dst=SENDER)
            end = (await _next_control(control, "end", cfg["timeout"])).args
            sent, n_raw, n_bridge = end["sent"], end["raw"], end["bridge"]
            # samples of different subscribers may reach the loop out of order, so "end" can
            # overtake the last probes: wait until every probe has reached the Bus (Zenoh is
            # reliable here; the shim counts each arrival, dropped or not), then for the ones
            # the shim's delays still hold
            ch = cfg["channel"]

            def arrived() -> int:
                c = bus.counters().get(ch, {})
                return int(c.get("arrived", 0)) + int(c.get("overflow", {}).get("intake_overflow", 0))

            await _wait_for(
                lambda: arrived() >= sent
                and bus.pending_deliveries() == 0
                and probes.queue.empty()
                and len(raw_cb) >= n_raw
                and len(bridge_lat) >= n_bridge,
                10.0,
                "delayed deliveries",
            )
            await asyncio.sleep(0)  # let the consumer record the last item it was handed
        finally:
            raw_sub.undeclare()
            bridge_sub.undeclare()
            for task in (consumer, bridge_task):
                task.cancel()
                try:
                    await task
                except (asyncio.CancelledError, Exception):  # noqa: BLE001
                    pass
        stats = summarize(indices, sent)
        counters = bus.counters()
        replayed = counters.get(cfg["channel"], {}).get("rejected", {}).get("replayed", 0)
        bus.send_control(Control(src=RECEIVER, command="done"), dst=SENDER)

    def throughput(ts: list[int]) -> float:
        if len(ts) < 2 or ts[-1] == ts[0]:
            return math.nan
        return round((len(ts) - 1) / ((ts[-1] - ts[0]) / 1e9), 1)

    shim = latency_summary(lat)
    raw = latency_summary(raw_cb)
    return {
        "sent": sent,
        "received": stats["received"],
        "delivered_fraction": stats["delivered_fraction"],
        "loss_runs": stats["loss_runs"],
        "duplicates": replayed + stats["repeats"],
        "reordered": stats["reordered"],
        "latency_ms": shim,
        "raw_zenoh_latency_ms": raw,
        "raw_asyncio_latency_ms": latency_summary(raw_loop),
        "bridge_latency_ms": latency_summary(bridge_lat),
        "overhead_ratio_p50": round(shim["p50"] / raw["p50"], 3) if raw["p50"] else math.nan,
        "throughput_msgs_per_s": throughput(t_recv),
        "raw_messages": len(raw_cb),
        "bridge_messages": len(bridge_lat),
        "raw_throughput_msgs_per_s": throughput(raw_t),
        "interleaved": bool(cfg["rate"]),
        "counters": counters,
    }


async def _sender(cfg: dict[str, Any]) -> dict[str, Any]:
    import zenoh
    from uavsearch.transport import keys
    from uavsearch.transport.runtime import open_bus
    from uavsearch.transport.session import SessionSpec

    from uavsearch import wire
    from uavsearch.wire_kinds import Control, SelftestProbe

    spec = SessionSpec(listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{cfg['port']}",))
    spos = tuple(cfg["sender_pos"])
    n, n_raw, ch, rate = cfg["messages"], cfg["raw_messages"], cfg["channel"], cfg["rate"]
    async with open_bus(spec, mission=MISSION, me=SENDER, position=lambda: spos) as bus:
        control = bus.subscribe([keys.CONTROL])
        alive = bus.watch_alive()

        async def receiver_alive() -> None:
            while (await alive.get()) != (RECEIVER, True):
                pass

        await asyncio.wait_for(receiver_alive(), cfg["timeout"])

        # the raw payload has the size of a probe envelope, so both paths move the same bytes
        probe_size = len(
            wire.encode_message(
                mission=MISSION, channel=ch, src=SENDER, dst=RECEIVER, seq=n, epoch=bus.epoch,
                t=1.0, pos=spos,
                body=SelftestProbe(src=SENDER, dst=RECEIVER, index=n, t_send_ns=time.monotonic_ns()),
            )
        )
        pad = b"\0" * max(0, probe_size - _RAW.size)
        pub = bus.session.declare_publisher(
            keys.data_key(MISSION, "raw", SENDER, RECEIVER),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

        def shim_probe(i: int) -> None:
            t = time.monotonic_ns()
            bus.send(ch, SelftestProbe(src=SENDER, dst=RECEIVER, index=i, t_send_ns=t), dst=RECEIVER)

        def raw_probe(i: int) -> None:
            pub.put(_RAW.pack(i, time.monotonic_ns()) + pad)

        bridge_pub = bus.session.declare_publisher(
            keys.data_key(MISSION, BRIDGE_CHANNEL, SENDER, RECEIVER),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

        def bridge_probe(i: int) -> None:
            t = time.monotonic_ns()
            bridge_pub.put(
                wire.encode_message(
                    mission=MISSION, channel=BRIDGE_CHANNEL, src=SENDER, dst=RECEIVER, seq=i,
                    epoch=bus.epoch, t=bus.clock(), pos=spos,
                    body=SelftestProbe(src=SENDER, dst=RECEIVER, index=i, t_send_ns=t),
                )
            )

        n_bridge = n_raw if cfg["bridge"] else 0
        if rate:
            period = 1.0 / rate
            gap = period / (3 if n_bridge else 2)
            t0 = time.monotonic() + period
            for i in range(max(n, n_raw)):
                slot = t0 + i * period
                if i < n:
                    _sleep_until(slot)
                    shim_probe(i)
                if i < n_raw:
                    _sleep_until(slot + gap)
                    raw_probe(i)
                if i < n_bridge:
                    _sleep_until(slot + 2 * gap)
                    bridge_probe(i)
                if i % 256 == 255:
                    await asyncio.sleep(0)
        else:
            for i in range(n_raw):
                raw_probe(i)
            for i in range(n_bridge):
                bridge_probe(i)
            bus.send_control(Control(src=SENDER, command="raw_done", args={"n": n_raw}), dst=RECEIVER)
            await _next_control(control, "go", cfg["timeout"])
            for i in range(n):
                shim_probe(i)
        pub.undeclare()
        bridge_pub.undeclare()
        bus.send_control(
            Control(src=SENDER, command="end", args={"sent": n, "raw": n_raw, "bridge": n_bridge}),
            dst=RECEIVER,
        )
        await _next_control(control, "done", cfg["timeout"])
        return {"sent": n}


def _process_main(role: str, cfg: dict[str, Any], results: Any) -> None:
    from uavsearch.transport.logs import configure_logging
    from uavsearch.transport.runtime import run

    configure_logging()
    try:
        out = run(lambda: (_receiver if role == "receiver" else _sender)(cfg))
        results.put((role, "ok", out))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which decides
        results.put((role, "error", f"{type(exc).__name__}: {exc}"))


def run_selftest(
    profile: str = "ideal",
    messages: int = 2000,
    *,
    rate: float | None = 2000.0,
    raw_messages: int | None = None,
    bridge: bool = False,
    channel: str = "dsf",
    sender_pos: tuple[float, float] = (0.0, 0.0),
    receiver_pos: tuple[float, float] = (0.0, 0.0),
    timeout: float = 60.0,
) -> dict[str, Any]:
    """Run the two-process self-test and return the receiver's report (see SCHEMA).

    `rate` is messages per second for both phases (None: as fast as possible, for throughput);
    `raw_messages` defaults to min(messages, 5000). Raises `RuntimeError` if a process fails or
    the run exceeds `timeout` seconds; both processes are always reaped.
    """
    from uavsearch.transport import keys
    from uavsearch.transport.faults import load_profile
    from uavsearch.transport.session import free_port

    load_profile(profile)  # refuse a bad profile here, with its message, before spawning
    keys.check_channel(channel)
    if not keys.is_faulted(channel):
        raise ValueError(f"channel {channel!r} is not faulted; the self-test needs an agent channel")
    if messages < 1:
        raise ValueError("messages must be >= 1")
    cfg = {
        "profile": str(profile),
        "messages": int(messages),
        "raw_messages": int(min(messages, 5000) if raw_messages is None else raw_messages),
        "bridge": bool(bridge),
        "rate": rate,
        "channel": channel,
        "port": free_port(),
        "sender_pos": list(sender_pos),
        "receiver_pos": list(receiver_pos),
        "timeout": timeout,
    }
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    t0 = time.monotonic()
    procs = {
        role: ctx.Process(target=_process_main, args=(role, cfg, results), name=f"selftest-{role}")
        for role in ("receiver", "sender")
    }
    try:
        for p in procs.values():
            p.start()
        got: dict[str, tuple[str, Any]] = {}
        deadline = t0 + timeout
        while len(got) < 2:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"self-test timed out after {timeout} s (got {sorted(got)})")
            try:
                role, status, out = results.get(timeout=min(left, 0.5))
            except Exception:  # noqa: BLE001 - queue.Empty
                dead = [r for r, p in procs.items() if r not in got and p.exitcode not in (None, 0)]
                if dead:
                    raise RuntimeError(f"self-test {dead[0]} died with exit code {procs[dead[0]].exitcode}") from None
                continue
            got[role] = (status, out)
            if status != "ok":
                raise RuntimeError(f"self-test {role} failed: {out}")
    finally:
        for p in procs.values():
            p.join(timeout=5)
        for p in procs.values():
            if p.is_alive():
                p.kill()  # only our own child, by its handle
                p.join(timeout=5)
        results.close()
    report = {"profile": str(profile), **got["receiver"][1]}
    report["elapsed_s"] = round(time.monotonic() - t0, 2)
    return report


def run_bench(messages: int = 5000, *, rate: float = 2000.0, timeout: float = 60.0) -> dict[str, Any]:
    """Latency (paced at `rate`, paths interleaved) and throughput (unpaced) through the shim with
    `ideal` against raw zenoh-python, plus the codec+bridge path without the shim."""
    paced = run_selftest("ideal", messages, rate=rate, raw_messages=messages, bridge=True, timeout=timeout)
    flood = run_selftest("ideal", messages, rate=None, raw_messages=messages, timeout=timeout)
    lat = {
        "shim_ideal": paced["latency_ms"],
        "raw_zenoh": paced["raw_zenoh_latency_ms"],
        "raw_zenoh_asyncio": paced["raw_asyncio_latency_ms"],
        "bridge_no_shim": paced["bridge_latency_ms"],
    }

    def ratio(a: float, b: float) -> float:
        return round(a / b, 3) if b and not math.isnan(b) else math.nan

    thr = {"shim_ideal": flood["throughput_msgs_per_s"], "raw_zenoh": flood["raw_throughput_msgs_per_s"]}
    return {
        "messages": messages,
        "rate": rate,
        "latency_ms": lat,
        "latency_ratio_p50": ratio(lat["shim_ideal"]["p50"], lat["raw_zenoh"]["p50"]),
        "latency_ratio_p50_vs_raw_asyncio": ratio(lat["shim_ideal"]["p50"], lat["raw_zenoh_asyncio"]["p50"]),
        "latency_ratio_p50_shim_vs_bridge": ratio(lat["shim_ideal"]["p50"], lat["bridge_no_shim"]["p50"]),
        "throughput_msgs_per_s": thr,
        "throughput_ratio": ratio(thr["shim_ideal"], thr["raw_zenoh"]),
        "delivered_fraction": {"paced": paced["delivered_fraction"], "unpaced": flood["delivered_fraction"]},
        "elapsed_s": round(paced["elapsed_s"] + flood["elapsed_s"], 2),
    }
