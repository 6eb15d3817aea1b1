"""The monitor: the mission's measuring instrument, a separate process on the telemetry plane (SPEC section 8).

It reads only the unfaulted telemetry plane (and liveliness), never a faulted channel, so the fault
shim cannot bias what it measures. It starts the mission once every agent is ready, replays the
agents' sensing actions, flights and messages into the simulator's own `Evaluator` (so C_first,
C_all, success, rho_rev, L_team, N_msg and payload are computed exactly as in the lockstep run),
announces T_end (coverage > coverage_stop) and stops the agents, and measures what the paper could
not see:

- `double_owned_max`: the most cells owned by two or more UAVs at once, checked on every region
  change. Region telemetry is applied in causal order: an adoption waits for the owner's matching
  yield (same peer and nonce), so a reordering of telemetry between two agents cannot fake a double
  ownership (a yield always precedes its grant);
- `orphan_cells_end`: cells owned by no surviving UAV in the final regions (the part that belonged
  to a failed agent is also given as `orphan_cells_of_failed_agents`);
- `dsf_consistency`: of all (UAV, positive record) pairs that could be held at the end, the share
  actually held (the agents report their DSF record sets after a drain in which floods may
  complete). A pair "could be held" when the UAV sensed the record itself or some DSF message
  carrying it was sent to that UAV (seen in the senders' unfaulted `msg_sent` telemetry): 1.0 means
  every offer of the flood arrived and was merged; lost offers lower it. Algorithm 2 itself does
  not bring every record to every UAV — a record received before the last hop is forwarded only to
  the neighbours of that moment — so the absolute share, `dsf_coverage` (pairs held over surviving
  UAVs x positive records), is below 1 in the lockstep simulator too and is reported beside it;
- per-channel message counters (sent, arrived, delivered, dropped, duplicated, rejected) summed
  from the agents' transport counters.

It writes `metrics.json`, `telemetry.jsonl` and the figures (see `uavsearch.agents.tools.figures`).
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import structlog

from uavsearch.messages import BRAIN_MESSAGE_KINDS
from uavsearch.methods import get_method
from uavsearch.sim.metrics import Evaluator
from uavsearch.sim.scenes import Scene
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus
from uavsearch.transport.process import die_with_parent
from uavsearch.transport.session import close_session, open_session
from uavsearch.transport.wire_kinds import Control, Telemetry

from . import telemetry as tm
from .agent import session_spec
from .config import ProcessConfig, mission_params

log = structlog.get_logger("uavsearch.monitor")


@dataclass(frozen=True, kw_only=True)
class MonitorConfig(ProcessConfig):
    agents: int
    out: Path | None = None
    figures: bool = True
    progress: bool = True
    startup_timeout_s: float = 120.0  # wall: every agent ready
    mission_timeout_s: float = 600.0  # wall: from start to the stop command
    idle_s: float = 10.0  # mission seconds with every UAV loitering and no region change -> end
    min_wall_s: float = 0.5  # floor of the idle period in wall seconds
    drain_quiet_s: float = 0.3  # wall: no DSF traffic for this long ends the drain
    drain_timeout_s: float = 5.0  # wall: longest drain
    report_timeout_s: float = 8.0  # wall: waiting for the agents' final reports
    causal_timeout_s: float = 2.0  # wall: longest an adoption waits for its yield


class Monitor:
    def __init__(self, cfg: MonitorConfig) -> None:
        self.cfg = cfg
        self.scene = Scene.load(cfg.scene)
        self.params = mission_params(self.scene, cfg.params_json)
        if cfg.agents != len(self.scene.starts):
            raise ValueError(f"--agents {cfg.agents}: the scene has {len(self.scene.starts)} UAVs")
        spec = self.scene.mission_spec(self.params)
        self.k = cfg.agents
        self.cfg_dsf = get_method(cfg.method).dsf
        self.grid = tuple(self.scene.grid_size)
        # the evaluation layer: the only place besides the sensors that reads the truth
        self.ev = Evaluator(self.scene.truth.targets, self.grid, self.params.coverage_stop)  # type: ignore[arg-type]
        self.initial_owner = spec.initial_owner.copy()
        self.regions: dict[int, np.ndarray] = {k: self.initial_owner == k for k in range(self.k)}
        self.paths: dict[int, list[tuple[float, float]]] = {
            k: [(float(spec.starts[k][0]), float(spec.starts[k][1]))] for k in range(self.k)
        }
        self.queues: dict[int, deque[tuple[str, dict[str, Any], float]]] = {k: deque() for k in range(self.k)}
        self.yields_seen: set[tuple[int, int, int]] = set()  # (owner, requester, nonce)
        self.causal_waits = 0
        self.bad_telemetry: Counter[str] = Counter()
        self.causal_timeouts = 0
        self.double_owned_max = 0
        self.region_changes = 0
        self.ready: dict[int, dict[str, Any]] = {}
        self.started: set[int] = set()
        self.alive: set[int] = set()
        self.ever_alive: set[int] = set()
        self.lost: list[int] = []
        self.crashed: dict[int, str] = {}
        self.protocol_errors: Counter[int] = Counter()
        self.loiter: dict[int, bool] = {k: False for k in range(self.k)}
        self.last_activity = time.monotonic()
        self.positives: set[tuple[int, int]] = set()
        self.offered: set[tuple[int, tuple[int, int]]] = set()  # (UAV, record id) offered or sensed
        self.finals: dict[int, dict[str, Any]] = {}
        self.last_stats: dict[int, dict[str, Any]] = {}
        self.sent_by_channel: Counter[str] = Counter()
        self.recv_by_channel: Counter[str] = Counter()
        self.after_t_end = Counter[str]()
        self.t_end_mission: float | None = None
        self.t_end_wall: float | None = None
        self.mission_t = 0.0
        self.last_dsf_wall = 0.0
        self.end_reason: str | None = None
        self.wall_start: float | None = None
        self.telemetry_file: TextIO | None = None
        self.bus: Bus | None = None

    # -- telemetry intake -----------------------------------------------------------------------------
    def push(self, src: int, event: str, data: dict[str, Any]) -> None:
        if self.telemetry_file is not None:
            self.telemetry_file.write(
                json.dumps({"wall": round(time.time(), 4), "src": src, "event": event, "data": data}) + "\n"
            )
        if not 0 <= src < self.k:
            return
        self.queues[src].append((event, data, time.monotonic()))
        self.pump()

    def _blocked(self, src: int, event: str, data: dict[str, Any], since: float) -> bool:
        if event != tm.EV_REGION:
            return False
        cause = data.get("cause") or {}
        if not isinstance(cause, dict) or cause.get("type") != "adopt":
            return False
        if (cause.get("peer"), src, cause.get("nonce")) in self.yields_seen:
            return False
        if time.monotonic() - since > self.cfg.causal_timeout_s:
            self.causal_timeouts += 1
            return False
        return True

    def pump(self) -> None:
        progress = True
        while progress:
            progress = False
            for src, q in self.queues.items():
                while q:
                    event, data, since = q[0]
                    if self._blocked(src, event, data, since):
                        if not data.get("_waited"):
                            data["_waited"] = True
                            self.causal_waits += 1
                        break
                    q.popleft()
                    self.apply_safely(src, event, data)
                    progress = True

    def apply_safely(self, src: int, event: str, data: dict[str, Any]) -> None:
        """`apply`, but a malformed telemetry event is counted and logged, never raised: one bad
        event must not stop the instrument."""
        try:
            self.apply(src, event, data)
        except Exception as exc:  # noqa: BLE001 - telemetry is decoded data of any shape
            self.bad_telemetry[event] += 1
            log.warning(
                "bad_telemetry",
                src=src,
                telemetry_event=event,
                error=f"{type(exc).__name__}: {exc}"[:200],
            )

    def apply(self, src: int, event: str, data: dict[str, Any]) -> None:
        t = float(data.get("t", 0.0))
        self.mission_t = max(self.mission_t, t)
        ev = self.ev
        if event == tm.EV_READY:
            self.ready[src] = data
        elif event == tm.EV_STARTED:
            self.started.add(src)
        elif event == tm.EV_SENSE:
            cell = (int(data["cell"][0]), int(data["cell"][1]))
            z = int(data["z"])
            if z:
                rid = (src, int(data["seq"]))
                self.positives.add(rid)
                self.offered.add((src, rid))
            self.last_activity = time.monotonic()
            if ev.ended:
                self.after_t_end["sense"] += 1
                return
            ev.on_sense(src, cell, z)
            if ev.ended:
                self.t_end_mission = t
                self.t_end_wall = time.monotonic()
        elif event == tm.EV_MOVE:
            self.paths[src].append((float(data["to"][0]), float(data["to"][1])))
            self.last_activity = time.monotonic()
            if ev.ended:
                self.after_t_end["move"] += 1
            else:
                ev.on_move(float(data["distance"]))
        elif event == tm.EV_STATE:
            self.loiter[src] = bool(data.get("loiter"))
            self.last_activity = time.monotonic()
        elif event == tm.EV_REGION:
            self.set_region(src, tm.region_from_hex(data["region"], self.grid))  # type: ignore[arg-type]
            cause = data.get("cause") or {}
            if cause.get("type") == "yield":
                self.yields_seen.add((src, int(cause["peer"]), int(cause["nonce"])))
            if cause.get("type") in ("yield", "adopt"):
                self.region_changes += 1
                self.last_activity = time.monotonic()
        elif event == tm.EV_MSG_SENT:
            ch = str(data["channel"])
            self.sent_by_channel[ch] += 1
            if ch == keys.DSF:
                self.last_dsf_wall = time.monotonic()
            kind = str(data["kind"])
            if kind == "dsf":
                dst = int(data["dst"])
                if dst in self.finals:  # offered after the receiver reported: it cannot hold it
                    self.after_t_end["dsf_offers_after_final"] += 1
                else:
                    for r in data["body"].get("r", ()):
                        self.offered.add((dst, (int(r[0]), int(r[1]))))
            model = BRAIN_MESSAGE_KINDS.get(kind)
            if model is None:
                return
            if ev.ended:
                self.after_t_end[f"msg_{kind}"] += 1
                return
            ev.on_message(model.from_wire(src, int(data["dst"]), data["body"]))  # type: ignore[attr-defined]
        elif event == tm.EV_MSG_RECV:
            self.recv_by_channel[str(data["channel"])] += 1
            if data.get("channel") == keys.DSF:
                self.last_dsf_wall = time.monotonic()
        elif event == tm.EV_ERROR:
            if data.get("what") == "protocol":
                self.protocol_errors[src] += 1
            else:
                self.crashed[src] = str(data.get("detail", ""))
        elif event == tm.EV_STATS:
            self.last_stats[src] = data
        elif event == tm.EV_FINAL:
            self.finals[src] = data
            self.set_region(src, tm.region_from_hex(data["region"], self.grid))  # type: ignore[arg-type]

    def set_region(self, src: int, region: np.ndarray) -> None:
        self.regions[src] = region
        owners = self.owner_count()
        self.double_owned_max = max(self.double_owned_max, int((owners >= 2).sum()))

    # -- helpers ---------------------------------------------------------------------------------------
    def control(self, command: str, **args: Any) -> None:
        assert self.bus is not None
        self.bus.send_control(Control(src=tm.MONITOR_ID, command=command, args=args))

    def progress(self, text: str) -> None:
        if self.cfg.progress:
            print(
                f"[monitor {time.monotonic() - (self.wall_start or time.monotonic()):6.1f}s] {text}",
                file=sys.stderr,
                flush=True,
            )

    async def _telemetry(self, sub: Any) -> None:
        async for msg in sub:
            body = msg.body
            if isinstance(body, Telemetry):
                self.push(msg.src, body.event, dict(body.data))

    async def _liveliness(self, q: asyncio.Queue[tuple[int, bool]]) -> None:
        while True:
            uav, alive = await q.get()
            if not 0 <= uav < self.k:
                continue
            if alive:
                self.alive.add(uav)
                self.ever_alive.add(uav)
            else:
                self.alive.discard(uav)
                if uav in self.ready and uav not in self.finals and uav not in self.lost:
                    self.lost.append(uav)

    async def _until(self, cond: Any, timeout: float, step: float = 0.05) -> bool:
        """Wait for a condition with a deadline (the pump also runs here for causal timeouts)."""
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(step)
            self.pump()
        return True

    def _failure(self) -> str | None:
        if self.lost:
            return "agent " + ", ".join(map(str, self.lost)) + " lost (liveliness token gone)"
        if self.crashed:
            k, d = next(iter(self.crashed.items()))
            return f"agent {k} crashed: {d}"
        return None

    # -- the mission -------------------------------------------------------------------------------------
    async def run(self) -> dict[str, Any]:
        cfg = self.cfg
        if cfg.out is not None:
            cfg.out.mkdir(parents=True, exist_ok=True)
            self.telemetry_file = open(cfg.out / "telemetry.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        session = open_session(session_spec(cfg.mode, cfg.listen, cfg.connect, cfg.zenoh_config))
        tasks: list[asyncio.Task[Any]] = []
        self.wall_start = time.monotonic()
        try:
            async with Bus(session, mission=cfg.mission, me=tm.MONITOR_ID) as bus:
                self.bus = bus
                sub = bus.subscribe([keys.TELEMETRY], everything=True, maxsize=100_000)
                alive_q = bus.watch_alive()
                bus.declare_alive()  # agents stop by themselves if the monitor disappears
                tasks += [
                    asyncio.create_task(self._telemetry(sub)),
                    asyncio.create_task(self._liveliness(alive_q)),
                ]
                self.progress(f"waiting for {self.k} agents on mission {cfg.mission!r}")
                ok = await self._until(
                    lambda: (
                        len(self.ready) == self.k and len(self.alive) == self.k or self._failure() is not None
                    ),
                    cfg.startup_timeout_s,
                )
                if not ok or self._failure():
                    missing = sorted(set(range(self.k)) - set(self.ready))
                    self.end_reason = (
                        self._failure() or f"agents {missing} not ready within {cfg.startup_timeout_s:.0f}s"
                    )
                    return self.finish(started=False)
                # start barrier: resend until every agent confirms
                t_start = time.monotonic()
                while (
                    len(self.started) < self.k and time.monotonic() - t_start < 10.0 and not self._failure()
                ):
                    self.control(tm.CMD_START)
                    await self._until(lambda: len(self.started) == self.k, 0.5)
                self.progress(
                    f"mission started: {self.k} agents, profile {cfg.profile}, speed x{cfg.speed:g}"
                )
                self.wall_start = time.monotonic()
                self.end_reason = await self._supervise()
                self.progress(f"stopping: {self.end_reason}")
                self.control(tm.CMD_STOP, reason=self.end_reason)
                t_stop = time.monotonic()
                await self._until(
                    lambda: time.monotonic() - max(self.last_dsf_wall, t_stop) > cfg.drain_quiet_s,
                    cfg.drain_timeout_s,
                )
                expected = lambda: set(range(self.k)) - set(self.lost) - set(self.crashed)  # noqa: E731
                t_rep = time.monotonic()
                while time.monotonic() - t_rep < cfg.report_timeout_s and not expected() <= set(self.finals):
                    self.control(tm.CMD_REPORT)
                    await self._until(lambda: expected() <= set(self.finals), 1.0)
                self.control(tm.CMD_EXIT)
                await asyncio.sleep(0)  # let the put leave before the summary work
                return self.finish(started=True)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            close_session(session)
            if self.telemetry_file is not None:
                self.telemetry_file.close()

    async def _supervise(self) -> str:
        cfg = self.cfg
        last_print = 0.0
        idle_wall = max(cfg.min_wall_s, cfg.idle_s / cfg.speed)
        while True:
            await asyncio.sleep(0.05)
            self.pump()
            now = time.monotonic()
            if now - last_print >= 1.0:
                last_print = now
                self.progress(
                    f"t={self.mission_t:7.1f}s coverage={self.ev.coverage:.3f} targets={len(self.ev.discovered)}/{len(self.ev.targets)} "
                    f"msgs={self.ev.n_msg} loitering={sum(self.loiter.values())}/{self.k} double_owned_max={self.double_owned_max}"
                )
            if self.ev.ended:
                return f"T_end: coverage {self.ev.coverage:.3f} > {self.params.coverage_stop}"
            failure = self._failure()
            if failure:
                return failure
            if all(self.loiter.values()) and now - self.last_activity > idle_wall:
                return "every UAV loiters with nothing left"
            if now - (self.wall_start or now) > cfg.mission_timeout_s:
                return f"mission timeout ({cfg.mission_timeout_s:.0f}s wall)"

    # -- results ----------------------------------------------------------------------------------------
    def message_counters(self) -> dict[str, dict[str, Any]]:
        total: dict[str, dict[str, Any]] = {}
        for k in range(self.k):
            snap = self.finals.get(k) or self.last_stats.get(k)
            if not snap:
                continue
            for ch, c in snap.get("counters", {}).items():
                t = total.setdefault(
                    ch,
                    {
                        "sent": 0,
                        "arrived": 0,
                        "delivered": 0,
                        "duplicated": 0,
                        "dropped": 0,
                        "rejected": 0,
                        "dropped_by": {},
                        "rejected_by": {},
                    },
                )
                for f in ("sent", "arrived", "delivered", "duplicated"):
                    t[f] += int(c.get(f, 0))
                for f, by in (("dropped", "dropped_by"), ("rejected", "rejected_by")):
                    for reason, n in dict(c.get(f, {})).items():
                        t[f] += int(n)
                        t[by][reason] = t[by].get(reason, 0) + int(n)
                over = dict(c.get("overflow", {}))
                if over:
                    t.setdefault("overflow", 0)
                    t["overflow"] += sum(int(n) for n in over.values())
        return dict(sorted(total.items()))

    def dsf_consistency(self) -> tuple[float | None, dict[str, Any]]:
        """(dsf_consistency, detail with dsf_coverage); see the module docstring."""
        holders = [k for k in range(self.k) if k in self.finals]
        if not holders or not self.cfg_dsf:
            return None, {
                "positives": len(self.positives),
                "holders": len(holders),
                "dsf_coverage": None,
            }
        have = {k: {(int(x[0]), int(x[1])) for x in self.finals[k].get("dsf_records", [])} for k in holders}
        could = [(k, rid) for (k, rid) in self.offered if k in have and rid in self.positives]
        held = sum(1 for k, rid in could if rid in have[k])
        held_all = sum(len(have[k] & self.positives) for k in holders)
        possible_all = len(holders) * len(self.positives)
        detail = {
            "positives": len(self.positives),
            "holders": len(holders),
            "could_pairs": len(could),
            "held_pairs": held,
            "dsf_coverage": held_all / possible_all if possible_all else 1.0,
        }
        return (held / len(could) if could else 1.0), detail

    def _summed(self, section: str) -> dict[str, int]:
        """Integer counters of one section of the agents' final (or last) snapshots, summed."""
        total: Counter[str] = Counter()
        for k in range(self.k):
            snap = self.finals.get(k) or self.last_stats.get(k) or {}
            for name, v in dict(snap.get(section, {})).items():
                if isinstance(v, int) and not isinstance(v, bool):
                    total[name] += v
        return dict(total)

    def owner_count(self) -> np.ndarray:
        """How many UAVs own each cell, in the monitor's causal view of the regions."""
        return np.sum(np.stack([r.astype(np.int16) for r in self.regions.values()]), axis=0)

    def finish(self, *, started: bool) -> dict[str, Any]:
        cfg = self.cfg
        owners = self.owner_count()
        # a failed agent's region has no surviving owner: orphaned too, and counted apart
        gone = set(self.lost) | set(self.crashed)
        alive_owners = np.sum(
            np.stack(
                [r.astype(np.int16) for k, r in self.regions.items() if k not in gone]
                or [np.zeros(self.grid, np.int16)]
            ),
            axis=0,
        )
        orphans = int((alive_owners == 0).sum())
        orphans_protocol = int((owners == 0).sum())
        self.double_owned_max = max(self.double_owned_max, int((owners >= 2).sum()))
        consistency, cons_detail = self.dsf_consistency()
        agents = [
            {key: self.ready.get(k, {}).get(key) for key in ("pid", "host", "netns")} | {"uav": k}
            for k in range(self.k)
        ]
        failure = self._failure()
        trial = self.ev.result(
            self.scene.seed,
            runtime="zenoh",
            method=cfg.method,
            profile=cfg.profile,
            speed=cfg.speed,
            mission=cfg.mission,
            panel=self.scene.panel,
            agents=agents,
            double_owned_max=self.double_owned_max,
            orphan_cells_end=orphans,
            orphan_cells_of_failed_agents=orphans - orphans_protocol,
            dsf_consistency=consistency,
            dsf_coverage=cons_detail.get("dsf_coverage"),
            dsf_detail=cons_detail,
            messages=self.message_counters(),
            messages_sent_by_agents=dict(self.sent_by_channel),
            messages_reaching_brains=dict(self.recv_by_channel),
            after_t_end=dict(self.after_t_end),
            end_reason=self.end_reason,
            failed_agents=sorted(set(self.lost) | set(self.crashed)),
            failure=failure,
            protocol_errors=dict(self.protocol_errors),
            region_changes=self.region_changes,
            causal_waits=self.causal_waits,
            bad_telemetry=dict(self.bad_telemetry),
            causal_timeouts=self.causal_timeouts,
            t_end_mission_s=self.t_end_mission,
            mission_time_s=self.mission_t,
            cells_transferred=sum(
                int(f.get("brain", {}).get("cells_adopted", 0)) for f in self.finals.values()
            ),
            reported=sorted(self.finals),
            agent_counters=self._summed("agent"),
            brain_stats=self._summed("brain"),
            started=started,
            wall_s=round(time.monotonic() - (self.wall_start or time.monotonic()), 3),
        )
        doc = trial.model_dump(mode="json")
        if cfg.out is not None:
            (cfg.out / "metrics.json").write_text(json.dumps(doc, indent=1) + "\n")
            if cfg.figures and started:
                from .tools.figures import FigureData, draw_figures

                try:
                    doc["figures"] = [str(p) for p in draw_figures(FigureData.from_monitor(self), cfg.out)]
                    (cfg.out / "metrics.json").write_text(json.dumps(doc, indent=1) + "\n")
                except Exception as exc:  # noqa: BLE001 - figures must not lose the metrics
                    log.warning("figures_failed", error=str(exc))
        return doc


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
    except asyncio.CancelledError:  # SIGINT/SIGTERM before the end: no results
        return {"end_reason": "interrupted"}, 130
    if not doc.get("started"):
        return doc, 3
    if doc.get("failure"):
        return doc, 2
    if str(doc.get("end_reason", "")).startswith("mission timeout"):
        return doc, 4
    return doc, 0


