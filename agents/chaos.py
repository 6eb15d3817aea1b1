"""Faults injected into a running mission by the launcher: real signals to real processes.

- `--kill WHO@MISSION_SECONDS`: SIGKILL (never a graceful stop) to agent WHO (a UAV index), the
  `router` or the `monitor`, that many mission seconds after the monitor started the mission;
- `--freeze UAV@MISSION_SECONDS:WALL_SECONDS`: SIGSTOP to that agent, then SIGCONT after that many
  wall seconds (15 s outlasts a Zenoh session lease: its peers see it vanish).
Mission time is wall time since the start × `--speed`; the start is the `started.json` the monitor
writes in the mission's output folder. Each fault done is logged with its wall time in
`chaos.json` beside `metrics.json`.
"""

from __future__ import annotations

import heapq
import json
import os
import re
import signal
import subprocess
import threading
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

from uavsearch.transport.clock import Clock

_KILL = re.compile(r"^(?P<who>\d+|router|monitor)@(?P<t>\d+(\.\d*)?)$")
_FREEZE = re.compile(r"^(?P<who>\d+)@(?P<t>\d+(\.\d*)?):(?P<w>\d+(\.\d*)?)$")


@dataclass(frozen=True)
class Fault:
    kind: str  # "kill" or "freeze"
    who: str  # "agent K", "router" or "monitor"
    at_s: float  # mission seconds after the start
    wall_s: float = 0.0  # freeze: how long it stays stopped (wall seconds)
    restart: bool = False  # kill of an agent: start it again at once (`--restart`)


def parse_kill(text: str) -> Fault:
    m = _KILL.match(text)
    if m is None:
        raise ValueError(f"--kill {text!r}: give WHO@MISSION_SECONDS, WHO a UAV index, router or monitor")
    who = m["who"]
    return Fault("kill", who if who in ("router", "monitor") else f"agent {int(who)}", float(m["t"]))


def parse_freeze(text: str) -> Fault:
    m = _FREEZE.match(text)
    if m is None:
        raise ValueError(f"--freeze {text!r}: give UAV@MISSION_SECONDS:WALL_SECONDS, e.g. 1@10:15")
    if float(m["w"]) <= 0:
        raise ValueError(f"--freeze {text!r}: the freeze lasts a positive number of wall seconds")
    return Fault("freeze", f"agent {int(m['who'])}", float(m["t"]), float(m["w"]))


def check_faults(faults: list[Fault], agents: int) -> None:
    for f in faults:
        if f.restart and not (f.kind == "kill" and f.who.startswith("agent ")):
            raise ValueError(f"--restart: only a killed agent is started again, not the {f.who}")
        if f.who.startswith("agent ") and not 0 <= int(f.who.split()[1]) < agents:
            raise ValueError(f"--{f.kind} {f.who}: the mission has agents 0..{agents - 1}")


class Chaos(threading.Thread):
    """Applies the faults at their mission times; stops early when `stop` is set."""

    def __init__(
        self,
        faults: list[Fault],
        procs: Mapping[str, subprocess.Popen[bytes]],
        out: Path,
        speed: float,
        say: Callable[[str], None],
        respawn: Callable[[str], subprocess.Popen[bytes]] | None = None,
        clock: Clock | None = None,
    ) -> None:
        """`respawn(who)`, given, starts a killed agent again (`--restart`); `clock` gives the time of
        day the start in `started.json` is compared with (default: the real clock)."""
        super().__init__(name="chaos", daemon=True)
        self.respawn = respawn
        self.faults = sorted(faults, key=lambda f: f.at_s)
        self.procs, self.out, self.speed, self.say = procs, out, speed, say
        self.clock = Clock() if clock is None else clock
        self.stop = threading.Event()
        self.done: list[dict[str, object]] = []

    def run(self) -> None:
        """Each fault at its time, and each freeze's SIGCONT at its own: faults overlap as their times
        say (a second freeze starts while the first agent is still stopped)."""
        start = self._start_wall()
        if start is None:
            return
        due: list[tuple[float, int, Fault, subprocess.Popen[bytes] | None]] = [
            (start + f.at_s / self.speed, i, f, None) for i, f in enumerate(self.faults)
        ]
        heapq.heapify(due)
        n = len(due)
        while due:
            at, _, f, stopped = heapq.heappop(due)
            if self.stop.wait(max(0.0, at - self.clock.wall())):
                return
            if stopped is not None:  # the end of a freeze
                if stopped.poll() is None:
                    os.kill(stopped.pid, signal.SIGCONT)
                    self.say(f"chaos: SIGCONT to {f.who} (pid {stopped.pid})")
                continue
            p = self._apply(f)
            if p is not None and f.kind == "freeze":
                heapq.heappush(due, (self.clock.wall() + f.wall_s, n, f, p))
                n += 1
        (self.out / "chaos.json").write_text(json.dumps(self.done, indent=1) + "\n")

    def _start_wall(self) -> float | None:
        from .standalone import mission_origin

        while (start := mission_origin(self.out)) is None:
            if self.stop.wait(0.1):
                return None
        return start

    def _apply(self, f: Fault) -> subprocess.Popen[bytes] | None:
        """Do fault `f` now; the process it stopped (a freeze), or None."""
        p = self.procs.get(f.who)
        if p is None or p.poll() is not None:
            self.say(f"chaos: {f.who} is not running; {f.kind} at {f.at_s:g} s skipped")
            return None
        self.done.append({**asdict(f), "pid": p.pid, "wall_time": self.clock.wall()})
        if f.kind == "kill":
            os.kill(p.pid, signal.SIGKILL)
            self.say(f"chaos: SIGKILL to {f.who} (pid {p.pid}) at mission {f.at_s:g} s")
            if f.restart and self.respawn is not None:
                p.wait(10.0)
                new = self.respawn(f.who)
                self.say(f"chaos: {f.who} started again (pid {new.pid}); it carries on from its journal")
            return None
        os.kill(p.pid, signal.SIGSTOP)
        self.say(f"chaos: SIGSTOP to {f.who} (pid {p.pid}) at mission {f.at_s:g} s for {f.wall_s:g} wall s")
        return p

    def finish(self) -> list[dict[str, object]]:
        """Stop, resume anything still frozen (so that it can be terminated), the faults applied."""
        self.stop.set()
        if self.is_alive():
            self.join(5.0)
        for f in self.faults:
            p = self.procs.get(f.who)
            if f.kind == "freeze" and p is not None and p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
        return self.done
