"""The monitor's results: the metrics document of a mission (`metrics.json`, figures) and its table.

`finish` turns the ledger into the simulator's `TrialMetrics` with the measurements of the Zenoh
runtime beside them: double ownership, orphaned cells, DSF consistency and coverage, the agents'
transport counters summed per channel, failures and the end reason.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from uavsearch.cli.output import format_pairs, write_json
from uavsearch.cli.output import format_table as format_columns
from uavsearch.transport import keys

from ..config import REAL_HOST, Host
from .base import MonitorConfig, log
from .ledger import Ledger

_COUNTER_FIELDS = ("sent", "arrived", "delivered", "duplicated")
_REASON_FIELDS = (("dropped", "dropped_by"), ("rejected", "rejected_by"))


class Results(Ledger):
    def __init__(self, cfg: MonitorConfig, host: Host = REAL_HOST) -> None:
        super().__init__(cfg, host)
        self.end_reason: str | None = None
        self.wall_start: float | None = None  # wall (monotonic) of the mission start

    # -- sums over the agents' reports ---------------------------------------------------------------
    def _snapshot(self, k: int) -> dict[str, Any]:
        """UAV `k`'s final report, or else its last periodic stats (empty if neither arrived)."""
        return self.finals.get(k) or self.last_stats.get(k) or {}

    def message_counters(self) -> dict[str, dict[str, Any]]:
        """The agents' transport counters (`Bus.counters()`), summed per channel."""
        total: dict[str, dict[str, Any]] = {}
        for k in range(self.k):
            for ch, c in self._snapshot(k).get("counters", {}).items():
                _add_counters(total.setdefault(ch, _zero_counters()), c)
        return dict(sorted(total.items()))

    def _summed(self, section: str) -> dict[str, int]:
        """Integer counters of one section of the agents' final (or last) snapshots, summed."""
        total: Counter[str] = Counter()
        for k in range(self.k):
            for name, v in dict(self._snapshot(k).get(section, {})).items():
                if isinstance(v, int) and not isinstance(v, bool):
                    total[name] += v
        return dict(total)

    def dsf_consistency(self) -> tuple[float | None, dict[str, Any]]:
        """(dsf_consistency, detail with dsf_coverage); see the `uavsearch.agents.monitor` docstring."""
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

    # -- the metrics document --------------------------------------------------------------------------
    def _ownership(self) -> dict[str, Any]:
        """Double ownership and orphaned cells of the final regions."""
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
        return {
            "double_owned_max": self.double_owned_max,
            "orphan_cells_end": orphans,
            "orphan_cells_of_failed_agents": orphans - orphans_protocol,
        }

    def _run_fields(self) -> dict[str, Any]:
        """How the mission was run: runtime, method, profile, speed, scene and agents."""
        cfg = self.cfg
        agents = [
            {key: self.ready.get(k, {}).get(key) for key in ("pid", "host", "netns", "startup_s")}
            | {"uav": k, "rss_mb_max": self.finals.get(k, {}).get("rss_mb_max")}
            for k in range(self.k)
        ]
        return {
            "runtime": "zenoh",
            "method": cfg.method,
            "profile": cfg.profile,
            "protocol": self.params.protocol,
            "quiescence_s": cfg.quiescence_s,
            "speed": cfg.speed,
            "mission": cfg.mission,
            "panel": self.scene.panel,
            "agents": agents,
        }

    def _dsf_fields(self) -> dict[str, Any]:
        consistency, detail = self.dsf_consistency()
        return {
            "dsf_consistency": consistency,
            "dsf_coverage": detail.get("dsf_coverage"),
            "dsf_detail": detail,
        }

    def _events_lost(self) -> int | None:
        """Positive records sensed in the mission that no agent holds at the end (a crash lost them);
        None without DSF (records are not reported then) or without any final report."""
        if not self.cfg_dsf or not self.finals:
            return None
        held = {(int(r[0]), int(r[1])) for f in self.finals.values() for r in f.get("dsf_records", [])}
        return len(self.positives - held)

    def _unsurvived(self) -> str | None:
        """Robust: a lost agent whose cells the team did not all take over is a failure after all."""
        if not (self.survivable() and self.lost):
            return None
        orphans = int(self._ownership()["orphan_cells_end"])
        if orphans == 0:
            return None
        lost = ", ".join(map(str, self.lost))
        return f"agent {lost} lost (liveliness token gone); {orphans} of its cells never taken over"

    def _reaching_brains(self) -> dict[str, int]:
        """Brain messages that reached a brain, per channel: summed from the agents' final (or last)
        snapshots, which count them (`brain_recv`); a log from agents that reported each one as a
        `msg_recv` event is counted from those."""
        total: Counter[str] = Counter(self.recv_by_channel)
        for k in range(self.k):
            for ch, n in dict(self._snapshot(k).get("brain_recv", {})).items():
                total[str(ch)] += int(n)
        return dict(total)

    def _telemetry_lost(self) -> int | None:
        """Telemetry events the monitor's own intake dropped (its backlog limit, or a full queue): a
        mission measured with losses says so. None when rebuilt from the log (no intake then)."""
        bus = getattr(self, "bus", None)
        if bus is None:
            return None
        c = bus.counters().get(keys.TELEMETRY, {})
        return sum(int(n) for n in dict(c.get("overflow", {})).values())

    def _mission_time(self) -> float:
        """The mission's length: T_end's mission time when it was reached, else the time at `stop`
        (events of the drain after it, or of an agent that woke late, do not lengthen it)."""
        if self.t_end_mission is not None:
            return float(self.t_end_mission)
        stop = self.mission_t_stop
        return float(self.mission_t if stop is None else min(stop, self.mission_t))

    def _traffic_fields(self) -> dict[str, Any]:
        return {
            "messages": self.message_counters(),
            "messages_sent_by_agents": dict(self.sent_by_channel),
            "messages_reaching_brains": self._reaching_brains(),
            "after_t_end": dict(self.after_t_end),
        }

    def _outcome_fields(self, started: bool) -> dict[str, Any]:
        """How the mission ended, the protocol's health and the agents' own counters."""
        return {
            "end_reason": self.end_reason,
            "failed_agents": sorted(set(self.lost) | set(self.crashed)),
            "failure": self._failure() or self._unsurvived(),
            "losses_survived": sorted(self.lost) if self.survivable() and not self._unsurvived() else [],
            "takeovers": self.takeovers,
            "stale_region_events": self.stale_regions,
            "protocol_errors": dict(self.protocol_errors),
            "region_changes": self.region_changes,
            "causal_waits": self.causal_waits,
            "bad_telemetry": dict(self.bad_telemetry),
            "causal_timeouts": self.causal_timeouts,
            "telemetry_lost": self._telemetry_lost(),
            "t_end_mission_s": self.t_end_mission,
            "mission_time_s": self._mission_time(),
            "cells_transferred": sum(
                int(f.get("brain", {}).get("cells_adopted", 0)) for f in self.finals.values()
            ),
            "reported": sorted(self.finals),
            "restarts": self.restarts,
            "events_lost": self._events_lost(),
            "agent_counters": self._summed("agent"),
            "brain_stats": self._summed("brain"),
            "started": started,
            "wall_s": round(self.clock() - (self.wall_start or self.clock()), 3),
        }

    def finish(self, *, started: bool) -> dict[str, Any]:
        """The metrics document; written to `out/metrics.json` (with the figures) when `out` is set."""
        ownership = self._ownership()  # first: it also updates double_owned_max
        # the measurements in mission-time order, not in the order telemetry happened to arrive
        live_t_end = self.t_end_mission
        self.ev, causal_t_end = self.causal_evaluator()
        if causal_t_end is not None or live_t_end is None:
            self.t_end_mission = causal_t_end
        fields = self._run_fields() | ownership | self._dsf_fields() | self._traffic_fields()
        fields["t_end_arrival_order_s"] = live_t_end
        trial = self.ev.result(self.scene.seed, **fields, **self._outcome_fields(started))
        doc = trial.model_dump(mode="json")
        if self.cfg.out is not None:
            self._write_results(doc, started)
        return doc

    def _write_results(self, doc: dict[str, Any], started: bool) -> None:
        out = self.cfg.out
        assert out is not None
        write_json(doc, out / "metrics.json")
        if not (self.cfg.figures and started):
            return
        from ..tools.figures import FigureData, draw_figures

        try:
            doc["figures"] = [str(p) for p in draw_figures(FigureData.from_monitor(self), out)]
            write_json(doc, out / "metrics.json")
        except Exception as exc:  # figures must not lose the metrics
            log.warning("figures_failed", error=str(exc))


