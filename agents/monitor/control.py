"""The monitor's control: the `Monitor`, which owns the intake (and through it the ledger), and the
mission it runs.

The run loop waits for every agent to be ready, starts the mission (a start barrier: `start` is
resent until every agent confirms), supervises it until T_end, an agent's failure, a team that only
loiters or the mission timeout, then commands `stop`, lets the DSF floods drain, asks for the final
`report`s and tells the agents to `exit` (the commands of `uavsearch.agents.telemetry`).
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable
from typing import Any

import structlog

from uavsearch.cli.output import Progress, write_json
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus
from uavsearch.transport.process import die_with_parent
from uavsearch.transport.session import close_session, open_session
from uavsearch.transport.wire_kinds import Control

from .. import telemetry as tm
from ..agent import session_spec
from ..config import LISTENING_FILE, REAL_HOST, Host
from ..view.recorder import open_recorder
from .base import MissionSetup, MonitorConfig
from .intake import Intake
from .ledger import Ledger
from .results import Ending, finish

log = structlog.get_logger("uavsearch.monitor")


class Monitor:
    """The mission's measuring instrument: its `Intake` feeds its `Ledger` from the Bus, the results
    (`uavsearch.agents.monitor.results`) sum the ledger up, and the methods here drive the mission."""

    def __init__(self, cfg: MonitorConfig, host: Host = REAL_HOST) -> None:
        self.cfg = cfg
        self.host = host
        self.clock = host.clock.monotonic  # the monitor reads time only through its host's clock
        self.setup = MissionSetup.load(cfg, host)
        self.ledger = Ledger(
            self.setup, self.clock(), rejoin_s=cfg.rejoin_s, observing=cfg.observe or cfg.passive
        )
        self.intake = Intake(cfg, host, self.ledger)
        self.k = self.setup.k
        if cfg.record is not None or cfg.view_url is not None:
            self.intake.recorder = rec = open_recorder(cfg, self.setup, host)
            if rec is not None:  # the legs after T_end apart, as L_team leaves them out
                rec.ended = lambda: self.ledger.ev.ended
        self.bus: Bus | None = None
        self.progress = Progress("monitor", enabled=cfg.progress, clock=self.clock)
        self.end_reason: str | None = None
        self.wall_start: float | None = None  # the host's monotonic clock at the mission start
        # the host's monotonic clock when it read the start's wall time (the agents' mission 0)
        self.start_mono: float | None = None
        self.on_report: Callable[[], None] | None = None  # told when the final reports are asked for
        self.on_start: Callable[[], None] | None = None  # told when the mission starts

    # -- helpers ---------------------------------------------------------------------------------------
    def control(self, command: str, dst: int | None = None, **args: Any) -> None:
        assert self.bus is not None
        self.bus.send_control(Control(src=tm.MONITOR_ID, dst=dst, command=command, args=args), dst=dst)

    def mission_now(self) -> float:
        """The team's mission time now, for a restarted agent to start its clock at.

        From this host's clock since the start's wall time was read (the agents' clocks start from
        it), never earlier than the latest telemetry applied. The ledger's time alone is that of the
        last event any UAV sent, and the team can be quiet for seconds: swarm seed 1711 (paper) told
        a UAV restarted at 20.0 s to start at 15.5 s, so it refused only envelopes stamped before
        15.2 s, and took an outsider's replay of one its first life had handled at 15.3 s."""
        led = self.ledger.mission_t
        if self.start_mono is None:  # a team that started by itself: it keeps its own time
            return led
        return max(led, (self.clock() - self.start_mono) * self.cfg.speed)

    def _mark_start(self) -> None:
        """Wall clock of the mission (and of the progress lines) from now on."""
        self.wall_start = self.clock()
        self.progress.restart()

    async def _until(self, cond: Callable[[], bool], timeout: float, step: float = 0.05) -> bool:
        """Wait for a condition with a deadline (the pump also runs here for causal timeouts)."""
        deadline = self.clock() + timeout
        while not cond():
            if self.clock() > deadline:
                return False
            await asyncio.sleep(step)
            self.intake.pump()
        return True

    def finish(self, *, started: bool) -> dict[str, Any]:
        """The metrics document of the mission so far (`results.finish`)."""
        now = self.clock()
        ending = Ending(
            started=started,
            end_reason=self.end_reason,
            wall_s=round(now - (self.wall_start or now), 3),
            telemetry_lost=self._telemetry_lost(),
        )
        doc = finish(self.ledger, self.cfg, ending)
        rec = self.intake.recorder
        if rec is not None:  # the trajectories as L_team has them (a leg can come late in a batch)
            try:
                rec.settle_paths(None if self.ledger.local else doc.get("t_end_mission_s"))
            except Exception as exc:  # the view must never stop the instrument
                log.warning("recording_stopped", error=f"{type(exc).__name__}: {exc}"[:200])
                self.intake.close_recorder()
        return doc

    def _telemetry_lost(self) -> int | None:
        """Telemetry events the monitor's own intake dropped (its backlog limit, or a full queue): a
        mission measured with losses says so. None without a Bus (a log replayed)."""
        if self.bus is None:
            return None
        c = self.bus.counters().get(keys.TELEMETRY, {})
        return sum(int(n) for n in dict(c.get("overflow", {})).values())

    # -- the mission -------------------------------------------------------------------------------------
    async def run(self) -> dict[str, Any]:
        cfg = self.cfg
        if cfg.out is not None:
            cfg.out.mkdir(parents=True, exist_ok=True)
            # line-buffered: a monitor killed mid-mission leaves every event it took in so far
            self.intake.telemetry_file = open(cfg.out / "telemetry.jsonl", "w", encoding="utf-8", buffering=1)
        if self.host.open_session is not None:
            session = self.host.open_session()
        else:
            session = open_session(session_spec(cfg))
        tasks: list[asyncio.Task[Any]] = []
        self._mark_start()
        try:
            bus = Bus(
                session,
                mission=cfg.mission,
                me=tm.MONITOR_ID,
                clock=self.host.clock.from_now(),
                epoch=self.host.epoch,
                key=cfg.key,
                intake_limit=200_000,  # a big team's telemetry backlog on a loaded host: held, not lost
            )
            async with bus:
                self.bus = bus
                tasks += self._start_intake(bus)
                return await self._mission()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            close_session(session)
            if self.intake.telemetry_file is not None:
                self.intake.telemetry_file.close()
            self.intake.close_recorder()

    def _start_intake(self, bus: Bus) -> list[asyncio.Task[Any]]:
        sub = bus.subscribe([keys.TELEMETRY], everything=True, maxsize=100_000)
        alive_q = bus.watch_alive()
        if not self.cfg.passive:  # a passive observer leaves no trace the team could see
            bus.declare_alive()  # agents stop by themselves if the monitor disappears
        sub.handle(self.intake.take)  # until the Bus closes with the mission
        if self.cfg.out is not None:
            write_json({"wall_time": self.host.clock.wall()}, self.cfg.out / LISTENING_FILE, indent=None)
        return [asyncio.create_task(self.intake.liveliness(alive_q))]

    async def _mission(self) -> dict[str, Any]:
        """Ready, start, supervise, stop, drain, report, exit; the metrics document."""
        cfg = self.cfg
        self.progress(f"waiting for {self.k} agents on mission {cfg.mission!r}")
        if cfg.passive:  # it waits for no `started` (one sent before it subscribed would be missed)
            return await self._listen()
        if not await (self._await_team() if cfg.observe else self._await_ready()):
            return self.finish(started=False)
        if not cfg.observe:
            await self._start_barrier()
        self.progress(f"mission started: {self.k} agents, profile {cfg.profile}, speed x{cfg.speed:g}")
        if cfg.out is not None:  # the launcher's fault injection counts mission time from here
            origin = self.ledger.origin_wall if cfg.observe else None
            started = {"wall_time": origin or self.host.clock.wall(), "speed": cfg.speed}
            write_json(started, cfg.out / "started.json", indent=None)
        self._mark_start()
        if self.on_start is not None:
            self.on_start()
        self.end_reason = await self._supervise()
        self.ledger.stop()
        self.progress(f"stopping: {self.end_reason}")
        self.control(tm.CMD_STOP, reason=self.end_reason)
        await self._drain()
        await self._collect_reports()
        self.control(tm.CMD_EXIT)
        await asyncio.sleep(0)  # let the put leave before the summary work
        return self.finish(started=True)

    async def _listen(self) -> dict[str, Any]:
        """A passive observer's mission: watch until every agent that can still report has sent its
        final report (or the mission timeout); nothing is sent."""
        self._mark_start()
        led, last_print = self.ledger, 0.0
        while True:
            await asyncio.sleep(0.1)
            self.intake.pump()
            self.intake.check_down()
            now = self.clock()
            if now - last_print >= 1.0:
                last_print = now
                self.progress(self._status())
            if led.expected() <= set(led.finals):
                self.end_reason = "every UAV sent its final report (a passive observer)"
                break
            if now - (self.wall_start or now) > self.cfg.mission_timeout_s:
                self.end_reason = f"mission timeout ({self.cfg.mission_timeout_s:.0f}s wall)"
                break
        self.ledger.stop()
        return self.finish(started=True)

    async def _await_ready(self) -> bool:
        """Every agent ready and alive; else False with the reason in `end_reason`."""
        cfg, led = self.cfg, self.ledger
        ok = await self._until(
            lambda: len(led.ready) == self.k and len(led.alive) == self.k or led.failure() is not None,
            cfg.startup_timeout_s,
        )
        if ok and not led.failure():
            return True
        missing = sorted(set(range(self.k)) - set(led.ready))
        self.end_reason = led.failure() or f"agents {missing} not ready within {cfg.startup_timeout_s:.0f}s"
        return False

    async def _await_team(self) -> bool:
        """A team that starts by itself: until every agent said it started (or one failed, or the
        start-up timeout, after which the mission goes on if any agent started)."""
        cfg, led = self.cfg, self.ledger

        def everyone() -> bool:  # every agent started, or gone before this monitor heard it start
            gone = led.ever_alive - led.alive
            started = bool(led.started) and all(u in led.started or u in gone for u in range(self.k))
            return started or led.failure() is not None

        await self._until(everyone, cfg.startup_timeout_s)
        if led.started and not led.failure():
            return True
        self.end_reason = led.failure() or f"no agent started within {cfg.startup_timeout_s:.0f}s"
        return False

    async def _start_barrier(self) -> None:
        """Resend `start` until every agent confirms (10 s at most, or until one fails)."""
        led = self.ledger
        t_start = self.clock()
        wall = self.host.clock.wall()  # every resend names the same start: the agents' clocks agree
        self.start_mono = self.clock()
        while len(led.started) < self.k and self.clock() - t_start < 10.0 and not led.failure():
            self.control(tm.CMD_START, wall=wall)
            await self._until(lambda: len(led.started) == self.k, 0.5)

    async def _supervise(self) -> str:
        """Watch the mission until it ends; the end reason."""
        last_print = 0.0
        poll = max(self.cfg.poll_min_wall_s, self.cfg.poll_s / self.cfg.speed)
        while True:
            await asyncio.sleep(poll)
            self.intake.pump()
            self.intake.check_down()
            for uav in self.ledger.rejoining:  # a restarted agent joins the running mission at its time
                self.control(tm.CMD_START, dst=uav, mission_t=self.mission_now())
            now = self.clock()
            if now - last_print >= 1.0:
                last_print = now
                self.progress(self._status())
            reason = self._end_reason(now)
            if reason is not None:
                return reason

    def _status(self) -> str:
        led = self.ledger
        ev = led.ev
        return (
            f"t={led.mission_t:7.1f}s coverage={ev.coverage:.3f} "
            f"targets={len(ev.discovered)}/{len(ev.targets)} msgs={ev.n_msg} "
            f"loitering={sum(led.loiter.values())}/{self.k} double_owned_max={led.double_owned_max}"
        )

    def _end_reason(self, now: float) -> str | None:
        """Why the mission ends now, or None while it goes on."""
        cfg, led = self.cfg, self.ledger
        if led.ev.ended:
            return f"T_end: coverage {led.ev.coverage:.3f} > {self.setup.params.coverage_stop}"
        if led.team_stopped():
            return f"the team stopped by itself: every UAV on a decision (coverage {led.ev.coverage:.3f})"
        failure = led.failure()
        if failure:
            return failure
        idle_wall = max(cfg.min_wall_s, cfg.idle_s / cfg.speed)
        # (asked every 0.05 s: the cheap condition first, the team's loiter flags only when it holds).
        # Not under the local rule: the team ends its own mission, and a team that loiters there is
        # resynchronising (a UAV with nothing left searches on, `Brain._seek`), not done: swarm seed
        # 4028 ended at coverage 0.17 with every UAV suspended after freezes and a restart
        if (
            not led.local
            and now - led.last_activity > idle_wall
            and all(v for k, v in led.loiter.items() if k not in led.lost and k not in led.down)
            and not led.takeover_pending()
        ):
            return "every UAV loiters with nothing left"
        if now - (self.wall_start or now) > cfg.mission_timeout_s:
            return f"mission timeout ({cfg.mission_timeout_s:.0f}s wall)"
        if cfg.stop_at_s is not None and now - (self.wall_start or now) >= cfg.stop_at_s / cfg.speed:
            return f"stopped at {cfg.stop_at_s:g} mission s (the heal)"
        return None

    async def _drain(self) -> None:
        """After `stop`: the quiescence. The team no longer senses or moves; for `quiescence_s`
        mission seconds (the same for every protocol) floods and hand-offs already in flight may
        finish; then the final reports are asked for, so `orphan_cells_end` and `dsf_consistency`
        are judged after it (`double_owned_max` covers the whole run)."""
        cfg = self.cfg
        wait = max(cfg.min_wall_s, cfg.quiescence_s / cfg.speed)
        if cfg.hold_until_s is not None:
            until = (self.wall_start or self.clock()) + cfg.hold_until_s / cfg.speed
            wait = max(wait, until - self.clock())
        deadline = self.clock() + wait
        while (left := deadline - self.clock()) > 0:
            await asyncio.sleep(min(left, cfg.rejoin_poll_s))
            self._drain_tick()
        if cfg.hold_until_s is None:  # a campaign judges its own liveness phase: it does not wait
            await self._settle()
        self.intake.pump()

    def _drain_tick(self) -> None:
        self.intake.pump()
        self.intake.check_down()
        # an agent restarted after the stop joins the stopped mission: started, then stopped
        for uav in list(self.ledger.rejoining):
            self.control(tm.CMD_START, dst=uav, mission_t=self.mission_now())
            self.control(tm.CMD_STOP, dst=uav, reason=self.end_reason)

    async def _settle(self) -> None:
        """Robust: a fault near the end leaves the team at work after the quiescence (a takeover
        round, a resync, an agent gone and not yet back or lost); wait until it settled, at most
        `settle_timeout_s` wall seconds, so that the final reports judge the protocol, not the moment
        the mission happened to stop. What it still waited for at the timeout is in `unsettled`."""
        cfg, led = self.cfg, self.ledger
        t0 = self.clock()
        while (busy := led.unsettled()) is not None and self.clock() - t0 < cfg.settle_timeout_s:
            if self.clock() - t0 >= 1.0:
                self.progress(f"settling after the stop: {busy}")
            await asyncio.sleep(cfg.rejoin_poll_s)
            self._drain_tick()
        led.settle_wall_s = round(self.clock() - t0, 3)
        led.unsettled_at_report = led.unsettled()

    async def _collect_reports(self) -> None:
        """Ask for the final reports (resending `report`) until every expected agent sent one."""
        led = self.ledger
        if self.on_report is not None:
            self.on_report()
        t_rep = self.clock()
        while self.clock() - t_rep < self.cfg.report_timeout_s and not led.expected() <= set(led.finals):
            self.control(tm.CMD_REPORT)
            await self._until(lambda: led.expected() <= set(led.finals), 1.0)


