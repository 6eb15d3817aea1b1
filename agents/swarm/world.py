"""A seed's whole world for `uavsearch swarm`, drawn from the seed alone: a scene, a fault
distribution (a `Profile`), a process-fault schedule, maybe an outsider, and a heal time.

Every part has its own stream, `numpy.random.Generator(PCG64(SeedSequence([seed, part])))`, so a
change to how one part is drawn leaves the others' draws as they were. What is drawn (the
distribution of the distributions; the README's swarm section and docs/swarm.md say it too):

- scene: panel A (35%), panel B (25%), or a generated design (40%) of 2-8 UAVs on a 20-44 cell grid
  with 1-5 targets, any layout and start rule (a design whose starts are not connected at d_com is
  drawn again);
- heal: 25-110 mission seconds; before it every fault below may act, after it the network is ideal,
  every frozen agent is awake and every killed one restarted or gone for good;
- the network: 1-3 rules, each on all channels or on 1-3 of them, on every link or on some senders
  or receivers only, each with a loss model (Bernoulli up to 50%, or Gilbert-Elliott bursts whose
  loss rate is at most 50%), a delay (constant, uniform, normal or Pareto heavy tails), reordering,
  duplication, corruption and a rate limit, each present or not; 0-3 partitions of the team into
  groups, inside the faulted period; and in a quarter of the worlds radio range at d_com;
- processes (45% of the worlds): 1-5 faults (up to 7 with K-1 down at once) of the kinds kill,
  kill and restart from the journal, short freeze (under `LEASE_S`), long freeze (past it) and
  clock jump; in a fifth of them K-1 of the K UAVs are down (dead or frozen) at one moment; at
  every moment at least one UAV is up;
- an outsider (12%): forging DSF records, grants and epochs and replaying real envelopes it
  overheard; then the mission has a key (as a deployment that fears one would), and otherwise 30%
  of the worlds have one too.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from uavsearch.model.params import SearchParams
from uavsearch.sim.designs import Layout, SceneDesign, StartRule
from uavsearch.sim.scenes import Scene, design_scene, generate_scene
from uavsearch.sim.sweep import design_params
from uavsearch.transport.faults import Profile

from ..config import AgentConfig
from ..outsider import ATTACKS
from ..process_faults import LEASE_S, ProcessFault, check_schedule

CHANNELS = ("pose", "dsf", "region", "region/request", "region/grant", "region/estate")
_PARTS = ("scene", "heal", "network", "processes", "attack")


class SceneChoice(BaseModel):
    """A panel scene or a generated one (`uavsearch.sim.designs`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    panel: Literal["A", "B"] | None = None
    design: SceneDesign | None = None
    scene_seed: int

    def build(self) -> Scene:
        if self.design is None:
            return generate_scene(self.panel or "A", self.scene_seed)
        return design_scene(self.design, self.scene_seed, design_params(self.design))

    def text(self) -> str:
        if self.design is None:
            return f"panel {self.panel} scene {self.scene_seed}"
        d = self.design
        return f"{d.agents} UAVs on {d.grid[0]}x{d.grid[1]}, {d.targets} targets, scene {self.scene_seed}"


class World(BaseModel):
    """Everything that decides one seed's mission (its JSON replays it without the seed's draws)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    seed: int
    protocol: Literal["paper", "robust"] = "robust"
    method: str = "proposed"
    scene: SceneChoice
    profile: Profile
    run_seed: int
    faults: tuple[ProcessFault, ...] = ()
    attack: tuple[str, ...] = ()
    mission_key: str | None = None
    heal_s: float = Field(gt=0)
    hold_s: float = Field(gt=0, description="the liveness bound: mission seconds after the heal")
    # who ends the mission: the monitor at the paper's T_end (the heal, in a campaign), or the team
    # itself (`uavsearch swarm --termination local`: checked for early stops and UAVs never stopped)
    termination: Literal["oracle", "local"] = "oracle"

    def kinds(self) -> list[str]:
        """The fault kinds this world holds (counted per kind by the campaign)."""
        out = set(profile_kinds(self.profile))
        for f in self.faults:
            if f.kind == "kill":
                out.add("kill_restart" if f.restart_s is not None else "kill")
            elif f.kind == "freeze":
                out.add("long_freeze" if (f.for_s or 0) > LEASE_S else "short_freeze")
            else:
                out.add("clock_jump")
        if self.attack:
            out.add("outsider")
        if max_down(self.faults) > 1:
            out.add("concurrent_faults")
        return sorted(out)


def liveness_bound(params: SearchParams, cfg: AgentConfig) -> float:
    """How long after the heal the team has to converge (mission seconds), from the protocols' own
    constants: the longest a retransmission whose budget ran out waits for its renewal (one
    renewal window, `Backoff.bound_s`), one retransmission interval at the cap, the takeover timeout
    of a UAV killed just before the heal, and two beacon periods for the neighbourhoods to settle."""
    from uavsearch.protocols.retry import Backoff

    window = Backoff(params.rto_s, params.rto_max_s, params.retry_budget).bound_s()
    return round(window + params.rto_max_s + cfg.takeover_after_s + 2 * cfg.beacon_period_s, 3)


def draw_world(
    seed: int,
    protocol: Literal["paper", "robust"] = "robust",
    termination: Literal["oracle", "local"] = "oracle",
) -> World:
    """The world of `seed` (see the module docstring); the protocol and the termination rule are the
    campaign's, not drawn."""
    rng = {part: _stream(seed, part) for part in _PARTS}
    scene_choice, scene = _draw_scene(rng["scene"])
    k = len(scene.starts)
    heal = round(float(rng["heal"].uniform(25.0, 110.0)), 3)
    profile = _draw_profile(rng["network"], seed, k, heal)
    faults = _draw_faults(rng["processes"], k, heal)
    attack, key = _draw_attack(rng["attack"])
    params = SearchParams.model_validate({**scene.params_defaults(), "protocol": protocol})
    return World(
        seed=seed,
        protocol=protocol,
        scene=scene_choice,
        profile=profile,
        run_seed=seed,
        faults=faults,
        attack=attack,
        mission_key=key,
        heal_s=heal,
        hold_s=liveness_bound(params, AgentConfig(uav=0, scene=Path("<simulated>"))),
        termination=termination,
    )


def _stream(seed: int, part: str) -> np.random.Generator:
    tag = int.from_bytes(hashlib.blake2b(part.encode(), digest_size=4).digest(), "big")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed & 0xFFFFFFFF, seed >> 32, tag])))


