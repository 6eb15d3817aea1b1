"""The asyncio bridge: an agent's `Bus` puts envelopes on Zenoh and yields decoded, validated, faulted
messages.

Where the shim sits. Faults are applied on the **receiving** side, for every sample of a faulted
channel, before decoding: a broadcast (pose beacon) is one put but n links, and only the receiver
can decide per link (src -> me), knows its own position for radio-range gating, and can apply
partitions and corruption the same way for unicast and broadcast. Since an agent can only obtain
messages through `Bus.subscribe`, no agent message path bypasses the shim. The telemetry plane
(`telemetry`, `control`) is the exemption: it carries only telemetry/control bodies (the codec
refuses brain bodies there and plane bodies elsewhere) and is sent with the clearly named
`send_telemetry` / `send_control`.

Threading. Zenoh calls the subscriber callbacks on its own threads. A callback only copies the key
and the payload bytes and hands them to the loop with `loop.call_soon_threadsafe`; at most
`intake_limit` hand-offs may be pending (beyond that samples are dropped and counted as
`intake_overflow`), so Zenoh's thread never blocks. Everything else — shim decisions, decoding,
delayed delivery (`loop.call_later`), replay checks, queueing — runs on the loop. No Zenoh call is
made from a callback.

Pipeline per received sample on a faulted channel:
key parse -> shim verdict (partition, loss, rate, duplicate, delay, reorder, corrupt) -> per copy:
decode (codec rejections counted) -> radio-range gate -> [delay] -> replay guard -> subscription
queue (bounded; a full queue drops and counts `queue_full`).
"""

from __future__ import annotations

import asyncio
import contextvars
import threading
from collections import Counter, deque
from collections.abc import Callable, Coroutine, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import structlog
import zenoh

from uavsearch.transport import keys, wire
from uavsearch.transport.clock import Clock
from uavsearch.transport.faults import IDEAL, PASS, FaultShim, LinkShim, Profile, corrupt_payload
from uavsearch.transport.liveliness import Liveliness
from uavsearch.transport.wire_kinds import new_tuple

log = structlog.get_logger("uavsearch.transport")

Position = tuple[float, float]


# the last payload this process decoded, with the decode's arguments and its result: a broadcast
# reaches every receiver in the same bytes, and in a simulation all of them live in one process, so
# each decodes it once (a result is immutable: a NamedTuple of a frozen envelope and a frozen body)
_LAST_DECODE: list[Any] = [None, None, None]


class Received(NamedTuple):
    """A message as the agent sees it: routing header, validated body, arrival mission time.

    A NamedTuple: one is built for every message delivered, and a tuple is cheaper to build than a
    frozen dataclass."""

    channel: str
    src: int
    dst: int | None
    seq: int
    sent_t: float
    pos: Position | None
    body: Any
    received_t: float
    duplicate: bool = False
    epoch: int = 0  # the sender's incarnation (the envelope's epoch)


@dataclass
class ChannelCounters:
    """Per-channel counters. `dropped` are the shim's (and radio range's) decisions; `rejected` the
    codec's and the replay guard's reasons; `overflow` the bridge's bounded queues."""

    sent: int = 0
    arrived: int = 0
    delivered: int = 0
    duplicated: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    overflow: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, Any]:
        return {
            "sent": self.sent,
            "arrived": self.arrived,
            "delivered": self.delivered,
            "duplicated": self.duplicated,
            "dropped": dict(self.dropped),
            "rejected": dict(self.rejected),
            "overflow": dict(self.overflow),
        }


class _RejectLog:
    """Logs the first rejections of each (channel, reason), then every 1000th, so floods stay readable."""

    def __init__(self) -> None:
        self.seen: Counter[tuple[str, str]] = Counter()

    def __call__(self, channel: str, reason: str, detail: str, src: int | None) -> None:
        n = self.seen[(channel, reason)] = self.seen[(channel, reason)] + 1
        if n <= 5 or n % 1000 == 0:
            log.warning("message_rejected", channel=channel, reason=reason, detail=detail, src=src, count=n)


class _Route(NamedTuple):
    """What the Bus knows of a received key once it has parsed it (see `Bus._route`)."""

    parts: keys.KeyParts
    counters: ChannelCounters
    link: LinkShim | None  # the shim's link (channel, src -> me); None: the shim leaves the key alone


_CLOSED = object()
_DROPS_NAMED = frozenset({keys.REGION_REQUEST, keys.REGION_GRANT})  # `Bus.take_drops`


