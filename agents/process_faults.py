"""Process faults for the deterministic simulation: what `uavsearch mission --kill/--freeze/--restart`
does to real processes, done to simulated ones (`uavsearch.agents.simulate`).

- `kill`: SIGKILL at `at_s` mission seconds: nothing of the agent runs again, its sessions close (its
  liveliness token vanishes at once, as when its links drop). With `restart_s`, a new incarnation
  starts that many mission seconds later from the crash journal, exactly as `--restart` starts one.
- `freeze`: SIGSTOP at `at_s`, SIGCONT `for_s` seconds later. Meanwhile the agent runs nothing and
  receives nothing; past the session lease (`LEASE_S`) its peers see its token vanish and what they
  send it is lost, until it wakes and its session reconnects.
- `jump`: its time of day steps by `by_s` seconds at `at_s` (an NTP step or a host's clock reset);
  its monotonic clock, and so its timers, do not move.

Text form, as the launcher's options: `kill UAV@T`, `kill UAV@T+R` (restart R seconds later),
`freeze UAV@T:D`, `jump UAV@T:S` (S may be negative).
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

LEASE_S = 10.0  # a Zenoh session's lease: a peer silent this long is disconnected
Kind = Literal["kill", "freeze", "jump"]
_KINDS: dict[str, Kind] = {"kill": "kill", "freeze": "freeze", "jump": "jump"}

_TEXT = re.compile(
    r"^(?P<kind>kill|freeze|jump)\s+(?P<uav>\d+)@(?P<t>\d+(?:\.\d*)?)"
    r"(?:(?P<sep>[+:])(?P<v>-?\d+(?:\.\d*)?))?$"
)


class ProcessFault(BaseModel):
    """One fault done to one simulated agent process (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Kind
    uav: int = Field(ge=0)
    at_s: float = Field(ge=0.0, description="mission seconds after the start")
    restart_s: float | None = Field(
        None, gt=0.0, description="kill: restart from the journal this much later"
    )
    for_s: float | None = Field(None, gt=0.0, description="freeze: how long the process stays stopped")
    by_s: float | None = Field(None, description="jump: the step of its time of day (seconds, +/-)")

    @model_validator(mode="after")
    def _fields_of_kind(self) -> ProcessFault:
        need = {"kill": set(), "freeze": {"for_s"}, "jump": {"by_s"}}[self.kind]
        allowed = need | ({"restart_s"} if self.kind == "kill" else set())
        given = {f for f in ("restart_s", "for_s", "by_s") if getattr(self, f) is not None}
        if need - given:
            raise ValueError(f"a {self.kind} needs {', '.join(sorted(need - given))}")
        if given - allowed:
            raise ValueError(f"a {self.kind} takes no {', '.join(sorted(given - allowed))}")
        return self

    @property
    def end_s(self) -> float:
        """When the fault is over: the restart or the wake (a plain kill and a jump: at once)."""
        if self.kind == "kill" and self.restart_s is not None:
            return self.at_s + self.restart_s
        if self.kind == "freeze" and self.for_s is not None:
            return self.at_s + self.for_s
        return self.at_s

    @property
    def takes_down(self) -> bool:
        """Whether the agent is out of the team while it lasts (a kill or a freeze)."""
        return self.kind in ("kill", "freeze")

    def text(self) -> str:
        if self.kind == "kill":
            return f"kill {self.uav}@{self.at_s:g}" + (f"+{self.restart_s:g}" if self.restart_s else "")
        if self.kind == "freeze":
            return f"freeze {self.uav}@{self.at_s:g}:{self.for_s:g}"
        return f"jump {self.uav}@{self.at_s:g}:{self.by_s:+g}"


def parse_fault(text: str) -> ProcessFault:
    """A fault from its text form; ValueError naming the text when it is not one."""
    m = _TEXT.match(text.strip())
    if m is None:
        raise ValueError(
            f"process fault {text!r}: give 'kill UAV@T', 'kill UAV@T+RESTART', 'freeze UAV@T:SECONDS' "
            "or 'jump UAV@T:SECONDS'"
        )
    kind, v = m["kind"], m["v"]
    extra: dict[str, float] = {}
    if kind == "kill" and v is not None:
        if m["sep"] != "+":
            raise ValueError(f"process fault {text!r}: a restart is written kill UAV@T+SECONDS")
        extra["restart_s"] = float(v)
    elif kind != "kill":
        if v is None or m["sep"] != ":":
            raise ValueError(f"process fault {text!r}: give {kind} UAV@T:SECONDS")
        extra["for_s" if kind == "freeze" else "by_s"] = float(v)
    return ProcessFault(kind=_KINDS[kind], uav=int(m["uav"]), at_s=float(m["t"]), **extra)


def check_schedule(faults: tuple[ProcessFault, ...], agents: int) -> None:
    """Every fault names an agent of the team, and no agent is taken down twice at once."""
    for f in faults:
        if f.uav >= agents:
            raise ValueError(f"process fault {f.text()!r}: the team has agents 0..{agents - 1}")
    downs = sorted((f for f in faults if f.takes_down), key=lambda f: (f.uav, f.at_s))
    for a, b in zip(downs, downs[1:], strict=False):
        if a.uav == b.uav and (b.at_s < a.end_s or (a.kind == "kill" and a.restart_s is None)):
            raise ValueError(f"process faults {a.text()!r} and {b.text()!r} overlap on agent {a.uav}")