# -- the scene --------------------------------------------------------------------------------------
def _draw_scene(rng: np.random.Generator) -> tuple[SceneChoice, Scene]:
    u = rng.random()
    scene_seed = int(rng.integers(0, 2**31))
    if u < 0.60:
        choice = SceneChoice(panel="A" if u < 0.35 else "B", scene_seed=scene_seed)
        return choice, choice.build()
    for _ in range(20):
        design = _draw_design(rng)
        choice = SceneChoice(design=design, scene_seed=int(rng.integers(0, 2**31)))
        try:
            return choice, choice.build()
        except (ValueError, RuntimeError):  # not placeable, or its starts not connected: draw again
            continue
    choice = SceneChoice(panel="B", scene_seed=scene_seed)
    return choice, choice.build()


def _draw_design(rng: np.random.Generator) -> SceneDesign:
    agents = int(rng.choice([2, 3, 4, 5, 6, 7, 8], p=[0.12, 0.16, 0.2, 0.16, 0.14, 0.12, 0.1]))
    side = int(rng.integers(20, 45))
    other = side if rng.random() < 0.6 else int(rng.integers(20, 45))
    targets = int(rng.integers(1, 6))
    layouts: list[Layout | None] = [None, "compact", "two-clusters", "dispersed"]
    layout = layouts[int(rng.integers(0, 4))]
    clusters = int(rng.integers(1, min(targets, 2) + 1))
    rules: list[StartRule] = ["corners", "ring", "midline"]
    starts = rules[int(rng.integers(0, 3))]
    if layout == "two-clusters" and targets < 2:
        layout = "compact"
    return SceneDesign(
        agents=agents,
        grid=(side, other),
        targets=targets,
        clusters=clusters,
        layout=layout,
        starts=starts,
        ring_radius=float(min(side, other)) / 4.0,
    )


