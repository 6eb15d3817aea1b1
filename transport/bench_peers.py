"""The Bus's receive path against a bare zenoh-python subscriber and asyncio-for-robotics' `zenoh.Sub`,
measured in the same run, on the same loopback Zenoh, with the same payloads.

Set-up. Two spawned processes joined by a pipe: a publisher and a receiver, each with its own Zenoh
session (peer mode, multicast scouting off, explicit `tcp/127.0.0.1` endpoints, `SessionSpec`).
The receiver holds three receivers on its session, each on its own key of the same shape and each
subscribed with a selector of the same shape, the Bus's for pose broadcasts (`.../pose/*`, see
`path_selector`):
- `bare`: a zenoh-python subscriber callback, on Zenoh's thread — the baseline, no asyncio;
- `afr`: `asyncio_for_robotics.zenoh.Sub`, consumed by an asyncio task (`listen_reliable`);
- `bus`: our `Bus` (profile `ideal`, a mission key, as an agent runs it), consumed as an agent
  consumes it, by a handler (`Subscription.handle`, run on the loop where a reading task would
  be): key parse, shim verdict, CRC + HMAC check, msgpack, header and routing checks, pydantic
  validation of the body, replay guard, rate limiter, bounded queue.

Same payloads. Every message of every receiver is a pose-beacon envelope of our wire codec with the
mission key's tag (the most frequent message of a mission), byte-identical to `wire.encode_message`
(checked when the template is built) and of the same length for all three; only its sequence
number and send stamp differ. The publisher puts them raw with identical publishers (express,
congestion control BLOCK, as `Bus.send` declares them), so sending costs the same for all three and
only the receive paths differ. `bare` and `afr` read the stamp at its fixed offset (no decoding:
they are transports); `bus` gets it from the decoded envelope.

Latency (paced): slot i every 1/rate s carries one message per receiver, a third of a period apart,
the receivers' order rotating from slot to slot, so none queues behind another and each goes first
equally often. Latency = the receiver's `time.monotonic_ns()` when the application code holds the
message's content (`bare`: in the callback, after `payload.to_bytes()`; `afr`: in the consuming task,
after `payload.to_bytes()`; `bus`: in its handler, the decoded message in hand) minus the
stamp the publisher wrote just before `put` (CLOCK_MONOTONIC is shared by the processes of a host).
Throughput (unpaced): per receiver in turn, a burst of N pre-encoded messages put back to back;
messages per second between the first and the last receipt; the best of `BURST_ROUNDS` bursts, the
receivers taking turns going first.

Phases are told apart by sequence number (the publisher reports each phase's range), so warm-up
messages that arrive late never mix into a measurement; Zenoh delivers one publisher's messages in
order, so the receiver waits for the last sequence number of a phase.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing as mp
import secrets
import struct
import time
from collections.abc import Callable, Sequence
from typing import Any

from uavsearch.transport.stats import (
    latency_summary,
    median_ci,
    percentile,
    ratio,
    reap,
    sleep_until,
    throughput,
)

PATHS = ("bare", "afr", "bus")
MISSION = "peers"
SRC, ME = 0, 1
SEQ0 = 1 << 16  # sequence numbers stay in [2**16, 2**32): msgpack packs them in 5 bytes, at one offset
_SEQ_PROBE, _T_PROBE = 0x0BADCAFE, 12345.678901234567  # distinctive values to locate the fields
POSITION, HEADING, SPEED = (12.5, 30.25), 1.25, 3.0
BURST_ROUNDS = 3  # throughput: the best of this many bursts per receiver (the least disturbed)
GOAL_P50_RATIO = 1.2  # the issue's goal: the Bus's p50 within 1.2x of asyncio-for-robotics'

_U32, _F64 = struct.Struct(">I"), struct.Struct(">d")

DESCRIPTIONS = {
    "bare": "zenoh-python subscriber callback (Zenoh thread, no asyncio): the baseline",
    "afr": "asyncio_for_robotics.zenoh.Sub, consumed by an asyncio task (listen_reliable)",
    "bus": "uavsearch Bus (profile ideal, mission key): codec, validation, shim, replay guard; agent handler",
}


def path_key(path: str) -> str:
    """Each receiver's key: the Bus's is the real pose broadcast key; the other two have the same shape."""
    return f"uavsearch/{_mission_of(path)}/pose/{SRC}"


def path_selector(path: str) -> str:
    """What `bare` and `afr` subscribe to: the selector the Bus declares for pose broadcasts
    (`keys.broadcast_selector`, every sender's key), on their own mission. A receiver of a team's
    beacons cannot name one sender's key; and Zenoh itself delivers a sample to a wildcard
    subscriber about 14 us later than to an exact one here (measured), which is not a receive
    path's cost."""
    from uavsearch.transport import keys

    return keys.broadcast_selector(_mission_of(path), "pose")


def _mission_of(path: str) -> str:
    return MISSION if path == "bus" else f"{MISSION}-{path}"


def _find_once(data: bytes, pattern: bytes) -> int:
    at = data.find(pattern)
    if at < 0 or data.find(pattern, at + 1) >= 0:
        raise RuntimeError(f"pattern {pattern.hex()} not found exactly once in the envelope")
    return at


class PoseTemplate:
    """Pose-beacon envelopes of the wire codec, re-stamped in place: `render(seq, t)` gives exactly
    the bytes of `wire.encode_message(seq=seq, t=t, ...)` in about a microsecond, so the send stamp
    is taken just before the put and encoding costs no receiver anything."""

    def __init__(self, key: bytes | None, epoch: int) -> None:
        import msgpack

        from uavsearch.transport import wire
        from uavsearch.transport.wire_kinds import PoseBeacon

        self.key = key
        self._seal = wire.seal
        body = PoseBeacon(src=SRC, position=POSITION, heading=HEADING, speed=SPEED)
        self.fields: dict[str, Any] = dict(
            mission=MISSION, channel="pose", src=SRC, dst=None, epoch=epoch, pos=POSITION, body=body
        )
        packed = msgpack.packb(
            wire.make_envelope(seq=_SEQ_PROBE, t=_T_PROBE, **self.fields), use_bin_type=True
        )
        self.seq_at = _find_once(packed, b"\xce" + _U32.pack(_SEQ_PROBE)) + 1
        self.t_at = _find_once(packed, b"\xcb" + _F64.pack(_T_PROBE)) + 1
        self._buf = bytearray(packed)
        for seq, t in ((SEQ0, 1.5), (SEQ0 + 123_457, 98_765.4321)):  # the codec's own bytes, or refuse
            if self.render(seq, t) != wire.encode_message(key=key, seq=seq, t=t, **self.fields):
                raise RuntimeError("the pose template differs from wire.encode_message")
        self.size = len(self.render(SEQ0, 0.0))

    def render(self, seq: int, t: float) -> bytes:
        if not SEQ0 <= seq < 1 << 32:
            raise ValueError(f"sequence number {seq} outside [2**16, 2**32)")
        _U32.pack_into(self._buf, self.seq_at, seq)
        _F64.pack_into(self._buf, self.t_at, t)
        return self._seal(bytes(self._buf), self.key)

    def read(self, data: bytes) -> tuple[int, float]:
        """(seq, stamp) at their fixed offsets, without decoding (what a bare transport reads)."""
        return _U32.unpack_from(data, self.seq_at)[0], _F64.unpack_from(data, self.t_at)[0]


# ----------------------------------------------------------------------------------- publisher


class _Publisher:
    """One raw publisher per receiver, identical, and a sequence counter per receiver."""

    def __init__(self, session: Any, template: PoseTemplate) -> None:
        import zenoh

        self.template = template
        self.pubs = {
            p: session.declare_publisher(
                path_key(p), express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            for p in PATHS
        }
        self.seq = dict.fromkeys(PATHS, SEQ0)

    def send(self, path: str) -> None:
        seq = self.seq[path]
        self.seq[path] = seq + 1
        self.pubs[path].put(self.template.render(seq, time.monotonic_ns() / 1e9))

    def poke(self) -> dict[str, list[int]]:
        first = dict(self.seq)
        for p in PATHS:
            self.send(p)
        return self._ranges(first)

    def paced(self, n: int, rate: float) -> dict[str, list[int]]:
        first = dict(self.seq)
        period = 1.0 / rate
        t0 = time.monotonic() + period
        for i in range(n):
            for k in range(len(PATHS)):
                sleep_until(t0 + i * period + k * period / len(PATHS))
                self.send(PATHS[(i + k) % len(PATHS)])  # the order rotates slot by slot
        return self._ranges(first)

    def burst(self, path: str, n: int) -> dict[str, Any]:
        seq0 = self.seq[path]
        payloads = [self.template.render(seq0 + i, 0.0) for i in range(n)]
        self.seq[path] = seq0 + n
        put = self.pubs[path].put
        t0 = time.monotonic_ns()
        for data in payloads:
            put(data)
        dt = (time.monotonic_ns() - t0) / 1e9
        return {path: [seq0, seq0 + n - 1], "put_msgs_per_s": round(n / dt, 1) if dt > 0 else math.nan}

    def _ranges(self, first: dict[str, int]) -> dict[str, list[int]]:
        return {p: [first[p], self.seq[p] - 1] for p in PATHS}

    def close(self) -> None:
        for pub in self.pubs.values():
            pub.undeclare()


def _publisher_main(conn: Any, port: int, key: bytes, epoch: int, timeout: float) -> None:
    """The publisher process: wait for the receiver, connect to it, then obey its commands."""
    from uavsearch.transport.session import SessionSpec, close_session, open_session

    if not conn.poll(timeout) or conn.recv() != ("listening",):
        return
    session = open_session(SessionSpec(listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        pub = _Publisher(session, PoseTemplate(key, epoch))
        conn.send(("ready", pub.template.size))
        while conn.poll(timeout):
            cmd = conn.recv()
            if cmd[0] == "stop":
                break
            if cmd[0] == "poke":
                conn.send(pub.poke())
            elif cmd[0] == "paced":
                conn.send(pub.paced(cmd[1], cmd[2]))
            elif cmd[0] == "burst":
                conn.send(pub.burst(cmd[1], cmd[2]))
        pub.close()
    finally:
        close_session(session)
        conn.close()


# ----------------------------------------------------------------------------------- receiver


class _Log:
    """What one receiver saw: (seq, receipt ns, send stamp s) in arrival order; an event when the
    sequence number it waits for arrives (safe to record from Zenoh's thread: appends are atomic)."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.seq: list[int] = []
        self.t_recv: list[int] = []
        self.t_sent: list[float] = []
        self.wait_seq = -1
        self.event = asyncio.Event()

    def record(self, seq: int, now: int, sent: float) -> None:
        self.seq.append(seq)
        self.t_recv.append(now)
        self.t_sent.append(sent)
        if seq == self.wait_seq:
            self.loop.call_soon_threadsafe(self.event.set)

    def arm(self, last_seq: int) -> None:
        self.event.clear()
        self.wait_seq = last_seq
        if last_seq in self.seq[-4:]:  # already there (a fast path)
            self.event.set()

    def window(self, lo: int, hi: int) -> list[tuple[int, int, float]]:
        return [
            (s, r, t) for s, r, t in zip(self.seq, self.t_recv, self.t_sent, strict=True) if lo <= s <= hi
        ]


async def _reply(conn: Any, timeout: float) -> Any:
    def get() -> Any:
        if not conn.poll(timeout):
            raise TimeoutError(f"the publisher did not answer within {timeout} s")
        return conn.recv()

    return await asyncio.to_thread(get)


async def _phase(conn: Any, logs: dict[str, _Log], cmd: tuple[Any, ...], timeout: float) -> dict[str, Any]:
    """Send one command, then wait until every receiver it fed has its last message."""
    conn.send(cmd)
    ranges = await _reply(conn, timeout)
    fed = [p for p in PATHS if p in ranges]
    for p in fed:
        logs[p].arm(ranges[p][1])
    try:
        await asyncio.wait_for(asyncio.gather(*(logs[p].event.wait() for p in fed)), timeout)
    except TimeoutError:
        got = {p: len(logs[p].window(*ranges[p])) for p in fed}
        raise TimeoutError(
            f"{cmd[0]}: messages missing after {timeout} s: received {got} of {ranges}"
        ) from None
    return dict(ranges)


async def _until_routed(conn: Any, logs: dict[str, _Log], timeout: float) -> None:
    """Poke until every receiver has heard the publisher (puts before the routes exist are lost)."""
    deadline = time.monotonic() + timeout
    while not all(logs[p].seq for p in PATHS):
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"receivers {[p for p in PATHS if not logs[p].seq]} heard nothing in {timeout} s"
            )
        conn.send(("poke",))
        await _reply(conn, timeout)
        await asyncio.sleep(0.02)


class _Receivers:
    """The three receivers on one session, each writing into its `_Log`."""

    def __init__(self, session: Any, key: bytes, template: PoseTemplate, capacity: int) -> None:
        from asyncio_for_robotics.zenoh import Sub

        from uavsearch.transport import keys
        from uavsearch.transport.bus import Bus
        from uavsearch.transport.faults import IDEAL

        loop = asyncio.get_running_loop()
        self.logs = {p: _Log(loop) for p in PATHS}
        read, bare_log = template.read, self.logs["bare"]

        def on_bare(sample: Any) -> None:  # Zenoh's thread
            data = sample.payload.to_bytes()
            now = time.monotonic_ns()
            seq, sent = read(data)
            bare_log.record(seq, now, sent)

        self.bare = session.declare_subscriber(path_selector("bare"), on_bare)
        self.afr = Sub(path_selector("afr"), session, scope=None)
        # the limiter runs (its cost is part of the path) with a bound the bursts never reach
        self.bus = Bus(
            session,
            mission=MISSION,
            me=ME,
            profile=IDEAL,
            key=key,
            intake_limit=capacity,
            rate_limit=(1e9, 1e9),
        )
        self.bus_sub = self.bus.subscribe([keys.POSE], maxsize=capacity)
        self.tasks = [
            asyncio.create_task(self._consume_afr(self.afr.listen_reliable(fresh=True, queue_size=0), read)),
        ]
        bus_log = self.logs["bus"]
        self.bus_sub.handle(lambda msg: bus_log.record(msg.seq, time.monotonic_ns(), msg.sent_t))

    async def _consume_afr(self, samples: Any, read: Callable[[bytes], tuple[int, float]]) -> None:
        log = self.logs["afr"]
        async for sample in samples:
            data = sample.payload.to_bytes()
            now = time.monotonic_ns()
            seq, sent = read(data)
            log.record(seq, now, sent)

    async def close(self) -> dict[str, Any]:
        counters = self.bus.counters()
        for task in self.tasks:
            task.cancel()
        await asyncio.gather(*self.tasks, return_exceptions=True)
        self.bus.close()
        self.afr.close()
        self.bare.undeclare()
        return counters


def _tell(conn: Any, cmd: tuple[Any, ...]) -> None:
    try:
        conn.send(cmd)
    except OSError:  # the publisher is gone already
        pass


def _latency_ms(rows: list[tuple[int, int, float]]) -> list[float]:
    return [(r - t * 1e9) / 1e6 for _, r, t in rows]


def _paired(a: dict[int, float], b: dict[int, float]) -> dict[str, Any]:
    """Median over slots of (a - b), slot by slot (cancels slow drifts of the machine), with its CI."""
    d = [a[i] - b[i] for i in a if i in b]
    lo, hi = median_ci(d)
    return {"p50": round(percentile(d, 0.5), 4), "ci95": [round(lo, 4), round(hi, 4)], "pairs": len(d)}


async def _receive(conn: Any, port: int, key: bytes, epoch: int, cfg: dict[str, Any]) -> dict[str, Any]:
    from uavsearch.transport.session import SessionSpec, close_session, open_session

    n, burst, timeout = cfg["messages"], cfg["burst"], cfg["timeout"]
    template = PoseTemplate(key, epoch)
    session = open_session(SessionSpec(listen=(f"tcp/127.0.0.1:{port}",), connect=()))
    try:
        rx = _Receivers(session, key, template, capacity=max(n, burst) + cfg["warmup"] + 1024)
        try:
            conn.send(("listening",))
            if (await _reply(conn, timeout))[0] != "ready":
                raise RuntimeError("the publisher did not start")
            await _until_routed(conn, rx.logs, timeout)
            await _phase(conn, rx.logs, ("paced", cfg["warmup"], cfg["rate"]), timeout)
            paced = await _phase(conn, rx.logs, ("paced", n, cfg["rate"]), timeout)
            bursts: dict[str, list[dict[str, Any]]] = {p: [] for p in PATHS}
            for r in range(BURST_ROUNDS):  # the receivers take turns going first
                for p in PATHS[r % len(PATHS) :] + PATHS[: r % len(PATHS)]:
                    bursts[p].append(await _phase(conn, rx.logs, ("burst", p, burst), timeout))
        finally:
            counters = await rx.close()
            _tell(conn, ("stop",))
    finally:
        close_session(session)
    return _report(rx.logs, paced, bursts, counters, template.size, cfg)


def _report(
    logs: dict[str, _Log],
    paced: dict[str, list[int]],
    bursts: dict[str, list[dict[str, Any]]],
    counters: dict[str, Any],
    size: int,
    cfg: dict[str, Any],
) -> dict[str, Any]:
    """The peers section of the bench JSON: per receiver figures, then their same-run ratios."""
    receivers: dict[str, Any] = {}
    by_slot: dict[str, dict[int, float]] = {}
    for p in PATHS:
        rows = logs[p].window(*paced[p])
        ms = _latency_ms(rows)
        by_slot[p] = {s - paced[p][0]: x for (s, _, _), x in zip(rows, ms, strict=True)}
        rounds = [logs[p].window(*b[p]) for b in bursts[p]]
        rates = [throughput([r for _, r, _ in rows_b]) for rows_b in rounds]
        best = max(range(len(rates)), key=lambda i: -math.inf if math.isnan(rates[i]) else rates[i])
        receivers[p] = {
            "what": DESCRIPTIONS[p],
            "latency_ms": latency_summary(ms),
            "throughput_msgs_per_s": rates[best],
            "throughput_rounds": rates,
            "received": {"paced": len(rows), "burst": min(len(x) for x in rounds)},
            "publisher_put_msgs_per_s": bursts[p][best]["put_msgs_per_s"],
        }
    receivers["bus"]["counters"] = counters
    return {
        "payload": {
            "kind": "pose beacon envelope (wire codec, mission-key HMAC tag, CRC-32)",
            "bytes": size,
            "same_for_all": "byte-identical to wire.encode_message; only seq and send stamp differ",
        },
        "transport": "zenoh peer to peer on tcp/127.0.0.1, multicast scouting off, express, BLOCK",
        "messages": cfg["messages"],
        "rate_slots_per_s": cfg["rate"],
        "burst": cfg["burst"],
        "burst_rounds": BURST_ROUNDS,
        "receivers": receivers,
        "ratios": _ratios(receivers),
        "paired_ms": {
            "bus_minus_afr": _paired(by_slot["bus"], by_slot["afr"]),
            "bus_minus_bare": _paired(by_slot["bus"], by_slot["bare"]),
            "afr_minus_bare": _paired(by_slot["afr"], by_slot["bare"]),
        },
    }


def _ratios(receivers: dict[str, Any]) -> dict[str, Any]:
    """Every ratio from the figures beside it; and whether the Bus meets the issue's p50 goal."""
    out: dict[str, Any] = {}
    for a, b in (("bus", "afr"), ("bus", "bare"), ("afr", "bare")):
        ra, rb = receivers[a], receivers[b]
        out[f"{a}_vs_{b}"] = {q: ratio(ra["latency_ms"][q], rb["latency_ms"][q]) for q in ("p50", "p99")} | {
            "throughput": ratio(ra["throughput_msgs_per_s"], rb["throughput_msgs_per_s"])
        }
    p50 = out["bus_vs_afr"]["p50"]
    out["goal"] = {
        "bus_vs_afr_p50_max": GOAL_P50_RATIO,
        "met": bool(not math.isnan(p50) and p50 <= GOAL_P50_RATIO),
    }
    return out


def _receiver_main(conn: Any, port: int, key: bytes, epoch: int, cfg: dict[str, Any], results: Any) -> None:
    try:
        out = asyncio.run(_receive(conn, port, key, epoch, cfg))
        results.put(("ok", out))
    except BaseException as exc:  # reported to the parent, which raises it
        results.put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


# ----------------------------------------------------------------------------------- driver


def check_request(messages: int, rate: float, burst: int) -> None:
    """ValueError naming the bad value: at least 2 messages per phase; a rate whose three sub-slots
    stay far apart compared with a loopback latency."""
    for name, v in (("--peers-messages", messages), ("--peers-burst", burst)):
        if v < 2:
            raise ValueError(f"{name} {v}: need at least 2")
    if not (math.isfinite(rate) and 0 < rate <= 2000):
        raise ValueError(f"--peers-rate {rate:g}: slots per second must be in (0, 2000]")


def run_peers(
    messages: int = 2000,
    *,
    rate: float = 300.0,
    burst: int = 5000,
    warmup: int = 100,
    timeout: float = 120.0,
) -> dict[str, Any]:
    """Spawn the publisher and the receiver, run the paced then the burst phases, return the report.

    Bounded: each phase waits at most `timeout` s and the whole run at most about twice that; both
    processes are always reaped. Raises RuntimeError naming what failed."""
    from uavsearch.transport.session import free_port

    check_request(messages, rate, burst)
    cfg = {"messages": messages, "rate": rate, "burst": burst, "warmup": warmup, "timeout": timeout}
    key, epoch, port = secrets.token_bytes(32), time.time_ns(), free_port()
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    pub_end, recv_end = ctx.Pipe()
    procs = [
        ctx.Process(
            target=_publisher_main, args=(pub_end, port, key, epoch, timeout), name="bench-publisher"
        ),
        ctx.Process(
            target=_receiver_main, args=(recv_end, port, key, epoch, cfg, results), name="bench-receiver"
        ),
    ]
    t0 = time.monotonic()
    try:
        for p in procs:
            p.start()
        pub_end.close()  # the children hold their ends: a dead one is then seen as EOF
        recv_end.close()
        status, out = _wait_result(procs, results, t0 + 2 * timeout + messages / rate)
    finally:
        reap(procs)
        results.close()
    if status != "ok":
        raise RuntimeError(f"peers benchmark failed: {out}")
    out["elapsed_s"] = round(time.monotonic() - t0, 2)
    return out


def _wait_result(procs: Sequence[Any], results: Any, deadline: float) -> tuple[str, Any]:
    import queue

    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return "error", "timed out"
        try:
            return results.get(timeout=min(left, 0.5))  # type: ignore[no-any-return]
        except queue.Empty:
            dead = [p for p in procs if p.exitcode not in (None, 0)]
            if dead:
                return "error", f"{dead[0].name} died with exit code {dead[0].exitcode}"
