"""The team of a simulated mission as processes: the monitor and K agent processes on one virtual
loop, and what happens to those processes (`uavsearch.agents.process_faults`).

Each agent runs as a simulated process of its own (`uavsearch.transport.vloop.in_process`), with a
host of its own: the virtual clock (its time of day stepped by any `jump`), a session of the shared
in-memory network, the mission's profile, and a process id per incarnation. A kill stops every
callback of the process for good and closes its sessions; a restart starts a new incarnation from the
crash journal of the last one, as `uavsearch mission --restart` does; a freeze holds the process's
callbacks (and its network stack: what is sent to it waits) until it wakes, cuts it off when it
outlives the session lease (`LEASE_S`: its token vanishes for the peers, what they send is lost) and
reconnects it when it wakes. The real agent code notices all of this itself, as it does over Zenoh.

An `Observer` (a campaign's checkers) is told of every incarnation that joins, every brain step an
agent applies, every message it hands its brain or sends, every fault, and the moment the monitor
asks for the final reports. Nothing of it adds a timer or a callback to the schedule, so a mission
with an observer is the same mission.
"""

from __future__ import annotations

import asyncio
import json
import tempfile
from collections.abc import Hashable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from uavsearch.transport.clock import Clock
from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import VirtualClockLoop, in_process

from .agent import Agent
from .config import AgentConfig, Host
from .monitor import Monitor, MonitorConfig
from .process_faults import LEASE_S, ProcessFault

if TYPE_CHECKING:
    from uavsearch.protocols.messages import BrainMessage
    from uavsearch.transport.bus import Received

    from .simulate import SimulatedMission

SIM_SCENE = Path("<simulated>")  # agents and monitor get the scene object, not a file
KILLED = -9  # the exit code reported for an incarnation that was killed (as for SIGKILL)
HUNG = -1  # the exit code reported for an agent still running EXIT_GRACE_S after the monitor ended
EXIT_GRACE_S = 60.0  # virtual seconds: above the agent's own exit_timeout_s and monitor_grace_s


class Observer(Protocol):
    """What a campaign's checkers are told (see the module docstring)."""

    def joined(self, uav: int, agent: Agent, restarted: bool) -> None: ...
    def stepped(self, agent: Agent) -> None: ...
    def handling(self, agent: Agent, msg: Received) -> None: ...
    def sent(self, agent: Agent, msg: BrainMessage) -> None: ...
    def faulted(self, fault: ProcessFault, what: str, now: float) -> None: ...
    def reporting(self, now: float) -> None: ...
    def exited(self, uav: int, agent: Agent) -> None: ...


def _no_sleep(seconds: float) -> None:
    raise RuntimeError("a simulated process cannot block: await asyncio.sleep instead")


