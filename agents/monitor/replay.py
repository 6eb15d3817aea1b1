"""The monitor's measurements rebuilt from its telemetry log, when the monitor itself died.

The monitor appends every telemetry event to `OUT/telemetry.jsonl` as it arrives, before the causal
pump applies it (`Intake.push`). Feeding those lines, in their order, through the intake of a fresh
`Monitor` rebuilds the ledger the dead monitor had, and `finish` sums it up exactly as the live one
would have: the same `Evaluator`, the same causal order of region changes. The replay's clock is the
wall time written on each line, so an adoption waits for its yield just as long as it did live; the
adoptions still waiting at the end of the log (their yield was never written) are applied last.

What the log cannot give: the events the monitor received but had not yet written (its file buffer
at the moment of death; a torn last line is skipped), liveliness (agents lost that way are not
named), the agents' final reports (the mission never reached them: DSF consistency and the final
regions are those of the last periodic reports and region changes) and the quiescence.

The replay opens no session and never writes `telemetry.jsonl` (a `Monitor` writes it only from
`run`); with `cfg.out` set, `finish` writes `metrics.json` (and the figures) there.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uavsearch.cli.output import write_json
from uavsearch.transport.clock import Clock

from ..config import Host
from .base import MonitorConfig
from .control import Monitor


class _LogClock:
    """The replay's clock: the wall time of the line being replayed (never goes back)."""

    def __init__(self, start: float) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance_to(self, wall: float) -> None:
        self.now = max(self.now, wall)


def telemetry_lines(path: Path) -> Iterator[dict[str, Any] | None]:
    """Each line of a telemetry log as `{"wall", "src", "event", "data"}`, or None for a line that is
    not one (the torn last line of a monitor killed while writing)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        for text in f:
            try:
                line = json.loads(text)
            except ValueError:
                yield None
                continue
            ok = (
                isinstance(line, dict)
                and isinstance(line.get("src"), int)
                and isinstance(line.get("event"), str)
                and isinstance(line.get("data"), dict)
            )
            yield line if ok else None


def rebuild_from_telemetry(
    cfg: MonitorConfig,
    telemetry: Path,
    end_reason: str,
    *,
    started_wall: float | None = None,
) -> dict[str, Any]:
    """The metrics document of the mission logged in `telemetry` (a monitor's `telemetry.jsonl`),
    ended for `end_reason`; `started_wall` is the mission start (`started.json`'s `wall_time`),
    from which `wall_s` counts. With `cfg.out` set, `metrics.json` is written there."""
    clock = _LogClock(started_wall or 0.0)
    mon = Monitor(cfg, Host(clock=Clock(monotonic=clock)))
    replayed = skipped = 0
    for line in telemetry_lines(telemetry):
        if line is None:
            skipped += 1
            continue
        if isinstance(line.get("wall"), (int, float)):
            clock.advance_to(float(line["wall"]))
        mon.intake.push(line["src"], line["event"], line["data"])
        replayed += 1
    last_wall = clock.now
    clock.advance_to(clock.now + cfg.causal_timeout_s + 1.0)  # adoptions whose yield was never logged
    mon.intake.pump()
    mon.wall_start = started_wall
    mon.end_reason = end_reason
    doc = mon.finish(started=bool(mon.ledger.started))
    doc["wall_s"] = round(last_wall - started_wall, 3) if started_wall else None  # to the last line
    doc["rebuilt_from_telemetry"] = True
    doc["telemetry_lines_replayed"] = replayed
    doc["telemetry_lines_skipped"] = skipped
    if cfg.out is not None:
        write_json(doc, cfg.out / "metrics.json")
    return doc
