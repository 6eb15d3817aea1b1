"""The fault shim's decisions, sans-IO: profiles (validated TOML), per-link loss/delay/duplication/reorder/
corruption/rate models, scheduled partitions and radio-range gating.

Nothing here does I/O or reads a clock. `FaultShim.decide` is told the link (channel, src, dst) and
the mission time `now` (used only by partitions and the rate limiter) and returns a `Verdict`: a drop
reason, or the copies to deliver with their delays. `uavsearch.transport.bus` applies verdicts on
the receiving side (see there for why).

Reproducibility. Every model of every rule of every link has its own `random.Random`, seeded from
(profile seed, channel, src, dst, rule index, model name) through BLAKE2b, so a decision depends
only on how many messages that link has carried before, never on wall-clock timing or on traffic of
other links, and changing one model's parameters does not change the draws of another.

Order for one message on a link: partitions, then each matching rule in file order: loss, rate
limit, duplication, delay + reorder hold, corruption. Delays of several matching rules add up; any
rule's drop ends the message with that rule's reason. Radio-range gating needs the stamped sender
position, so it runs after decoding (`FaultShim.in_range`).

Model definitions:
- Bernoulli: each message lost with probability p.
- Gilbert–Elliott (netem `gemodel` p r h k, with h and k the *delivery* probabilities): per message,
  the loss is drawn in the current state (Good: lost with 1-k; Bad: lost with 1-h), then the state
  moves Good→Bad with p, Bad→Good with r. Stationary Bad share π_B = p/(p+r); loss rate
  π_G(1-k) + π_B(1-h); with h = 0, k = 1 loss runs are geometric with mean 1/r.
- Delay: base_ms + jitter: `constant` (no jitter), `uniform` base ± jitter, `normal` N(base, jitter),
  `pareto` base + jitter·(U^(-1/α) - 1) (heavy-tailed, α = pareto_alpha); clipped at 0.
- Reorder: with probability `reorder` a message is held `reorder_gap_ms` longer, so that later
  messages overtake it (netem's reorder instead sends a share undelayed; holding back works with zero
  base delay too).
- Duplicate: with probability `duplicate` a second copy is delivered, with its own delay draw.
- Corrupt: with probability `corrupt` a copy gets `corrupt_bytes` bytes XOR-ed with non-zero values
  before decoding; the envelope's CRC-32 makes the decoder refuse it (`checksum`), as a radio's
  frame check would.
- Rate: a link carries at most `per_s` messages per second (mission time); at most `queue` messages
  wait, later ones are dropped (`rate_queue_full`).
- Partition: inside [start_s, end_s) of mission time, a message between two nodes listed in
  different groups is dropped; a node listed in no group is not partitioned.
- Radio: a message whose stamped sender position is farther than d_com from the receiver's current
  position is dropped (`out_of_range`); messages without a stamped position, or when the receiver
  does not know its own position, pass.
- Heal: from `heal_s` mission seconds on, nothing of the profile applies any more (every message
  passes as under `ideal`; what an earlier rule delayed still arrives late). A campaign's worlds
  heal so that the protocols can be asked to converge (`uavsearch swarm`).
"""

from __future__ import annotations

import hashlib
import math
import random
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

_STRICT = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
Prob = Annotated[float, Field(ge=0.0, le=1.0)]


class ProfileError(ValueError):
    """A profile that cannot be loaded; the message names the file and the bad field."""


class Bernoulli(BaseModel):
    model_config = _STRICT
    model: Literal["bernoulli"]
    p: Prob


class GilbertElliott(BaseModel):
    model_config = _STRICT
    model: Literal["gilbert-elliott", "gilbert_elliott", "gemodel"]  # netem calls it gemodel
    p: Prob = Field(description="P(Good -> Bad) per message")
    r: Prob = Field(1.0, description="P(Bad -> Good) per message")
    h: Prob = Field(0.0, description="delivery probability in the Bad state")
    k: Prob = Field(1.0, description="delivery probability in the Good state")

    @model_validator(mode="after")
    def _reachable(self) -> GilbertElliott:
        if self.p + self.r == 0:
            raise ValueError("p and r cannot both be 0")
        return self

    @property
    def bad_share(self) -> float:
        return self.p / (self.p + self.r)

    @property
    def loss_rate(self) -> float:
        pb = self.bad_share
        return (1 - pb) * (1 - self.k) + pb * (1 - self.h)


