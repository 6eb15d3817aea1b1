"""The monitor's results: the metrics document of a mission (`metrics.json`, figures) and its table,
as functions of the ledger.

`finish` turns the ledger and the mission's `Ending` into the simulator's `TrialMetrics` with the
measurements of the Zenoh runtime beside them: double ownership, orphaned cells, DSF consistency and
coverage, the agents' transport counters summed per channel, failures and the end reason. It reads
the ledger and changes nothing in it, so it may be called again (the interrupted monitor does).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavsearch.cli.output import format_pairs, write_json
from uavsearch.cli.output import format_table as format_columns
from uavsearch.sim.metrics import Evaluator

from .. import telemetry as tm
from .base import MonitorConfig, log
from .ledger import Ledger

_COUNTER_FIELDS = ("sent", "arrived", "delivered", "duplicated")
_REASON_FIELDS = (("dropped", "dropped_by"), ("rejected", "rejected_by"))


@dataclass(frozen=True)
class Ending:
    """How the mission ended, beside the ledger: whether it started, why it ended, the wall seconds
    from its start, the telemetry the monitor's own intake dropped (None without an intake)."""

    started: bool
    end_reason: str | None
    wall_s: float | None
    telemetry_lost: int | None = None


def finish(ledger: Ledger, cfg: MonitorConfig, ending: Ending) -> dict[str, Any]:
    """The metrics document; written to `out/metrics.json` (with the figures) when `cfg.out` is set."""
    # the measurements in mission-time order, not in the order telemetry happened to arrive
    live_t_end = ledger.t_end_mission
    ev, causal_t_end = ledger.causal_evaluator()
    t_end = causal_t_end if causal_t_end is not None or live_t_end is None else live_t_end
    fields = _run_fields(ledger, cfg) | ownership(ledger) | _dsf_fields(ledger) | _traffic_fields(ledger)
    fields["t_end_arrival_order_s"] = live_t_end
    if ledger.local:  # the paper's rule adds nothing: its documents (and digests) stay as they were
        fields["termination"] = term = termination(ledger, causal_t_end)
        if "unseen_senses" in term:
            n = sum(term["unseen_senses"].values())
            fields["notes"] = [
                f"the monitor never heard of {n} sensing actions (it began listening after the team "
                "started, or telemetry was lost): its coverage figures, T_end and stop verdicts are "
                "those of what it heard; `uavsearch collect` on the agents' summaries gives them whole"
            ]
            log.warning("unseen sensing actions", per_uav=term["unseen_senses"])
    trial = ev.result(ledger.setup.scene.seed, **fields, **_outcome_fields(ledger, ending, t_end))
    doc = trial.model_dump(mode="json")
    if cfg.out is not None:
        _write_results(doc, cfg, ledger, ev, ending.started)
    return doc


def termination(ledger: Ledger, oracle_t: float | None) -> dict[str, Any]:
    """How the mission ended. `rule`: "oracle" (the paper's: the monitor stops the team when the
    team-wide union crosses coverage_stop) or "local" (each agent stops on the team's own decision,
    `uavsearch.protocols.coverage`). Under the local rule: `oracle_t_end_s`, when the union crossed
    (measured, not acted on); `stops`, each agent's stop (`t`) and the decision it stopped on (made
    `at` by `by`; its `estimate` then); `termination_lag_s` (p50, p99, max of stop - oracle_t_end_s);
    `early_stops`, stops before the crossing (must be 0); `never_stopped`, agents in the mission at
    the end that never stopped on a decision (must be empty)."""
    stops = {
        k: {"t": ev.t, "by": ev.by, "at": ev.at, "estimate": ev.estimate}
        for k, ev in ledger.team_stops.items()
    }
    gone = set(ledger.lost) | set(ledger.crashed)
    doc = {
        "rule": ledger.setup.params.termination,
        "oracle_t_end_s": oracle_t,
        **stop_figures(oracle_t, stops, ledger.started - gone),
    }
    unseen = ledger.unseen_senses()  # (counted only while observing: the simulation's documents
    if unseen:  # and their digests stay as they were)
        doc["unseen_senses"] = {str(k): n for k, n in unseen.items()}
    return doc


def stop_figures(
    oracle_t: float | None, stops: dict[int, dict[str, Any]], present: set[int]
) -> dict[str, Any]:
    """`stops` (each UAV's stop `t` and its decision), `termination_lag_s`, `early_stops` and
    `never_stopped` of the UAVs `present` at the end, against the oracle T_end (see `termination`)."""
    stops = dict(sorted(stops.items()))
    lags = sorted(d["t"] - oracle_t for d in stops.values()) if oracle_t is not None else []
    return {
        "stops": {str(k): {f: d[f] for f in ("t", "by", "at", "estimate")} for k, d in stops.items()},
        "termination_lag_s": _lag_quantiles(lags),
        "early_stops": sum(1 for d in stops.values() if oracle_t is None or d["t"] < oracle_t),
        "never_stopped": sorted(k for k in present if k not in stops),
    }


