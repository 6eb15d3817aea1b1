"""A team in the deterministic simulation of the asynchronous runtime (`uavsearch.agents.simulate`):
the real agents and monitor on a virtual clock and an in-memory network through the fault shim.

The agents are imported when a mission is flown, not when this module is: pytest loads the plugin in
every session.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from uavsearch.testing.results import MissionResult, fly

if TYPE_CHECKING:
    from uavsearch.methods import MethodSpec
    from uavsearch.sim.scenes import Panel, Scene


def method_name(method: str | MethodSpec) -> str:
    """The registered name of `method`: the agents look methods up by name in the registry, so a
    `MethodSpec` must be the one registered under its name (`uavsearch.methods` entry points)."""
    from uavsearch.methods import get_method

    if isinstance(method, str):
        get_method(method)  # an unknown name: ValueError naming the choices
        return method
    try:
        registered: MethodSpec | None = get_method(method.name)
    except ValueError:
        registered = None
    if registered is not method:
        raise ValueError(
            f"method {method.name!r} is not the MethodSpec registered under that name: agents find "
            "methods through the entry-point group uavsearch.methods (see docs/methods.md)"
        )
    return method.name


def mission_values(params: Mapping[str, Any] | None, protocol: str) -> dict[str, Any]:
    """The SearchParams overrides of a mission: `params` with `protocol` (given once, not in both)."""
    values = dict(params or {})
    if values.get("protocol", protocol) != protocol:
        raise ValueError(f"params protocol={values['protocol']!r} disagrees with protocol={protocol!r}")
    values.pop("protocol", None)
    if protocol not in ("paper", "robust"):
        raise ValueError(f"protocol={protocol!r}: paper or robust")
    if protocol != "paper":
        values["protocol"] = protocol
    return values


def panel_scene(panel: Panel, scene_seed: int, values: Mapping[str, Any]) -> Scene:
    """Scene `scene_seed` of `panel`, generated as `uavsearch stress` generates a row's scene."""
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.scenes import generate_scene

    known = {k: v for k, v in values.items() if k in SearchParams.model_fields}
    return generate_scene(panel, scene_seed, SearchParams(**known))


def run_simulated(
    method: str | MethodSpec = "proposed",
    *,
    scene: Scene | None = None,
    panel: Panel = "A",
    scene_seed: int = 1,
    profile: str = "ideal",
    protocol: str = "robust",
    run_seed: int = 0,
    params: Mapping[str, Any] | None = None,
    faults: Sequence[str] = (),
    mission_timeout_s: float = 3000.0,
) -> MissionResult:
    """Fly one mission of the team in the deterministic simulation and return its result.

    `scene`: a `uavsearch.sim.scenes.Scene`; default scene `scene_seed` of `panel` (as `uavsearch
    stress` numbers them, so a stress row's `scene_seed` and `run_seed` give its mission here).
    `profile`: a shipped fault profile's name or a TOML path, its streams seeded by `run_seed`.
    `protocol`: "robust" (acknowledged DSF and hand-off, succession) or "paper". `params`:
    SearchParams overrides. `mission_timeout_s`: simulated seconds before the monitor stops.

    `faults`: process faults (kill, freeze, restart), written as the Zenoh team takes them
    ("kill 1@20", "freeze 2@10:15"). The deterministic simulation has no process faults: only an
    empty schedule is accepted, and a non-empty one raises NotImplementedError; the Zenoh team
    (`uavsearch_zenoh_team`) flies them with real signals."""
    if faults:
        raise NotImplementedError(
            f"faults={list(faults)!r}: the deterministic simulation runs no process faults; fly them "
            "with real processes (the uavsearch_zenoh_team fixture)"
        )
    from uavsearch.agents.simulate import SimulatedMission

    values = mission_values(params, protocol)
    mission = SimulatedMission(
        scene=scene if scene is not None else panel_scene(panel, scene_seed, values),
        method=method_name(method),
        profile=profile,
        run_seed=run_seed,
        params=values,
        mission_timeout_s=mission_timeout_s,
    )
    return fly(mission, protocol)