Loss = Annotated[Bernoulli | GilbertElliott, Field(discriminator="model")]


class Delay(BaseModel):
    model_config = _STRICT
    base_ms: float = Field(0.0, ge=0.0)
    jitter_ms: float = Field(0.0, ge=0.0)
    distribution: Literal["constant", "uniform", "normal", "pareto"] = "uniform"
    pareto_alpha: float = Field(2.5, gt=0.0)


class Rate(BaseModel):
    model_config = _STRICT
    per_s: float = Field(gt=0.0)
    queue: int = Field(100, ge=0)


class Rule(BaseModel):
    model_config = _STRICT
    channels: list[str] = Field(default_factory=lambda: ["*"], min_length=1)
    src: list[int] | None = Field(None, description="only links from these senders")
    dst: list[int] | None = Field(None, description="only links to these receivers")
    loss: Loss | None = None
    delay: Delay | None = None
    duplicate: Prob = 0.0
    reorder: Prob = 0.0
    reorder_gap_ms: float = Field(10.0, ge=0.0)
    corrupt: Prob = 0.0
    corrupt_bytes: int = Field(1, ge=1)
    rate: Rate | None = None

    def matches(self, channel: str, src: int, dst: int) -> bool:
        if self.src is not None and src not in self.src:
            return False
        if self.dst is not None and dst not in self.dst:
            return False
        return channel_matches(self.channels, channel)


class Partition(BaseModel):
    model_config = _STRICT
    start_s: float = Field(ge=0.0)
    end_s: float
    groups: list[list[Annotated[int, Field(ge=0)]]] = Field(min_length=1)
    channels: list[str] = Field(default_factory=lambda: ["*"], min_length=1)

    @model_validator(mode="after")
    def _check(self) -> Partition:
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s={self.end_s} must be after start_s={self.start_s}")
        seen: set[int] = set()
        for g in self.groups:
            if seen & set(g):
                raise ValueError(f"groups overlap on nodes {sorted(seen & set(g))}")
            seen |= set(g)
        return self

    def group_of(self, node: int) -> int | None:
        for i, g in enumerate(self.groups):
            if node in g:
                return i
        return None

    def separates(self, src: int, dst: int, now: float) -> bool:
        if not self.start_s <= now < self.end_s:
            return False
        a, b = self.group_of(src), self.group_of(dst)
        return a is not None and b is not None and a != b


DEFAULT_D_COM = 15.0  # SearchParams.d_com's default (the paper's Table 3)


class Radio(BaseModel):
    model_config = _STRICT
    d_com: float | None = Field(
        None,
        gt=0.0,
        description="communication radius (cells); unset: the mission's SearchParams.d_com",
    )
    channels: list[str] = Field(default_factory=lambda: ["*"], min_length=1)


class Profile(BaseModel):
    """A fault profile (TOML). `ideal` has no rule, no partition and no radio: it changes nothing."""

    model_config = _STRICT
    name: str = Field(min_length=1)
    seed: int = 0
    description: str = ""
    rule: list[Rule] = Field(default_factory=list)
    partition: list[Partition] = Field(default_factory=list)
    radio: Radio | None = None
    heal_s: float | None = Field(
        None, ge=0.0, description="from this mission time on nothing is faulted (unset: never heals)"
    )

    @property
    def is_ideal(self) -> bool:
        return all(_rule_is_noop(r) for r in self.rule) and not self.partition and self.radio is None

    def for_mission(self, d_com: float) -> Profile:
        """This profile with an unset radio range taken from the mission's SearchParams.d_com."""
        if self.radio is None or self.radio.d_com is not None:
            return self
        return self.model_copy(update={"radio": self.radio.model_copy(update={"d_com": float(d_com)})})


def _rule_is_noop(r: Rule) -> bool:
    lossless = r.loss is None or (r.loss.p == 0 if isinstance(r.loss, Bernoulli) else r.loss.loss_rate == 0)
    return lossless and _only_drops(r)