def run_monitor(cfg: MonitorConfig) -> tuple[dict[str, Any], int]:
    """Run the monitor to the end of the mission; returns (metrics document, exit code).

    Exit codes: 0 the mission ended normally (T_end or every UAV loitering); 2 an agent failed or
    was lost (named in `failure`); 3 the mission never started; 4 timeout."""
    die_with_parent()
    mon = Monitor(cfg)

    async def main() -> dict[str, Any]:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)  # type: ignore[union-attr]
        return await mon.run()

    try:
        doc = asyncio.run(main())
    except asyncio.CancelledError:  # SIGINT/SIGTERM before the end: the results flown so far
        stopped = "stopped after the team exited (a passive observer)" if cfg.passive else ""
        mon.end_reason = mon.end_reason or stopped or "interrupted (signal to the monitor)"
        try:
            return mon.finish(started=bool(mon.ledger.started)), 130
        except Exception:  # a half-built ledger must not hide the interruption
            log.exception("finish_after_interrupt_failed")
            return {"end_reason": mon.end_reason}, 130
    return doc, _exit_code(doc)


def _exit_code(doc: dict[str, Any]) -> int:
    if not doc.get("started"):
        return 3
    if doc.get("failure"):
        return 2
    if str(doc.get("end_reason", "")).startswith("mission timeout"):
        return 4
    return 0