class Subscription:
    """Messages of some channels, in a bounded queue; `async for msg in sub` or `await sub.recv()`.

    The queue is `asyncio.Queue`'s, step for step, for what a subscription does with it (bounded
    `put_nowait` by the Bus, `get` by its readers, nobody awaiting a put or joining): a deque of
    items and a deque of the readers' futures, the first live one woken per item put. Written out
    because every delivered message goes through it, and the Queue spends eight calls on each."""

    def __init__(self, bus: Bus, channels: tuple[str, ...], maxsize: int) -> None:
        self.bus = bus
        self.channels = channels
        self.maxsize = maxsize  # 0 or less: unbounded (as asyncio.Queue)
        self._items: deque[Any] = deque()
        self._getters: deque[asyncio.Future[None]] = deque()
        self._zsubs: list[Any] = []
        self.closed = False
        # handler mode (`handle`): the reader is a plain call, run where a reading task would be
        self._handler: Callable[[Received], None] | None = None
        self._handler_ctx: Any = None
        self._draining = False  # a drain is scheduled or running
        self._inline = False  # drain at once (see `handle`)

    def handle(self, handler: Callable[[Received], None]) -> None:
        """Hand every message to `handler`, a plain call, instead of to readers of `recv` / `async
        for`; `stop_handling` ends it (so does `close`). Where a task would run `for msg in sub:
        handler(msg)`, this runs the same calls in the same order at the same turns of the loop:
        the first message put while nothing is pending schedules one drain (`call_soon`, in the
        context `handle` was called in, as a task's wake-up is scheduled in the task's), and the
        drain takes every message queued by the time it runs, as the woken task would. It saves a
        future, a task step and a coroutine resumption per wake-up on the receive path. `handler`
        must not raise: an error it lets through is logged, and the next message still goes to it.

        Over a network that hands samples over from its own threads (Zenoh), where no schedule is
        there to keep, the drain runs at once, in the loop callback that delivered the message: the
        handler holds it one turn of the loop sooner. A simulated network that delivers on the loop
        (`delivers_on_loop`) gets the scheduled drain, so a seeded simulation keeps its schedule."""
        if self._handler is not None or self._getters:
            raise RuntimeError("this subscription already has a reader")
        self._handler = handler
        self._handler_ctx = contextvars.copy_context()
        self._inline = getattr(self.bus.session, "delivers_on_loop", None) is None
        if self._items:
            self._schedule_drain()

    def stop_handling(self) -> None:
        """No more messages go to the handler (what cancelling a reading task does)."""
        self._handler = None

    def _schedule_drain(self) -> None:
        self._draining = True
        self.bus._running_loop().call_soon(self._drain, context=self._handler_ctx)

    def _drain(self) -> None:
        """Every message queued, to the handler (a put meanwhile joins this drain, as it would
        join a woken task's)."""
        items = self._items
        try:
            while items:
                handler = self._handler
                if handler is None:
                    return
                item = items[0]
                if item is _CLOSED:
                    self._handler = None
                    return
                items.popleft()
                try:
                    handler(item)
                except Exception:  # the handler's own errors are its to report; the loop goes on
                    log.exception("subscription_handler_failed", channels=list(self.channels))
        finally:
            self._draining = False

    def qsize(self) -> int:
        return len(self._items)

    def recv(self) -> Coroutine[Any, Any, Received]:
        """The next message; raises `ConnectionError` once the subscription or the bus is closed."""
        return self._next(ConnectionError)

    def get_nowait(self) -> Received | None:
        items = self._items
        if not items:
            return None
        item = items.popleft()
        if item is _CLOSED:
            self._put(_CLOSED)
            return None
        return item  # type: ignore[no-any-return]

    def __aiter__(self) -> Subscription:
        return self

    def __anext__(self) -> Coroutine[Any, Any, Received]:
        return self._next(StopAsyncIteration)

    async def _next(self, closed: type[Exception]) -> Received:
        """`recv` (`closed` is ConnectionError) or the next step of `async for` (StopAsyncIteration)."""
        items = self._items
        if self.closed and not items:
            raise closed("subscription closed")
        while not items:  # asyncio.Queue.get
            getter = asyncio.get_running_loop().create_future()
            self._getters.append(getter)
            try:
                await getter
            except BaseException:
                getter.cancel()  # just in case getter is not done yet
                try:
                    self._getters.remove(getter)
                except ValueError:
                    pass
                if items and not getter.cancelled():
                    self._wake()
                raise
        item = items.popleft()
        if item is _CLOSED:
            self._put(_CLOSED)  # wake other waiters too
            raise closed("subscription closed")
        return item  # type: ignore[no-any-return]

    def _put(self, item: Any) -> bool:
        """asyncio.Queue.put_nowait; False when the queue is full."""
        items = self._items
        if 0 < self.maxsize <= len(items):
            return False
        items.append(item)
        self._wake()
        return True

    def _wake(self) -> None:
        """Wake the first reader still waiting (asyncio.Queue's `_wakeup_next`), or schedule the
        handler's drain."""
        if self._handler is not None:
            if self._draining:
                return
            if self._inline:
                self._draining = True
                self._drain()
            else:
                self._schedule_drain()
            return
        getters = self._getters
        while getters:
            getter = getters.popleft()
            if not getter.done():
                getter.set_result(None)
                break

    _offer = _put  # a message from the Bus: False when the queue is full

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for z in self._zsubs:
            try:
                z.undeclare()
            except Exception:  # session may already be closed
                pass
        self._zsubs.clear()
        if 0 < self.maxsize <= len(self._items):
            self._items.popleft()
        self._put(_CLOSED)