def _only_drops(r: Rule) -> bool:
    """Whether a rule can only drop a message (loss), never delay, copy, reorder or corrupt one: a
    message it lets through gets `PASS`, and it draws nothing for it."""
    no_delay = r.delay is None or (
        r.delay.base_ms == 0 and (r.delay.jitter_ms == 0 or r.delay.distribution == "constant")
    )
    return no_delay and r.duplicate == 0 and r.reorder == 0 and r.corrupt == 0 and r.rate is None


def channel_matches(patterns: list[str], channel: str) -> bool:
    """`*` matches every channel; `region` matches `region` and `region/...`; globs are allowed."""
    for p in patterns:
        if p == "*" or p == channel or channel.startswith(p + "/") or fnmatchcase(channel, p):
            return True
    return False


# --------------------------------------------------------------------------- loading


PROFILE_PACKAGE = "uavsearch.transport"


def builtin_profiles() -> list[str]:
    """Names of the profiles shipped in the package."""
    root = resources.files(PROFILE_PACKAGE) / "profiles"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def parse_profile(text: str, *, origin: str = "<string>", default_name: str = "") -> Profile:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"profile {origin}: not valid TOML: {exc}") from None
    if default_name and "name" not in data:
        data["name"] = default_name
    try:
        return Profile.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors(include_url=False):
            lines.append(f"{_loc(err['loc'])}: {err['msg']}")
        raise ProfileError(f"profile {origin}: " + "; ".join(lines)) from None


