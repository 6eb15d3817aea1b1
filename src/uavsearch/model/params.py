"""Validated search parameters: every Table 3 value of the paper is a field of `SearchParams`."""

from __future__ import annotations

import math
from functools import cached_property
from statistics import NormalDist
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

_STD_NORMAL = NormalDist()


def q_function(x: float) -> float:
    """Gaussian tail Q(x) = P(N(0,1) > x)."""
    return 0.5 * math.erfc(x / math.sqrt(2.0))


def q_inverse(p: float) -> float:
    """Inverse of the Gaussian tail: Q(Q^-1(p)) = p."""
    return -_STD_NORMAL.inv_cdf(p)


LOCKSTEP_ONLY = ("sensing_schedule", "discovery_check", "t_end_test", "t_end_check", "payload_record_values")
"""Readings of the evaluation (section 7.1) that only the lockstep reference makes; the agent
runtime's monitor keeps their defaults."""


class SearchParams(BaseModel):
    """Parameters of the paper's search (Table 3 defaults). Bad values are refused naming the field."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    grid_size: tuple[int, int] = Field((40, 40), description="M x N unit cells (Table 3: 40 x 40)")
    n_uavs: int = Field(4, ge=1, le=256, description="K, number of UAVs")
    n_targets: int = Field(3, ge=1, description="N_T / s, prescribed target count for p_b")
    r_max: float = Field(6.0, gt=0, description="R_max, detection radius (cells)")
    theta: float = Field(math.pi / 3, gt=0, le=2 * math.pi, description="FoV aperture (rad)")
    beta: float = Field(2.0, gt=0, description="beta_s, amplitude-decay exponent of (14)")
    d_min: float = Field(0.5, gt=0, description="minimum effective sensing distance (cells)")
    p_fa: float = Field(0.03, gt=0, lt=0.5, description="P_F, nominal false-alarm probability")
    pd_at_rmax: float = Field(0.95, gt=0, lt=1, description="P_D(R_max) used to calibrate A")
    tau_s: float = Field(0.08, gt=0, description="atomic sensing duration (s)")
    v_max: float = Field(1.0, gt=0, description="maximum UAV speed (cells/s)")
    eps_d: float = Field(0.15, ge=0, le=1, description="boundary-request belief threshold")
    eps_c: float = Field(0.15, ge=0, le=1, description="confirmation belief threshold")
    eta: float = Field(0.8, gt=0, description="spatial-correlation gain of kernel (1)")
    r: float = Field(3.0, gt=0, description="characteristic target spacing of kernel (1)")
    sigma: float = Field(2.2, gt=0, description="spatial-kernel width of kernel (1)")
    sigma_h: float = Field(4.0, gt=0, description="prior-hotspot Gaussian width")
    p_min: float = Field(0.005, gt=0, lt=1, description="minimum initial score of the prior")
    p_peak: float = Field(0.65, gt=0, lt=1, description="peak initial score of the prior")
    l_max: float = Field(12.0, gt=0, description="maximum request distance (cells)")
    a: int = Field(2, ge=1, description="boundary-layer thickness (Chebyshev cells)")
    alpha_m: float = Field(1.0, gt=0, description="early mass ratio alpha_M")
    alpha_w: float = Field(1.0, gt=0, description="early workload ratio alpha_W")
    n_waypoints: int = Field(20, ge=1, description="d, number of nearest waypoint candidates")
    lambda_g: float = Field(1.0, gt=0, description="detection-gain weight lambda_G")
    lambda_c: float = Field(0.2, gt=0, description="travel-cost weight lambda_C")
    n_psi: int = Field(16, ge=1, description="N_psi, candidate headings per waypoint")
    d_com: float = Field(15.0, gt=0, description="communication radius (cells)")
    n_r: int = Field(2, ge=1, description="N_r, DSF rounds (hop budget) per activation")
    coverage_stop: float = Field(0.8, gt=0, le=1, description="T_end: team coverage threshold")
    termination: Literal["oracle", "local"] = Field(
        "oracle",
        description="oracle: the paper's T_end, the team-wide inspection union crossing coverage_stop; "
        "local: each UAV stops when its own gossiped estimate crosses it, or when it learns that a "
        "peer's did (uavsearch.protocols.coverage)",
    )
    gossip_s: float = Field(
        6.0,
        gt=0,
        description="local termination: mission seconds between a UAV's coverage broadcasts (each "
        "carries the cells it sensed since the last one)",
    )
    clip: float = Field(1e-6, ge=0, lt=0.5, description="beliefs are clipped to [clip, 1-clip]")
    kernel_tol: float = Field(
        0.0,
        ge=0,
        lt=1,
        description="update only cells where kappa(d) >= kernel_tol (0: the whole grid, as the paper)",
    )
    early_balance: bool = Field(
        False,
        description="trigger (40) as chi_nbr & chi_req & (chi_dep | chi_bal) instead of the paper's product",
    )
    # -- readings of the text where the paper is silent (docs/ablation.md, `uavsearch study ablation`);
    # each default is today's choice (docs/choices.md), the other values the alternatives the text allows
    detection_order: Literal["recompute", "sorted"] = Field(
        "recompute",
        description="detection phase (5.1): recompute: the next cell is the argmax of p P_D after each "
        "fused outcome; sorted: C_k sorted once by p P_D when the phase starts (Theorem 2's fixed scores)",
    )
    sensing_schedule: Literal["interleaved", "serial"] = Field(
        "interleaved",
        description="lockstep only: interleaved: the UAVs take one sensing action each in turn; serial: "
        "each UAV's whole detection phase after the previous one's ('accumulated serially across UAVs')",
    )
    confirmation: Literal["after", "before", "end_of_phase"] = Field(
        "after",
        description="one-repeat confirmation: after: a positive whose belief after fusion reaches eps_c is "
        "sensed again at once; before: the belief before fusion must reach eps_c; end_of_phase: as after, "
        "the repeat once the rest of C_k is sensed",
    )
    dsf_innovation: Literal["offered_once", "own_only", "since_session", "per_neighbour"] = Field(
        "offered_once",
        description="DSF innovations: offered_once: own new positives and records that arrived on a "
        "session's last hop, each offered once; own_only: own new positives only (Algorithm 2's T(0)); "
        "since_session: own new positives and every record received since the last session start; "
        "per_neighbour: every held record not yet sent to or received from a current neighbour",
    )
    request_cells: Literal["believed_owner", "layer"] = Field(
        "believed_owner",
        description="request set (35): believed_owner: layer cells the requester believes a current "
        "neighbour owns (owner maps); layer: every cell of (35), whoever owns it",
    )
    empty_grant: Literal["send", "omit"] = Field(
        "send",
        description="send: every request gets a grant, possibly empty (the requester stops asking for "
        "what was not granted); omit: an owner with nothing to yield or return sends nothing",
    )
    discovery_check: Literal["sensing", "cycle"] = Field(
        "sensing",
        description="lockstep only: when C_first/C_all read the coverage: sensing: at the sensing action "
        "that found the target; cycle: after the cycle's detection phase ('ground truth is checked after "
        "each complete ... cycle')",
    )
    payload_record_values: int = Field(
        7,
        ge=5,
        le=7,
        description="lockstep only: values a record counts in payload_values: 7 (origin, seq, i, j, z, P_D, "
        "P_F), 6 (Table 2's '6 n_ret'), 5 (the event tuple e = (n, m, z, P_D, P_F))",
    )
    t_end_test: Literal["gt", "ge"] = Field(
        "gt", description="lockstep only: T_end when coverage > coverage_stop (gt) or >= it (ge)"
    )
    t_end_check: Literal["sensing", "cycle"] = Field(
        "sensing",
        description="lockstep only: T_end's test after every sensing action, or after each cycle's "
        "detection phase",
    )
    protocol: Literal["paper", "robust"] = Field(
        "paper",
        description="paper: one-shot DSF (Algorithm 2) and grants (47)-(50), ideal delivery assumed; "
        "robust: acknowledged DSF (uavsearch.protocols.robust_dsf) and acknowledged hand-off "
        "(uavsearch.protocols.handoff)",
    )
    rto_s: float = Field(
        0.5, gt=0, description="robust: first retransmission timeout of a DSF delta or an offer (mission s)"
    )
    rto_max_s: float = Field(4.0, gt=0, description="robust: cap of the exponential backoff (mission s)")
    retry_budget: int = Field(
        16,
        ge=1,
        le=1000,
        description="robust: retransmissions per contact with a peer (refreshed when it re-enters the "
        "neighbour set or a message from it arrives)",
    )
    grant_timeout_s: float = Field(
        4.0,
        gt=0,
        description="robust: how long a requester waits for the grants of one request round before it "
        "closes the round's nonce and rejects late offers (mission s)",
    )

    @model_validator(mode="after")
    def _check(self) -> SearchParams:
        m, n = self.grid_size
        if m < 1 or n < 1:
            raise ValueError(f"grid_size must be two positive integers, got {self.grid_size}")
        if self.n_targets > m * n:
            raise ValueError(f"n_targets={self.n_targets} exceeds the {m * n} cells of grid_size")
        if self.p_min >= self.p_peak:
            raise ValueError(f"p_min={self.p_min} must be below p_peak={self.p_peak}")
        if not self.p_fa < self.pd_at_rmax:
            raise ValueError(f"pd_at_rmax={self.pd_at_rmax} must exceed p_fa={self.p_fa}")
        if self.rto_max_s < self.rto_s:
            raise ValueError(f"rto_max_s={self.rto_max_s} must be >= rto_s={self.rto_s}")
        return self

    def lockstep_only(self) -> list[str]:
        """The `LOCKSTEP_ONLY` fields set away from their defaults, as NAME=VALUE."""
        fields = type(self).model_fields
        return [f"{f}={getattr(self, f)}" for f in LOCKSTEP_ONLY if getattr(self, f) != fields[f].default]

    @cached_property
    def p_b(self) -> float:
        """Pairwise base-occupancy reference p_b = 1 - (1 - 1/MN)^s (Table 3)."""
        m, n = self.grid_size
        return 1.0 - (1.0 - 1.0 / (m * n)) ** self.n_targets

    @cached_property
    def amplitude(self) -> float:
        """A_s/sigma_n = R_max^beta (Q^-1(P_F) - Q^-1(P_D(R_max))), so that P_D(R_max) = pd_at_rmax."""
        return self.r_max**self.beta * (q_inverse(self.p_fa) - q_inverse(self.pd_at_rmax))

    @cached_property
    def q_inv_pf(self) -> float:
        return q_inverse(self.p_fa)
