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
from typing import TYPE_CHECKING, Any

from uavsearch.transport.stats import (
    latency_summary,
    median_ci,
    percentile,
    ratio,
    reap,
    sleep_until,
    throughput,
)

if TYPE_CHECKING:
    import zenoh

    from uavsearch.transport.bus import Bus

SCHEMA = {
    "profile": "profile name or path",
    "sent": "probes sent through the shim",
    "received": "probes delivered to the receiving task (after codec and replay guard)",
    "delivered_fraction": "distinct probe indices received / sent",
    "loss_runs": {"count": "maximal runs of missing indices", "mean_length": "their mean length"},
    "duplicates": "extra copies that reached the receiver (refused as replays or seen twice)",
    "reordered": "probes that arrived after a higher index",
    "latency_ms": {"p50": "", "p99": "", "mean": "", "n": "latencies measured"},
    "raw_zenoh_latency_ms": {"p50": "", "p99": "", "mean": "", "n": ""},
    "raw_asyncio_latency_ms": {"p50": "", "p99": "", "mean": "", "n": ""},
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
# How the paths share the slots, and how unpaced runs hand over from phase to phase, is described in
# the module docstring; the receiver's steps follow one another in `_receiver`, the sender's in
# `_sender`.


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


class _RawLog:
    """What the receiver saw of the raw path: latency in the Zenoh callback and once on the event
    loop, and the callback's receipt times."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.callback_ms: list[float] = []
        self.loop_ms: list[float] = []
        self.t_recv: list[int] = []

    def on_sample(self, sample: zenoh.Sample) -> None:  # Zenoh thread: stamp and hand over
        t = time.monotonic_ns()
        data = sample.payload.to_bytes()
        self.loop.call_soon_threadsafe(self._on_loop, t, data)

    def _on_loop(self, t_cb: int, data: bytes) -> None:
        now = time.monotonic_ns()
        _, t_send = _RAW.unpack_from(data)
        self.callback_ms.append((t_cb - t_send) / 1e6)
        self.loop_ms.append((now - t_send) / 1e6)
        self.t_recv.append(t_cb)


async def _hand_over_phases(bus: Bus, control: Any, phases: Sequence[Sequence[Any]], timeout: float) -> None:
    """Unpaced runs: for each phase (raw, then A/B), wait for the sender's count and for that many
    probes, then let the sender go on."""
    from uavsearch.transport.wire_kinds import Control

    for got in phases:
        n_phase = (await _next_control(control, "phase_done", timeout)).args["n"]
        await _wait_for(lambda got=got, k=n_phase: len(got) >= k, 10.0, "the phase's probes")
        bus.send_control(Control(src=RECEIVER, command="go"), dst=SENDER)


async def _wait_delivered(bus: Bus, probes: Any, channel: str, sent: int, others_done: Any) -> None:
    """Wait until the shim path's `sent` probes have all been dealt with and `others_done()`.

    Samples of different subscribers may reach the loop out of order, so "end" can overtake the
    last probes: wait until every probe has reached the Bus (Zenoh is reliable here; the shim counts
    each arrival, dropped or not), then for the ones the shim's delays still hold."""

    def arrived() -> int:
        c = bus.counters().get(channel, {})
        return int(c.get("arrived", 0)) + int(c.get("overflow", {}).get("intake_overflow", 0))

    await _wait_for(
        lambda: arrived() >= sent and bus.pending_deliveries() == 0 and probes.qsize() == 0 and others_done(),
        10.0,
        "delayed deliveries",
    )


async def _cancel_all(tasks: Sequence[asyncio.Task[Any]]) -> None:
    for task in tasks:
        task.cancel()
        try:
            await task
        except (asyncio.CancelledError, Exception):
            pass


async def _receiver(cfg: dict[str, Any]) -> dict[str, Any]:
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
    # the probes come far faster than any agent sends: the rate limiter runs (its cost is measured)
    # but with a bound they never reach
    bus_kwargs: dict[str, Any] = {
        "mission": MISSION, "me": RECEIVER, "position": lambda: rpos, "rate_limit": (1e9, 1e9),
    }  # fmt: skip
    async with open_bus(spec, profile=profile, intake_limit=intake, **bus_kwargs) as bus:
        raw = _RawLog(asyncio.get_running_loop())
        raw_sub = bus.session.declare_subscriber(
            keys.data_key(MISSION, "raw", SENDER, RECEIVER), raw.on_sample
        )
        # the A/B path: this same Bus class on the same session, without the shim
        ab_bus = Bus(bus.session, apply_shim=False, intake_limit=intake, **bus_kwargs)
        ab_probes = ab_bus.subscribe([NO_SHIM_CHANNEL], maxsize=cfg["raw_messages"] + 16)
        probes = bus.subscribe([cfg["channel"]], maxsize=cfg["messages"] + 16)
        control = bus.subscribe([keys.CONTROL])
        bus.declare_alive()

        shim_log, ab_log = _ProbeLog(), _ProbeLog()
        consumers = [
            asyncio.create_task(shim_log.consume(probes)),
            asyncio.create_task(ab_log.consume(ab_probes)),
        ]
        try:
            if not cfg["rate"]:  # raw, then A/B, each drained before the next phase starts
                await _hand_over_phases(bus, control, (raw.callback_ms, ab_log.indices), cfg["timeout"])
            end = (await _next_control(control, "end", cfg["timeout"])).args
            sent, n_raw = end["sent"], end["raw"]
            await _wait_delivered(
                bus,
                probes,
                cfg["channel"],
                sent,
                lambda: len(raw.callback_ms) >= n_raw and len(ab_log.indices) >= n_raw,
            )
            await asyncio.sleep(0)  # let the consumers record the last items they were handed
        finally:
            raw_sub.undeclare()
            ab_bus.close()
            await _cancel_all(consumers)
        counters = bus.counters()
        bus.send_control(Control(src=RECEIVER, command="done"), dst=SENDER)
    return _receiver_report(cfg, sent, counters, shim_log, ab_log, raw)


def _receiver_report(
    cfg: dict[str, Any],
    sent: int,
    counters: dict[str, dict[str, Any]],
    shim_log: _ProbeLog,
    ab_log: _ProbeLog,
    raw: _RawLog,
) -> dict[str, Any]:
    """The receiver's part of the report (see SCHEMA), in SCHEMA's order."""
    stats = summarize(shim_log.indices, sent)
    replayed = counters.get(cfg["channel"], {}).get("rejected", {}).get("replayed", 0)
    shim = latency_summary(shim_log.latency)
    raw_cb = latency_summary(raw.callback_ms)
    added = shim_log.paired_difference(ab_log)
    return {
        "sent": sent,
        "received": stats["received"],
        "delivered_fraction": stats["delivered_fraction"],
        "loss_runs": stats["loss_runs"],
        "duplicates": replayed + stats["repeats"],
        "reordered": stats["reordered"],
        "latency_ms": shim,
        "raw_zenoh_latency_ms": raw_cb,
        "raw_asyncio_latency_ms": latency_summary(raw.loop_ms),
        "no_shim_latency_ms": latency_summary(ab_log.latency),
        "shim_added_ms": added,
        "shim_overhead_p50": ratio(added["p50"], raw_cb["p50"]),
        "end_to_end_ratio_p50": ratio(shim["p50"], raw_cb["p50"], 3),
        "throughput_msgs_per_s": throughput(shim_log.t_recv),
        "raw_messages": len(raw.callback_ms),
        "no_shim_messages": len(ab_log.indices),
        "raw_throughput_msgs_per_s": throughput(raw.t_recv),
        "no_shim_throughput_msgs_per_s": throughput(ab_log.t_recv),
        "interleaved": bool(cfg["rate"]),
        "counters": counters,
    }


class _Prober:
    """The sender's probes: `probe` through `Bus.send` (the same call for the shim and the A/B
    channel), `raw` through a zenoh-python publisher, padded to a probe envelope's size so that both
    paths move the same bytes."""

    def __init__(self, bus: Bus, channel: str, n: int, pos: tuple[float, ...]) -> None:
        import zenoh

        from uavsearch.transport import keys, wire
        from uavsearch.transport.wire_kinds import SelftestProbe

        self.bus, self.probe_body = bus, SelftestProbe
        probe_size = len(
            wire.encode_message(
                mission=MISSION,
                channel=channel,
                src=SENDER,
                dst=RECEIVER,
                seq=n,
                epoch=bus.epoch,
                t=1.0,
                pos=pos,
                body=SelftestProbe(src=SENDER, dst=RECEIVER, index=n, t_send_ns=time.monotonic_ns()),
            )
        )
        self.pad = b"\0" * max(0, probe_size - _RAW.size)
        self.pub = bus.session.declare_publisher(
            keys.data_key(MISSION, "raw", SENDER, RECEIVER),
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def probe(self, channel: str, i: int) -> None:
        t = time.monotonic_ns()
        body = self.probe_body(src=SENDER, dst=RECEIVER, index=i, t_send_ns=t)
        self.bus.send(channel, body, dst=RECEIVER)

    def raw(self, i: int) -> None:
        self.pub.put(_RAW.pack(i, time.monotonic_ns()) + self.pad)

    def close(self) -> None:
        self.pub.undeclare()


async def _send_paced(prober: _Prober, channel: str, n: int, n_raw: int, rate: float) -> None:
    """Slot i every 1/rate s, its probes a third of a period apart (see the module docstring)."""
    period = 1.0 / rate
    gap = period / 3
    t0 = time.monotonic() + period
    for i in range(max(n, n_raw)):
        slot = t0 + i * period
        # the shim and A/B probes take turns going first; raw always goes in the middle
        order = (channel, "raw", NO_SHIM_CHANNEL) if i % 2 == 0 else (NO_SHIM_CHANNEL, "raw", channel)
        for k, path in enumerate(order):
            if i >= (n if path == channel else n_raw):
                continue
            sleep_until(slot + k * gap)
            if path == "raw":
                prober.raw(i)
            else:
                prober.probe(path, i)
        if i % 256 == 255:
            await asyncio.sleep(0)


async def _send_unpaced(
    prober: _Prober, control: Any, channel: str, n: int, n_raw: int, timeout: float
) -> None:
    """All raw probes, then all A/B probes, each phase acknowledged by the receiver, then the shim's."""
    from uavsearch.transport.wire_kinds import Control

    for send_one in (prober.raw, lambda i: prober.probe(NO_SHIM_CHANNEL, i)):
        for i in range(n_raw):
            send_one(i)
        prober.bus.send_control(Control(src=SENDER, command="phase_done", args={"n": n_raw}), dst=RECEIVER)
        await _next_control(control, "go", timeout)
    for i in range(n):
        prober.probe(channel, i)


async def _sender(cfg: dict[str, Any]) -> dict[str, Any]:
    from uavsearch.transport import keys
    from uavsearch.transport.process import open_bus
    from uavsearch.transport.session import SessionSpec
    from uavsearch.transport.wire_kinds import Control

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
        prober = _Prober(bus, ch, n, spos)
        if rate:
            await _send_paced(prober, ch, n, n_raw, rate)
        else:
            await _send_unpaced(prober, control, ch, n, n_raw, cfg["timeout"])
        prober.close()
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
    except BaseException as exc:  # reported to the parent, which decides
        results.put((role, "error", f"{type(exc).__name__}: {exc}"))


def _check_request(profile: str, messages: int, channel: str) -> None:
    """Refuse a bad request here, with its message, before spawning."""
    from uavsearch.transport import keys
    from uavsearch.transport.faults import load_profile

    load_profile(profile)
    keys.check_channel(channel)
    if not keys.is_faulted(channel):
        raise ValueError(f"channel {channel!r} is not faulted; the self-test needs an agent channel")
    if channel == NO_SHIM_CHANNEL:
        raise ValueError(f"channel {channel!r} is the self-test's own A/B channel; pick another")
    if messages < 1:
        raise ValueError("messages must be >= 1")


def _collect(procs: dict[str, Any], results: Any, deadline: float, timeout: float) -> dict[str, Any]:
    """Each role's output off the results queue; RuntimeError when one fails, dies or is late."""
    got: dict[str, tuple[str, Any]] = {}
    while len(got) < 2:
        left = deadline - time.monotonic()
        if left <= 0:
            raise RuntimeError(f"self-test timed out after {timeout} s (got {sorted(got)})")
        try:
            role, status, out = results.get(timeout=min(left, 0.5))
        except Exception:  # queue.Empty
            dead = [r for r, p in procs.items() if r not in got and p.exitcode not in (None, 0)]
            if dead:
                raise RuntimeError(
                    f"self-test {dead[0]} died with exit code {procs[dead[0]].exitcode}"
                ) from None
            continue
        got[role] = (status, out)
        if status != "ok":
            raise RuntimeError(f"self-test {role} failed: {out}")
    return {role: out for role, (_, out) in got.items()}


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
    from uavsearch.transport.session import free_port

    _check_request(profile, messages, channel)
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
        outputs = _collect(procs, results, t0 + timeout, timeout)
    finally:
        reap(procs.values(), join_s=5)
        results.close()
    report = {"profile": str(profile), **outputs["receiver"]}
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
        "latency_ratio_p50_shim_vs_no_shim": ratio(lat["shim_ideal"]["p50"], lat["no_shim"]["p50"], 3),
        "latency_ratio_p50_vs_raw_asyncio": ratio(
            lat["shim_ideal"]["p50"], lat["raw_zenoh_asyncio"]["p50"], 3
        ),
        "end_to_end_ratio_p50": paced["end_to_end_ratio_p50"],
        "throughput_msgs_per_s": thr,
        "throughput_ratio_shim_vs_no_shim": ratio(thr["shim_ideal"], thr["no_shim"], 3),
        "throughput_ratio_shim_vs_raw": ratio(thr["shim_ideal"], thr["raw_zenoh"], 3),
        "delivered_fraction": {
            "paced": paced["delivered_fraction"],
            "unpaced": flood["delivered_fraction"],
        },
        "elapsed_s": round(paced["elapsed_s"] + flood["elapsed_s"], 2),
    }
