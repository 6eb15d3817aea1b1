"""Shrinking a failing world: for each fault it holds, fly it without that fault, and keep the removal
when the world still breaks the same invariant; repeat until no fault can go (a 1-minimal world).
The result prints as a profile TOML and a process-fault list, and saves as a world JSON that
`uavsearch swarm --world FILE` flies again."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from uavsearch.transport.faults import Profile

from .run import fly_world
from .world import World

Trial = Callable[[World], dict[str, Any]]


def candidates(world: World) -> Iterator[tuple[str, World]]:
    """Every world with one fault fewer, and what was taken away."""
    p = world.profile
    for i, f in enumerate(world.faults):
        yield (
            f"process fault {f.text()}",
            world.model_copy(update={"faults": world.faults[:i] + world.faults[i + 1 :]}),
        )
    for i in range(len(p.partition)):
        yield f"partition {i}", _with_profile(world, partition=p.partition[:i] + p.partition[i + 1 :])
    if p.radio is not None:
        yield "radio range", _with_profile(world, radio=None)
    for i, rule in enumerate(p.rule):
        yield f"rule {i}", _with_profile(world, rule=p.rule[:i] + p.rule[i + 1 :])
        for part in ("loss", "delay", "rate"):
            if getattr(rule, part) is not None:
                yield f"rule {i} {part}", _with_rule(world, i, **{part: None})
        for part in ("duplicate", "reorder", "corrupt"):
            if getattr(rule, part):
                yield f"rule {i} {part}", _with_rule(world, i, **{part: 0.0})
    for kind in world.attack:
        yield (
            f"outsider's {kind}",
            world.model_copy(update={"attack": tuple(a for a in world.attack if a != kind)}),
        )


def _with_profile(world: World, **update: Any) -> World:
    return world.model_copy(update={"profile": world.profile.model_copy(update=update)})


def _with_rule(world: World, i: int, **update: Any) -> World:
    rules = list(world.profile.rule)
    rules[i] = rules[i].model_copy(update=update)
    return _with_profile(world, rule=rules)


def minimize(
    world: World, trial: Trial = fly_world, say: Callable[[str], None] | None = None, budget: int = 200
) -> tuple[World, list[str]]:
    """The smallest world (1-minimal) that still breaks an invariant the given one breaks; the
    faults taken away. `budget` missions at most."""
    first = trial(world)
    target = set(first["broken"])
    if not target:
        raise ValueError(f"seed {world.seed} ({world.protocol}) breaks nothing: nothing to shrink")
    removed: list[str] = []
    flown = 1
    changed = True
    while changed and flown < budget:
        changed = False
        for what, smaller in candidates(world):
            if flown >= budget:
                break
            row = trial(smaller)
            flown += 1
            if target & set(row["broken"]):
                world, changed = smaller, True
                removed.append(what)
                if say is not None:
                    say(f"without {what}: still {sorted(target & set(row['broken']))} ({flown} missions)")
                break
    return world, removed


def profile_toml(profile: Profile) -> str:
    """A profile as the TOML file `--profile PATH` loads."""
    data = profile.model_dump(exclude_defaults=True)
    lines = [f"name = {_toml(data.pop('name'))}"]
    for key in ("seed", "description", "heal_s"):
        if key in data:
            lines.append(f"{key} = {_toml(data.pop(key))}")
    if "radio" in data:
        lines += ["", "[radio]", *(f"{k} = {_toml(v)}" for k, v in data.pop("radio").items())]
    for table in ("rule", "partition"):
        for entry in data.pop(table, []):
            lines += ["", f"[[{table}]]", *(f"{k} = {_toml(v)}" for k, v in entry.items())]
    return "\n".join(lines) + "\n"


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)
