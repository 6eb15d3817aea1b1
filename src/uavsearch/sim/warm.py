"""Fill numba's on-disk cache with every kernel, once: `python -m uavsearch.sim.warm`.

The kernels (`uavsearch.model.kernels_jit`, `uavsearch.model.paths_jit`) are compiled at their first
call and cached beside their source (`cache=True`). On a fresh install no cache exists, so every
process compiles what it calls: the four agents of a first Zenoh mission do it at once, and a
Hollinger mission's path kernels cost each about 6 s of CPU (a fresh clone's Hollinger mission test
took 66 s against 21 s with the cache). `make` runs this after installing. A lockstep trial of
Proposed and one of Hollinger call every kernel with the argument types every method uses (the
other methods' trials add no cache entry)."""

from __future__ import annotations

import sys
import time

from uavsearch.model.params import SearchParams

from .lockstep import run_trial
from .scenes import generate_scene

WARM_METHODS = ("proposed", "hollinger")


def warm() -> float:
    """Run the trials that compile (or load) every kernel; the seconds it took."""
    t0 = time.monotonic()
    scene = generate_scene("A", 3, SearchParams())
    for method in WARM_METHODS:
        run_trial(scene, method, SearchParams())
    return time.monotonic() - t0


def main() -> int:
    took = warm()
    print(f"numba kernels compiled or loaded from the cache in {took:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
