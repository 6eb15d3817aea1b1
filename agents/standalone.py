"""What lets an agent fly a mission that no other process steers: it starts with its team by itself
(`TeamStart`, the hellos of `uavsearch.protocols.assembly`), it leaves by itself once the team has
stopped on its own decision and nobody watches (`linger`), and it writes its own summary next to its
journal (`Summary`), from which `uavsearch collect` works out the mission's metrics.

The monitor, when there is one, only watches such a mission: it sends no `start`, and its `report`
and `exit` are the way an observed mission ends, not a condition for it to end.
"""

from __future__ import annotations

import asyncio
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import structlog

from uavsearch.protocols.assembly import Assembly, default_quorum
from uavsearch.transport import keys
from uavsearch.transport.wire_kinds import Hello

from . import telemetry as tm

if TYPE_CHECKING:
    from .agent import Agent

log = structlog.get_logger("uavsearch.agent")

SUMMARY_VERSION = 2


def summary_path(state_dir: Path, uav: int) -> Path:
    return state_dir / f"uav-{uav}.summary.json"


def events_path(state_dir: Path, uav: int) -> Path:
    return state_dir / f"uav-{uav}.events.jsonl"


def read_events(path: Path) -> dict[str, Any]:
    """A UAV's events log (`Summary`): its `sensings` ([t, row, col, z, seq]), `travel` and first
    `decision` ({t, by, at, estimate} or None). A torn last line (a write cut by a crash of the
    machine, not of the process) and lines that are not ours are skipped."""
    sensings: list[list[Any]] = []
    travel = 0.0
    decision: dict[str, Any] | None = None
    try:
        lines = path.read_bytes().splitlines()
    except OSError:
        lines = []
    for raw in lines:
        try:
            line = json.loads(raw)
            kind = line[0]
            if kind == "s" and len(line) == 6:
                sensings.append(line[1:])
            elif kind == "m" and len(line) == 2:
                travel += float(line[1])
            elif kind == "d" and len(line) == 5 and decision is None:
                decision = dict(zip(("t", "by", "at", "estimate"), line[1:], strict=True))
        except (ValueError, TypeError, IndexError, KeyError):
            continue
    return {"sensings": sensings, "travel": travel, "decision": decision}


def read_summaries(state_dir: Path) -> dict[int, dict[str, Any]]:
    """The summaries in `state_dir` by UAV, each with its events log's `sensings`, `travel` and
    `decision` (`read_events`) merged in (a torn or foreign summary is skipped: it is rewritten whole,
    so a torn one can only be a file that is not ours)."""
    out: dict[int, dict[str, Any]] = {}
    for p in sorted(state_dir.glob("uav-*.summary.json")):
        try:
            doc = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if (
            isinstance(doc, dict)
            and doc.get("version") == SUMMARY_VERSION
            and isinstance(doc.get("uav"), int)
        ):
            out[doc["uav"]] = doc | read_events(events_path(state_dir, doc["uav"]))
    return out