def _lag_quantiles(lags: list[float]) -> dict[str, float | None]:
    if not lags:
        return {"p50": None, "p99": None, "max": None}
    q = np.quantile(np.asarray(lags), [0.5, 0.99])
    return {"p50": round(float(q[0]), 4), "p99": round(float(q[1]), 4), "max": round(lags[-1], 4)}


# -- sums over the agents' reports -------------------------------------------------------------------
def _snapshot(ledger: Ledger, k: int) -> tm.Stats | None:
    """UAV `k`'s final report, or else its last periodic stats (None if neither arrived)."""
    return ledger.finals.get(k) or ledger.last_stats.get(k)


def message_counters(ledger: Ledger) -> dict[str, dict[str, Any]]:
    """The agents' transport counters (`Bus.counters()`), summed per channel."""
    total: dict[str, dict[str, Any]] = {}
    for k in range(ledger.k):
        snap = _snapshot(ledger, k)
        for ch, c in (snap.counters if snap else {}).items():
            _add_counters(total.setdefault(ch, _zero_counters()), c)
    return dict(sorted(total.items()))


def _summed(ledger: Ledger, section: str) -> dict[str, int]:
    """Integer counters of one section (`agent`, `brain`) of the agents' final (or last) snapshots,
    summed."""
    total: Counter[str] = Counter()
    for k in range(ledger.k):
        snap = _snapshot(ledger, k)
        for name, v in (getattr(snap, section) if snap else {}).items():
            if isinstance(v, int) and not isinstance(v, bool):
                total[name] += v
    return dict(total)


def dsf_consistency(ledger: Ledger) -> tuple[float | None, dict[str, Any]]:
    """(dsf_consistency, detail with dsf_coverage); see the `uavsearch.agents.monitor` docstring."""
    holders = [k for k in range(ledger.k) if k in ledger.finals]
    if not holders or not ledger.setup.dsf:
        return None, {
            "positives": len(ledger.positives),
            "holders": len(holders),
            "dsf_coverage": None,
        }
    have = {k: {(int(x[0]), int(x[1])) for x in ledger.finals[k].dsf_records} for k in holders}
    could = [(k, rid) for (k, rid) in ledger.offered if k in have and rid in ledger.positives]
    held = sum(1 for k, rid in could if rid in have[k])
    held_all = sum(len(have[k] & ledger.positives) for k in holders)
    possible_all = len(holders) * len(ledger.positives)
    detail = {
        "positives": len(ledger.positives),
        "holders": len(holders),
        "could_pairs": len(could),
        "held_pairs": held,
        "dsf_coverage": held_all / possible_all if possible_all else 1.0,
    }
    return (held / len(could) if could else 1.0), detail


# -- the metrics document --------------------------------------------------------------------------
def ownership(ledger: Ledger) -> dict[str, Any]:
    """Double ownership (the most over the run, the final regions included) and orphaned cells of the
    final regions."""
    # a failed agent's region has no surviving owner: orphaned too, and counted apart
    gone = set(ledger.lost) | set(ledger.crashed)
    alive_owners = _owners(ledger, [k for k in ledger.regions if k not in gone])
    orphans = int((alive_owners == 0).sum())
    orphans_protocol = int((_owners(ledger, list(ledger.regions)) == 0).sum())
    return {
        "double_owned_max": max(ledger.double_owned_max, int((ledger.owner_count() >= 2).sum())),
        "orphan_cells_end": orphans,
        "orphan_cells_of_failed_agents": orphans - orphans_protocol,
    }


def _owners(ledger: Ledger, uavs: list[int]) -> np.ndarray:
    """How many of `uavs` own each cell in their last reported regions."""
    return np.sum(
        np.stack([ledger.regions[k].astype(np.int16) for k in uavs] or [np.zeros(ledger.grid, np.int16)]),
        axis=0,
    )


def _run_fields(ledger: Ledger, cfg: MonitorConfig) -> dict[str, Any]:
    """How the mission was run: runtime, method, profile, speed, scene and agents."""
    agents = []
    for k in range(ledger.k):
        ready, final = ledger.ready.get(k), ledger.finals.get(k)
        row = {key: getattr(ready, key) if ready else None for key in ("pid", "host", "netns", "startup_s")}
        extra = {"uav": k, "rss_mb_max": final.rss_mb_max if final else None}
        if final is not None and final.cpu_s is not None:  # a real process (a simulated one has none)
            extra["cpu_s"] = final.cpu_s
        agents.append(row | extra)
    return {
        "runtime": "zenoh",
        "method": cfg.method,
        "profile": cfg.profile,
        "protocol": ledger.setup.params.protocol,
        "quiescence_s": cfg.quiescence_s,
        "speed": cfg.speed,
        "mission": cfg.mission,
        "panel": ledger.setup.scene.panel,
        "agents": agents,
    }


def _dsf_fields(ledger: Ledger) -> dict[str, Any]:
    consistency, detail = dsf_consistency(ledger)
    return {
        "dsf_consistency": consistency,
        "dsf_coverage": detail.get("dsf_coverage"),
        "dsf_detail": detail,
    }