# -- the network ------------------------------------------------------------------------------------
def _draw_profile(rng: np.random.Generator, seed: int, k: int, heal: float) -> Profile:
    rules = [_draw_rule(rng, k) for _ in range(int(rng.integers(1, 4)))]
    n_parts = int(rng.choice([0, 1, 2, 3], p=[0.4, 0.3, 0.2, 0.1])) if k > 1 else 0
    partitions = [_draw_partition(rng, k, heal) for _ in range(n_parts)]
    radio = {"channels": ["*"]} if rng.random() < 0.25 else None
    return Profile.model_validate(
        {
            "name": f"swarm-{seed}",
            "seed": seed,
            "description": f"drawn for swarm seed {seed}",
            "rule": rules,
            "partition": partitions,
            "radio": radio,
        }
    )


def _draw_rule(rng: np.random.Generator, k: int) -> dict[str, Any]:
    rule: dict[str, Any] = {"channels": ["*"]}
    if rng.random() < 0.5:
        n = int(rng.integers(1, 4))
        rule["channels"] = sorted({str(c) for c in rng.choice(CHANNELS, size=n, replace=False)})
    if k > 1 and rng.random() < 0.25:
        side = "src" if rng.random() < 0.5 else "dst"
        rule[side] = sorted(int(u) for u in rng.choice(k, size=int(rng.integers(1, k)), replace=False))
    if rng.random() < 0.8:
        rule["loss"] = _draw_loss(rng)
    if rng.random() < 0.6:
        dist = ["constant", "uniform", "normal", "pareto"][int(rng.integers(0, 4))]
        rule["delay"] = {
            "base_ms": round(float(rng.uniform(0, 200)), 1),
            "jitter_ms": round(float(rng.uniform(0, 300)), 1),
            "distribution": dist,
            "pareto_alpha": round(float(rng.uniform(1.1, 3.0)), 2),
        }
    if rng.random() < 0.4:
        rule["reorder"] = round(float(rng.uniform(0, 0.3)), 3)
        rule["reorder_gap_ms"] = round(float(rng.uniform(5, 300)), 1)
    if rng.random() < 0.4:
        rule["duplicate"] = round(float(rng.uniform(0, 0.3)), 3)
    if rng.random() < 0.2:
        rule["corrupt"] = round(float(rng.uniform(0, 0.1)), 3)
        rule["corrupt_bytes"] = int(rng.integers(1, 5))
    if rng.random() < 0.15:
        rule["rate"] = {"per_s": round(float(rng.uniform(5, 200)), 1), "queue": int(rng.integers(5, 101))}
    return rule


def _draw_loss(rng: np.random.Generator) -> dict[str, Any]:
    if rng.random() < 0.5:
        return {"model": "bernoulli", "p": round(float(rng.uniform(0, 0.5)), 3)}
    p, r = float(rng.uniform(0.01, 0.3)), float(rng.uniform(0.1, 0.9))
    h, k = float(rng.uniform(0, 0.5)), float(rng.uniform(0.9, 1.0))
    share = p / (p + r)
    rate = (1 - share) * (1 - k) + share * (1 - h)
    if rate > 0.5:  # at most 50% lost: fewer, shorter bursts
        p *= 0.5 / rate
    return {
        "model": "gilbert-elliott",
        "p": round(p, 4),
        "r": round(r, 4),
        "h": round(h, 4),
        "k": round(k, 4),
    }


def _draw_partition(rng: np.random.Generator, k: int, heal: float) -> dict[str, Any]:
    order = [int(u) for u in rng.permutation(k)]
    n_groups = int(rng.integers(2, min(3, k) + 1))
    cuts = sorted(int(c) for c in rng.choice(range(1, k), size=n_groups - 1, replace=False))
    groups = [order[a:b] for a, b in zip([0, *cuts], [*cuts, k], strict=True)]
    start = float(rng.uniform(0, max(1.0, heal - 5.0)))
    end = min(heal, start + float(rng.uniform(2.0, 40.0)))
    return {"start_s": round(start, 3), "end_s": round(max(end, start + 0.5), 3), "groups": groups}


def profile_kinds(p: Profile) -> list[str]:
    """The kinds of network fault a profile holds."""
    out = set()
    for r in p.rule:
        if r.loss is not None:
            out.add("loss_bursts" if r.loss.model != "bernoulli" else "loss")
        if r.delay is not None:
            out.add("heavy_tail_delay" if r.delay.distribution == "pareto" else "delay")
        for name in ("reorder", "duplicate", "corrupt"):
            if getattr(r, name):
                out.add(name)
        if r.rate is not None:
            out.add("rate_limit")
    if p.partition:
        out.add("partition")
    if p.radio is not None:
        out.add("radio")
    return sorted(out)


