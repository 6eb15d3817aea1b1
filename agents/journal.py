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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.protocols.messages import Record


@dataclass
class Restored:
    """What a journal held: records in order, the last region (hex, `telemetry.region_to_hex`), pose."""

    records: list[Record] = field(default_factory=list)
    region_hex: str | None = None
    pose: tuple[tuple[float, float], float] | None = None
    succession: dict[str, Any] | None = None  # robust: the last `Brain.protocol_state()`
    entries: int = 0
    torn: int = 0  # lines that could not be read (a crash mid-write)


class Journal:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)

    def _write(self, entry: dict[str, Any]) -> None:
        os.write(self._fd, json.dumps(entry, separators=(",", ":")).encode() + b"\n")
        os.fsync(self._fd)

    def record(self, rec: Record) -> None:
        self._write({"e": "rec", "r": rec.to_wire()})

    def region(self, region_hex: str) -> None:
        self._write({"e": "region", "hex": region_hex})

    def pose(self, position: tuple[float, float], heading: float) -> None:
        self._write({"e": "pose", "p": [position[0], position[1]], "h": heading})

    def succession(self, state: dict[str, Any]) -> None:
        self._write({"e": "succ", "s": state})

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
                out.entries += 1
            except (ValueError, KeyError, TypeError, IndexError):
                out.torn += 1
        return out
