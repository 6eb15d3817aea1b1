"""An agent's crash journal: an append-only, fsync'd JSON-lines file in the mission's state folder.

What it keeps is what a restarted agent needs to carry on without losing a detection or owning a
cell twice: every record it fused (its own outcomes, z = 0 or 1, and the positives it received),
its responsibility region after every change (cells it offered are no longer in it, so a restart
never reclaims a cell a peer may have adopted), its pose on every arrival, and (robust) its
succession state after every change: lives, the dead, and the takeover round it is locked in. A torn last line
(the process died mid-write) is skipped on reading; everything before it was fsync'd.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import structlog

from uavsearch.brain import ProtocolState, RecordsFused, RegionChanged
from uavsearch.protocols.messages import Record

from . import telemetry as tm

if TYPE_CHECKING:
    from uavsearch.brain import Brain

log = structlog.get_logger("uavsearch.agent")


@dataclass
class Restored:
    """What a journal held: records in order, the last region (hex, `telemetry.region_to_hex`), pose."""

    records: list[Record] = field(default_factory=list)
    region_hex: str | None = None
    pose: tuple[tuple[float, float], float] | None = None
    succession: dict[str, Any] | None = None  # robust: the last `Brain.protocol_state()`
    epoch: int | None = None  # the Bus epoch of the last incarnation that journalled one
    entries: int = 0
    torn: int = 0  # lines that could not be read (a crash mid-write)


class Journal:
    def __init__(self, path: Path, fsync: bool = True) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.fsync = fsync  # False only where no crash can lose a write the OS accepted (a simulation)
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)

    def _write(self, entry: dict[str, Any]) -> None:
        os.write(self._fd, json.dumps(entry, separators=(",", ":")).encode() + b"\n")
        if self.fsync:
            os.fsync(self._fd)

    def record(self, rec: Record) -> None:
        self._write({"e": "rec", "r": rec.to_wire()})

    def region(self, region_hex: str) -> None:
        self._write({"e": "region", "hex": region_hex})

    def pose(self, position: tuple[float, float], heading: float) -> None:
        self._write({"e": "pose", "p": [position[0], position[1]], "h": heading})

    def succession(self, state: dict[str, Any]) -> None:
        self._write({"e": "succ", "s": state})

    def epoch(self, epoch: int) -> None:
        """This incarnation's Bus epoch: the next one's must be newer, whatever its clock says."""
        self._write({"e": "epoch", "n": int(epoch)})

    def note(self, notice: object, region: Callable[[], np.ndarray]) -> None:
        """Journal what a brain notice changed: a region (`region()`: R_k now; a release leaves it
        as it is), the succession state, fused records."""
        if isinstance(notice, RegionChanged) and notice.cause != "release":
            self.region(tm.region_to_hex(region()))
        elif isinstance(notice, ProtocolState):
            self.succession(notice.state)
        elif isinstance(notice, RecordsFused):
            for rec in notice.records:
                self.record(rec)

    def close(self) -> None:
        os.close(self._fd)

    @staticmethod
    def load(path: Path) -> Restored:
        out = Restored()
        if not path.is_file():
            return out
        for line in path.read_bytes().splitlines():
            try:
                entry = json.loads(line)
                kind = entry["e"]
                if kind == "rec":
                    out.records.append(Record.from_wire(entry["r"]))
                elif kind == "region":
                    out.region_hex = str(entry["hex"])
                elif kind == "pose":
                    out.pose = ((float(entry["p"][0]), float(entry["p"][1])), float(entry["h"]))
                elif kind == "succ":
                    out.succession = dict(entry["s"])
                elif kind == "epoch":
                    out.epoch = max(out.epoch or 0, int(entry["n"]))
                out.entries += 1
            except (ValueError, KeyError, TypeError, IndexError):
                out.torn += 1
        return out


def carry_on(
    brain: Brain, path: Path, grid: tuple[int, int], peers: Iterable[int], fsync: bool = True
) -> tuple[Journal, int, int | None]:
    """Carry `brain` on from the journal an earlier incarnation left at `path` (if any; its region
    a bitmap of `grid`), then keep journalling there. Returns the journal, how many entries it
    carried on from (0: a fresh start, whose region and pose are journalled at once), and the last
    incarnation's Bus epoch (None: none journalled).

    A restored brain is suspended at once: it may have been declared dead while it was down, and
    until its `peers` say (robust), it neither searches nor yields nor adopts; the questions go out
    once the bus is up."""
    old = Journal.load(path)
    if old.entries:
        region = None if old.region_hex is None else tm.region_from_hex(old.region_hex, grid)
        pos, heading = old.pose if old.pose is not None else (None, brain.heading)
        brain.restore(old.records, region, pos, heading, old.succession)
        brain.suspend(0.0, list(peers))
        log.warning("restored", uav=brain.uav, entries=old.entries, torn=old.torn, records=len(old.records))
    journal = Journal(path, fsync)
    if not old.entries:
        journal.region(tm.region_to_hex(brain.region))
        journal.pose(brain.position, brain.heading)
    return journal, old.entries, old.epoch
