"""Evaluation layer (paper section 7.1-7.2, Table 4): the only place besides the sensor that reads
ground truth. Per-trial metrics and their aggregates (mean, sample sd, Wilson 95% CI)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from uavsearch.protocols.messages import BrainMessage


class TrialMetrics(BaseModel):
    model_config = ConfigDict(extra="allow")

    scene_seed: int
    C_first: float
    C_all: float
    success: bool
    rho_rev: float
    L_team: float
    N_msg: int
    payload_values: int
    payload_bytes: int


def message_size(msg: BrainMessage) -> tuple[int, int, int]:
    """What the paper counts of one message: its scalar values, its records, its msgpack bytes."""
    return msg.payload_values(), len(getattr(msg, "records", ())), msg.payload_bytes()


class Evaluator:
    """Team-wide inspection union D(t), discoveries, revisits, travel and messages of one trial."""

    def __init__(
        self,
        targets: Iterable[tuple[int, int]],
        grid_size: tuple[int, int],
        coverage_stop: float,
        *,
        discovery_check: str = "sensing",
        t_end_test: str = "gt",
        t_end_check: str = "sensing",
        record_values: int = 7,
    ) -> None:
        """The last three are SearchParams' readings of section 7.1 (the defaults: the choices of
        docs/choices.md): `discovery_check="cycle"` reads C_first/C_all at `end_cycle` rather than at
        the sensing action; `t_end_test="ge"` ends at coverage >= coverage_stop rather than >;
        `t_end_check="cycle"` tests T_end at `end_cycle` only; `record_values` < 7 counts each
        record a message carries as that many values (SearchParams.payload_record_values)."""
        self.targets = frozenset(targets)
        self.grid_cells = grid_size[0] * grid_size[1]
        self.coverage_stop = coverage_stop
        self.discovery_check = discovery_check
        self.t_end_test = t_end_test
        self.t_end_check = t_end_check
        self.record_values = record_values
        self._pending_first = self._pending_all = False
        self.inspectors: dict[tuple[int, int], set[int]] = {}
        self.discovered: set[tuple[int, int]] = set()
        self.c_first: float | None = None
        self.c_all: float | None = None
        self.sensing_actions = 0
        self.travel = 0.0
        self.n_msg = 0
        self.payload_values = 0
        self.payload_bytes = 0
        self.msg_by_kind: dict[str, int] = {}
        self.ended = False

    @property
    def coverage(self) -> float:
        return len(self.inspectors) / self.grid_cells

    def on_sense(self, uav: int, cell: tuple[int, int], z: int) -> None:
        """One completed sensing action; ends the trial (T_end) once coverage exceeds the threshold."""
        if self.ended:
            raise RuntimeError("sensing after T_end")
        self.sensing_actions += 1
        self.inspectors.setdefault(cell, set()).add(uav)
        if z and cell in self.targets and cell not in self.discovered:
            self.discovered.add(cell)
            cycle = self.discovery_check == "cycle"
            if self.c_first is None and not self._pending_first:
                self._pending_first = cycle
                self.c_first = None if cycle else self.coverage
            if self.discovered == self.targets:
                self._pending_all = cycle
                self.c_all = None if cycle else self.coverage
        if self.t_end_check == "sensing" and self._past_stop():
            self.ended = True

    def _past_stop(self) -> bool:
        if self.t_end_test == "ge":
            return self.coverage >= self.coverage_stop
        return self.coverage > self.coverage_stop

    def end_cycle(self) -> None:
        """The cycle's detection phase is over (ground truth checked, T_end tested, as configured)."""
        if self._pending_first:
            self.c_first, self._pending_first = self.coverage, False
        if self._pending_all:
            self.c_all, self._pending_all = self.coverage, False
        if self.t_end_check == "cycle" and self._past_stop():
            self.ended = True

    def on_move(self, distance: float) -> None:
        self.travel += distance

    def on_message(self, msg: BrainMessage) -> None:
        self.on_sized(msg.kind, *message_size(msg))

    def on_sized(self, kind: str, values: int, records: int, nbytes: int) -> None:
        """`on_message` of a message of `kind` whose `message_size` is (values, records, nbytes)
        (the monitor sizes each message once, and counts it in two evaluators)."""
        self.n_msg += 1
        self.payload_values += values
        if self.record_values != 7:  # a record is 7 values on the wire (origin, seq, i, j, z, P_D, P_F)
            self.payload_values -= (7 - self.record_values) * records
        self.payload_bytes += nbytes
        self.msg_by_kind[kind] = self.msg_by_kind.get(kind, 0) + 1

    def rho_rev(self) -> float:
        """Fraction of inspected cells inspected by two or more distinct UAVs."""
        if not self.inspectors:
            return 0.0
        return sum(1 for s in self.inspectors.values() if len(s) >= 2) / len(self.inspectors)

    def result(self, scene_seed: int, **extra: object) -> TrialMetrics:
        if self._pending_first or self._pending_all:
            self.end_cycle()
        c_end = self.coverage
        return TrialMetrics(
            scene_seed=scene_seed,
            C_first=self.c_first if self.c_first is not None else c_end,
            C_all=self.c_all if self.c_all is not None else c_end,
            success=self.c_all is not None,
            rho_rev=self.rho_rev(),
            L_team=self.travel,
            N_msg=self.n_msg,
            payload_values=self.payload_values,
            payload_bytes=self.payload_bytes,
            C_end=c_end,
            sensing_actions=self.sensing_actions,
            targets_found=len(self.discovered),
            messages_by_kind=dict(self.msg_by_kind),
            **extra,
        )


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    phat = successes / n
    denom = 1 + z * z / n
    centre = (phat + z * z / (2 * n)) / denom
    half = z * math.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_sd(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {
        "mean": float(a.mean()) if a.size else math.nan,
        "sd": float(a.std(ddof=1)) if a.size > 1 else 0.0,
    }


SUMMARY_FIELDS = (
    "C_first",
    "C_all",
    "rho_rev",
    "L_team",
    "N_msg",
    "payload_values",
    "payload_bytes",
)


def summarize(trials: Sequence[TrialMetrics]) -> dict[str, object]:
    out: dict[str, object] = {f: mean_sd([getattr(t, f) for t in trials]) for f in SUMMARY_FIELDS}
    k = sum(1 for t in trials if t.success)
    lo, hi = wilson_interval(k, len(trials))
    out["P_succ"] = {"value": k / len(trials) if trials else math.nan, "ci95": [lo, hi]}
    out["payload_values_x8"] = mean_sd([8 * t.payload_values for t in trials])
    return out


def paired_difference(a: Sequence[float], b: Sequence[float], z: float = 1.959963984540054) -> dict[str, Any]:
    """Mean of a - b over matched trials with a normal-approximation 95% CI."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    mean = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else 0.0
    return {"mean": mean, "ci95": [mean - z * se, mean + z * se]}


def paired_test(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Paired difference of means (a - b over matched trials): the mean, a two-sided 95% confidence
    interval and p-value of the paired t-test (scipy.stats.ttest_rel, n - 1 degrees of freedom).
    Constant differences have no spread: the interval is the difference itself and p is 1 when it
    is 0, else 0."""
    from scipy import stats

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if d.size == 0:
        raise ValueError("a paired test needs at least one matched pair")
    mean = float(d.mean())
    if d.size < 2 or float(np.ptp(d)) == 0.0:
        return {"diff": mean, "ci95": [mean, mean], "p": 1.0 if mean == 0.0 else 0.0}
    res = stats.ttest_rel(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    ci = res.confidence_interval(0.95)
    return {"diff": mean, "ci95": [float(ci.low), float(ci.high)], "p": float(res.pvalue)}
