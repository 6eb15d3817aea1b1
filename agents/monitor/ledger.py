"""The monitor's ledger: what it measures, updated by one small handler per telemetry event.

The agents' sensing actions, flights and messages are replayed into the simulator's own
`Evaluator` (`uavsearch.sim.metrics`); beside it the ledger keeps the responsibility regions in
causal order (and the most cells ever owned twice), the DSF records offered to and held by each UAV,
the per-channel message counts, and who was ready, started, crashed or lost.

Two evaluators: the live one takes events as they arrive and only decides when to stop the mission;
the measurements come from `causal_evaluator`, which replays the same events in mission-time order
(every agent stamps each event with the shared mission clock). Telemetry from a loaded host arrives
seconds late and interleaved differently from how it happened, and coverage, C_first, C_all and
T_end depend on the order of sensing actions across UAVs: in arrival order a late sense can end the
mission after one that came later in fact. When the live evaluator ends, the events it has seen all
happened by the latest mission time among them, and they already pass the threshold, so the causal
T_end is no later than that: the mission always runs past it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from uavsearch.protocols.messages import BRAIN_MESSAGE_KINDS
from uavsearch.sim.metrics import Evaluator

from .. import telemetry as tm
from ..config import REAL_HOST, Host
from .base import MonitorBase, MonitorConfig

#: One telemetry event's handler: (source UAV, event data, the event's mission time).
Handler = Callable[[int, dict[str, Any], float], None]


class Ledger(MonitorBase):
    def __init__(self, cfg: MonitorConfig, host: Host = REAL_HOST) -> None:
        super().__init__(cfg, host)
        spec = self.spec
        # the evaluation layer: the only place besides the sensors that reads the truth
        self.ev = Evaluator(self.scene.truth.targets, self.grid, self.params.coverage_stop)
        self.initial_owner = spec.initial_owner.copy()
        self.regions: dict[int, np.ndarray] = {k: self.initial_owner == k for k in range(self.k)}
        self.paths: dict[int, list[tuple[float, float]]] = {
            k: [(float(spec.starts[k][0]), float(spec.starts[k][1]))] for k in range(self.k)
        }
        self.yields_seen: set[tuple[int, int, int]] = set()  # (owner, requester, nonce)
        # robust succession: whose region (of which life) the team took over, who gave one up
        self.taken: dict[int, int] = {}
        self.voided: dict[int, int] = {}
        self.takeovers = 0  # takeover rounds completed, summed over the agents
        self.stale_regions = 0  # region events of a life the team had taken over (ignored)
        self.double_owned_max = 0
        self.region_changes = 0
        # the evaluator's inputs as (mission time, arrival index, what, args), for `causal_evaluator`
        self.timeline: list[tuple[float, int, str, tuple[Any, ...]]] = []
        self.applied_t: dict[int, float] = {}  # the latest mission time applied from each UAV
        # who takes part
        self.ready: dict[int, dict[str, Any]] = {}
        self.started: set[int] = set()
        self.alive: set[int] = set()
        self.ever_alive: set[int] = set()
        self.lost: list[int] = []
        self.down: dict[int, float] = {}  # started agents whose token vanished -> when (wall)
        self.rejoining: dict[int, int] = {}  # restarted agents waiting for `start` -> their pid
        self.restarts = 0
        self.crashed: dict[int, str] = {}
        self.protocol_errors: Counter[int] = Counter()
        self.loiter: dict[int, bool] = {k: False for k in range(self.k)}
        self.last_activity = self.clock()
        # DSF records: the positives sensed, (UAV, record id) pairs offered or sensed, final holdings
        self.positives: set[tuple[int, int]] = set()
        self.offered: set[tuple[int, tuple[int, int]]] = set()
        self.finals: dict[int, dict[str, Any]] = {}
        self.last_stats: dict[int, dict[str, Any]] = {}
        # counters
        self.sent_by_channel: Counter[str] = Counter()
        self.recv_by_channel: Counter[str] = Counter()
        self.after_t_end = Counter[str]()
        self.causal_waits = 0  # adoptions held back for their yield
        self.causal_timeouts = 0  # adoptions applied without their yield
        self.bad_telemetry: Counter[str] = Counter()  # malformed events per event name
        self.t_end_mission: float | None = None
        self.t_end_wall: float | None = None
        self.mission_t = 0.0
        self.mission_t_stop: float | None = None  # the mission time when `stop` was commanded
        self.handlers: dict[str, Handler] = {
            tm.EV_READY: self._on_ready,
            tm.EV_STARTED: self._on_started,
            tm.EV_SENSE: self._on_sense,
            tm.EV_MOVE: self._on_move,
            tm.EV_ARRIVE: self._on_arrive,
            tm.EV_STATE: self._on_state,
            tm.EV_REGION: self._on_region,
            tm.EV_MSG_SENT: self._on_msg_sent,
            tm.EV_MSG_RECV: self._on_msg_recv,
            tm.EV_ERROR: self._on_error,
            tm.EV_STATS: self._on_stats,
            tm.EV_FINAL: self._on_final,
        }

    def apply(self, src: int, event: str, data: dict[str, Any]) -> None:
        """Account one telemetry event (in causal order: see `Intake.pump`); unknown events only
        advance the mission clock."""
        t = float(data.get("t", 0.0))
        if not math.isfinite(t):
            raise ValueError(f"mission time {t!r}")  # counted as bad telemetry by `apply_safely`
        self.mission_t = max(self.mission_t, t)
        self.applied_t[src] = max(self.applied_t.get(src, -math.inf), t)
        handler = self.handlers.get(event)
        if handler is not None:
            handler(src, data, t)

    # -- the handlers ------------------------------------------------------------------------------------
    def _on_ready(self, src: int, data: dict[str, Any], t: float) -> None:
        before = self.ready.get(src)
        if src in self.started and before is not None and data.get("pid") != before.get("pid"):
            # a new incarnation of an agent already in the mission: it carries on from its journal
            self.restarts += 1
            self.rejoining[src] = int(data.get("pid") or 0)
            self.down.pop(src, None)
        self.ready[src] = data

    def _on_started(self, src: int, data: dict[str, Any], t: float) -> None:
        self.started.add(src)
        self.rejoining.pop(src, None)

    def _on_sense(self, src: int, data: dict[str, Any], t: float) -> None:
        cell = (int(data["cell"][0]), int(data["cell"][1]))
        z = int(data["z"])
        if z:
            rid = (src, int(data["seq"]))
            self.positives.add(rid)
            self.offered.add((src, rid))
        self.last_activity = self.clock()
        self._record(t, "sense", (src, cell, z))
        if self.ev.ended:
            self.after_t_end["sense"] += 1
            return
        self.ev.on_sense(src, cell, z)
        if self.ev.ended:
            self.t_end_mission = t
            self.t_end_wall = self.clock()

    def _on_move(self, src: int, data: dict[str, Any], t: float) -> None:
        self.paths[src].append((float(data["to"][0]), float(data["to"][1])))
        self.last_activity = self.clock()
        self._record(t, "move", (float(data["distance"]),))
        if self.ev.ended:
            self.after_t_end["move"] += 1
        else:
            self.ev.on_move(float(data["distance"]))

    def _on_arrive(self, src: int, data: dict[str, Any], t: float) -> None:
        """A flight ended early (a new record arrived): it ends where the UAV stopped, and the part
        not flown is taken off L_team (the move counted the whole planned distance)."""
        if not data.get("aborted"):
            return
        self.paths[src][-1] = (float(data["pos"][0]), float(data["pos"][1]))
        self._record(t, "short", (float(data.get("short", 0.0)),))
        if not self.ev.ended:
            self.ev.travel -= float(data.get("short", 0.0))

    def _on_state(self, src: int, data: dict[str, Any], t: float) -> None:
        if "loiter" in data:
            self.loiter[src] = bool(data["loiter"])
        self.last_activity = self.clock()

    def _on_region(self, src: int, data: dict[str, Any], t: float) -> None:
        cause = data.get("cause") or {}
        kind = cause.get("type")
        dead = [(int(u), int(life)) for u, life in cause.get("dead") or ()]
        if kind == "void":
            for u, life in dead:
                if u == src:
                    self.voided[src] = max(self.voided.get(src, -1), life)
        elif src in self.taken and self.voided.get(src, -1) < self.taken[src]:
            self.stale_regions += 1  # sent in a life whose region is the team's now
            return
        if kind == "takeover":
            self.takeovers += 1
            for u, life in dead:  # the dead UAV's claim ends with that life: first, so no false double
                if self.voided.get(u, -1) < life:
                    self.taken[u] = max(self.taken.get(u, -1), life)
                    self.regions[u] = np.zeros(self.grid, dtype=bool)
            self.last_activity = self.clock()
        self.set_region(src, tm.region_from_hex(data["region"], self.grid))
        if cause.get("type") == "yield":
            self.yields_seen.add((src, int(cause["peer"]), int(cause["nonce"])))
        if cause.get("type") in ("yield", "adopt", "reclaim"):
            self.region_changes += 1
            self.last_activity = self.clock()

    def _on_msg_sent(self, src: int, data: dict[str, Any], t: float) -> None:
        ch = str(data["channel"])
        self.sent_by_channel[ch] += 1
        kind = str(data["kind"])
        if kind == "dsf":
            self._note_offer(int(data["dst"]), data["body"])
        model = BRAIN_MESSAGE_KINDS.get(kind)
        if model is None:
            return
        msg = model.from_wire(src, int(data["dst"]), data["body"])  # type: ignore[attr-defined]
        self._record(t, "message", (msg,))
        if self.ev.ended:
            self.after_t_end[f"msg_{kind}"] += 1
            return
        self.ev.on_message(msg)

    def _note_offer(self, dst: int, body: dict[str, Any]) -> None:
        """The records of one DSF message become pairs that `dst` could hold at the end."""
        if dst in self.finals:  # offered after the receiver reported: it cannot hold it
            self.after_t_end["dsf_offers_after_final"] += 1
            return
        for r in body.get("r", ()):
            self.offered.add((dst, (int(r[0]), int(r[1]))))
        ids = body.get("i", ())  # robust: advertised ids (flat origin, seq pairs) the peer must end up with
        for k in range(0, len(ids) - 1, 2):
            self.offered.add((dst, (int(ids[k]), int(ids[k + 1]))))

    def _on_msg_recv(self, src: int, data: dict[str, Any], t: float) -> None:
        self.recv_by_channel[str(data["channel"])] += 1

    def _on_error(self, src: int, data: dict[str, Any], t: float) -> None:
        if data.get("what") == "protocol":
            self.protocol_errors[src] += 1
        else:
            self.crashed[src] = str(data.get("detail", ""))

    def _on_stats(self, src: int, data: dict[str, Any], t: float) -> None:
        self.last_stats[src] = data

    def _on_final(self, src: int, data: dict[str, Any], t: float) -> None:
        self.finals[src] = data
        self.set_region(src, tm.region_from_hex(data["region"], self.grid))

    # -- the causal evaluation ---------------------------------------------------------------------
    def _record(self, t: float, what: str, args: tuple[Any, ...]) -> None:
        self.timeline.append((t, len(self.timeline), what, args))

    def causal_evaluator(self) -> tuple[Evaluator, float | None]:
        """The evaluator fed every recorded sense, move and message in mission-time order (ties in
        arrival order, which keeps each agent's own order), up to T_end; and T_end's mission time
        (None when the coverage threshold was never passed)."""
        ev = Evaluator(self.scene.truth.targets, self.grid, self.params.coverage_stop)
        for t, _, what, args in sorted(self.timeline, key=lambda e: (e[0], e[1])):
            if what == "sense":
                ev.on_sense(*args)
                if ev.ended:
                    return ev, t
            elif what == "move":
                ev.on_move(*args)
            elif what == "short":
                ev.travel -= args[0]
            else:
                ev.on_message(*args)
        return ev, None

    # -- regions and failures ------------------------------------------------------------------------
    def set_region(self, src: int, region: np.ndarray) -> None:
        self.regions[src] = region
        owners = self.owner_count()
        self.double_owned_max = max(self.double_owned_max, int((owners >= 2).sum()))

    def survivable(self) -> bool:
        """Robust: the team goes on without a lost agent (its neighbours take its cells over)."""
        return self.params.protocol == "robust"

    def takeover_pending(self) -> bool:
        """Robust: an agent that is down or lost still owns cells in the monitor's view: the team has
        not taken them over yet, so a team that only loiters is waiting for them, not done."""
        return self.survivable() and any(self.regions[k].any() for k in set(self.down) | set(self.lost))

    def owner_count(self) -> np.ndarray:
        """How many UAVs own each cell, in the monitor's causal view of the regions."""
        return np.sum(np.stack([r.astype(np.int16) for r in self.regions.values()]), axis=0)

    def _failure(self) -> str | None:
        if self.lost and not self.survivable():
            return "agent " + ", ".join(map(str, self.lost)) + " lost (liveliness token gone)"
        if self.crashed:
            k, d = next(iter(self.crashed.items()))
            return f"agent {k} crashed: {d}"
        return None
