"""Transport self-test and benchmark: a sender and a receiver process over real Zenoh on loopback.

Three paths are measured in one run, by the same processes, at the same pacing:
1. shim: `Bus.send` of `SelftestProbe` bodies on a faulted channel (default `dsf`, so profiles
   written for agent channels apply) to the receiver's `Bus`, which applies the profile; latency is
   taken when the receiving task gets the message from its subscription (what an agent sees).
2. no shim (the A/B path): the same `Bus.send` on channel `NO_SHIM_CHANNEL` to a second `Bus` on
   the receiver's session built with `apply_shim=False` — the identical receive code (key parse,
   codec, replay guard, bounded queue, task) minus the shim. The difference between paths 1 and 2,
   paired slot by slot, is what the shim adds (`shim_added_ms`); `shim_overhead_p50` expresses its
   median as a fraction of raw Zenoh's p50.
3. raw: zenoh-python put -> subscriber callback, payload of the same size as a probe envelope, no
   codec, no shim, no asyncio. `raw_zenoh_latency_ms` is taken in the callback;
   `raw_asyncio_latency_ms` when the same sample reaches the receiver's event loop through
   `call_soon_threadsafe` (what any asyncio program pays). `end_to_end_ratio_p50` is path 1 over
   the raw callback: codec, asyncio hand-off and shim together.

Paced runs give slot i (period 1/rate) three sub-slots a third of a period apart: the shim and the
A/B probe take turns going first, raw goes in the middle, so all paths see the same load and none
queues behind another. Unpaced runs (throughput) send all raw probes, then all A/B probes, then
all shim probes, each phase starting once the receiver has drained the one before.

Latency = receiver's `time.monotonic_ns()` minus the sender's stamp (taken before `Bus.send`, so
encoding counts); CLOCK_MONOTONIC is system-wide on Linux, so this is valid between two processes of
one host. The receiver reports (see `summarize`): distinct probe indices received over those sent,
maximal runs of consecutive missing indices, duplicates (copies refused by the replay guard plus any
repeats the application saw), reordered arrivals (an index below one seen before), latency
quantiles and throughput.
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
    "no_shim_latency_ms": "the same Bus path without the shim (the A/B path)",
    "shim_added_ms": {
        "p50": "median over slots of (shim latency - A/B latency)",
        "ci95": "distribution-free 95% interval of that median",
        "mean": "",
        "pairs": "slots both paths delivered",
    },
    "shim_overhead_p50": "shim_added_ms.p50 / raw_zenoh_latency_ms.p50",
    "end_to_end_ratio_p50": "latency_ms.p50 / raw_zenoh_latency_ms.p50 (codec + asyncio + shim)",
    "throughput_msgs_per_s": "shim phase, first to last receipt",
    "raw_throughput_msgs_per_s": "raw phase, first to last receipt",
    "no_shim_throughput_msgs_per_s": "A/B phase, first to last receipt",
    "counters": "receiving Bus counters per channel",
    "elapsed_s": "wall time of the whole self-test",
}

MISSION = "selftest"
NO_SHIM_CHANNEL = "noshim-ab"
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


def median_ci(xs: Sequence[float], z: float = 1.96) -> tuple[float, float]:
    """Distribution-free ~95% confidence interval of the median: the order statistics at ranks
    n/2 -+ z*sqrt(n)/2 (the binomial(n, 1/2) count of values below the median). NaN for < 2 values."""
    n = len(xs)
    if n < 2:
        return (math.nan, math.nan)
    s = sorted(xs)
    half = z * math.sqrt(n) / 2
    lo = max(0, int(math.floor(n / 2 - half)))
    hi = min(n - 1, int(math.ceil(n / 2 + half)) - 1)
    return (s[lo], s[hi])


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
    from uavsearch.transport.bus import Bus
    from uavsearch.transport.faults import load_profile
    from uavsearch.transport.process import open_bus
    from uavsearch.transport.session import SessionSpec
    from uavsearch.transport.wire_kinds import Control

    profile = load_profile(cfg["profile"])
    spec = SessionSpec(listen=(f"tcp/127.0.0.1:{cfg['port']}",), connect=())
    rpos = tuple(cfg["receiver_pos"])
    intake = max(10_000, cfg["messages"] + 2 * cfg["raw_messages"] + 100)
    async with open_bus(
        spec,
        mission=MISSION,
        me=RECEIVER,
        profile=profile,
        position=lambda: rpos,
        intake_limit=intake,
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
        # the A/B path: this same Bus class on the same session, without the shim
        ab_bus = Bus(
            bus.session,
            mission=MISSION,
            me=RECEIVER,
            apply_shim=False,
            position=lambda: rpos,
            intake_limit=intake,
        )
        ab_probes = ab_bus.subscribe([NO_SHIM_CHANNEL], maxsize=cfg["raw_messages"] + 16)
        probes = bus.subscribe([cfg["channel"]], maxsize=cfg["messages"] + 16)
        control = bus.subscribe([keys.CONTROL])
        bus.declare_alive()

        shim_log = _ProbeLog()
        ab_log = _ProbeLog()
        consumers = [
            asyncio.create_task(shim_log.consume(probes)),
            asyncio.create_task(ab_log.consume(ab_probes)),
        ]
        try:
            if not cfg["rate"]:  # raw, then A/B, each drained before the next phase starts
                for got in (raw_cb, ab_log.indices):
                    n_phase = (await _next_control(control, "phase_done", cfg["timeout"])).args["n"]
                    await _wait_for(lambda got=got, k=n_phase: len(got) >= k, 10.0, "the phase's probes")
                    bus.send_control(Control(src=RECEIVER, command="go"), dst=SENDER)
            end = (await _next_control(control, "end", cfg["timeout"])).args
            sent, n_raw = end["sent"], end["raw"]
            # samples of different subscribers may reach the loop out of order, so "end" can
            # overtake the last probes: wait until every probe has reached the Bus (Zenoh is
            # reliable here; the shim counts each arrival, dropped or not), then for the ones
            # the shim's delays still hold
            ch = cfg["channel"]

            def arrived() -> int:
                c = bus.counters().get(ch, {})
                return int(c.get("arrived", 0)) + int(c.get("overflow", {}).get("intake_overflow", 0))

            await _wait_for(
                lambda: (
                    arrived() >= sent
                    and bus.pending_deliveries() == 0
                    and probes.queue.empty()
                    and len(raw_cb) >= n_raw
                    and len(ab_log.indices) >= n_raw
                ),
                10.0,
                "delayed deliveries",
            )
            await asyncio.sleep(0)  # let the consumers record the last items they were handed
        finally:
            raw_sub.undeclare()
            ab_bus.close()
            for task in consumers:
                task.cancel()
                try:
                    await task
                except (asyncio.CancelledError, Exception):  # noqa: BLE001
                    pass
        stats = summarize(shim_log.indices, sent)
        counters = bus.counters()
        replayed = counters.get(cfg["channel"], {}).get("rejected", {}).get("replayed", 0)
        bus.send_control(Control(src=RECEIVER, command="done"), dst=SENDER)

    def throughput(ts: list[int]) -> float:
        if len(ts) < 2 or ts[-1] == ts[0]:
            return math.nan
        return round((len(ts) - 1) / ((ts[-1] - ts[0]) / 1e9), 1)

    shim = latency_summary(shim_log.latency)
    raw = latency_summary(raw_cb)
    no_shim = latency_summary(ab_log.latency)
    added = shim_log.paired_difference(ab_log)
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
        "no_shim_latency_ms": no_shim,
        "shim_added_ms": added,
        "shim_overhead_p50": round(added["p50"] / raw["p50"], 4) if raw["p50"] else math.nan,
        "end_to_end_ratio_p50": round(shim["p50"] / raw["p50"], 3) if raw["p50"] else math.nan,
        "throughput_msgs_per_s": throughput(shim_log.t_recv),
        "raw_messages": len(raw_cb),
        "no_shim_messages": len(ab_log.indices),
        "raw_throughput_msgs_per_s": throughput(raw_t),
        "no_shim_throughput_msgs_per_s": throughput(ab_log.t_recv),
        "interleaved": bool(cfg["rate"]),
        "counters": counters,
    }


class _ProbeLog:
    """What a receiving task saw of one path: indices in arrival order, latencies, receipt times."""

    def __init__(self) -> None:
        self.indices: list[int] = []
        self.latency: list[float] = []
        self.t_recv: list[int] = []
        self.first: dict[int, float] = {}  # index -> latency of its first copy

    async def consume(self, sub: Any) -> None:
        async for msg in sub:
            now = time.monotonic_ns()
            i = msg.body.index
            ms = (now - msg.body.t_send_ns) / 1e6
            self.indices.append(i)
            self.latency.append(ms)
            self.t_recv.append(now)
            self.first.setdefault(i, ms)

    def paired_difference(self, other: _ProbeLog) -> dict[str, Any]:
        """Median and mean of (this path's latency - other's) over the slots both delivered.

        The two probes of a slot were sent a third of a period apart, in alternating order, so the
        pairing cancels the machine's slow drifts and any advantage of going first."""
        d = sorted(ms - other.first[i] for i, ms in self.first.items() if i in other.first)
        return {
            "p50": round(percentile(d, 0.5), 4),
            "ci95": [round(x, 4) for x in median_ci(d)],
            "mean": round(sum(d) / len(d), 4) if d else math.nan,
            "pairs": len(d),
        }


