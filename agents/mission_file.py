"""The mission file: everything a team that needs nobody shares, so that on each host
`uavsearch agent --mission FILE --uav K` is all it takes (docs/termination.md, "Deploying a team").

It names the scene (a file beside it), the method, the fault profile, the speed-up, the parameters
(`termination` is `local`: nobody else ends the mission), and how the team assembles: an optional
start time of day, the quorum and the deadline after which a quorum may start. The network is not
in it: each host gives its own endpoints on the command line. The mission key is not in it either
(it is a secret: `--mission-key-file`).

```json
{"format": "uavsearch-mission/1", "mission": "m1", "scene": "scene.json", "method": "proposed",
 "profile": "lossy-30", "speed": 50, "params": {"protocol": "robust", "termination": "local"},
 "start_at": null, "quorum": null, "assemble_deadline_s": 60, "await_monitor_s": 0}
```

`await_monitor_s` (default 0): a mission watched by a monitor (`uavsearch mission` writes 30 when
it starts one). Each UAV waits up to that long, before it says it is ready and proposes an origin,
for the monitor's liveliness token, so that the monitor hears the team from its first second
(one that came up after the team started missed its first sensing actions, and with them the
coverage it measures and its verdicts on the stops). A UAV that hears the team running, or comes
back from its journal, does not wait; nor does any under a fixed `start_at`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from uavsearch.model.params import SearchParams

FORMAT: Literal["uavsearch-mission/1"] = "uavsearch-mission/1"


class MissionFile(BaseModel):
    """A mission file's contents (see the module docstring); `scene` is relative to the file."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    format: Literal["uavsearch-mission/1"] = FORMAT
    mission: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    scene: str = Field(min_length=1)
    method: str = "proposed"
    profile: str = "ideal"
    speed: float = Field(1.0, gt=0)
    params: dict[str, Any] = Field(default_factory=dict)
    start_at: float | None = Field(None, description="time of day (s) the mission starts at; None: assembled")
    quorum: int | None = Field(None, ge=1)
    assemble_deadline_s: float = Field(60.0, gt=0)
    await_monitor_s: float = Field(
        0.0,
        ge=0,
        description="wall s each UAV waits, before it is ready, for a monitor to listen; 0: none",
    )

    @field_validator("params")
    @classmethod
    def _local(cls, v: dict[str, Any]) -> dict[str, Any]:
        values = {"termination": "local", **v}
        if values["termination"] != "local":
            raise ValueError("must be 'local' (a mission file describes a team that ends by itself)")
        SearchParams(**values)  # a bad value names its field here
        return values

    def scene_path(self, file: Path) -> Path:
        p = Path(self.scene)
        return p if p.is_absolute() else file.parent / p

    def params_json(self) -> str:
        return json.dumps(self.params)


def load_mission_file(path: Path) -> MissionFile:
    """The mission file at `path`; ValueError naming the file and the bad field."""
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: {exc.strerror}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    try:
        mf = MissionFile.model_validate(doc)
    except ValidationError as exc:
        errors = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or 'file'}: {e['msg']}" for e in exc.errors()
        )
        raise ValueError(f"{path}: {errors}") from None
    if mf.quorum is not None:
        from uavsearch.sim.scenes import Scene

        team = len(Scene.load(mf.scene_path(path)).starts)
        if mf.quorum > team:
            raise ValueError(f"{path}: quorum {mf.quorum}: the team has {team} UAVs")
    return mf


def write_mission_file(path: Path, mf: MissionFile) -> Path:
    path.write_text(json.dumps(mf.model_dump(), indent=1) + "\n")
    return path
