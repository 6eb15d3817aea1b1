"""The detection phase of section 5.1 at one pose: which visible cell to sense next, in non-increasing
p P_D (Theorem 2), with the one-repeat confirmation of a strong positive (Table 3 `eps_c`)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uavsearch.methods.spec import Sense
from uavsearch.model.belief import detection_probability, field_of_view
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import Cell


class Detection:
    """The sensing schedule of one UAV: the field of view of its pose, the action under the sensor,
    and the confirmation repeats still due."""

    def __init__(self, params: SearchParams) -> None:
        self.params = params
        self.sensing: Sense | None = None  # committed action awaiting its outcome
        self._confirm: list[Cell] = []
        self._confirmed: set[Cell] = set()
        self._fov_i = self._fov_j = np.zeros(0, dtype=np.int64)
        self._fov_pd = np.zeros(0)
        self._order: np.ndarray | None = None  # detection_order="sorted": the phase's fixed order

    def begin(self, position: tuple[float, float], heading: float) -> None:
        """A stationary detection phase begins at this pose: its field of view (6) and P_D (14)."""
        fi, fj, fd = field_of_view(position, heading, self.params)
        self._fov_i, self._fov_j = fi, fj
        self._fov_pd = np.asarray(detection_probability(fd, self.params), dtype=float)
        self._order = None

    @property
    def fov(self) -> tuple[np.ndarray, np.ndarray]:
        """The cells of the current field of view, as (row, column) index arrays."""
        return self._fov_i, self._fov_j

    def next(self, belief: np.ndarray, mask: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> Sense | None:
        """The next cell among those of the field of view that `mask` allows, the pending
        confirmation repeat first; None when the phase is over. The action is committed: until
        `done` reports its outcome the same action is returned again."""
        if self.sensing is not None:
            return self.sensing
        deferred = self.params.confirmation == "end_of_phase"
        if self._confirm and not deferred:
            self.sensing = Sense(self._confirm.pop(0), attempt=1)
            return self.sensing
        fi, fj = self._fov_i, self._fov_j
        cand = mask(fi, fj)
        if not cand.any():
            if self._confirm:  # end_of_phase: the repeats once C_k is empty
                self.sensing = Sense(self._confirm.pop(0), attempt=1)
            return self.sensing
        if self.params.detection_order == "sorted":
            k = self._next_sorted(belief, cand)
        else:
            score = np.where(cand, belief[fi, fj] * self._fov_pd, -1.0)
            k = int(np.argmax(score))
        self.sensing = Sense((int(fi[k]), int(fj[k])), attempt=0)
        return self.sensing

    def _next_sorted(self, belief: np.ndarray, cand: np.ndarray) -> int:
        """detection_order="sorted": C_k sorted once, at the phase's first action, in non-increasing
        p P_D (ties in field-of-view order, as the argmax); the first cell still a candidate."""
        if self._order is None:
            score = belief[self._fov_i, self._fov_j] * self._fov_pd
            self._order = np.argsort(-score, kind="stable")
        return int(self._order[np.argmax(cand[self._order])])

    def done(
        self, cell: Cell, positive: bool, belief_after: float, belief_before: float | None = None
    ) -> None:
        """The outcome of sensing `cell` was fused: a positive whose belief reached eps_c is sensed
        once more by this UAV (one repeat, never more). confirmation="before": the belief before the
        outcome was fused must have reached eps_c."""
        if self.sensing is not None and self.sensing.cell == cell:
            self.sensing = None
        belief = belief_after
        if self.params.confirmation == "before" and belief_before is not None:
            belief = belief_before
        if positive and cell not in self._confirmed and belief >= self.params.eps_c:
            self._confirmed.add(cell)
            self._confirm.append(cell)