RATE_LIMIT = (500.0, 1000.0)  # messages per second of the Bus clock, burst, per (sender, channel)


class RateLimiter:
    """Token buckets per key: `rate` tokens per second of the caller's clock, at most `burst`."""

    def __init__(self, rate: float, burst: float) -> None:
        if rate <= 0 or burst < 1:
            raise ValueError(f"rate limit needs rate > 0 and burst >= 1, got {rate}, {burst}")
        self.rate, self.burst = rate, burst
        self._buckets: dict[Any, list[float]] = {}  # key -> [tokens, last time]

    def allow(self, key: Any, now: float) -> bool:
        b = self._buckets.get(key)
        if b is None:
            b = self._buckets[key] = [self.burst, now]
        b[0] = min(self.burst, b[0] + max(0.0, now - b[1]) * self.rate)
        b[1] = now
        if b[0] < 1.0:
            return False
        b[0] -= 1.0
        return True


class Bus:
    """One agent's view of the mission network (see module docstring).

    `me` is this node's UAV index; `position()` its current planar position (stamped on every
    envelope and used for radio-range gating; None when unknown); `clock` the process's `Clock`: its
    mission time stamps envelopes and arrivals and drives partitions and rate limits (every agent
    should share the same origin; default: the real clock, mission time 0 when the Bus was
    created), its time of day checks epochs (the replay guard); `epoch` this incarnation's id
    (default: the clock's time of day in ns, so a restarted agent is not taken for a replay).

    `apply_shim=False` exists for one purpose: the self-test's A/B measurement of what the shim
    itself costs, by running this same receive path without it. Agents never pass it (the agent
    runtime builds its Bus with the default, and a test checks that faults reach agents).
    """

    def __init__(
        self,
        session: zenoh.Session,
        *,
        mission: str,
        me: int,
        profile: Profile = IDEAL,
        position: Callable[[], Position | None] | None = None,
        clock: Clock | None = None,
        epoch: int | None = None,
        max_bytes: int = wire.DEFAULT_MAX_BYTES,
        intake_limit: int = 10_000,
        express: bool = True,
        congestion_control: zenoh.CongestionControl = zenoh.CongestionControl.BLOCK,
        apply_shim: bool = True,
        key: bytes | None = None,
        rate_limit: tuple[float, float] | None = RATE_LIMIT,
    ) -> None:
        keys.check_mission(mission)
        self.session = session
        self.mission = mission
        self.me = me
        self.shim = FaultShim(profile)
        self.apply_shim = apply_shim
        self.position = position or (lambda: None)
        self.clock = Clock().from_now() if clock is None else clock
        self.epoch = self.clock.wall_ns() if epoch is None else epoch
        self.max_bytes = max_bytes
        self.express = express
        self.congestion_control = congestion_control
        self.replay = wire.ReplayGuard()
        # a restarted UAV's fresh replay guard has not seen what its earlier incarnation received:
        # envelopes stamped (by their senders' mission clocks) before this mission time are refused,
        # so that one recorded then cannot be replayed to it (None: a first incarnation)
        self.not_before_t: float | None = None
        self.key = key or None  # the mission key: every envelope sent is tagged, every one received checked
        self.limiter = RateLimiter(*rate_limit) if rate_limit else None
        self.channel_counters: dict[str, ChannelCounters] = {}
        self._seq: Counter[str] = Counter()
        self._publishers: dict[tuple[str, int | None], Any] = {}
        self._routes: dict[str, _Route | None] = {}
        self._subs: list[Subscription] = []
        self._timers: set[asyncio.TimerHandle] = set()
        # the shim's drops of region requests and grants, one by one (mission t, channel, src,
        # reason), for whoever wants to show them (`take_drops`); the latest 256
        self._drops: deque[tuple[float, str, int, str]] = deque(maxlen=256)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._intake_lock = threading.Lock()
        self._intake_pending = 0
        self._intake_limit = intake_limit
        self._intake_overflow: Counter[str] = Counter()
        self._reject_log = _RejectLog()
        self.alive = Liveliness(session, mission, me)
        self.closed = False

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> Bus:
        self._loop = asyncio.get_running_loop()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything this Bus declared and cancel pending deliveries (not the session)."""
        if self.closed:
            return
        self.closed = True
        for t in self._timers:
            t.cancel()
        self._timers.clear()
        for s in self._subs:
            s.close()
        for p in self._publishers.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._publishers.clear()
        self.alive.undeclare()

    def _running_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
        return self._loop

    # ------------------------------------------------------------------ sending

    def counters_for(self, channel: str) -> ChannelCounters:
        c = self.channel_counters.get(channel)
        if c is None:
            c = self.channel_counters[channel] = ChannelCounters()
        return c

    def send(self, channel: str, body: Any, dst: int | None = None) -> int:
        """Put an agent message (faulted at the receivers); returns its sequence number."""
        if not keys.is_faulted(channel):
            raise ValueError(
                f"channel {channel!r} is the unfaulted telemetry plane: use send_telemetry/send_control"
            )
        return self._put(channel, body, dst)

    def send_telemetry(self, body: Any) -> int:
        """Put a telemetry body on the telemetry plane, which the fault shim never touches."""
        return self._put(keys.TELEMETRY, body, None)

    def send_control(self, body: Any, dst: int | None = None) -> int:
        """Put a control body on the control plane, which the fault shim never touches."""
        return self._put(keys.CONTROL, body, dst)

    def _put(self, channel: str, body: Any, dst: int | None) -> int:
        if self.closed:
            raise ConnectionError("bus closed")
        seq = self._seq[channel]
        self._seq[channel] = seq + 1
        env = wire.envelope_of(
            self.mission, channel, self.me, dst, seq, self.epoch, self.clock.mission(), self.position(), body
        )
        data = wire.encode(env, self.key)
        pub = self._publishers.get((channel, dst))
        if pub is None:
            key = keys.data_key(self.mission, channel, self.me, dst)
            pub = self._publishers[(channel, dst)] = self.session.declare_publisher(
                key,
                express=self.express,
                congestion_control=self.congestion_control,
                allowed_destination=zenoh.Locality.REMOTE,  # not back to this session: no echo to drop
            )
        pub.put(data)
        self.counters_for(channel).sent += 1
        return seq

    # ------------------------------------------------------------------ receiving

    def subscribe(
        self,
        channels: Iterable[str],
        *,
        maxsize: int = 1024,
        broadcast: bool = True,
        addressed: bool = True,
        everything: bool = False,
    ) -> Subscription:
        """Receive messages of `channels`: broadcasts and/or those addressed to `me`.

        `everything=True` (the monitor) receives every message of the channels, whoever it is
        addressed to; it is allowed only on the unfaulted telemetry plane, because a faulted link
        needs a receiver.
        """
        loop = self._running_loop()
        chans = tuple(keys.check_channel(c) for c in channels)
        # one subscription per channel: two would each consult the shim, so a link's decisions
        # would depend on how many subscriptions exist
        taken = {c for s in self._subs if not s.closed for c in s.channels}
        if taken & set(chans) or len(set(chans)) != len(chans):
            raise ValueError(f"channels {sorted(taken & set(chans)) or chans} already subscribed")
        sub = Subscription(self, chans, maxsize)
        for ch in chans:
            if everything:
                if keys.is_faulted(ch):
                    raise ValueError(f"everything=True on faulted channel {ch!r}")
                selectors = [keys.any_selector(self.mission, ch)]
            else:
                selectors = []
                if broadcast:
                    selectors.append(keys.broadcast_selector(self.mission, ch))
                if addressed:
                    selectors.append(keys.addressed_selector(self.mission, ch, self.me))
            for sel in selectors:
                sub._zsubs.append(self.session.declare_subscriber(sel, self._make_callback(loop, sub, ch)))
        self._subs.append(sub)
        return sub

    def _make_callback(
        self, loop: asyncio.AbstractEventLoop, sub: Subscription, channel: str
    ) -> Callable[[zenoh.Sample], None]:
        lock = self._intake_lock
        on_loop = self._on_sample
        if getattr(self.session, "delivers_on_loop", None) is loop:
            # a simulated network that delivers on this very loop: no thread to hop from, and no
            # hand-off pending (counting one in and out again around the call would change nothing)
            take = self._take

            def on_loop_sample(sample: Any) -> None:
                take(sub, str(sample.key_expr), sample.payload.to_bytes())

            return on_loop_sample

        def on_sample(sample: zenoh.Sample) -> None:  # runs on a Zenoh thread
            key = str(sample.key_expr)
            data = sample.payload.to_bytes()
            with lock:
                if self._intake_pending >= self._intake_limit:
                    self._intake_overflow[channel] += 1
                    return
                self._intake_pending += 1
            try:
                loop.call_soon_threadsafe(on_loop, sub, key, data)
            except RuntimeError:  # loop closed during shutdown
                with lock:
                    self._intake_pending -= 1

        return on_sample

    def _route(self, key: str) -> _Route | None:
        """What a key says (its parts, its channel's counters, the shim's link for it), parsed once
        per key; None when the key does not follow the schema. Made at the key's first arrival, when
        the shim would make the link for its first verdict (an echo of our own has none)."""
        try:
            return self._routes[key]
        except KeyError:
            pass
        parts = keys.parse_data_key(key)
        route = None
        if parts is not None:
            ch = parts.channel
            faulted = self.apply_shim and keys.is_faulted(ch) and parts.src != self.me
            link = self.shim.link(ch, parts.src, self.me) if faulted else None
            route = _Route(parts, self.counters_for(ch), link)
        if len(self._routes) < 4096:  # keys are few (channels x peers); bound it anyway
            self._routes[key] = route
        return route

    def _on_sample(self, sub: Subscription, key: str, data: bytes) -> None:
        """A sample handed over from a Zenoh thread: one hand-off less pending, then `_take`."""
        with self._intake_lock:
            self._intake_pending -= 1
        self._take(sub, key, data)

    def _take(self, sub: Subscription, key: str, data: bytes) -> None:
        """One received sample on the loop: routed, shimmed, and each copy accepted."""
        if sub.closed or self.closed:
            return
        route = self._route(key)
        if route is None:
            c = self.counters_for("?")
            c.rejected["bad_key"] += 1
            self._reject_log("?", "bad_key", key[:100], None)
            return
        parts, c, link = route
        c.arrived += 1
        if parts.src == self.me:
            return  # our own broadcast echoed back: not a message to us
        if link is None:
            self._accept(sub, parts, c, data, 0.0, False, False)
            return
        ch = parts.channel
        verdict = link.decide(self.clock.mission())
        if verdict is PASS:  # the one copy, as it is (what the loop below does with it)
            self._accept(sub, parts, c, data, 0.0, False, True)
            return
        if verdict.drop is not None:
            c.dropped[verdict.drop] += 1
            if ch in _DROPS_NAMED:
                self._drops.append((round(self.clock.mission(), 4), ch, parts.src, verdict.drop))
            return
        for copy in verdict.copies:
            payload = data
            if copy.corrupt is not None:
                n = self.shim.corrupt_bytes_for(ch, parts.src, self.me)
                payload = corrupt_payload(data, copy.corrupt, n)
            if copy.duplicate:
                c.duplicated += 1
            self._accept(sub, parts, c, payload, copy.delay_s, copy.duplicate, True)

    def _accept(
        self,
        sub: Subscription,
        parts: keys.KeyParts,
        c: ChannelCounters,
        payload: bytes,
        delay_s: float,
        duplicate: bool,
        faulted: bool,
    ) -> None:
        """One copy of a sample: decoded, radio-range gated, delivered now or after its delay."""
        ch = parts.channel
        args = (self.max_bytes, self.mission, ch, parts.src, parts.dst, self.key)
        last = _LAST_DECODE
        if last[0] is payload and last[1] == args:
            res = last[2]  # the same bytes decoded a moment ago by another receiver of this process
        else:
            res = wire.decode_as(payload, *args)
            last[0], last[1], last[2] = payload, args, res
        if type(res) is wire.Rejection:
            c.rejected[res.reason] += 1
            self._reject_log(ch, res.reason, res.detail, parts.src)
            return
        assert type(res) is wire.Decoded
        shim = self.shim
        if (  # (no radio in the profile: always in range, and our position is not needed)
            faulted
            and shim.profile.radio is not None
            and not shim.in_range(ch, res.envelope.pos, self.position(), self.clock.mission())
        ):
            c.dropped["out_of_range"] += 1
            if ch in _DROPS_NAMED:
                self._drops.append((round(self.clock.mission(), 4), ch, parts.src, "out_of_range"))
            return
        if delay_s > 0:
            loop = self._running_loop()
            handle: asyncio.TimerHandle | None = None

            def later() -> None:
                self._timers.discard(handle)  # type: ignore[arg-type]
                self._deliver(sub, ch, c, res, duplicate)

            handle = loop.call_later(delay_s, later)
            self._timers.add(handle)
        else:
            self._deliver(sub, ch, c, res, duplicate)

    def _deliver(
        self, sub: Subscription, ch: str, c: ChannelCounters, res: wire.Decoded, duplicate: bool
    ) -> None:
        if sub.closed:
            return
        env = res.envelope
        clock = self.clock
        now = clock.mission()
        faulted = ch not in keys.UNFAULTED_CHANNELS  # `keys.is_faulted(ch)`
        if self.not_before_t is not None and env.t < self.not_before_t and faulted:
            c.rejected["before_incarnation"] += 1  # sent to an earlier incarnation of this UAV
            return
        reason = self.replay.check(env.src, ch, env.epoch, env.seq, clock.wall_ns(), now)
        if reason is not None:
            c.rejected[reason] += 1
            if reason != "replayed" or not duplicate:  # shim duplicates are expected, not news
                self._reject_log(ch, reason, f"seq {env.seq} epoch {env.epoch}", env.src)
            return
        # counted only on messages that passed every check, so garbage sent under a real UAV's key
        # cannot use up that UAV's budget
        # (the telemetry plane is the measuring instrument: like the shim, the limiter leaves it alone)
        limiter = self.limiter
        if limiter is not None and faulted and not limiter.allow((env.src, ch), now):
            c.dropped["rate_limited"] += 1
            return
        msg = new_tuple(  # `Received(...)` in one C call
            Received, (ch, env.src, env.dst, env.seq, env.t, env.pos, res.body, now, duplicate, env.epoch)
        )
        if sub._offer(msg):
            c.delivered += 1
        else:
            c.overflow["queue_full"] += 1

    # ------------------------------------------------------------------ liveliness

    def declare_alive(self) -> None:
        """Declare this node's liveliness token (`uavsearch.transport.liveliness`)."""
        self.alive.declare()

    def redeclare_alive(self) -> None:
        """Declare the token again (after a freeze past the session lease)."""
        self.alive.redeclare()

    def watch_alive(self, maxsize: int = 256) -> asyncio.Queue[tuple[int, bool]]:
        """A queue of (uav, alive) liveliness changes, starting with the tokens already present; a
        vanished incarnation's replay windows are forgotten (its next epoch is believed at once)."""
        q, zsub = self.alive.watch(self._running_loop(), self.replay.forget, self._intake_overflow, maxsize)
        holder = Subscription(self, (keys.ALIVE,), 1)
        holder._zsubs.append(zsub)
        self._subs.append(holder)
        return q

    # ------------------------------------------------------------------ introspection

    def take_drops(self) -> list[tuple[float, str, int, str]]:
        """The region requests and grants the shim dropped since the last call, one by one: (mission
        t, channel, sender, reason)."""
        out = list(self._drops)
        self._drops.clear()
        return out

    def pending_deliveries(self) -> int:
        """Messages held by the shim's delays and not yet delivered."""
        return len(self._timers)

    def counters(self) -> dict[str, dict[str, Any]]:
        """Per-channel counters (see ChannelCounters), plus the bridge's intake overflow."""
        out = {ch: c.as_dict() for ch, c in self.channel_counters.items()}
        for ch, n in self._intake_overflow.items():
            out.setdefault(ch, ChannelCounters().as_dict())["overflow"]["intake_overflow"] = n
        return out
