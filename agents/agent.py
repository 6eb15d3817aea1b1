"""One UAV as one OS process: an unchanged core `Brain` (`uavsearch.brain`) driven asynchronously
over Zenoh (`uavsearch.transport.bus`), or on a virtual clock (`uavsearch.agents.simulate`).

The agent is a host: it wires sans-IO pieces to the Bus and the brain — the neighbourhood
(`uavsearch.agents.neighbourhood`), the watch over the peers' liveliness and silence
(`uavsearch.agents.peer_watch`) and the flight (`uavsearch.agents.flight`) — and runs these tasks on
one asyncio loop:
- `search`: Algorithm 3 per UAV (`uavsearch.agents.search`): detection phase, DSF session start,
  region requests, plan, fly or loiter;
- `intake`: every brain message as it arrives — also while sensing or flying — handed to
  `Brain.handle`; the agent acts on the events of the returned `Step` (region changed, records
  fused) and sends its messages (DSF forwards, grants, acknowledgements);
- `beacon`: pose beacons, and the neighbour set N_k (beacons heard recently within d_com,
  dead-reckoned; departures from Zenoh liveliness) refreshed at every beacon sent or received;
- `timers` and `succession` (robust protocols, `uavsearch.agents.robust`): the brain's
  retransmission and grant-wait deadlines; peers gone for good declared dead; this UAV suspended
  when it was restarted from its journal or frozen;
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
import typing
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import structlog

from uavsearch.brain import (
    FlyTo,
    MissionSpec,
    RecordsFused,
    RegionChanged,
    Resumed,
    Step,
    TeamStop,
    make_brain,
)
from uavsearch.methods import MethodSpec, get_method
from uavsearch.model import kernels
from uavsearch.protocols.messages import BrainMessage, CoverageGossip, EstateShare, RegionGrant
from uavsearch.protocols.region import ProtocolError
from uavsearch.sim.scenes import MatchedSensor
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus, Received, Subscription
from uavsearch.transport.clock import process_cpu_s
from uavsearch.transport.process import die_with_parent
from uavsearch.transport.session import SessionSpec, close_session, open_session
from uavsearch.transport.wire_kinds import Hello, PoseBeacon

from . import telemetry as tm
from .beacons import beacon_loop, motion_beacon
from .config import REAL_HOST, AgentConfig, Host, ProcessConfig, mission_params
from .control_plane import obey_control, ready_data, watch_liveliness
from .journal import Journal, carry_on
from .neighbourhood import Neighbourhood
from .outbox import Outbox
from .peer_watch import PeerWatch
from .robust import RobustDriver
from .search import SearchLoop
from .standalone import Summary, TeamStart, linger, self_start, summary_path
from .waits import wait_for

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
    "coverage": keys.COVERAGE,
}
BRAIN_MESSAGE_TYPES = typing.get_args(BrainMessage)


@dataclass
class _Counters:
    protocol_errors: int = 0
    loiters: int = 0
    grant_timeouts: int = 0
    request_rounds: int = 0
    neighbour_changes: int = 0
    replans: int = 0  # flights ended early because a new record arrived
    extra: dict[str, int] = field(default_factory=dict)


def warm_up(uav: int, spec: MissionSpec, method: MethodSpec) -> None:
    """Exercise a brain's kernels on a throwaway one before reporting ready: numba loads (or
    compiles) them at first call, which at --speed 50 would otherwise cost tens of mission seconds
    of the first detection phase and skew the start against the lockstep reference."""
    spare = make_brain(uav, spec, method)
    others = {k: (float(x), float(y)) for k, (x, y) in enumerate(spec.starts) if k != uav}
    spare.set_neighbours(others)
    for z in (1, 0):
        s = spare.next_sense()
        if s is None:
            break
        spare.observe(s.cell, z)
    spare.request_regions(0.0)
    spare.flush(0.0)
    act = spare.plan()
    if isinstance(act, FlyTo):
        spare.arrived(act.target, act.heading)
        spare.next_sense()


def incarnation_epoch(now_ns: int, last: int | None, journal: Journal | None) -> int:
    """This incarnation's Bus epoch: the time of day in ns (`now_ns`; or the host's), and always
    newer than the last incarnation's (`last`, from the journal), so that a clock stepped back cannot
    make a restarted UAV's traffic look stale; journalled for the next one."""
    epoch = now_ns if last is None else max(now_ns, last + 1)
    if journal is not None:
        journal.epoch(epoch)
    return epoch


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


