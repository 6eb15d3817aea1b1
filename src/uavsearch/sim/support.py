"""Positive-event support maps, the diagnostic of the paper's Figs. 9 and 10 (section 7.4;
`../shared/paper/EXTRACT.md` section 4.2): "every positive event contributes a Gaussian kernel with
width sigma_corr, the summed support is weighted by the visible initial prior, and all panels use a
common normalization". The maps use no ground-truth coordinate and are not what the planner scores.

What the paper leaves open is chosen here:

- **the kernel**: an isotropic Gaussian of unit peak centred on the event's cell,
  exp(-d^2 / (2 sigma_corr^2)), d the distance between cell centres (not the ring kernel of (2));
- **sigma_corr = 2.2 cells**, Table 3's spatial-kernel width sigma (the paper never gives sigma_corr;
  `sigma_corr=` changes it);
- **events**: every positive record (z = 1) a UAV holds at the end of the trial, its own and those
  received (DSF, hand-offs), each (origin, sequence) once, so a confirmation repeat on the same
  cell counts again, and a false alarm stays on the map;
- **per-UAV support** S_k = p0 * sum over k's events of the kernel, p0 the visible initial prior
  (the hotspot prior every UAV starts from); **team average** = the mean of the K per-UAV maps;
- **normalisation**: every support panel of a figure is divided by one number, the largest value of
  all the support panels drawn together (so the brightest cell of the figure is 1 and the panels
  compare on one scale; it is computed from the maps, never from the targets). The initial-prior
  panel of Fig. 9 is p0 / max p0, on the same 0-1 colour scale.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavsearch.model.belief import cell_centres

SIGMA_CORR = 2.2
"""The kernel width chosen for the support maps (= Table 3's sigma; the paper does not give one)."""

Event = tuple[int, int, int, int]
"""A positive record as (origin UAV, origin sequence, i, j)."""

NORMALISATION = "divided by the largest support value among the support panels drawn together"


def kernel_sum(
    cells: Iterable[tuple[int, int]], grid: tuple[int, int], sigma_corr: float = SIGMA_CORR
) -> np.ndarray:
    """Sum over `cells` (repeats count again) of exp(-d^2 / (2 sigma_corr^2)) centred on each cell."""
    if not sigma_corr > 0:
        raise ValueError(f"sigma_corr must be > 0, got {sigma_corr}")
    x, y = cell_centres(grid)
    out = np.zeros(grid)
    for i, j in cells:
        out += np.exp(-((x - i) ** 2 + (y - j) ** 2) / (2 * sigma_corr**2))
    return out


def support_map(events: Iterable[Event], prior: np.ndarray, sigma_corr: float = SIGMA_CORR) -> np.ndarray:
    """One UAV's prior-weighted positive-event support: p0 * the kernel sum over its events (each
    (origin, seq) once)."""
    distinct = {(e[0], e[1]): (e[2], e[3]) for e in events}
    grid = (int(prior.shape[0]), int(prior.shape[1]))
    return prior * kernel_sum(distinct.values(), grid, sigma_corr)


@dataclass(frozen=True)
class SupportMaps:
    """Per-UAV support maps and their team average, unnormalised (see `normalise`)."""

    per_uav: Mapping[int, np.ndarray]
    team: np.ndarray
    events: Mapping[int, int]  # per UAV, the distinct positive events it holds
    sigma_corr: float


def support_maps(
    held: Mapping[int, Sequence[Event]], prior: np.ndarray, sigma_corr: float = SIGMA_CORR
) -> SupportMaps:
    """Every UAV's support map and the team average (the mean of the per-UAV maps)."""
    if not held:
        raise ValueError("support maps need at least one UAV")
    per = {k: support_map(held[k], prior, sigma_corr) for k in sorted(held)}
    team = np.mean(np.stack(list(per.values())), axis=0)
    events = {k: len({(e[0], e[1]) for e in held[k]}) for k in sorted(held)}
    return SupportMaps(per, team, events, sigma_corr)


def common_scale(maps: Iterable[np.ndarray]) -> float:
    """The one normaliser of the panels drawn together: their largest value (1 when all are zero)."""
    top = max((float(np.max(m)) for m in maps), default=0.0)
    return top if top > 0 else 1.0


def normalise(maps: Mapping[Any, np.ndarray]) -> tuple[dict[Any, np.ndarray], float]:
    """The maps divided by their common scale, and the scale."""
    scale = common_scale(maps.values())
    return {k: m / scale for k, m in maps.items()}, scale


# ---------------------------------------------------------------------------- where events come from


def held_from_trace(held_positives: Mapping[int, Sequence[Sequence[int]]]) -> dict[int, list[Event]]:
    """The lockstep `Trace.held_positives` (or its JSON) as events per UAV."""
    return {int(k): [_event(e) for e in v] for k, v in held_positives.items()}


def _unbatched(events: Iterable[Mapping[str, Any]]) -> Iterator[Mapping[str, Any]]:
    """The telemetry lines with each `batch` (an agent's search cycle in one message) as its
    events: [event, data] items, a sensing action's data as [t, cx, cy, z, attempt, seq, px, py]
    (`uavsearch.agents.telemetry.batch_item`)."""
    for ev in events:
        data = ev.get("data")
        if ev.get("event") != "batch" or not isinstance(data, Mapping):
            yield ev
            continue
        for item in data.get("e") or ():
            if not (isinstance(item, list) and len(item) == 2):
                continue
            kind, body = item
            if kind == "sense":
                if not (isinstance(body, list) and len(body) == 8):
                    continue  # (not a sensing action: the monitor counted it as bad telemetry)
                body = {"t": body[0], "cell": body[1:3], "z": body[3], "attempt": body[4], "seq": body[5]}
            yield {"src": ev.get("src"), "event": kind, "data": body}


def held_from_telemetry(events: Iterable[Mapping[str, Any]], k: int | None = None) -> dict[int, list[Event]]:
    """Events per UAV (UAVs 0..k-1 when `k` is given, else every UAV that reported) from a Zenoh
    mission's telemetry (`telemetry.jsonl` lines as dicts): the cells of positive `sense` events by
    (src, seq); each UAV holds its own positives and the records its `final` report lists
    (`dsf_records`, the DSF-held set). A UAV without a `final` report holds its own positives only.
    Records received through region hand-offs are not in the telemetry, so a mission's map can miss
    those (the lockstep map has them)."""
    cells: dict[tuple[int, int], tuple[int, int]] = {}
    finals: dict[int, list[tuple[int, int]]] = {}
    uavs: set[int] = set()
    for ev in _unbatched(events):
        src, data = ev.get("src"), ev.get("data") or {}
        if not isinstance(src, int) or src < 0:
            continue
        kind = ev.get("event")
        if kind in ("ready", "sense", "final"):
            uavs.add(src)
        if kind == "sense" and int(data.get("z", 0)) == 1:
            cells[(src, int(data["seq"]))] = (int(data["cell"][0]), int(data["cell"][1]))
        elif kind == "final" and data.get("dsf_records") is not None:
            finals[src] = [(int(a), int(b)) for a, b in data["dsf_records"]]
    if k is not None:  # the scene's team: UAVs 0..k-1, whatever else wrote telemetry
        uavs = set(range(k))
    out: dict[int, list[Event]] = {}
    for u in sorted(uavs):
        ids = {rid for rid in cells if rid[0] == u} | {rid for rid in finals.get(u, []) if rid in cells}
        out[u] = sorted((o, s, *cells[(o, s)]) for o, s in ids)
    return out


def _event(e: Sequence[int]) -> Event:
    o, s, i, j = (int(v) for v in e)
    return (o, s, i, j)