def _events_lost(ledger: Ledger) -> int | None:
    """Positive records sensed in the mission that no agent holds at the end (a crash lost them);
    None without DSF (records are not reported then) or without any final report."""
    if not ledger.setup.dsf or not ledger.finals:
        return None
    held = {(int(r[0]), int(r[1])) for f in ledger.finals.values() for r in f.dsf_records}
    return len(ledger.positives - held)


def _unsurvived(ledger: Ledger) -> str | None:
    """Robust: a lost agent whose cells the team did not all take over is a failure after all."""
    if not (ledger.survivable() and ledger.lost):
        return None
    orphans = int(ownership(ledger)["orphan_cells_end"])
    if orphans == 0:
        return None
    lost = ", ".join(map(str, ledger.lost))
    return f"agent {lost} lost (liveliness token gone); {orphans} of its cells never taken over"


def _unsafe(ledger: Ledger) -> str | None:
    """A broken safety invariant fails the mission, whatever else went well."""
    double = int(ownership(ledger)["double_owned_max"])
    if double:
        return f"safety: {double} cells owned by two acting UAVs at once (double_owned_max)"
    return None


def _reaching_brains(ledger: Ledger) -> dict[str, int]:
    """Brain messages that reached a brain, per channel: summed from the agents' final (or last)
    snapshots, which count them (`brain_recv`); a log whose agents reported each one as a
    `msg_recv` event is counted from those."""
    total: Counter[str] = Counter(ledger.recv_by_channel)
    for k in range(ledger.k):
        snap = _snapshot(ledger, k)
        for ch, n in (snap.brain_recv if snap else {}).items():
            total[str(ch)] += int(n)
    return dict(total)


def _mission_time(ledger: Ledger, t_end: float | None) -> float:
    """The mission's length: T_end's mission time when it was reached, else the time at `stop`
    (events of the drain after it, or of an agent that woke late, do not lengthen it)."""
    if t_end is not None:
        return float(t_end)
    stop = ledger.mission_t_stop
    return float(ledger.mission_t if stop is None else min(stop, ledger.mission_t))


def _traffic_fields(ledger: Ledger) -> dict[str, Any]:
    return {
        "messages": message_counters(ledger),
        "messages_sent_by_agents": dict(ledger.sent_by_channel),
        "messages_reaching_brains": _reaching_brains(ledger),
        "after_t_end": dict(ledger.after_t_end),
    }


def _outcome_fields(ledger: Ledger, ending: Ending, t_end: float | None) -> dict[str, Any]:
    """How the mission ended, the protocol's health and the agents' own counters."""
    unsurvived = _unsurvived(ledger)
    return {
        "end_reason": ending.end_reason,
        "failed_agents": sorted(set(ledger.lost) | set(ledger.crashed)),
        "failure": ledger.failure() or _unsafe(ledger) or unsurvived,
        "losses_survived": sorted(ledger.lost) if ledger.survivable() and not unsurvived else [],
        "takeovers": ledger.takeovers,
        "settle_wall_s": ledger.settle_wall_s,
        "unsettled_at_report": ledger.unsettled_at_report,
        "stale_region_events": ledger.stale_regions,
        "protocol_errors": dict(ledger.protocol_errors),
        "region_changes": ledger.region_changes,
        "causal_waits": ledger.causal_waits,
        "bad_telemetry": dict(ledger.bad_telemetry),
        "causal_timeouts": ledger.causal_timeouts,
        "telemetry_lost": ending.telemetry_lost,
        "t_end_mission_s": t_end,
        "mission_time_s": _mission_time(ledger, t_end),
        "cells_transferred": sum(int(f.brain.get("cells_adopted", 0)) for f in ledger.finals.values()),
        "reported": sorted(ledger.finals),
        "restarts": ledger.restarts,
        "events_lost": _events_lost(ledger),
        "agent_counters": _summed(ledger, "agent"),
        "brain_stats": _summed(ledger, "brain"),
        "started": ending.started,
        "wall_s": ending.wall_s,
    }


def _write_results(
    doc: dict[str, Any], cfg: MonitorConfig, ledger: Ledger, ev: Evaluator, started: bool
) -> None:
    out = cfg.out
    assert out is not None
    write_json(doc, out / "metrics.json")
    if not (cfg.figures and started):
        return
    from ..tools.figures import FigureData, draw_figures

    try:
        data = FigureData.from_ledger(ledger, ev, cfg.method, cfg.profile)
        doc["figures"] = [str(p) for p in draw_figures(data, out)]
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
    term = doc.get("termination")
    if term:  # local termination: how late the team learnt it was done, and whether any stopped early
        lag = term.get("termination_lag_s") or {}
        pairs[4:4] = [
            ("oracle T_end (s)", term.get("oracle_t_end_s")),
            ("termination lag p50 / max (s)", f"{lag.get('p50')} / {lag.get('max')}"),
            ("early_stops / never_stopped", f"{term.get('early_stops')} / {term.get('never_stopped')}"),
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
