"""What the launcher saw of a mission, and the metrics document it writes from it (`out/metrics.json`).

The monitor's metrics are the mission's measurements; the launcher completes them with what only it
sees: how every process exited, which agents failed, the router's death in a peer mission, the
faults injected, and, when the monitor died without writing its metrics, the measurements rebuilt
from the telemetry log it wrote as it went (`uavsearch.agents.monitor.replay`).
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavsearch.cli.output import Progress, one_line, write_json
from uavsearch.transport.clock import Clock

if TYPE_CHECKING:
    from .launcher import MissionOptions

# what the sensing actions make: filled in from the agents' summaries when the monitor missed some
SENSED_FIELDS = (
    "C_first", "C_all", "success", "rho_rev", "C_end", "L_team", "sensing_actions", "targets_found",
)  # fmt: skip


def describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with code {rc}"


def _doubtful(doc: dict[str, Any]) -> bool:
    """Whether the monitor's stop verdicts may rest on telemetry it never had: it counted sensing
    actions it did not hear (`unseen_senses`), it lost telemetry, or it judged a stop early or a UAV
    never stopped (a UAV's last sensing actions lost leave no gap to count, and its union then
    crosses late or never). The summaries hold every sensing action, so a stop that was really
    early is early there too."""
    term = doc.get("termination") or {}
    return bool(
        term.get("unseen_senses") or doc.get("telemetry_lost") or term.get("early_stops")
        or term.get("never_stopped")
    )  # fmt: skip


def fill_from_summaries(doc: dict[str, Any], out: Path) -> None:
    """The monitor's stop verdicts are doubtful (`_doubtful`): the figures the sensing actions make
    (`SENSED_FIELDS`) and the `termination` section, with its oracle T_end, are taken from the
    agents' summaries, which hold every one (`uavsearch collect`, also written to
    `collected.json`); the rest (ownership, DSF, traffic, `t_end_mission_s`) stay the monitor's."""
    from .collect import CollectError, collect

    try:
        team = collect(out)
    except CollectError as exc:
        doc.setdefault("notes", []).append(f"the agents' summaries could not fill them in: {exc}")
        return
    write_json(team, out / "collected.json")
    unseen = doc["termination"].get("unseen_senses")
    for key in SENSED_FIELDS:
        doc[key] = team[key]
    doc["termination"] = {**team["termination"], "from": "summaries"}
    if unseen:
        doc["termination"]["unseen_senses"] = unseen
    doc.setdefault("notes", []).append(
        f"{', '.join(SENSED_FIELDS)} and `termination` are the agents' summaries' (collected.json)"
    )


def started_wall(out: Path) -> float | None:
    """The time of day the mission started at (the monitor's `started.json` in `out`, else the agents'
    own origin from their summaries), or None before."""
    from .standalone import mission_origin

    return mission_origin(out)