class Team:
    """The monitor, the agents and their processes for one simulated mission."""

    def __init__(
        self,
        run: SimulatedMission,
        loop: asyncio.AbstractEventLoop,
        net: MemoryNetwork,
        observer: Observer | None,
    ) -> None:
        self.run, self.loop, self.net, self.observer = run, loop, net, observer
        self.k = len(run.scene.starts)
        self.profile = run.load_profile()
        self.offsets = [0.0] * self.k  # each agent's step of its time of day (`jump`)
        self.incarnation = [0] * self.k
        self.tasks: dict[int, asyncio.Task[int]] = {}  # uav -> its live incarnation's task
        self.codes: dict[int, int] = {}  # uav -> the exit code of an incarnation that ended
        self.killed: list[tuple[Hashable, asyncio.Task[int]]] = []
        self.cut: set[int] = set()
        self.forged: dict[str, int] = {}
        self._started = asyncio.Event()  # the monitor started the mission: fault times count from it
        self._monitor: Monitor | None = None
        restarting = {f.uav for f in run.faults if f.kind == "kill" and f.restart_s is not None}
        self._journals = tempfile.TemporaryDirectory(prefix="uavsearch-sim-") if restarting else None
        self.restarting = restarting
        self.common: dict[str, Any] = dict(
            scene=SIM_SCENE,
            mission="sim",
            method=run.method,
            profile=run.profile,
            speed=1.0,
            params_json=_params_json(run.params),
            mission_key=run.mission_key,
        )

    # -- clocks and hosts ------------------------------------------------------------------------
    def clock_of(self, uav: int | None) -> Clock:
        """The virtual clock; an agent's time of day carries its steps (`jump`)."""
        loop, offsets = self.loop, self.offsets
        if uav is None:
            return Clock(loop.time, lambda: round(loop.time() * 1e9), 1.0, _no_sleep, loop.time)
        return Clock(
            loop.time,
            lambda: round((loop.time() + offsets[uav]) * 1e9),
            1.0,
            _no_sleep,
            lambda: loop.time() + offsets[uav],
        )

    def _host(self, uav: int | None) -> Host:
        inc = 0 if uav is None else self.incarnation[uav]
        epoch = 1 if inc == 0 else self.clock_of(uav).wall_ns()  # a new incarnation's epoch is newer
        return Host(
            clock=self.clock_of(uav) if self.run.faults else self.clock_of(None),
            open_session=self.net.session,
            scene=self.run.scene,
            epoch=epoch,
            profile=self.profile,
            pid=None if uav is None else 1000 * (uav + 1) + inc,  # a simulated pid per incarnation
            observer=None if uav is None else self.observer,
        )

    def _agent(self, uav: int) -> Agent:
        state_dir = None
        if self._journals is not None and uav in self.restarting:
            state_dir = Path(self._journals.name)
        # a campaign's monitor holds the final reports until the heal plus the liveness bound: an agent
        # stopped early (T_end) must wait for them, not report by itself and leave mid-phase (its
        # peers would see every token vanish and take its cells: swarm seeds 567 and 678)
        drain = AgentConfig.drain_timeout_s
        if self.run.heal_s is not None:
            drain += self.run.heal_s + self.run.hold_s
        cfg = AgentConfig(
            uav=uav,
            warm_up=False,
            flight_time_scale=self.run.flight_time_scale,
            drain_timeout_s=drain,
            state_dir=state_dir,
            journal_fsync=False,  # one simulated machine: a crash loses no write, fsync buys nothing
            belief_telemetry=self.run.record is not None,
            **self.common,
        )
        return Agent(cfg, self._host(uav))

    def _start(self, uav: int, agent: Agent) -> None:
        run = agent.run() if self.observer is None else self._observed(uav, agent)
        if self.run.faults:
            self.tasks[uav] = in_process(self._proc(uav), run)
        else:
            self.tasks[uav] = asyncio.create_task(run, name=f"agent {uav}")

    async def _observed(self, uav: int, agent: Agent) -> int:
        """`agent.run()`, and the observer told when it returns (not when it is killed): a UAV that
        left the mission acts no more (swarm seed 21981 had a peer take the cells of one that had
        exited, which the checks counted as a second owner)."""
        code = await agent.run()
        assert self.observer is not None
        self.observer.exited(uav, agent)
        return code

    def _proc(self, uav: int) -> tuple[int, int]:
        return (uav, self.incarnation[uav])

    # -- the mission -------------------------------------------------------------------------------
    async def fly(self) -> dict[str, Any]:
        run = self.run
        hold = None if run.heal_s is None else run.heal_s + run.hold_s
        monitor = Monitor(
            MonitorConfig(
                agents=self.k,
                figures=False,
                progress=False,
                mission_timeout_s=run.mission_timeout_s,
                # the team that ends its own mission is not stopped at the heal: it searches on
                stop_at_s=None if run.params.get("termination") == "local" else run.heal_s,
                hold_until_s=hold,
                record=run.record,
                **self.common,
            ),
            self._host(None),
        )
        self._monitor = monitor
        monitor.on_start = self._started.set
        if self.observer is not None:
            observer = self.observer
            monitor.on_report = lambda: observer.reporting(self.mission_time())
        agents = [self._agent(u) for u in range(self.k)]
        for u, a in enumerate(agents):
            if self.observer is not None:
                self.observer.joined(u, a, restarted=False)
            self._start(u, a)
        helpers = [asyncio.create_task(self._inject(), name="faults")] if run.faults else []
        if run.attack:
            from .outsider import outsider

            helpers.append(asyncio.create_task(outsider(self.net, run, self.forged, self.clock_of(None))))
        try:
            doc = await monitor.run()
            live = list(self.tasks.items())
            # every agent got `exit` (or sees the monitor's token vanish): one still running after
            # EXIT_GRACE_S is a bug of the agent; it is named in the document, not waited for for ever
            done, _ = await asyncio.wait([t for _, t in live], timeout=EXIT_GRACE_S)
            for u, t in live:
                self.codes[u] = t.result() if t in done else HUNG
            doc["agents_not_exited"] = sorted(u for u, t in live if t not in done)
        finally:
            for h in helpers:
                h.cancel()
            await self._reap()
            if self._journals is not None:
                self._journals.cleanup()
        doc["agent_exit_codes"] = [self.codes.get(u, KILLED) for u in range(self.k)]
        return doc

    async def _reap(self) -> None:
        """Cancel what is left: the killed incarnations (their cleanup runs now, on closed sessions)
        and any live one that did not exit."""
        loop = self.loop
        for proc, task in self.killed:
            assert isinstance(loop, VirtualClockLoop)
            loop.reap_process(proc, [task])
        left = [t for _, t in self.killed] + [t for t in self.tasks.values() if not t.done()]
        for t in left:
            t.cancel()
        await asyncio.gather(*left, return_exceptions=True)

    # -- process faults ----------------------------------------------------------------------------
    def _timeline(self) -> list[tuple[float, int, str, ProcessFault]]:
        """(time, order, what, fault): kills, restarts, freezes, lease expiries, wakes, jumps."""
        out: list[tuple[float, int, str, ProcessFault]] = []
        for i, f in enumerate(self.run.faults):
            if f.kind == "kill":
                out.append((f.at_s, i, "kill", f))
                if f.restart_s is not None:
                    out.append((f.end_s, i, "restart", f))
            elif f.kind == "freeze":
                out.append((f.at_s, i, "freeze", f))
                if f.for_s is not None and f.for_s > LEASE_S:
                    out.append((f.at_s + LEASE_S, i, "cut", f))
                out.append((f.end_s, i, "wake", f))
            else:
                out.append((f.at_s, i, "jump", f))
        return sorted(out, key=lambda e: (e[0], e[1]))

    def mission_time(self) -> float:
        """Seconds since the monitor started the mission (0 before)."""
        start = None if self._monitor is None else self._monitor.wall_start
        return 0.0 if start is None else self.loop.time() - start

    async def _inject(self) -> None:
        loop = self.loop
        assert isinstance(loop, VirtualClockLoop)
        await self._started.wait()
        for t, _, what, f in self._timeline():
            if t > self.mission_time():
                await asyncio.sleep(t - self.mission_time())
            getattr(self, f"_{what}")(loop, f)
            if self.observer is not None:
                self.observer.faulted(f, what, self.mission_time())
            recorder = None if self._monitor is None else self._monitor.intake.recorder
            if recorder is not None:
                recorder.fault(self.mission_time(), f"{what}: {f.text()}")

    def _kill(self, loop: VirtualClockLoop, f: ProcessFault) -> None:
        proc = self._proc(f.uav)
        loop.kill_process(proc)
        self.net.sever(proc)
        self.killed.append((proc, self.tasks.pop(f.uav)))

    def _restart(self, loop: VirtualClockLoop, f: ProcessFault) -> None:
        self.incarnation[f.uav] += 1
        agent = self._agent(f.uav)
        if self.observer is not None:
            self.observer.joined(f.uav, agent, restarted=True)
        self._start(f.uav, agent)

    def _freeze(self, loop: VirtualClockLoop, f: ProcessFault) -> None:
        loop.stop_process(self._proc(f.uav))

    def _cut(self, loop: VirtualClockLoop, f: ProcessFault) -> None:
        self.net.cut(self._proc(f.uav))
        self.cut.add(f.uav)

    def _wake(self, loop: VirtualClockLoop, f: ProcessFault) -> None:
        proc = self._proc(f.uav)
        if f.uav in self.cut:
            self.cut.discard(f.uav)
            self.net.rejoin(proc)
        loop.continue_process(proc)

    def _jump(self, loop: VirtualClockLoop, f: ProcessFault) -> None:
        self.offsets[f.uav] += float(f.by_s or 0.0)


def _params_json(params: dict[str, Any]) -> str | None:
    return json.dumps(params) if params else None