def _zero_counters() -> dict[str, Any]:
    return {
        "sent": 0,
        "arrived": 0,
        "delivered": 0,
        "duplicated": 0,
        "dropped": 0,
        "rejected": 0,
        "dropped_by": {},
        "rejected_by": {},
    }


def _add_counters(total: dict[str, Any], c: dict[str, Any]) -> None:
    """Add one agent's counters of one channel to the channel's total."""
    for f in _COUNTER_FIELDS:
        total[f] += int(c.get(f, 0))
    for f, by in _REASON_FIELDS:
        for reason, n in dict(c.get(f, {})).items():
            total[f] += int(n)
            total[by][reason] = total[by].get(reason, 0) + int(n)
    over = dict(c.get("overflow", {}))
    if over:
        total.setdefault("overflow", 0)
        total["overflow"] += sum(int(n) for n in over.values())


def format_table(doc: dict[str, Any]) -> str:
    """The readable metrics table the launcher prints."""
    pairs = [
        ("scene", f"panel {doc.get('panel')} seed {doc.get('scene_seed')}"),
        ("method / profile", f"{doc.get('method')} / {doc.get('profile')} (speed x{doc.get('speed')})"),
        ("protocol", doc.get("protocol")),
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
    text = format_pairs(pairs)
    msgs = doc.get("messages") or {}
    if msgs:
        text += "\n\n" + format_channels(msgs)
    return text


_CHANNEL_COLUMNS = (  # (header, counter, width)
    ("channel", "", 16),
    ("sent", "sent", 8),
    ("arrived", "arrived", 9),
    ("delivered", "delivered", 10),
    ("dropped", "dropped", 9),
    ("dup", "duplicated", 6),
    ("rejected", "rejected", 9),
)


def format_channels(msgs: dict[str, dict[str, Any]]) -> str:
    """The per-channel message counters (`message_counters`) as a table."""
    rows = [[ch, *(c[f] for _, f, _ in _CHANNEL_COLUMNS[1:])] for ch, c in msgs.items()]
    return format_columns(
        [h for h, _, _ in _CHANNEL_COLUMNS],
        rows,
        widths=[w for _, _, w in _CHANNEL_COLUMNS],
        sep="",
    )