def _loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("bernoulli", "gilbert-elliott", "gilbert_elliott", "gemodel"):
            continue  # discriminator tag, not a field the user wrote
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a shipped profile by name (`lossy-10`) or any TOML file by path."""
    s = str(name_or_path)
    path = Path(s)
    if s.endswith(".toml") or path.is_file() or "/" in s:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ProfileError(f"profile {s}: cannot read: {exc.strerror}") from None
        return parse_profile(text, origin=s, default_name=path.stem)
    res = resources.files(PROFILE_PACKAGE) / "profiles" / f"{s}.toml"
    if not res.is_file():
        raise ProfileError(f"no profile named {s!r}; shipped: {', '.join(builtin_profiles())}")
    return parse_profile(res.read_text(encoding="utf-8"), origin=f"{s} (shipped)", default_name=s)


IDEAL = Profile(name="ideal")


# --------------------------------------------------------------------------- decisions


def link_seed(seed: int, channel: str, src: int, dst: int, rule: int, model: str) -> int:
    """Stable 64-bit seed of one model of one rule on one link."""
    h = hashlib.blake2b(f"{seed}|{channel}|{src}|{dst}|{rule}|{model}".encode(), digest_size=8)
    return int.from_bytes(h.digest(), "big")


@dataclass(frozen=True, slots=True)
class Copy:
    """One copy to deliver: after `delay_s`; `corrupt` is a seed for `corrupt_payload` or None."""

    delay_s: float
    corrupt: int | None = None
    duplicate: bool = False
    reordered: bool = False


@dataclass(frozen=True, slots=True)
class Verdict:
    drop: str | None
    copies: tuple[Copy, ...] = ()


PASS = Verdict(None, (Copy(0.0),))  # one copy, undelayed: the message as it is


@dataclass
class LinkCounters:
    messages: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    duplicated: int = 0
    corrupted: int = 0
    reordered: int = 0
    delayed: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "messages": self.messages,
            "dropped": dict(self.dropped),
            "duplicated": self.duplicated,
            "corrupted": self.corrupted,
            "reordered": self.reordered,
            "delayed": self.delayed,
        }


class _LossState:
    __slots__ = ("model", "rng", "bad", "lost")

    def __init__(self, model: Bernoulli | GilbertElliott, seed: int) -> None:
        self.model = model
        self.rng = random.Random(seed)
        self.bad = False
        self.lost = 0

    def lose(self) -> bool:
        m = self.model
        if isinstance(m, Bernoulli):
            return self.rng.random() < m.p
        # loss drawn in the current state, then the transition (two draws per message, always)
        u_loss, u_move = self.rng.random(), self.rng.random()
        lost = u_loss >= (m.h if self.bad else m.k)
        if self.bad:
            if u_move < m.r:
                self.bad = False
        elif u_move < m.p:
            self.bad = True
        return lost


class _Copies:
    """The copies of one message being decided: one delay, corruption seed and reorder flag each."""

    __slots__ = ("delays", "corrupt", "reordered")

    def __init__(self) -> None:
        self.delays = [0.0]
        self.corrupt: list[int | None] = [None]
        self.reordered = [False]

    def delay_all(self, dt: float) -> None:
        self.delays = [d + dt for d in self.delays]

    def duplicate_first(self) -> None:
        self.delays.append(self.delays[0])
        self.corrupt.append(self.corrupt[0])
        self.reordered.append(self.reordered[0])

    def verdict(self) -> Verdict:
        return Verdict(
            None,
            tuple(
                Copy(delay_s=d, corrupt=cs, duplicate=k > 0, reordered=ro)
                for k, (d, cs, ro) in enumerate(zip(self.delays, self.corrupt, self.reordered, strict=True))
            ),
        )


class _RuleState:
    """One matching rule on one link: a seeded stream per model, and the rate limiter's clock."""

    __slots__ = ("rule", "loss", "delay_rng", "dup_rng", "reorder_rng", "corrupt_rng", "next_free")

    def __init__(self, rule: Rule, seed: int, channel: str, src: int, dst: int, index: int) -> None:
        def s(model: str) -> int:
            return link_seed(seed, channel, src, dst, index, model)

        self.rule = rule
        self.loss = _LossState(rule.loss, s("loss")) if rule.loss is not None else None
        self.delay_rng = random.Random(s("delay"))
        self.dup_rng = random.Random(s("duplicate"))
        self.reorder_rng = random.Random(s("reorder"))
        self.corrupt_rng = random.Random(s("corrupt"))
        self.next_free = -math.inf  # rate limiter: mission time the link is free again

    def drop_reason(self, now: float, copies: _Copies) -> str | None:
        """Loss, then the rate limit (whose wait delays every copy): the drop reason, or None."""
        r = self.rule
        if self.loss is not None and self.loss.lose():
            return "loss:bernoulli" if isinstance(r.loss, Bernoulli) else "loss:gilbert-elliott"
        if r.rate is not None:
            start = max(now, self.next_free)
            waiting = (start - now) * r.rate.per_s  # messages queued ahead of this one
            if waiting > r.rate.queue + 1e-9:
                return "rate_queue_full"
            self.next_free = start + 1.0 / r.rate.per_s
            copies.delay_all(start - now)
        return None

    def perturb(self, index: int, copies: _Copies) -> None:
        """Duplication, then per copy: delay, reorder hold, corruption (`index`: this rule's among the
        link's matching rules, mixed into the corruption seed)."""
        r = self.rule
        if r.duplicate and self.dup_rng.random() < r.duplicate:
            copies.duplicate_first()
        for k in range(len(copies.delays)):
            if r.delay is not None:
                copies.delays[k] += draw_delay(r.delay, self.delay_rng)
            if r.reorder and self.reorder_rng.random() < r.reorder:
                copies.delays[k] += r.reorder_gap_ms / 1000.0
                copies.reordered[k] = True
            if r.corrupt and self.corrupt_rng.random() < r.corrupt:
                copies.corrupt[k] = self.corrupt_rng.getrandbits(64) ^ (index << 56)


def draw_delay(d: Delay, rng: random.Random) -> float:
    """One delay draw in seconds (see module docstring for the distributions)."""
    base, j = d.base_ms, d.jitter_ms
    if d.distribution == "constant" or j == 0:
        ms = base
    elif d.distribution == "uniform":
        ms = base + rng.uniform(-j, j)
    elif d.distribution == "normal":
        ms = rng.gauss(base, j)
    else:  # pareto
        ms = base + j * ((1.0 - rng.random()) ** (-1.0 / d.pareto_alpha) - 1.0)
    return max(ms, 0.0) / 1000.0


_NO_COPIES = _Copies()  # what a rule without a rate limit is handed (it never touches it)