def _check_config(cfg: AgentConfig, team_size: int) -> None:
    if not 0 <= cfg.uav < team_size:
        raise ValueError(f"--uav {cfg.uav}: the scene has UAVs 0..{team_size - 1}")
    if cfg.speed <= 0:
        raise ValueError("--speed must be positive")
    for name in ("beacon_period_s", "neighbour_refresh_s", "drain_period_s"):
        if not getattr(cfg, name) > 0:
            raise ValueError(f"{name} must be positive, got {getattr(cfg, name)!r}")


class Agent:
    """One UAV's host (see the module docstring): its brain, its Bus and its tasks; `run` is its life."""

    def __init__(self, cfg: AgentConfig, host: Host = REAL_HOST) -> None:
        self.cfg = cfg
        self.host = host
        self.scene = host.load_scene(cfg)
        self.params = mission_params(self.scene, cfg.params_json)
        _check_config(cfg, len(self.scene.starts))
        # this agent's mission clock, on the host's sources: started by the monitor's `start`
        self.clock = host.clock.at_speed(cfg.speed)
        self.profile = host.load_profile(cfg).for_mission(self.params.d_com)
        self.spec = self.scene.mission_spec(self.params)
        self.brain = make_brain(cfg.uav, self.spec, get_method(cfg.method))
        self.counters = _Counters()
        self.brain_recv: Counter[str] = Counter()  # brain messages that reached the brain, per channel
        self.peers = [k for k in range(len(self.scene.starts)) if k != cfg.uav]
        # this agent's beacon period: the mission's, stretched for big teams so that no agent
        # receives more than `beacon_budget_per_s` beacons per wall second
        self.beacon_gap = len(self.peers) / cfg.beacon_budget_per_s  # wall s at least between two beacons
        self.beacon_s = max(self.floored_span(cfg.beacon_period_s), self.beacon_gap)
        self.tick_s = min(self.beacon_s, max(self.floored_span(cfg.neighbour_refresh_s), self.beacon_gap))
        # an unheard neighbour stays one for the timeout, and never under 3 beacon periods
        timeout = max(cfg.neighbour_timeout_min_wall_s, self.floored_span(cfg.neighbour_timeout_s))
        horizon = max(timeout, 3 * self.beacon_s)
        self.hood = Neighbourhood(self.params.d_com, cfg.speed, self.beacon_s, horizon)
        self.watch = PeerWatch(self.peers, cfg.takeover_after_s, cfg.freeze_gap_s, cfg.monitor_grace_s)
        sensor = MatchedSensor(self.scene, self.params)
        self.search = SearchLoop(self, self.brain, cfg, self.params, self.clock, sensor, self.counters)
        self.robust = RobustDriver(self, self.brain, cfg, self.clock, self.watch)
        self.started = asyncio.Event()
        self.stopping = asyncio.Event()
        self.report = asyncio.Event()
        self.exit = asyncio.Event()
        self.bus: Bus | None = None
        self.stop_reason = ""
        self.journal: Journal | None = None
        self.restored = 0  # journal entries this incarnation carried on from (0: a fresh start)
        self.last_epoch: int | None = None  # the last incarnation's Bus epoch (from the journal)
        if cfg.state_dir is not None:
            path = cfg.state_dir / f"uav-{cfg.uav}.jsonl"
            self.journal, self.restored, self.last_epoch = carry_on(
                self.brain, path, self.params.grid_size, self.peers, cfg.journal_fsync
            )
            self.search.journal = self.journal
        # a team that needs nobody: it assembles by itself, and each agent keeps its own summary
        self.team_start = TeamStart(self) if cfg.self_start else None
        self.summary: Summary | None = None
        if cfg.summary and cfg.state_dir is not None:
            self.summary = Summary(summary_path(cfg.state_dir, cfg.uav), cfg.uav)
        self.monitor_alive = False  # the monitor's liveliness token is there
        self.intake: Subscription | None = None  # the brain and pose channels, handled by `take`
        self.outbox = Outbox(self, cfg.telemetry_batch)
        self.pose_sent = -math.inf  # monotonic time of the last pose beacon
        self.pose_pending: asyncio.TimerHandle | None = None  # a motion beacon the budget deferred

    # -- clocks and kinematics -----------------------------------------------------------------
    def floored_span(self, mission_s: float) -> float:
        """Monotonic seconds for a mission-time span, floored so that timers stay meaningful."""
        return max(self.cfg.min_wall_s, self.clock.span(mission_s))

    def position(self) -> tuple[float, float]:
        return self.search.position()

    # -- telemetry -------------------------------------------------------------------------------
    def tele(self, event: str, **data: Any) -> None:
        """One telemetry event to the monitor (`uavsearch.agents.outbox`: a cycle's sense, move and
        arrive events go as one batch)."""
        self.outbox.put(event, data)

    def flush_telemetry(self) -> None:
        """The detection phase ended: its batch goes now."""
        self.outbox.flush()

    def tele_region(self, cause: dict[str, Any]) -> None:
        self.tele(tm.EV_REGION, region=tm.region_to_hex(self.brain.region), cause=cause)

    # -- sending -----------------------------------------------------------------------------------
    def send_brain(self, msgs: list[Any]) -> None:
        assert self.bus is not None
        for m in msgs:
            ch = CHANNEL_OF_KIND[m.kind]
            try:
                self.bus.send(ch, m, dst=None if m.broadcast else m.dst)
            except ConnectionError:
                return
            if self.host.observer is not None:
                self.host.observer.sent(self, m)
            body = m.to_wire()
            if m.kind in BYTES_KINDS:  # telemetry carries plain data: bytes as hex
                body = _plain(body)
            self.tele(tm.EV_MSG_SENT, kind=m.kind, channel=ch, dst=m.dst, body=body)

    # -- neighbourhood ------------------------------------------------------------------------------
    def refresh_neighbours(self) -> None:
        """N_k (`uavsearch.agents.neighbourhood`) at the current position, told to the brain."""
        n = self.hood.current(self.clock.monotonic(), self.position(), self.watch.alive)
        if set(n.near) != set(self.brain.neighbours):
            self.counters.neighbour_changes += 1
            self.search.wake.set()
        self.brain.set_neighbours(n.near, self.clock.mission(), reachable=n.reachable)
        self.robust.arm()  # a peer that entered the set gets a contact sync

    def on_beacon(self, src: int, beacon: PoseBeacon) -> None:
        """A pose beacon: O(1) unless it changes who the neighbours are (`Neighbourhood.moves`)."""
        self.hood.beacon(src, beacon, self.clock.monotonic())
        brain = self.brain
        if self.hood.moves(src, beacon, self.position(), self.watch.alive, brain.neighbours, brain.reachable):
            self.refresh_neighbours()

    # -- tasks ---------------------------------------------------------------------------------------
    def take(self, msg: Received) -> None:
        """One message of the agent's subscription (its handler: `Subscription.handle`)."""
        try:
            self.on_received(msg)
        except Exception as exc:  # a bad message must not kill the loop
            log.exception("intake_error", uav=self.cfg.uav)
            self.tele(tm.EV_ERROR, what="intake", detail=f"{type(exc).__name__}: {exc}"[:300])

    def on_received(self, msg: Received) -> None:
        body = msg.body
        self.check_gap()
        self.watch.spoke(msg.src, self.clock.monotonic())
        if isinstance(body, PoseBeacon):
            self.on_beacon(msg.src, body)
            told = self.brain.heard(msg.src, self.clock.mission())
            if told.messages:  # it holds the sender dead: a dead notice
                self.apply(told)
            self.robust.arm()  # its retry budgets may have been renewed
            return
        if isinstance(body, Hello):
            if self.team_start is not None:
                self.team_start.hear(msg.src, body)
            return
        if not isinstance(body, BRAIN_MESSAGE_TYPES):
            return
        if self.restored and not self.started.is_set():
            # a restarted UAV takes brain messages only once it knows the mission's time (its Bus
            # then refuses what was sent to its earlier incarnation): peers send again what matters
            self.counters.extra["before_start"] = self.counters.extra.get("before_start", 0) + 1
            return
        self.brain_recv[msg.channel] += 1  # counted, not reported one by one (the stats carry it)
        self.refresh_neighbours()  # forwards go to the neighbours of now
        if self.host.observer is not None:
            self.host.observer.handling(self, msg)
        try:
            step = self.brain.handle(body, self.clock.mission())
        except ProtocolError as exc:
            self.counters.protocol_errors += 1
            self.tele(tm.EV_ERROR, what="protocol", detail=str(exc)[:300])
            log.warning("protocol_error", uav=self.cfg.uav, error=str(exc))
            step = Step()
        if isinstance(body, RegionGrant):
            self.search.granted(body.src, body.nonce)
        self.apply(step)

    def apply(self, step: Step) -> None:
        """Act on what the brain did (its events) and send what it returned."""
        for ev in step.notices:
            if self.journal is not None:
                self.journal.note(ev, lambda: self.brain.region)
            if isinstance(ev, RegionChanged) and ev.cause != "release":  # release leaves R_k as it is
                self.tele_region(tm.region_cause(ev))
                self.search.wake.set()
            elif isinstance(ev, Resumed):
                self.tele(tm.EV_RESUMED, life=ev.life, voided=ev.voided)
                log.warning("resumed", uav=self.cfg.uav, life=ev.life, voided=ev.voided)
                self.search.wake.set()
                self.robust.resumed.set()
            elif isinstance(ev, RecordsFused):
                self.search.wake.set()
                self.search.learnt.set()
            elif isinstance(ev, TeamStop):  # local termination: the team decided (here or heard)
                self.tele(tm.EV_TEAM_STOP, by=ev.by, at=ev.at, estimate=round(ev.estimate, 6))
                self.stop_reason = f"team decision (UAV {ev.by} at {ev.at:.1f} mission s)"
                self.stopping.set()
        self.send_brain(list(step.messages))
        self.robust.arm()
        if self.host.observer is not None:
            self.host.observer.stepped(self)

    # -- the robust side (`uavsearch.agents.robust`) --------------------------------------------------
    def check_gap(self) -> None:
        self.robust.check_gap()

    def redeclare_alive(self) -> None:
        if self.bus is not None:
            self.bus.redeclare_alive()

    def check_monitor(self) -> None:
        if self.exit.is_set() or not self.watch.monitor_lost(self.clock.monotonic()):
            return
        if self.brain.termination is not None:  # the team ends its mission by itself: it carries on
            return
        log.warning("monitor_lost", uav=self.cfg.uav)
        self.stop_reason = "monitor lost"
        self.stopping.set()
        self.report.set()
        self.exit.set()

    def motion_changed(self) -> None:
        """A flight started or ended: a pose beacon at once (`uavsearch.agents.beacons`)."""
        motion_beacon(self)

    async def beacon(self) -> None:
        await beacon_loop(self)

    async def liveliness(self, q: asyncio.Queue[tuple[int, bool]]) -> None:
        await watch_liveliness(self, q)

    async def control(self, sub: Any) -> None:
        await obey_control(self, sub)

    async def stats(self) -> None:
        cfg = self.cfg
        team = len(self.scene.starts) / cfg.stats_budget_per_s
        period = max(self.clock.span(cfg.stats_period_s), cfg.stats_min_period_s, team)
        while True:
            await asyncio.sleep(period)
            self.tele(tm.EV_STATS, **self.snapshot())
            if self.summary is not None:
                self.summary.write(self, final=False)

    def snapshot(self) -> dict[str, Any]:
        assert self.bus is not None
        out = {
            "counters": self.bus.counters(),
            "brain": flat_asdict(self.brain.stats),
            "agent": flat_asdict(self.counters),
            "brain_recv": dict(self.brain_recv),
            "pos": list(self.position()),
        }
        if self.cfg.belief_telemetry:  # the view's: the belief map, the region messages the shim dropped
            out["belief"], out["belief_shape"] = tm.belief_to_hex(self.brain.belief, self.params.clip)
            if drops := self.bus.take_drops():
                out["drops"] = [list(d) for d in drops]
        return out

    # -- lifecycle ---------------------------------------------------------------------------------
    async def run(self) -> int:
        """The agent's life: ready, start, search until `stop`, drain, final report, exit; the exit
        code (0 done, 1 crashed, 3 never started, 4 no `report` after `stop`, 130 cancelled)."""
        cfg = self.cfg
        if cfg.warm_up:
            warm_up(cfg.uav, self.spec, self.brain.method)
        opener = self.host.open_session or (lambda: open_session(session_spec(cfg)))
        session = opener()
        try:
            bus = Bus(
                session,
                mission=cfg.mission,
                me=cfg.uav,
                profile=self.profile,
                position=self.position,
                clock=self.clock,
                epoch=incarnation_epoch(
                    self.host.epoch if self.host.epoch is not None else self.clock.wall_ns(),
                    self.last_epoch,
                    self.journal,
                ),
                key=cfg.key,
            )
            async with bus, asyncio.TaskGroup() as tasks:
                self.bus = bus
                rc = await self._live(bus, tasks)
        except asyncio.CancelledError:
            rc = 130
        except Exception as exc:
            log.exception("agent_failed", uav=cfg.uav)
            err = _first_error(exc)
            self.tele(tm.EV_ERROR, what="crash", detail=f"{type(err).__name__}: {err}"[:300])
            rc = 1
        finally:
            if self.bus is not None:
                self.bus.close()
            close_session(session)
        return rc

    async def _live(self, bus: Bus, tasks: asyncio.TaskGroup) -> int:
        """Ready, start, search until `stop`, drain, final report, exit. Every task of the agent
        belongs to `tasks`: one that fails ends the agent (the group cancels the others and raises
        its error), and they all end with it."""
        daemons = self._start_tasks(bus, tasks)
        try:
            started = await (
                self._await_start() if self.team_start is None else self_start(self, ready_data(self))
            )
            if not started:
                return 3
            if self.summary is not None:
                self.summary.write(self, final=False)
            self.tele_region({"type": "initial"})
            daemons.append(tasks.create_task(self.stats(), name="stats"))
            if self.brain.robust or self.brain.termination is not None:  # retransmissions, gossip
                daemons.append(tasks.create_task(self.robust.timers(), name="timers"))
            if self.brain.robust:
                daemons.append(
                    tasks.create_task(self.robust.succession(self.restored > 0), name="succession")
                )
            await self._search_until_stopped(tasks)
            if self.brain.termination is not None:  # nobody may ask for the report: leave by itself
                daemons.append(tasks.create_task(linger(self), name="linger"))
            return await self._drain_and_report()
        finally:
            if self.intake is not None:
                self.intake.stop_handling()
            for t in daemons:
                t.cancel()

    def _start_tasks(self, bus: Bus, tasks: asyncio.TaskGroup) -> list[asyncio.Task[None]]:
        """Subscriptions, liveliness and the tasks that run from before the start to the exit."""
        channels = list(keys.AGENT_PUT_CHANNELS if self.team_start is not None else keys.AGENT_CHANNELS)
        self.intake = bus.subscribe(channels, maxsize=4096)
        ctl = bus.subscribe([keys.CONTROL], maxsize=64)
        alive_q = bus.watch_alive()
        bus.declare_alive()
        hellos = (
            [] if self.team_start is None else [tasks.create_task(self.team_start.hellos(), name="hellos")]
        )
        self.intake.handle(self.take)  # until `_live` ends (`stop_handling`), as a task until cancelled
        return [
            *hellos,
            tasks.create_task(self.control(ctl), name="control"),
            tasks.create_task(self.liveliness(alive_q), name="liveliness"),
            tasks.create_task(self.beacon(), name="beacon"),
        ]

    async def _await_start(self) -> bool:
        """Announce `ready` until the monitor's `start` arrives; False after `start_timeout_s`."""
        cfg = self.cfg
        ready = ready_data(self)
        deadline = self.clock.monotonic() + cfg.start_timeout_s
        while not self.started.is_set():
            if self.exit.is_set():  # the mission ended before this agent was started
                return False
            if self.clock.monotonic() > deadline:
                log.error("no_start", uav=cfg.uav, timeout_s=cfg.start_timeout_s)
                return False
            self.tele(tm.EV_READY, **ready)
            try:
                await wait_for(self.started.wait(), cfg.ready_period_s)
            except TimeoutError:
                pass
        return True

    async def _search_until_stopped(self, tasks: asyncio.TaskGroup) -> None:
        """Search until the `stop` command (a search error ends the group, and so the agent)."""
        search = tasks.create_task(self.search.run(), name="search")
        await self.stopping.wait()
        search.cancel()
        self.search.land()

    async def _drain_and_report(self) -> int:
        """Drain until `report`, send the final report, wait for `exit`; 4 if no `report` came."""
        cfg = self.cfg
        rc = 0
        try:
            await wait_for(self.search.drain(self.report), cfg.drain_timeout_s)
        except TimeoutError:
            log.warning("no_report", uav=cfg.uav)
            rc = 4
        await self.robust.settle()
        final = self.snapshot()
        final.update(
            rss_mb_max=peak_rss_mb() if self.host is REAL_HOST else None,  # one process runs them all
            cpu_s=round(process_cpu_s(), 3) if self.host is REAL_HOST else None,
            region=tm.region_to_hex(self.brain.region),
            dsf_records=sorted([list(k) for k in self.brain.flooded]),
            stop_reason=self.stop_reason,
        )
        self.tele(tm.EV_FINAL, **final)
        if self.summary is not None:
            self.summary.write(self, final=True)
        try:
            await wait_for(self.exit.wait(), cfg.exit_timeout_s)
        except TimeoutError:
            log.warning("no_exit", uav=cfg.uav)
        return rc


