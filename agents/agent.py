"""One UAV as one OS process: an unchanged core `Brain` (`uavsearch.brain`) driven asynchronously
over Zenoh (`uavsearch.transport.bus`), or on a virtual clock (`uavsearch.agents.simulate`).

Tasks on one asyncio loop:
- `search`: Algorithm 3 per UAV — detection phase (one cell per `tau_s/speed` s), DSF session start
  (`Brain.flush`), region requests (then waits for their grants, bounded), plan, fly
  (`distance/(v_max*speed)` s; a new record that changes the plan ends the flight early), arrive;
  on Loiter it waits until the region or the neighbourhood changes or a record arrives, retrying
  the requests at a bounded rate;
- `intake`: every brain message as it arrives — also while sensing or flying — handed to
  `Brain.handle`; the agent acts on the events of the returned `Step` (region changed, records
  fused) and sends its messages (DSF forwards, grants, acknowledgements);
- `beacon`: pose beacons, and the neighbour set N_k (beacons heard recently within d_com,
  dead-reckoned; departures from Zenoh liveliness) refreshed at every beacon sent or received;
- `timers` (robust protocols): the brain's retransmission and grant-wait deadlines;
- `succession` (robust protocols, `uavsearch.protocols.succession`): a peer whose liveliness token vanished
  and that neither came back nor spoke for `takeover_after_s` wall seconds is declared dead (the
  team divides its cells); this UAV suspends itself and asks its peers what changed when it was
  restarted from its journal or its clock jumped by more than `freeze_gap_s` (it was frozen);
- `stats` and telemetry: every sensing action, flight, region change and message goes to the
  monitor on the unfaulted telemetry plane (`uavsearch.agents.telemetry` lists the events).

Time is read only through the `Host`'s clock (`uavsearch.agents.config.Host`).
The agent shares nothing with the others but its start-up arguments (scene file, UAV index,
endpoints, profile, speed, mission id). Sensor outcomes are the scene's matched outcomes, so a
mission is comparable trial by trial with the lockstep simulator.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import resource
import signal
import socket
import typing
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import structlog

from uavsearch.brain import FlyTo, ProtocolState, RecordsFused, RegionChanged, Resumed, Step
from uavsearch.methods import get_method, make_brain
from uavsearch.model import kernels
from uavsearch.protocols.messages import BrainMessage, RegionGrant, RegionRequest
from uavsearch.protocols.region import ProtocolError
from uavsearch.sim.scenes import MatchedSensor
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus, Received
from uavsearch.transport.clock import Stopwatch
from uavsearch.transport.process import die_with_parent
from uavsearch.transport.session import SessionSpec, close_session, open_session
from uavsearch.transport.wire_kinds import Control, PoseBeacon, Telemetry

from . import telemetry as tm
from .config import REAL_HOST, Host, ProcessConfig, mission_params
from .journal import Journal

log = structlog.get_logger("uavsearch.agent")

# acknowledgements travel with what they answer: DSF acks on the DSF channel, hand-off acks from the
# requester to the owner beside its requests
CHANNEL_OF_KIND = {
    "dsf": keys.DSF,
    "dsf_ack": keys.DSF,
    "region_request": keys.REGION_REQUEST,
    "region_ack": keys.REGION_REQUEST,
    "region_grant": keys.REGION_GRANT,
    "belief_share": keys.FUSION,
    "auction": keys.AUCTION,
    "estate": keys.SUCCESSION,
    "resync": keys.SUCCESSION,
    "resync_reply": keys.SUCCESSION,
}
BRAIN_MESSAGE_TYPES = typing.get_args(BrainMessage)


@dataclass(frozen=True, kw_only=True)
class AgentConfig(ProcessConfig):
    """Start-up arguments of one agent process: the only thing agents share."""

    uav: int
    beacon_period_s: float = 0.5  # mission seconds between pose beacons
    # at most this many beacons reach an agent per wall second, whatever the team size: a team of K
    # beacons at least (K - 1) / budget wall seconds apart (beacons are all-to-all, K^2 deliveries)
    beacon_budget_per_s: float = 200.0
    neighbour_timeout_s: float = 2.0  # mission seconds after which an unheard neighbour is dropped
    grant_timeout_s: float = 1.0  # mission seconds to wait for the grants of one request round
    loiter_retry_s: float = 2.0  # mission seconds between request retries while loitering
    min_wall_s: float = 0.02  # floor of the beacon and loiter periods in wall seconds
    neighbour_timeout_min_wall_s: float = 0.5  # a loaded host delays beacons: never expire faster
    grant_timeout_min_wall_s: float = 0.25  # a grant round trip through the router on a loaded host
    drain_timeout_s: float = 120.0  # wall seconds the agent waits for `report` after `stop`
    start_timeout_s: float = 120.0  # wall seconds the agent waits for `start`
    timer_poll_s: float = 0.25  # robust: mission seconds between checks of the brain's timers
    warm_up: bool = True  # compile the brain's kernels before reporting ready (once per process)
    flight_time_scale: float = 1.0  # ablation only: 0 makes flights instant, as the lockstep cycle's
    state_dir: Path | None = None  # the crash journal's folder (`uavsearch.agents.journal`); None: none
    takeover_after_s: float = 3.0  # robust: wall seconds a vanished peer has to come back or speak
    # robust: a wall-clock jump this long means this process was frozen; below the session lease
    # (10 s) plus takeover_after_s, so every freeze that can get it declared dead is noticed
    freeze_gap_s: float = 5.0
    monitor_grace_s: float = 2.0  # wall seconds the monitor's token may vanish before the agent stops
    # the kernels' backend in this process (`uavsearch.model.kernels`, same bits either way), set by
    # `run_agent`: numpy keeps numba (about 60 MiB) out of an agent process
    kernels: str = "numpy"
    nice: int = 0  # added to the process's niceness by `run_agent`
    max_start_lag_s: float = 60.0  # a longer lag behind the monitor's `start` means unsynchronised clocks
    # wall seconds between periodic stats: 0.5, and longer for big teams, so that the monitor gets at
    # most `stats_budget_per_s` of them per wall second from the whole team
    stats_budget_per_s: float = 16.0


@dataclass
class _Flight:
    frm: tuple[float, float]
    to: tuple[float, float]
    t0: float  # wall (monotonic)
    duration: float  # wall seconds

    @property
    def heading(self) -> float:
        """The direction of flight, in [0, 2 pi)."""
        return math.atan2(self.to[1] - self.frm[1], self.to[0] - self.frm[0]) % (2 * math.pi)


@dataclass
class _Counters:
    protocol_errors: int = 0
    loiters: int = 0
    grant_timeouts: int = 0
    request_rounds: int = 0
    neighbour_changes: int = 0
    replans: int = 0  # flights ended early because a new record arrived
    extra: dict[str, int] = field(default_factory=dict)


def session_spec(cfg: ProcessConfig) -> SessionSpec:
    """Peer (default): listens on explicit endpoints and connects to the router; client: connects
    only (what a UAV behind a router on another host uses, and every process of a secure mission)."""
    return SessionSpec(
        mode=cfg.mode,  # validated by SessionSpec
        listen=() if cfg.mode == "client" else cfg.listen,
        connect=cfg.connect,
        config_file=cfg.zenoh_config,
        extra=json.loads(cfg.zenoh_extra),
    )


class Agent:
    def __init__(self, cfg: AgentConfig, host: Host = REAL_HOST) -> None:
        self.cfg = cfg
        self.host = host
        self.scene = host.load_scene(cfg)
        self.params = mission_params(self.scene, cfg.params_json)
        if not 0 <= cfg.uav < len(self.scene.starts):
            raise ValueError(f"--uav {cfg.uav}: the scene has UAVs 0..{len(self.scene.starts) - 1}")
        if cfg.speed <= 0:
            raise ValueError("--speed must be positive")
        # this agent's mission clock, on the host's sources: started by the monitor's `start`
        self.clock = host.clock.at_speed(cfg.speed)
        self.profile = host.load_profile(cfg).for_mission(self.params.d_com)
        self.spec = self.scene.mission_spec(self.params)
        self.brain = make_brain(cfg.uav, self.spec, get_method(cfg.method))
        self.sensor = MatchedSensor(self.scene, self.params)  # the only truth reader in the agent
        self.counters = _Counters()
        self.brain_recv: Counter[str] = Counter()  # brain messages that reached the brain, per channel
        self.heard: dict[int, PoseBeacon] = {}  # uav -> its latest beacon
        self.heard_at: dict[int, float] = {}  # uav -> wall time of that beacon
        self.alive_peers: set[int] = set()
        self.flight: _Flight | None = None
        self.started = asyncio.Event()
        self.stopping = asyncio.Event()
        self.report = asyncio.Event()
        self.exit = asyncio.Event()
        self.wake = asyncio.Event()  # region / neighbourhood / records changed (ends a loiter)
        self.learnt = asyncio.Event()  # a record this UAV did not hold was fused (ends a flight)
        self.grants_answered = asyncio.Event()
        self.pending_requests: set[tuple[int, int]] = set()  # (owner, nonce) without a grant yet
        self.bus: Bus | None = None
        self.stop_reason = ""
        self.journal: Journal | None = None
        self.restored = 0  # journal entries this incarnation carried on from (0: a fresh start)
        self.gone_since: dict[int, float] = {}  # robust: peers without token or word -> since (wall)
        self.last_tick: float | None = None  # robust: the succession watchdog's last look (wall)
        self.monitor_gone_since: float | None = None  # wall: the monitor's token vanished
        if cfg.state_dir is not None:
            self._restore(cfg.state_dir / f"uav-{cfg.uav}.jsonl")

    def _restore(self, path: Path) -> None:
        """Carry on from the journal of an earlier incarnation (if any), then keep journalling."""
        old = Journal.load(path)
        if old.entries:
            region = (
                None if old.region_hex is None else tm.region_from_hex(old.region_hex, self.params.grid_size)
            )
            pos, heading = old.pose if old.pose is not None else (None, self.brain.heading)
            self.brain.restore(old.records, region, pos, heading, old.succession)
            self.restored = old.entries
            # robust: it may have been declared dead while it was down; until its peers say, it
            # neither searches nor yields nor adopts (the questions go out once the bus is up)
            self.brain.suspend(0.0, [k for k in range(len(self.scene.starts)) if k != self.cfg.uav])
            log.warning(
                "restored", uav=self.cfg.uav, entries=old.entries, torn=old.torn, records=len(old.records)
            )
        self.journal = Journal(path)
        if not old.entries:
            self.journal.region(tm.region_to_hex(self.brain.region))
            self.journal.pose(self.brain.position, self.brain.heading)

    def warm_up(self) -> None:
        """Exercise the brain's kernels on a throwaway copy before reporting ready: numba loads (or
        compiles) them at first call, which at --speed 50 would otherwise cost tens of mission seconds
        of the first detection phase and skew the start against the lockstep reference."""
        spare = make_brain(self.cfg.uav, self.spec, self.brain.method)
        others = {k: (float(x), float(y)) for k, (x, y) in enumerate(self.spec.starts) if k != self.cfg.uav}
        spare.set_neighbours(others)
        for z in (1, 0):
            s = spare.next_sense()
            if s is None:
                break
            spare.observe(s.cell, z)
        spare.region_requests()
        spare.dsf_flush()
        act = spare.plan()
        if isinstance(act, FlyTo):
            spare.arrived(act.target, act.heading)
            spare.next_sense()

    # -- clocks and kinematics -----------------------------------------------------------------
    def floored_span(self, mission_s: float) -> float:
        """Monotonic seconds for a mission-time span, floored so that timers stay meaningful."""
        return max(self.cfg.min_wall_s, self.clock.span(mission_s))

    def position(self) -> tuple[float, float]:
        f = self.flight
        if f is None:
            return self.brain.position
        a = min(1.0, (self.clock.monotonic() - f.t0) / f.duration) if f.duration > 0 else 1.0
        return (f.frm[0] + a * (f.to[0] - f.frm[0]), f.frm[1] + a * (f.to[1] - f.frm[1]))

    # -- telemetry -------------------------------------------------------------------------------
    def tele(self, event: str, **data: Any) -> None:
        if self.bus is None or self.bus.closed:
            return
        data.setdefault("t", round(self.clock.mission(), 4))
        try:
            self.bus.send_telemetry(Telemetry(src=self.cfg.uav, event=event, data=data))
        except Exception as exc:  # telemetry must never kill the UAV
            log.warning("telemetry_failed", telemetry_event=event, error=str(exc))

    def tele_region(self, cause: dict[str, Any]) -> None:
        self.tele(tm.EV_REGION, region=tm.region_to_hex(self.brain.region), cause=cause)

    # -- sending -----------------------------------------------------------------------------------
    def send_brain(self, msgs: list[Any]) -> None:
        assert self.bus is not None
        for m in msgs:
            ch = CHANNEL_OF_KIND[m.kind]
            try:
                self.bus.send(ch, m, dst=m.dst)
            except ConnectionError:
                return
            body = m.to_wire()
            if isinstance(body.get("h"), bytes):  # an estate share's mask: telemetry carries plain data
                body["h"] = body["h"].hex()
            self.tele(tm.EV_MSG_SENT, kind=m.kind, channel=ch, dst=m.dst, body=body)

    # -- neighbourhood ------------------------------------------------------------------------------
    def refresh_neighbours(self) -> None:
        """N_k: agents heard within the timeout, alive, and within d_com of the current position.

        A neighbour's position is dead-reckoned from its latest beacon (heading and speed), capped at
        one beacon period ahead: beacons from beyond radio range never arrive, and a UAV flying away
        must not stay a neighbour at the last position it was heard from."""
        now = self.clock.monotonic()
        horizon = self.neighbour_horizon()
        me = self.position()
        nb: dict[int, tuple[float, float]] = {}
        heard: list[int] = []  # reachable at all: heard recently and alive, within d_com or not
        for k, b in self.heard.items():
            age = now - self.heard_at[k]
            if age > horizon or k not in self.alive_peers:
                continue
            heard.append(k)
            step = b.speed * min(age, 2 * self.beacon_wall()) * self.cfg.speed
            pos = (
                b.position[0] + step * math.cos(b.heading),
                b.position[1] + step * math.sin(b.heading),
            )
            if math.dist(me, pos) <= self.params.d_com:
                nb[k] = pos
        if set(nb) != set(self.brain.neighbours):
            self.counters.neighbour_changes += 1
            self.wake.set()
        self.brain.set_neighbours(nb, self.clock.mission(), reachable=heard)

    def beacon_wall(self) -> float:
        """Wall seconds between this agent's pose beacons: the mission's period, stretched for big
        teams so that no agent receives more than `beacon_budget_per_s` beacons per wall second."""
        k = len(self.scene.starts)
        return max(self.floored_span(self.cfg.beacon_period_s), (k - 1) / self.cfg.beacon_budget_per_s)

    def neighbour_horizon(self) -> float:
        """Wall seconds an unheard neighbour stays one: the timeout, and never under 3 beacon periods."""
        cfg = self.cfg
        timeout = max(cfg.neighbour_timeout_min_wall_s, self.floored_span(cfg.neighbour_timeout_s))
        return max(timeout, 3 * self.beacon_wall())

    def on_beacon(self, src: int, beacon: PoseBeacon) -> None:
        """A pose beacon: O(1) unless it changes who the neighbours are. Only the sender's standing
        can change with its beacon; when it stays as it was (in range and heard, or out of range),
        the full `refresh_neighbours` waits for this agent's own beacon tick or next message, which
        take up the sender's newer position. With K UAVs that is O(K) work per beacon period, not
        per beacon received."""
        self.heard[src] = beacon
        self.heard_at[src] = self.clock.monotonic()
        brain = self.brain
        near = math.dist(self.position(), beacon.position) <= self.params.d_com
        settled = src in self.alive_peers and src in brain.reachable and (src in brain.neighbours) == near
        if not settled:
            self.refresh_neighbours()

    # -- tasks ---------------------------------------------------------------------------------------
    async def intake(self, sub: Any) -> None:
        async for msg in sub:
            try:
                self.on_received(msg)
            except Exception as exc:  # a bad message must not kill the loop
                log.exception("intake_error", uav=self.cfg.uav)
                self.tele(tm.EV_ERROR, what="intake", detail=f"{type(exc).__name__}: {exc}"[:300])

    def on_received(self, msg: Received) -> None:
        body = msg.body
        self.check_gap()
        if msg.src in self.gone_since:  # it speaks: not gone (a late message restarts the timeout)
            if msg.src in self.alive_peers:
                del self.gone_since[msg.src]
            else:
                self.gone_since[msg.src] = self.clock.monotonic()
        if isinstance(body, PoseBeacon):
            self.on_beacon(msg.src, body)
            self.brain.heard(msg.src, self.clock.mission())
            return
        if not isinstance(body, BRAIN_MESSAGE_TYPES):
            return
        self.brain_recv[msg.channel] += 1  # counted, not reported one by one (the stats carry it)
        self.refresh_neighbours()  # forwards go to the neighbours of now
        try:
            step = self.brain.handle(body, self.clock.mission())
        except ProtocolError as exc:
            self.counters.protocol_errors += 1
            self.tele(tm.EV_ERROR, what="protocol", detail=str(exc)[:300])
            log.warning("protocol_error", uav=self.cfg.uav, error=str(exc))
            step = Step()
        if isinstance(body, RegionGrant):
            self.pending_requests.discard((body.src, body.nonce))
            if not self.pending_requests:
                self.grants_answered.set()
        self.apply(step)

    def apply(self, step: Step) -> None:
        """Act on what the brain did (its events) and send what it returned."""
        for ev in step.events:
            if isinstance(ev, RegionChanged) and ev.cause != "release":  # release leaves R_k as it is
                cause: dict[str, Any] = {"type": ev.cause, "peer": ev.peer, "nonce": ev.nonce, "tid": ev.tid}
                if ev.dead:
                    cause["dead"] = [list(p) for p in ev.dead]
                self.tele_region(cause)
                if self.journal is not None:
                    self.journal.region(tm.region_to_hex(self.brain.region))
                self.wake.set()
            elif isinstance(ev, ProtocolState):
                if self.journal is not None:
                    self.journal.succession(ev.state)
            elif isinstance(ev, Resumed):
                self.tele(tm.EV_STATE, resync=False, life=ev.life, voided=ev.voided)
                log.warning("resumed", uav=self.cfg.uav, life=ev.life, voided=ev.voided)
                self.wake.set()
            elif isinstance(ev, RecordsFused):
                if self.journal is not None:
                    for rec in ev.records:
                        self.journal.record(rec)
                self.wake.set()
                self.learnt.set()
        self.send_brain(list(step.messages))

    async def timers(self) -> None:
        """Robust protocols: run the brain's timers (retransmissions, contact syncs, grant waits)
        at the mission times it asks for, re-checked at least every `timer_poll_s` mission seconds
        because a message handled meanwhile may have brought an earlier deadline."""
        brain = self.brain
        while True:
            self.check_gap()  # woken from a freeze: suspend before retransmitting anything
            now = self.clock.mission()
            nxt = brain.next_deadline()
            wait = self.cfg.timer_poll_s if nxt is None else min(self.cfg.timer_poll_s, max(0.0, nxt - now))
            await asyncio.sleep(self.floored_span(wait))
            nxt = brain.next_deadline()
            if nxt is not None and nxt <= self.clock.mission():
                self.refresh_neighbours()
                self.apply(brain.on_timer(self.clock.mission()))

    # -- succession (robust) ------------------------------------------------------------------------
    def check_gap(self) -> None:
        """A wall-clock jump longer than `freeze_gap_s` since the watchdog last looked: this process
        was frozen (SIGSTOP, a suspended VM), perhaps past its session lease, and the team may have
        declared it dead meanwhile. It suspends before it acts on anything it received."""
        if self.last_tick is None or not self.brain.robust:
            return
        now = self.clock.monotonic()
        gap = now - self.last_tick
        self.last_tick = now
        if gap > self.cfg.freeze_gap_s:
            log.warning("woke_after_gap", uav=self.cfg.uav, gap_s=round(gap, 3))
            self.tele(tm.EV_STATE, resync=True, reason=f"clock jumped {gap:.1f}s (frozen)")
            if self.bus is not None:
                self.bus.redeclare_alive()
            for k in range(len(self.scene.starts)):  # we were away, not they: they get the full timeout
                if k != self.cfg.uav:
                    self.gone_since[k] = now
            if self.monitor_gone_since is not None:
                self.monitor_gone_since = now
            self.suspend()

    def suspend(self) -> None:
        peers = [k for k in range(len(self.scene.starts)) if k != self.cfg.uav]
        self.apply(self.brain.suspend(self.clock.mission(), peers))

    async def succession(self) -> None:
        """Robust: the watchdog (freezes) and the judge of peers gone for good."""
        self.last_tick = self.clock.monotonic()
        if self.restored:  # carried on from a journal: the team may have declared it dead meanwhile
            self.tele(tm.EV_STATE, resync=True, reason="restarted from its journal")
            self.suspend()
        for k in range(len(self.scene.starts)):
            if k != self.cfg.uav and k not in self.alive_peers:
                self.gone_since.setdefault(k, self.clock.monotonic())  # never seen since this start
        while True:
            await asyncio.sleep(0.1)
            self.check_gap()
            now = self.clock.monotonic()
            for peer, since in sorted(self.gone_since.items()):
                if now - since >= self.cfg.takeover_after_s and peer not in self.brain.gone:
                    log.warning("declared_dead", uav=self.cfg.uav, peer=peer, after_s=round(now - since, 3))
                    self.tele(tm.EV_STATE, declared_dead=peer)
                    self.refresh_neighbours()
                    self.apply(self.brain.declare_dead(peer, self.clock.mission()))

    def check_monitor(self) -> None:
        since = self.monitor_gone_since
        if since is None or self.exit.is_set() or self.clock.monotonic() - since < self.cfg.monitor_grace_s:
            return
        log.warning("monitor_lost", uav=self.cfg.uav)
        self.stop_reason = "monitor lost"
        self.stopping.set()
        self.report.set()
        self.exit.set()

    async def beacon(self) -> None:
        assert self.bus is not None
        while True:
            self.check_monitor()
            pos = self.position()
            f = self.flight
            heading = f.heading if f else self.brain.heading
            speed = self.params.v_max if f else 0.0
            try:
                self.bus.send(
                    keys.POSE,
                    PoseBeacon(src=self.cfg.uav, position=pos, heading=heading % (2 * math.pi), speed=speed),
                )
            except ConnectionError:
                return
            self.refresh_neighbours()  # expire the unheard, take up the neighbours' newer positions
            await asyncio.sleep(self.beacon_wall())

    async def liveliness(self, q: asyncio.Queue[tuple[int, bool]]) -> None:
        while True:
            uav, alive = await q.get()
            if uav == tm.MONITOR_ID and not alive and self.report.is_set():
                self.exit.set()  # the monitor finished before its `exit` reached us
                continue
            if uav == tm.MONITOR_ID and not alive and self.started.is_set():
                # the monitor may be gone (crashed host, Ctrl-C on it): unless its token comes back
                # within `monitor_grace_s` (this process was frozen, a link blinked), nobody will
                # stop or read us
                self.monitor_gone_since = self.clock.monotonic()
                continue
            if uav == tm.MONITOR_ID and alive:
                self.monitor_gone_since = None
                continue
            if uav == self.cfg.uav or uav >= len(self.scene.starts):
                continue
            if alive:
                self.alive_peers.add(uav)
                self.gone_since.pop(uav, None)
                if self.started.is_set():
                    self.apply(self.brain.peer_back(uav, self.clock.mission()))
            else:
                self.alive_peers.discard(uav)
                self.gone_since.setdefault(uav, self.clock.monotonic())
                self.heard.pop(uav, None)
                self.heard_at.pop(uav, None)
                self.refresh_neighbours()

    async def control(self, sub: Any) -> None:
        async for msg in sub:
            body = msg.body
            if not isinstance(body, Control) or msg.src != tm.MONITOR_ID:
                continue
            if body.dst is not None and body.dst != self.cfg.uav:
                continue
            if body.command == tm.CMD_START and not self.started.is_set():
                # a restarted agent joins a running mission: its clock starts at the mission's time
                elapsed = float(body.args.get("mission_t", 0.0)) if self.restored else 0.0
                self.clock.start(elapsed, self.start_lag(body.args))
                self.started.set()
                self.tele(tm.EV_STARTED)
            elif body.command == tm.CMD_START:
                self.tele(tm.EV_STARTED)  # the monitor missed our first answer
            elif body.command == tm.CMD_STOP:
                self.stop_reason = str(body.args.get("reason", ""))
                self.stopping.set()
            elif body.command == tm.CMD_REPORT:
                self.stopping.set()
                self.report.set()
            elif body.command == tm.CMD_EXIT:
                self.exit.set()

    def start_lag(self, args: dict[str, Any]) -> float:
        """Wall seconds since the monitor started the mission (the `start` carries its wall time), so
        that every agent's mission clock reads the same: on a loaded host an agent may take the
        command seconds after another, which at --speed 20 would skew its clock by a minute of
        mission time and put its telemetry out of order with the team's. 0 when the clocks cannot
        be compared (no wall time sent, or a lag that is negative or over `max_start_lag_s`)."""
        sent = args.get("wall")
        if not isinstance(sent, (int, float)):
            return 0.0
        lag = self.clock.wall() - float(sent)
        return lag if 0.0 <= lag <= self.cfg.max_start_lag_s else 0.0

    async def stats(self) -> None:
        period = max(0.5, len(self.scene.starts) / self.cfg.stats_budget_per_s)
        while True:
            await asyncio.sleep(period)
            self.tele(tm.EV_STATS, **self.snapshot())

    def snapshot(self) -> dict[str, Any]:
        assert self.bus is not None
        return {
            "counters": self.bus.counters(),
            "brain": asdict(self.brain.stats),
            "agent": asdict(self.counters),
            "brain_recv": dict(self.brain_recv),
            "pos": list(self.position()),
        }

    async def sense_phase(self) -> None:
        """Detection (section 5.1): candidates one at a time in non-increasing p P_D. `next_sense`
        commits the action (the brain will not yield that cell while it is under the sensor); the
        outcome arrives tau_s/speed wall seconds later and is fused at once."""
        brain = self.brain
        while (s := brain.next_sense()) is not None:
            await asyncio.sleep(self.params.tau_s / self.cfg.speed)
            self.check_gap()
            z = self.sensor.sense(self.cfg.uav, s.cell, brain.position)
            rec = brain.observe(s.cell, z)
            if self.journal is not None:
                self.journal.record(rec)
            self.tele(
                tm.EV_SENSE,
                cell=list(s.cell),
                z=int(z),
                attempt=s.attempt,
                seq=rec.seq,
                pos=list(brain.position),
            )

    async def negotiate(self) -> None:
        """Region requests of this cycle, then wait (bounded) for their grants, as the lockstep
        cycle adopts before planning."""
        step = self.brain.request_regions(self.clock.mission())
        reqs = [m for m in step.messages if isinstance(m, RegionRequest)]
        if not reqs:
            self.apply(step)
            return
        self.counters.request_rounds += 1
        self.pending_requests = {(r.dst, r.nonce) for r in reqs}
        self.grants_answered.clear()
        self.apply(step)
        # robust rounds close in the brain at grant_timeout_s (later offers are refused): wait as long
        wait_s = self.params.grant_timeout_s if self.brain.robust else self.cfg.grant_timeout_s
        try:
            await asyncio.wait_for(
                self.grants_answered.wait(), max(self.cfg.grant_timeout_min_wall_s, self.floored_span(wait_s))
            )
        except TimeoutError:
            self.counters.grant_timeouts += 1
        self.pending_requests.clear()

    async def search(self) -> None:
        brain = self.brain
        loitering = False
        while True:
            await self.sense_phase()
            self.refresh_neighbours()
            self.apply(brain.flush(self.clock.mission()))
            self.wake.clear()
            await self.negotiate()
            act = brain.plan()
            if isinstance(act, FlyTo):
                if loitering:
                    loitering = False
                    self.tele(tm.EV_STATE, loiter=False, reason="")
                frm = brain.position
                self.tele(
                    tm.EV_MOVE,
                    frm=list(frm),
                    to=list(act.target),
                    heading=act.heading,
                    distance=act.distance,
                )
                await self.fly(act)
                continue
            if not loitering:
                loitering = True
                self.counters.loiters += 1
                self.tele(tm.EV_STATE, loiter=True, reason=act.reason)
            try:
                await asyncio.wait_for(self.wake.wait(), self.floored_span(self.cfg.loiter_retry_s))
                # debounce: a burst of wake-ups (records, beacons) retries once, so a loitering UAV
                # sends at most one request round per min_wall_s
                await asyncio.sleep(self.cfg.min_wall_s)
            except TimeoutError:
                pass

    async def fly(self, act: FlyTo) -> None:
        """Straight-line flight to the waypoint, `distance/(v_max*speed)` wall seconds. The search is
        event-driven: when a record that this UAV did not hold arrives during the flight (a
        neighbour's positive, records returned with a grant), the UAV plans again with the new
        belief; if the plan changed, the flight ends where the UAV is, and a new detection phase
        starts there (a plan that still leads to the same waypoint flies on)."""
        frm = self.brain.position
        duration = self.cfg.flight_time_scale * act.distance / (self.params.v_max * self.cfg.speed)
        t0 = self.clock.monotonic()
        self.flight = _Flight(frm, act.target, t0, duration)
        while True:
            self.learnt.clear()
            left = duration - (self.clock.monotonic() - t0)
            try:
                await asyncio.wait_for(self.learnt.wait(), max(0.0, left))
            except TimeoutError:
                self.flight = None
                self._arrived(act.target, act.heading)
                self.tele(tm.EV_ARRIVE, pos=list(act.target))
                return
            again = self.brain.plan()  # from the flight's start, with what was just learnt
            if not (isinstance(again, FlyTo) and again.target == act.target):
                break
        pos = self.position()
        heading = self.flight.heading
        self.flight = None
        self._arrived(pos, heading)
        self.counters.replans += 1
        short = math.dist(pos, act.target)
        self.tele(tm.EV_ARRIVE, pos=list(pos), aborted=True, short=round(short, 6))

    def _arrived(self, position: tuple[float, float], heading: float) -> None:
        self.brain.arrived(position, heading)
        if self.journal is not None:
            self.journal.pose(position, heading)

    async def drain(self) -> None:
        """After `stop`: no more sensing or flying, but records keep flooding (DSF sessions at the
        current pose) until the monitor asks for the report."""
        while not self.report.is_set():
            self.refresh_neighbours()
            self.apply(self.brain.flush(self.clock.mission()))
            try:
                await asyncio.wait_for(self.report.wait(), self.floored_span(self.cfg.beacon_period_s))
            except TimeoutError:
                pass

    # -- lifecycle ---------------------------------------------------------------------------------
    async def run(self) -> int:
        """The agent's life: ready, start, search until `stop`, drain, final report, exit; the exit
        code (0 done, 1 crashed, 3 never started, 4 no `report` after `stop`, 130 cancelled)."""
        cfg = self.cfg
        if cfg.warm_up:
            self.warm_up()
        session = self._open_session()
        tasks: list[asyncio.Task[Any]] = []
        rc = 0
        try:
            bus = Bus(
                session,
                mission=cfg.mission,
                me=cfg.uav,
                profile=self.profile,
                position=self.position,
                clock=self.clock,
                epoch=self.host.epoch,
                key=cfg.key,
            )
            async with bus:
                self.bus = bus
                tasks += self._start_tasks(bus)
                if not await self._await_start():
                    return 3
                self.tele_region({"type": "initial"})
                tasks.append(asyncio.create_task(self.stats(), name="stats"))
                if self.brain.robust:
                    tasks.append(asyncio.create_task(self.timers(), name="timers"))
                    tasks.append(asyncio.create_task(self.succession(), name="succession"))
                await self._search_until_stopped()
                rc = await self._drain_and_report()
        except asyncio.CancelledError:
            rc = 130
        except Exception as exc:
            log.exception("agent_failed", uav=cfg.uav)
            self.tele(tm.EV_ERROR, what="crash", detail=f"{type(exc).__name__}: {exc}"[:300])
            rc = 1
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            if self.bus is not None:
                self.bus.close()
            close_session(session)
        return rc

    async def _settle_resync(self, timeout_s: float = 10.0) -> None:
        """A suspended UAV reports its region only once it knows whether it is still its own (or
        after `timeout_s` wall seconds, saying so)."""
        deadline = self.clock.monotonic() + timeout_s
        while self.brain.suspended and self.clock.monotonic() < deadline:
            self.refresh_neighbours()
            self.apply(self.brain.on_timer(self.clock.mission()))
            await asyncio.sleep(0.05)
        if self.brain.suspended:
            log.warning("report_while_suspended", uav=self.cfg.uav)

    def _open_session(self) -> Any:
        if self.host.open_session is not None:
            return self.host.open_session()
        cfg = self.cfg
        return open_session(session_spec(cfg))

    def _start_tasks(self, bus: Bus) -> list[asyncio.Task[Any]]:
        """Subscriptions, liveliness and the tasks that run from before the start to the exit."""
        sub = bus.subscribe(list(keys.AGENT_CHANNELS), maxsize=4096)
        ctl = bus.subscribe([keys.CONTROL], maxsize=64)
        alive_q = bus.watch_alive()
        bus.declare_alive()
        return [
            asyncio.create_task(self.intake(sub), name="intake"),
            asyncio.create_task(self.control(ctl), name="control"),
            asyncio.create_task(self.liveliness(alive_q), name="liveliness"),
            asyncio.create_task(self.beacon(), name="beacon"),
        ]

    async def _await_start(self) -> bool:
        """Announce `ready` until the monitor's `start` arrives; False after `start_timeout_s`."""
        cfg = self.cfg
        ready = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "position": list(self.brain.position),
            "heading": self.brain.heading,
            "method": cfg.method,
            "profile": self.profile.name,
            "netns": _netns_id(),
            "restored": self.restored,
            # wall seconds from the start of the process (None on a simulated clock)
            "startup_s": round(_STARTUP.wall_s(), 3) if self.host is REAL_HOST else None,
            "region": tm.region_to_hex(self.brain.region),
        }
        deadline = self.clock.monotonic() + cfg.start_timeout_s
        while not self.started.is_set():
            if self.clock.monotonic() > deadline:
                log.error("no_start", uav=cfg.uav, timeout_s=cfg.start_timeout_s)
                return False
            self.tele(tm.EV_READY, **ready)
            try:
                await asyncio.wait_for(self.started.wait(), 0.25)
            except TimeoutError:
                pass
        return True

    async def _search_until_stopped(self) -> None:
        """Search until the `stop` command (a search error is raised)."""
        search = asyncio.create_task(self.search(), name="search")
        stop = asyncio.create_task(self.stopping.wait())
        await asyncio.wait({search, stop}, return_when=asyncio.FIRST_COMPLETED)
        if search.done() and not stop.done():
            search.result()  # the search loop never returns: re-raise its error
        search.cancel()
        f = self.flight
        if f is not None:  # stopped mid-flight: the quiescence is spent where the UAV is
            pos = self.position()
            self.flight = None
            self.brain.arrived(pos, f.heading)

    async def _drain_and_report(self) -> int:
        """Drain until `report`, send the final report, wait for `exit`; 4 if no `report` came."""
        cfg = self.cfg
        rc = 0
        try:
            await asyncio.wait_for(self.drain(), cfg.drain_timeout_s)
        except TimeoutError:
            log.warning("no_report", uav=cfg.uav)
            rc = 4
        await self._settle_resync()
        final = self.snapshot()
        final.update(
            rss_mb_max=peak_rss_mb() if self.host is REAL_HOST else None,  # one process runs them all
            region=tm.region_to_hex(self.brain.region),
            dsf_records=sorted([list(k) for k in self.brain.dsf.records]),
            stop_reason=self.stop_reason,
        )
        self.tele(tm.EV_FINAL, **final)
        try:
            await asyncio.wait_for(self.exit.wait(), 10.0)
        except TimeoutError:
            log.warning("no_exit", uav=cfg.uav)
        return rc


_STARTUP = Stopwatch()  # made at the import of this module: the agent's start-up begins about here


def peak_rss_mb() -> float:
    """This process's peak resident set size in MiB: Linux's VmHWM (the high-water mark of this
    program's own memory). Not `ru_maxrss`, which Linux carries across exec from the process that
    forked it: an agent started by a big parent (a benchmark, a test runner) would report the
    parent's size. `ru_maxrss` (KiB) only where /proc is missing."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024, 1)
    except (OSError, ValueError, IndexError):
        pass
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def _netns_id() -> int | None:
    """The inode of this process's network namespace (distinct per virtual host of the test bed)."""
    try:
        return os.stat("/proc/self/ns/net").st_ino
    except OSError:
        return None


def run_agent(cfg: AgentConfig) -> int:
    """Run one agent to completion in this process (SIGINT/SIGTERM end it cleanly)."""
    die_with_parent()
    kernels.set_backend(cfg.kernels)
    if cfg.nice:
        os.nice(cfg.nice)
    agent = Agent(cfg)

    async def main() -> int:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)  # type: ignore[union-attr]
        try:
            return await agent.run()
        except asyncio.CancelledError:
            return 130

    return asyncio.run(main())
