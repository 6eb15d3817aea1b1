"""A restarted UAV carries on from what its crash journal kept (`uavsearch.agents.journal`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from uavsearch.protocols.messages import Record

if TYPE_CHECKING:
    from uavsearch.brain.brain import Brain


def carry_on(
    brain: Brain,
    records: Sequence[Record],
    region: np.ndarray | None,
    position: tuple[float, float] | None,
    heading: float,
    protocol: dict[str, Any] | None = None,
) -> None:
    """Every record `brain` had fused is fused again (its own mark their cells inspected and advance
    its sequence; positives are held for DSF again, so neighbours that lack one get it), `region`
    (the cells it owned, None: the initial) becomes R_k, and the detection phase starts at
    `position`. Cells it no longer owns have an unknown owner until a neighbour says otherwise.
    `protocol` (robust): the `protocol_state()` it last journalled; its cell states replace
    `region`, and it carries on with the same transfer ids, decisions, lives and takeover round."""
    for rec in records:
        brain.fuse(rec)
        if rec.origin == brain.uav or rec.z == 1:
            brain.inspected[rec.cell] = True
        if rec.origin == brain.uav:
            brain.record_own(rec)
            brain.stats.sensed += 1
        if rec.z == 1 and brain.dsf is not None:
            brain.dsf.add_local(rec)
    if brain.termination is not None:  # its own inspection log, in the order it sensed
        own = sorted((r for r in records if r.origin == brain.uav), key=lambda r: r.seq)
        brain.termination.rebuild(r.cell for r in own)
    if region is not None:
        mask = np.asarray(region, dtype=bool)
        if mask.shape != brain.inspected.shape:
            raise ValueError(f"restored region shape {mask.shape} != grid {brain.inspected.shape}")
        brain.regions.restore(mask)
        brain.protocols.rebind()
    if protocol is not None and brain.robust:
        brain.regions.load(protocol)
        brain.protocols.load(protocol, brain.now)
    if position is not None:
        brain.arrived(position, heading)
