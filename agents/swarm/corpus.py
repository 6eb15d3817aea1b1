"""The corpus of seeds the swarm found failing: one JSON file each, with the whole world (so a later
change to how worlds are drawn cannot lose it), what it broke when it was found and what fixed it.

- a robust-protocol entry is a regression test: it must hold every invariant now;
- a paper-protocol entry shows that the checks bite and that a failure replays bit for bit: it must
  still break what it broke, with the same outcome digest (`uavsearch.agents.swarm.run.digest`).
  A deliberate change of the simulated schedule changes the digests: refresh them with
  `python -m uavsearch.agents.swarm.corpus refresh DIR` and say so in the commit.

`make test` replays the corpus (`tests/agents/test_swarm.py`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from uavsearch.model.params import SearchParams

from ..config import AgentConfig
from .run import fly_world
from .world import World, draw_world, liveness_bound


def entry(world: World, row: dict[str, Any], found: str, broke: list[str] | None = None) -> dict[str, Any]:
    """A corpus entry for `world` (flown as `row`); `broke`: what it broke when found (default:
    what `row` broke)."""
    return {
        "seed": world.seed,
        "protocol": world.protocol,
        "broke_when_found": sorted(broke if broke is not None else row["broken"]),
        "expect_broken": sorted(row["broken"]),
        "digest": row["digest"] if row["broken"] else None,
        "found": found,
        "world": json.loads(world.model_dump_json()),
    }


def load(folder: Path) -> list[tuple[Path, dict[str, Any]]]:
    return [(p, json.loads(p.read_text(encoding="utf-8"))) for p in sorted(folder.glob("*.json"))]


def replay(e: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Fly an entry's world; (its row, what is wrong with it against the entry)."""
    world = World.model_validate(e["world"])
    row = fly_world(world)
    problems = []
    if world.protocol == "robust" and row["broken"]:
        problems.append(f"broke {row['broken']} again (it broke {e['broke_when_found']} when found)")
    if world.protocol == "paper":
        if not set(e["expect_broken"]) <= set(row["broken"]):
            problems.append(f"broke {row['broken']}, not {e['expect_broken']}")
        if e["digest"] is not None and row["digest"] != e["digest"]:
            problems.append(f"digest {row['digest']} != {e['digest']} (not the same mission bit for bit)")
    return row, problems


def _refresh(folder: Path) -> None:
    """Fly every entry again and keep what it breaks now and its digest; a world's liveness bound
    (`hold_s`, derived from the protocols' constants) becomes the one a world is drawn with now."""
    for path, e in load(folder):
        world = World.model_validate(e["world"])
        scene = world.scene.build()
        params = SearchParams.model_validate({**scene.params_defaults(), "protocol": world.protocol})
        bound = liveness_bound(params, AgentConfig(uav=0, scene=Path("<simulated>")))
        if world.hold_s != bound:
            print(f"{path.name}: liveness bound {world.hold_s:g} -> {bound:g} s")
            world = world.model_copy(update={"hold_s": bound})
            e["world"] = json.loads(world.model_dump_json())
        row = fly_world(world)
        e["expect_broken"], e["digest"] = sorted(row["broken"]), row["digest"] if row["broken"] else None
        path.write_text(json.dumps(e, indent=1) + "\n", encoding="utf-8")
        print(f"{path.name}: broken {row['broken']} digest {e['digest']}")


def _add(folder: Path, seed: int, protocol: str, found: str, broke: list[str] | None) -> None:
    world = draw_world(seed, "paper" if protocol == "paper" else "robust")
    row = fly_world(world)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{protocol}-{seed}.json"
    path.write_text(json.dumps(entry(world, row, found, broke), indent=1) + "\n", encoding="utf-8")
    print(f"{path}: broken now {row['broken']}")


def main(argv: list[str]) -> int:
    """`refresh DIR` or `add DIR SEED PROTOCOL FOUND [BROKE,...]` (maintainers' tool)."""
    from .run import quiet

    quiet()
    if len(argv) == 2 and argv[0] == "refresh":
        _refresh(Path(argv[1]))
        return 0
    if len(argv) in (5, 6) and argv[0] == "add":
        broke = argv[5].split(",") if len(argv) == 6 else None
        _add(Path(argv[1]), int(argv[2]), argv[3], argv[4], broke)
        return 0
    print("usage: python -m uavsearch.agents.swarm.corpus refresh DIR | add DIR SEED PROTOCOL FOUND [BROKE]")
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