def _first_error(exc: BaseException) -> BaseException:
    """The error a task group raised for (its first), or `exc` itself."""
    while isinstance(exc, BaseExceptionGroup) and exc.exceptions:
        exc = exc.exceptions[0]
    return exc


_SCALARS = frozenset({int, float, str, bool, type(None)})
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def flat_asdict(obj: Any) -> dict[str, Any]:
    """`dataclasses.asdict(obj)` for a dataclass of scalars and maps of scalars (the counters the stats
    report carries every half second), without the deep copy `asdict` makes of every value; any
    other dataclass goes through `asdict` itself."""
    names = _FIELD_NAMES.get(type(obj))
    if names is None:
        names = _FIELD_NAMES[type(obj)] = tuple(f.name for f in fields(obj))
    out = {name: getattr(obj, name) for name in names}
    for name, v in out.items():
        t = type(v)
        if t in _SCALARS:
            continue
        if t is not dict or not all(type(k) in _SCALARS and type(x) in _SCALARS for k, x in v.items()):
            return asdict(obj)
        out[name] = dict(v)
    return out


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


#: the kinds whose wire form holds bytes (an estate share's mask, a coverage gossip's bitmaps)
BYTES_KINDS = frozenset({EstateShare.kind, CoverageGossip.kind})


def _plain(v: Any) -> Any:
    """A wire form with its bytes (an estate share's mask, a gossip's cell bitmaps) as hex strings."""
    if isinstance(v, bytes):
        return v.hex()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v