def mission_origin(out: Path) -> float | None:
    """The time of day a mission started: the monitor's `started.json`, else (no monitor) the
    earliest origin in the agents' summaries under `out/state`; None before the start."""
    try:
        return float(json.loads((out / "started.json").read_text())["wall_time"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    origins = [d["origin_wall"] for d in read_summaries(out / "state").values() if d.get("origin_wall")]
    return min(origins) if origins else None


class TeamStart:
    """Hellos out and in until this UAV's `Assembly` decides the origin; then the agent's clock
    starts there, and the hellos go on (slower) so that a UAV that comes late or back joins."""

    def __init__(self, agent: Agent) -> None:
        cfg = agent.cfg
        self.agent = agent
        team = len(agent.scene.starts)
        now = agent.clock.wall()
        self.assembly = Assembly(
            team=team,
            me=cfg.uav,
            proposal=now + cfg.assemble_margin_s,
            deadline=now + cfg.assemble_deadline_s,
            quorum=cfg.quorum if cfg.quorum is not None else default_quorum(team),
            fixed=cfg.start_at,
        )
        self.proposing = asyncio.Event()  # the hellos wait for it: set once this UAV is ready
        if cfg.await_monitor_s <= 0 or cfg.start_at is not None:  # a fixed start waits for nobody
            self.proposing.set()

    async def await_monitor(self, timeout_s: float) -> None:
        """Before it is ready (the mission file's `await_monitor_s`): until the monitor's liveliness
        token is there, so that the monitor hears the team from its first second; not for a UAV
        that hears the team running or came back from its journal (a monitor that died must not
        hold it back), and `timeout_s` at most. Then it proposes an origin from now."""
        agent, cfg = self.agent, self.agent.cfg
        t0 = agent.clock.monotonic()
        while not (agent.monitor_alive or self.assembly.origins or agent.restored or agent.exit.is_set()):
            if agent.clock.monotonic() - t0 > timeout_s:
                log.warning("no_monitor", uav=cfg.uav, waited_s=timeout_s)
                break
            await asyncio.sleep(cfg.hello_period_s / 2)
        now = agent.clock.wall()
        self.assembly.propose(now + cfg.assemble_margin_s, now + cfg.assemble_deadline_s)
        self.proposing.set()
        log.info("proposing", uav=cfg.uav, monitor=agent.monitor_alive, waited_s=agent.clock.monotonic() - t0)

    def hear(self, src: int, hello: Hello) -> None:
        self.assembly.hear(src, hello.proposals, hello.origin)

    async def hellos(self) -> None:
        """Send a hello every `hello_period_s` until the start, every `hello_running_s` after it."""
        agent, cfg = self.agent, self.agent.cfg
        assert agent.bus is not None
        await self.proposing.wait()
        while True:
            a = self.assembly
            origin = a.origin if agent.started.is_set() else None
            try:
                agent.bus.send(
                    keys.TEAM, Hello(src=cfg.uav, proposals=tuple(sorted(a.proposals.items())), origin=origin)
                )
            except ConnectionError:
                return
            await asyncio.sleep(cfg.hello_running_s if agent.started.is_set() else cfg.hello_period_s)

    async def wait_origin(self, timeout_s: float) -> float | None:
        """The origin once decided (and reached: the agent waits for it), None after `timeout_s`."""
        agent, cfg = self.agent, self.agent.cfg
        deadline = agent.clock.monotonic() + timeout_s
        while (origin := self.assembly.decide(agent.clock.wall())) is None:
            if agent.exit.is_set() or agent.clock.monotonic() > deadline:
                log.error("no_team", uav=cfg.uav, heard=self.assembly.heard, timeout_s=timeout_s)
                return None
            await asyncio.sleep(cfg.hello_period_s / 2)
        if (ahead := origin - agent.clock.wall()) > 0:
            await asyncio.sleep(ahead)
        return origin

    def start(self, origin: float) -> None:
        """Start the agent's mission clock on `origin`: mission time 0 there, later for a late joiner."""
        agent = self.agent
        agent.clock.start(0.0, max(0.0, agent.clock.wall() - origin))
        log.info("team_started", uav=agent.cfg.uav, origin=origin, heard=self.assembly.heard)


async def self_start(agent: Agent, ready: dict[str, Any]) -> bool:
    """Ready, then the team's own start (`TeamStart`): False if the team did not assemble within
    `start_timeout_s`, or the agent was told to exit first."""
    cfg, team = agent.cfg, agent.team_start
    assert team is not None
    if not team.proposing.is_set():
        await team.await_monitor(cfg.await_monitor_s)
    agent.tele(tm.EV_READY, **ready)
    origin = await team.wait_origin(cfg.start_timeout_s)
    if origin is None:
        return False
    team.start(origin)
    if agent.restored and agent.bus is not None:  # refuse what was sent to an earlier incarnation
        agent.bus.not_before_t = agent.clock.mission() - cfg.incarnation_margin_s
    agent.started.set()
    agent.tele(tm.EV_STARTED, origin=origin)
    return True


async def linger(agent: Agent) -> None:
    """Local termination, after the stop: flood and gossip for `linger_s` mission seconds, then, if no
    monitor watches (none ever did, or its token vanished), end the mission for this agent: the
    final report goes out, and the agent leaves without waiting for a `report` or an `exit`."""
    await asyncio.sleep(agent.floored_span(agent.cfg.linger_s))
    while not agent.report.is_set():
        if not agent.monitor_alive:
            log.info("left_by_itself", uav=agent.cfg.uav)
            agent.report.set()
            agent.exit.set()
            return
        await asyncio.sleep(0.25)


class Summary:
    """One agent's account of its mission, in two files beside its journal.

    - `uav-K.events.jsonl`: every sensing action (`["s", t, row, col, z, seq]`), the distance of
      every leg (`["m", distance]`, a negative one for the part of an aborted leg not flown) and the
      decision (`["d", t, by, at, estimate]`), one line appended the moment it happens. A UAV killed
      for good therefore loses none of them, and a restarted one appends to its predecessor's.
    - `uav-K.summary.json`: what it ends with (records, region, estimate, messages sent), rewritten
      whole (atomically) at its start, with every stats report and at its end.
    """

    def __init__(self, path: Path, uav: int) -> None:
        self.path = path
        self.uav = uav
        self.decided = False
        self.finalized = False  # this incarnation wrote its final summary
        self.incarnations = 1
        try:
            before = json.loads(path.read_text())
        except (OSError, ValueError):
            before = None
        if isinstance(before, dict) and before.get("uav") == uav:
            self.incarnations = int(before.get("incarnations", 1)) + 1
        self.decided = read_events(events_path(path.parent, uav))["decision"] is not None
        self._events: int | None = None
        try:
            flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND
            self._events = os.open(events_path(path.parent, uav), flags, 0o644)
        except OSError as exc:
            log.warning("summary_failed", uav=uav, error=str(exc))

    def _append(self, line: list[Any]) -> None:
        if self._events is None:
            return
        try:  # one write(2) on an O_APPEND file: whole lines, and in the file once the call returns
            os.write(self._events, json.dumps(line, separators=(",", ":")).encode() + b"\n")
        except OSError as exc:  # a full disk must not kill the UAV: the summary is an account of it
            log.warning("summary_failed", uav=self.uav, error=str(exc))

    def note(self, event: str, data: dict[str, Any]) -> None:
        """Called with every telemetry event the agent emits (what the monitor would have seen)."""
        if event == tm.EV_SENSE:
            self._append(["s", data["t"], *data["cell"], data["z"], data["seq"]])
        elif event == tm.EV_MOVE:
            self._append(["m", float(data["distance"])])
        elif event == tm.EV_ARRIVE and data.get("aborted"):
            self._append(["m", -float(data.get("short", 0.0))])
        elif event == tm.EV_TEAM_STOP and not self.decided:
            self.decided = True
            self._append(["d", *(data[k] for k in ("t", "by", "at", "estimate"))])

    def write(self, agent: Agent, *, final: bool) -> None:
        """Rewrite `summary.json`; once a final one is written, a later stats tick's (the stats task
        runs on while the agent waits for `exit`) leaves it alone."""
        if self.finalized and not final:
            return
        self.finalized = self.finalized or final
        brain = agent.brain
        term = brain.termination
        doc = {
            "version": SUMMARY_VERSION,
            "uav": self.uav,
            "mission": agent.cfg.mission,
            "incarnations": self.incarnations,
            "origin_wall": agent.team_start.assembly.origin if agent.team_start is not None else None,
            "t": round(agent.clock.mission(), 4),
            "final": final,
            "stop_reason": agent.stop_reason,
            "estimate": None if term is None else round(term.estimate, 6),
            "records": sorted([list(k) for k in brain.flooded]),
            "region": tm.region_to_hex(brain.region),
            "messages_sent": {}
            if agent.bus is None
            else {ch: c["sent"] for ch, c in agent.bus.counters().items()},
        }
        tmp = self.path.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps(doc, separators=(",", ":")))
            os.replace(tmp, self.path)
        except OSError as exc:
            log.warning("summary_failed", uav=self.uav, error=str(exc))