class LinkShim:
    """The fault state of one link (channel, src -> dst): its matching rules and counters."""

    def __init__(self, profile: Profile, channel: str, src: int, dst: int) -> None:
        self.profile = profile
        self.channel, self.src, self.dst = channel, src, dst
        self.rules = [
            _RuleState(r, profile.seed, channel, src, dst, i)
            for i, r in enumerate(profile.rule)
            if r.matches(channel, src, dst)
        ]
        self.partitions = [p for p in profile.partition if channel_matches(p.channels, channel)]
        self.counters = LinkCounters()
        self._noop = not self.partitions and all(_rule_is_noop(r.rule) for r in self.rules)
        self._only_drops = all(_only_drops(r.rule) for r in self.rules)  # (lossy-30: loss only)
        self._heal = math.inf if profile.heal_s is None else profile.heal_s

    def decide(self, now: float) -> Verdict:
        """The verdict on the link's next message (see the module docstring for the order)."""
        c = self.counters
        c.messages += 1
        if self._noop or now >= self._heal:
            return PASS
        if any(p.separates(self.src, self.dst, now) for p in self.partitions):
            return self._drop("partition")
        if self._only_drops:  # the verdict below, without copies to make and count: one, undelayed
            for st in self.rules:
                reason = st.drop_reason(now, _NO_COPIES)  # (no rate limit: the copies are not touched)
                if reason is not None:
                    return self._drop(reason)
            return PASS
        copies = _Copies()
        for i, st in enumerate(self.rules):
            reason = st.drop_reason(now, copies)
            if reason is not None:
                return self._drop(reason)
            st.perturb(i, copies)
        verdict = copies.verdict()
        c.duplicated += len(verdict.copies) - 1
        c.corrupted += sum(cp.corrupt is not None for cp in verdict.copies)
        c.reordered += sum(cp.reordered for cp in verdict.copies)
        c.delayed += sum(cp.delay_s > 0 for cp in verdict.copies)
        return verdict

    def _drop(self, reason: str) -> Verdict:
        self.counters.dropped[reason] += 1
        return Verdict(reason)


def corrupt_payload(data: bytes, seed: int, n_bytes: int = 1) -> bytes:
    """Flip `n_bytes` bytes of `data` (XOR with non-zero values) at positions drawn from `seed`."""
    if not data:
        return data
    rng = random.Random(seed)
    out = bytearray(data)
    for _ in range(n_bytes):
        out[rng.randrange(len(out))] ^= rng.randrange(1, 256)
    return bytes(out)


class FaultShim:
    """All links of one receiver (or of a whole simulated network): `decide`, `in_range`, counters."""

    def __init__(self, profile: Profile) -> None:
        self.profile = profile
        self.links: dict[tuple[str, int, int], LinkShim] = {}
        self.radio_dropped: Counter[str] = Counter()

    @property
    def is_ideal(self) -> bool:
        return self.profile.is_ideal

    def link(self, channel: str, src: int, dst: int) -> LinkShim:
        key = (channel, src, dst)
        ln = self.links.get(key)
        if ln is None:
            ln = self.links[key] = LinkShim(self.profile, channel, src, dst)
        return ln

    def decide(self, channel: str, src: int, dst: int, now: float) -> Verdict:
        return self.link(channel, src, dst).decide(now)

    def corrupt_bytes_for(self, channel: str, src: int, dst: int) -> int:
        n = 1
        for st in self.link(channel, src, dst).rules:
            if st.rule.corrupt:
                n = max(n, st.rule.corrupt_bytes)
        return n

    def in_range(
        self,
        channel: str,
        sender_pos: tuple[float, float] | None,
        receiver_pos: tuple[float, float] | None,
        now: float | None = None,
    ) -> bool:
        """Radio-range gating: False when both positions are known and farther apart than d_com
        (and the profile has not healed by mission time `now`)."""
        radio = self.profile.radio
        if radio is None or sender_pos is None or receiver_pos is None:
            return True
        heal = self.profile.heal_s
        if heal is not None and now is not None and now >= heal:
            return True
        if not channel_matches(radio.channels, channel):
            return True
        d = math.hypot(sender_pos[0] - receiver_pos[0], sender_pos[1] - receiver_pos[1])
        if d > (radio.d_com if radio.d_com is not None else DEFAULT_D_COM):
            self.radio_dropped[channel] += 1
            return False
        return True

    def counters(self) -> dict[str, dict[str, Any]]:
        """Per-link counters keyed `channel:src->dst`."""
        return {f"{ch}:{s}->{d}": ln.counters.as_dict() for (ch, s, d), ln in self.links.items()}