class MissionRecord:
    """The launcher's observations of one mission (`procs` is the launcher's own map of its
    children, by name, as it changes) and the metrics document made of them."""

    def __init__(
        self, opts: MissionOptions, procs: dict[str, subprocess.Popen[bytes]], clock: Clock, say: Progress
    ) -> None:
        self.opts = opts
        self.procs = procs
        self.clock = clock
        self.say = say
        self.t0 = say.t0
        self.failed: dict[int, str] = {}  # agent -> how it exited, when it failed
        self.router_exit: str | None = None  # how the router ended, when it died during a peer mission
        self.notes: list[str] = []  # what the launcher saw that the monitor's metrics do not say
        self.monitor_death_t: float | None = None  # mission seconds when the monitor was seen dead
        self.faults_done: list[dict[str, object]] = []  # the chaos injector's log

    def collect(self, mission: str, out: Path, abnormal: str) -> dict[str, Any]:
        """The monitor's metrics completed with the processes' exits and failures; `out/metrics.json`."""
        metrics_path = out / "metrics.json"
        mon = self.procs.get("monitor")
        if self.local and (mon is None or mon.poll() not in (None, 0)):  # no monitor at the end
            assert mon is None or mon.returncode is not None
            at = "" if self.monitor_death_t is None else f" at mission t={self.monitor_death_t:.1f}s"
            gone = "" if mon is None else f"the monitor {describe_exit(mon.returncode)}{at}"
            doc, monitor_death = self._team_doc(out, gone), ""
        else:
            doc, monitor_death = self._monitor_doc(mission, out)
            if self.local and _doubtful(doc):
                fill_from_summaries(doc, out)
        if self.local:
            self._judge_stops(doc)
        abnormal = abnormal or monitor_death
        doc.setdefault("runtime", "zenoh")
        doc["mission"] = mission
        doc["endpoint"] = self.opts.endpoint
        doc["out"] = str(out)
        doc["agents"] = self._agents_section(doc)
        doc["monitor_exit"] = None if mon is None or mon.returncode is None else describe_exit(mon.returncode)
        if self.router_exit is not None:
            doc["router_exit"] = self.router_exit
        if self.notes:
            doc["notes"] = [*(doc.get("notes") or []), *self.notes]
        if self.opts.faults:
            doc["chaos"] = self.faults_done
        self._failed_agents(doc)
        if abnormal:  # the launcher's reason overrides: the monitor did not end this mission
            doc["failure"] = doc["end_reason"] = abnormal
        elif doc.get("failure") and not doc.get("end_reason"):
            doc["end_reason"] = "failed"
        doc["wall_s"] = round(self.clock.monotonic() - self.t0, 3)
        write_json(doc, metrics_path)
        leftover = [n for n, p in self.procs.items() if p.poll() is None]
        if leftover:  # cannot happen after cleanup(); say so loudly if it ever does
            doc["leftover_processes"] = leftover
        return doc

    @property
    def local(self) -> bool:
        """The team ends its own mission (`termination="local"`): the monitor only watches it."""
        values = json.loads(self.opts.params_json) if self.opts.params_json else {}
        return bool(values.get("termination") == "local")

    def _team_doc(self, out: Path, monitor_death: str) -> dict[str, Any]:
        """A team that ended its own mission with no monitor at its end (none was started, or it died):
        the metrics the agents' summaries give (`uavsearch.agents.collect`), with what happened to
        the monitor as a note, not as a failure."""
        from .collect import CollectError, collect

        try:
            doc = collect(out)
        except CollectError as exc:
            return {"failure": f"no metrics: {exc}"}
        write_json(doc, out / "collected.json")
        if monitor_death:
            doc["notes"] = [f"{monitor_death}; the team went on and ended its mission by itself"]
        term = doc["termination"]
        doc["end_reason"] = "the team stopped by itself" if term["stops"] else "no UAV stopped on a decision"
        return doc

    @staticmethod
    def _judge_stops(doc: dict[str, Any]) -> None:
        """Under the local rule, with or without a monitor: a UAV that stopped before the oracle
        T_end, or one in the mission at its end that never stopped on a decision, is a `failure`."""
        term = doc.get("termination") or {}
        if doc.get("failure") or "early_stops" not in term:
            return
        if term["early_stops"]:
            doc["failure"] = f"{term['early_stops']} UAVs stopped before the oracle T_end"
        elif term["never_stopped"]:
            doc["failure"] = f"UAVs {term['never_stopped']} never stopped on a decision"

    def _failed_agents(self, doc: dict[str, Any]) -> None:
        """`failed_agents`: every agent that failed or was lost; those the team survived (the monitor's
        `losses_survived`, robust protocol) are no `failure`."""
        named = sorted(set(self.failed) | set(doc.get("failed_agents") or []))
        doc["failed_agents"] = named
        survived = set(doc.get("losses_survived") or [])
        fatal = [k for k in named if k not in survived]
        if fatal and not doc.get("failure"):
            doc["failure"] = "; ".join(f"agent {k} {self.failed.get(k, 'lost')}" for k in fatal)

    def _monitor_doc(self, mission: str, out: Path) -> tuple[dict[str, Any], str]:
        """(the monitor's metrics, "" or how it died). Whatever it wrote when it ended by itself (also
        when stopped early: it writes what was flown so far); when it died without writing them (a
        signal, a crash), its measurements rebuilt from its telemetry log."""
        mon = self.procs.get("monitor")
        if mon is None or mon.poll() is None:
            return {}, ""
        metrics_path = out / "metrics.json"
        if mon.returncode >= 0 and metrics_path.exists():
            try:
                return json.loads(metrics_path.read_text()), ""
            except ValueError:
                pass  # torn: rebuilt below
        at = "" if self.monitor_death_t is None else f" at mission t={self.monitor_death_t:.1f}s"
        death = f"the monitor {describe_exit(mon.returncode)}{at}"
        telemetry = out / "telemetry.jsonl"
        if not telemetry.exists():
            return {}, f"{death}: its measurements are lost"
        reason = f"{death}; measurements rebuilt from telemetry.jsonl up to its death"
        try:
            doc = self._rebuild(mission, out, telemetry, reason)
        except Exception as exc:  # a failed rebuild must not lose the launcher's own record
            return {}, f"{death}: its measurements are lost (rebuilding them failed: {one_line(exc)})"
        self.say(f"{death}: its measurements were rebuilt from {telemetry}")
        return doc, reason

    def _rebuild(self, mission: str, out: Path, telemetry: Path, reason: str) -> dict[str, Any]:
        from .monitor import MonitorConfig
        from .monitor.replay import rebuild_from_telemetry

        o = self.opts
        cfg = MonitorConfig(
            scene=out / "scene.json",
            agents=o.agents,
            out=out,
            figures=o.figures,
            progress=False,
            mission=mission,
            method=o.method,
            profile=o.profile,
            speed=o.speed,
            params_json=o.params_json,
        )
        started = started_wall(out)
        return rebuild_from_telemetry(cfg, telemetry, reason, started_wall=started)

    def _agents_section(self, doc: dict[str, Any]) -> list[dict[str, Any]]:
        """The monitor's view of each agent (pid, host, netns) with its process's exit."""
        agents_doc = {a["uav"]: a for a in doc.get("agents", [])}
        for k in range(self.opts.agents):
            child = self.procs.get(f"agent {k}")
            a = agents_doc.setdefault(
                k, {"uav": k, "pid": child.pid if child else None, "host": socket.gethostname()}
            )
            a["pid"] = a.get("pid") or (child.pid if child else None)
            a["exit"] = (
                describe_exit(child.returncode)
                if child is not None and child.returncode is not None
                else None
            )
        return [agents_doc[k] for k in sorted(agents_doc)]