# -- processes --------------------------------------------------------------------------------------
def _draw_faults(rng: np.random.Generator, k: int, heal: float) -> tuple[ProcessFault, ...]:
    if k < 2 or rng.random() >= 0.45:
        return ()
    if rng.random() < 0.2:
        return _concurrent(rng, k, heal)
    out: list[ProcessFault] = []
    for _ in range(int(rng.integers(1, 6))):
        f = _one_fault(rng, int(rng.integers(0, k)), heal)
        if f is not None and _fits(out, f, k):
            out.append(f)
    return tuple(sorted(out, key=lambda f: (f.at_s, f.uav)))


def _one_fault(
    rng: np.random.Generator, uav: int, heal: float, at: float | None = None
) -> ProcessFault | None:
    kind = ["kill", "restart", "short", "long", "jump"][int(rng.choice(5, p=[0.2, 0.25, 0.2, 0.2, 0.15]))]
    length = {
        "kill": 0.0,
        "restart": float(rng.uniform(1.0, 30.0)),
        "short": float(rng.uniform(1.0, 8.0)),
        "long": float(rng.uniform(LEASE_S + 1.0, 40.0)),
        "jump": 0.0,
    }[kind]
    latest = heal - length - 1.0
    if latest <= 2.0:
        return None
    t = round(float(rng.uniform(2.0, latest)) if at is None else min(at, latest), 3)
    if kind == "kill":
        return ProcessFault(kind="kill", uav=uav, at_s=t)
    if kind == "restart":
        return ProcessFault(kind="kill", uav=uav, at_s=t, restart_s=round(length, 3))
    if kind in ("short", "long"):
        return ProcessFault(kind="freeze", uav=uav, at_s=t, for_s=round(length, 3))
    by = float(rng.uniform(-30.0, 30.0))
    return ProcessFault(kind="jump", uav=uav, at_s=t, by_s=round(by if abs(by) > 0.5 else 1.0, 3))


def _concurrent(rng: np.random.Generator, k: int, heal: float) -> tuple[ProcessFault, ...]:
    """K-1 UAVs down at one moment: each is killed (maybe restarted) or frozen around time `at`."""
    at = float(rng.uniform(5.0, max(6.0, heal * 0.5)))
    out: list[ProcessFault] = []
    for uav in sorted(int(u) for u in rng.permutation(k)[: k - 1]):
        for _ in range(10):
            f = _one_fault(rng, uav, heal, at=round(at + float(rng.uniform(0.0, 2.0)), 3))
            if f is not None and f.kind != "jump" and _fits(out, f, k):
                out.append(f)
                break
    return tuple(sorted(out, key=lambda f: (f.at_s, f.uav)))


def _fits(faults: list[ProcessFault], f: ProcessFault, k: int) -> bool:
    """`f` overlaps no fault of its UAV, and leaves at least one UAV up at every moment."""
    trial = (*faults, f)
    try:
        check_schedule(trial, k)
    except ValueError:
        return False
    return max_down(trial) < k


def max_down(faults: tuple[ProcessFault, ...] | list[ProcessFault]) -> int:
    """The most UAVs down (killed, not yet restarted, or frozen) at one moment."""
    events: list[tuple[float, int]] = []
    for f in faults:
        if not f.takes_down:
            continue
        events.append((f.at_s, 1))
        if not (f.kind == "kill" and f.restart_s is None):
            events.append((f.end_s, -1))
    down = peak = 0
    for _, step in sorted(events, key=lambda e: (e[0], e[1])):
        down += step
        peak = max(peak, down)
    return peak


# -- the outsider -----------------------------------------------------------------------------------
def _draw_attack(rng: np.random.Generator) -> tuple[tuple[str, ...], str | None]:
    key = rng.bytes(16).hex()
    if rng.random() < 0.12:
        kinds = tuple(a for a in ATTACKS if rng.random() < 0.6) or ("replay",)
        return kinds, key
    return (), (key if rng.random() < 0.3 else None)