def format_table(doc: dict[str, Any]) -> str:
    """The readable metrics table the launcher prints."""

    def f(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}" if not math.isnan(v) else "nan"
        return str(v)

    rows = [
        ("scene", f"panel {doc.get('panel')} seed {doc.get('scene_seed')}"),
        (
            "method / profile",
            f"{doc.get('method')} / {doc.get('profile')} (speed x{doc.get('speed')})",
        ),
        ("end", doc.get("end_reason")),
        ("C_first", doc.get("C_first")),
        ("C_all", doc.get("C_all")),
        ("success", doc.get("success")),
        ("targets found", f"{doc.get('targets_found')}"),
        ("rho_rev", doc.get("rho_rev")),
        ("L_team (cells)", doc.get("L_team")),
        ("N_msg", doc.get("N_msg")),
        (
            "payload bytes / values x8",
            f"{doc.get('payload_bytes')} / {8 * int(doc.get('payload_values') or 0)}",
        ),
        ("double_owned_max", doc.get("double_owned_max")),
        ("orphan_cells_end", doc.get("orphan_cells_end")),
        ("dsf_consistency", doc.get("dsf_consistency")),
        ("dsf_coverage", doc.get("dsf_coverage")),
        ("protocol errors", sum((doc.get("protocol_errors") or {}).values())),
        ("mission time (s)", doc.get("mission_time_s")),
        ("wall (s)", doc.get("wall_s")),
    ]
    w = max(len(r[0]) for r in rows)
    lines = [f"{k:<{w}}  {f(v)}" for k, v in rows]
    msgs = doc.get("messages") or {}
    if msgs:
        lines.append("")
        lines.append(
            f"{'channel':<16}{'sent':>8}{'arrived':>9}{'delivered':>10}{'dropped':>9}{'dup':>6}{'rejected':>9}"
        )
        for ch, c in msgs.items():
            lines.append(
                f"{ch:<16}{c['sent']:>8}{c['arrived']:>9}{c['delivered']:>10}{c['dropped']:>9}{c['duplicated']:>6}{c['rejected']:>9}"
            )
    return "\n".join(lines)