async def _sender(cfg: dict[str, Any]) -> dict[str, Any]:
    import zenoh

    from uavsearch.transport import keys, wire
    from uavsearch.transport.process import open_bus
    from uavsearch.transport.session import SessionSpec
    from uavsearch.transport.wire_kinds import Control, SelftestProbe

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
                mission=MISSION,
                channel=ch,
                src=SENDER,
                dst=RECEIVER,
                seq=n,
                epoch=bus.epoch,
                t=1.0,
                pos=spos,
                body=SelftestProbe(src=SENDER, dst=RECEIVER, index=n, t_send_ns=time.monotonic_ns()),
            )
        )
        pad = b"\0" * max(0, probe_size - _RAW.size)
        pub = bus.session.declare_publisher(
            keys.data_key(MISSION, "raw", SENDER, RECEIVER),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

        def probe(channel: str, i: int) -> None:  # the same Bus.send for the shim and A/B paths
            t = time.monotonic_ns()
            bus.send(channel, SelftestProbe(src=SENDER, dst=RECEIVER, index=i, t_send_ns=t), dst=RECEIVER)

        def raw_probe(i: int) -> None:
            pub.put(_RAW.pack(i, time.monotonic_ns()) + pad)

        if rate:
            period = 1.0 / rate
            gap = period / 3
            t0 = time.monotonic() + period
            for i in range(max(n, n_raw)):
                slot = t0 + i * period
                # the shim and A/B probes take turns going first; raw always goes in the middle
                order = (ch, "raw", NO_SHIM_CHANNEL) if i % 2 == 0 else (NO_SHIM_CHANNEL, "raw", ch)
                for k, channel in enumerate(order):
                    if i >= (n if channel == ch else n_raw):
                        continue
                    _sleep_until(slot + k * gap)
                    if channel == "raw":
                        raw_probe(i)
                    else:
                        probe(channel, i)
                if i % 256 == 255:
                    await asyncio.sleep(0)
        else:
            for send_one in (raw_probe, lambda i: probe(NO_SHIM_CHANNEL, i)):
                for i in range(n_raw):
                    send_one(i)
                bus.send_control(Control(src=SENDER, command="phase_done", args={"n": n_raw}), dst=RECEIVER)
                await _next_control(control, "go", cfg["timeout"])
            for i in range(n):
                probe(ch, i)
        pub.undeclare()
        bus.send_control(Control(src=SENDER, command="end", args={"sent": n, "raw": n_raw}), dst=RECEIVER)
        await _next_control(control, "done", cfg["timeout"])
        return {"sent": n}


def _process_main(role: str, cfg: dict[str, Any], results: Any) -> None:
    from uavsearch.transport.logs import configure_logging
    from uavsearch.transport.process import run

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
    channel: str = "dsf",
    sender_pos: tuple[float, float] = (0.0, 0.0),
    receiver_pos: tuple[float, float] = (0.0, 0.0),
    timeout: float = 60.0,
) -> dict[str, Any]:
    """Run the two-process self-test and return the receiver's report (see SCHEMA).

    `rate` is slots per second (None: as fast as possible, for throughput); `raw_messages` is the
    number of raw and of A/B probes, default `messages`, so that all paths cover the same slots.
    Raises `RuntimeError` if a process fails or the run exceeds `timeout` seconds; both processes
    are always reaped.
    """
    from uavsearch.transport import keys
    from uavsearch.transport.faults import load_profile
    from uavsearch.transport.session import free_port

    load_profile(profile)  # refuse a bad profile here, with its message, before spawning
    keys.check_channel(channel)
    if not keys.is_faulted(channel):
        raise ValueError(f"channel {channel!r} is not faulted; the self-test needs an agent channel")
    if channel == NO_SHIM_CHANNEL:
        raise ValueError(f"channel {channel!r} is the self-test's own A/B channel; pick another")
    if messages < 1:
        raise ValueError("messages must be >= 1")
    cfg = {
        "profile": str(profile),
        "messages": int(messages),
        "raw_messages": int(messages if raw_messages is None else raw_messages),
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
                    raise RuntimeError(
                        f"self-test {dead[0]} died with exit code {procs[dead[0]].exitcode}"
                    ) from None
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
    `ideal`, against the same Bus path without the shim and against raw zenoh-python."""
    paced = run_selftest("ideal", messages, rate=rate, raw_messages=messages, timeout=timeout)
    flood = run_selftest("ideal", messages, rate=None, raw_messages=messages, timeout=timeout)
    lat = {
        "shim_ideal": paced["latency_ms"],
        "no_shim": paced["no_shim_latency_ms"],
        "raw_zenoh": paced["raw_zenoh_latency_ms"],
        "raw_zenoh_asyncio": paced["raw_asyncio_latency_ms"],
    }

    def ratio(a: float, b: float) -> float:
        return round(a / b, 3) if b and not math.isnan(b) else math.nan

    thr = {
        "shim_ideal": flood["throughput_msgs_per_s"],
        "no_shim": flood["no_shim_throughput_msgs_per_s"],
        "raw_zenoh": flood["raw_throughput_msgs_per_s"],
    }
    return {
        "messages": messages,
        "rate": rate,
        "latency_ms": lat,
        "shim_added_ms": paced["shim_added_ms"],
        "shim_overhead_p50": paced["shim_overhead_p50"],
        "latency_ratio_p50_shim_vs_no_shim": ratio(lat["shim_ideal"]["p50"], lat["no_shim"]["p50"]),
        "latency_ratio_p50_vs_raw_asyncio": ratio(lat["shim_ideal"]["p50"], lat["raw_zenoh_asyncio"]["p50"]),
        "end_to_end_ratio_p50": paced["end_to_end_ratio_p50"],
        "throughput_msgs_per_s": thr,
        "throughput_ratio_shim_vs_no_shim": ratio(thr["shim_ideal"], thr["no_shim"]),
        "throughput_ratio_shim_vs_raw": ratio(thr["shim_ideal"], thr["raw_zenoh"]),
        "delivered_fraction": {
            "paced": paced["delivered_fraction"],
            "unpaced": flood["delivered_fraction"],
        },
        "elapsed_s": round(paced["elapsed_s"] + flood["elapsed_s"], 2),
    }
