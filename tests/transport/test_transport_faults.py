"""Each fault model against its theory, with tolerances derived from standard errors (5 sigma, fixed
seeds)."""

from __future__ import annotations

import math
from statistics import NormalDist

import pytest

from tests.helpers import prof
from uavsearch.transport.faults import (
    Delay,
    FaultShim,
    LinkShim,
    ProfileError,
    builtin_profiles,
    corrupt_payload,
    draw_delay,
    load_profile,
)

Z = 5.0  # tolerance in standard errors: a wrong model fails, a right one passes with p < 1e-6


def outcomes(link: LinkShim, n: int, now: float = 0.0) -> list[bool]:
    """True when message i is lost."""
    return [link.decide(now).drop is not None for _ in range(n)]


def runs_of(lost: list[bool]) -> list[int]:
    runs, run = [], 0
    for x in lost:
        if x:
            run += 1
        elif run:
            runs.append(run)
            run = 0
    if run:
        runs.append(run)
    return runs


# ----------------------------------------------------------------------------- loss


def test_bernoulli_loss_rate_matches_p():
    n, p = 40_000, 0.1
    pr = prof('name="b"\nseed=1\n[[rule]]\nloss={model="bernoulli", p=0.1}')
    lost = outcomes(LinkShim(pr, "dsf", 0, 1), n)
    se = math.sqrt(p * (1 - p) / n)
    assert abs(sum(lost) / n - p) < Z * se
    # independence: mean loss run of a Bernoulli process is 1/(1-p)
    runs = runs_of(lost)
    mean_run, var_run = 1 / (1 - p), p / (1 - p) ** 2
    assert abs(sum(runs) / len(runs) - mean_run) < Z * math.sqrt(var_run / len(runs))


def _ge_loss_se(p: float, r: float, h: float, k: float, n: int) -> float:
    """Standard error of the loss fraction of a Gilbert-Elliott chain (conditional Bernoulli variance
    plus the state process' variance with the Markov autocorrelation factor (1+lam)/(1-lam))."""
    pb = p / (p + r)
    pg = 1 - pb
    lam = 1 - p - r
    within = pg * k * (1 - k) + pb * h * (1 - h)
    between = (h - k) ** 2 * pg * pb * (1 + lam) / (1 - lam)
    return math.sqrt((within + between) / n)


def test_gilbert_elliott_stationary_loss_and_mean_run():
    p, r, n = 0.05, 0.25, 60_000
    pr = prof(f'name="ge"\nseed=7\n[[rule]]\nloss={{model="gilbert-elliott", p={p}, r={r}, h=0.0, k=1.0}}')
    lost = outcomes(LinkShim(pr, "dsf", 0, 1), n)
    pb = p / (p + r)
    assert abs(sum(lost) / n - pb) < Z * _ge_loss_se(p, r, 0.0, 1.0, n)
    runs = runs_of(lost)
    # with h = 0, k = 1 a loss run is the sojourn in Bad: geometric with mean 1/r, variance (1-r)/r^2
    mean_run = sum(runs) / len(runs)
    assert abs(mean_run - 1 / r) < Z * math.sqrt((1 - r) / r**2 / len(runs))
    # a Bernoulli model of the same rate would give mean runs 1/(1-pb) = 1.2: far outside
    assert mean_run > 3.0


def test_gilbert_elliott_general_h_k():
    p, r, h, k, n = 0.1, 0.3, 0.4, 0.95, 60_000
    pr = prof(f'name="ge"\nseed=3\n[[rule]]\nloss={{model="gilbert-elliott", p={p}, r={r}, h={h}, k={k}}}')
    lost = outcomes(LinkShim(pr, "dsf", 2, 3), n)
    pb = p / (p + r)
    expected = (1 - pb) * (1 - k) + pb * (1 - h)
    assert pr.rule[0].loss.loss_rate == pytest.approx(expected)
    assert abs(sum(lost) / n - expected) < Z * _ge_loss_se(p, r, h, k, n)


# ----------------------------------------------------------------------------- delay


def _quantile_se(q: float, density: float, n: int) -> float:
    return math.sqrt(q * (1 - q) / n) / density


def _empirical(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[int(q * (len(s) - 1))]


@pytest.mark.parametrize("q", [0.1, 0.5, 0.9, 0.99])
def test_delay_quantiles(q):
    import random

    n = 20_000
    base, j = 40.0, 10.0
    nd = NormalDist()
    cases = {
        "uniform": (base + j * (2 * q - 1), 1 / (2 * j)),
        "normal": (base + j * nd.inv_cdf(q), nd.pdf(nd.inv_cdf(q)) / j),
    }
    alpha = 2.5
    x_q = j * ((1 - q) ** (-1 / alpha) - 1)
    cases["pareto"] = (base + x_q, alpha / j * (1 + x_q / j) ** (-alpha - 1))
    for dist, (theory, density) in cases.items():
        d = Delay(base_ms=base, jitter_ms=j, distribution=dist, pareto_alpha=alpha)
        rng = random.Random(11)
        xs = [draw_delay(d, rng) * 1000 for _ in range(n)]
        got = _empirical(xs, q)
        assert abs(got - theory) < Z * _quantile_se(q, density, n), (dist, q, got, theory)


def test_constant_delay_is_exact_and_clipped_at_zero():
    import random

    d = Delay(base_ms=30, jitter_ms=5, distribution="constant")
    assert {draw_delay(d, random.Random(1)) for _ in range(100)} == {0.030}
    neg = Delay(base_ms=0, jitter_ms=50, distribution="normal")
    rng = random.Random(2)
    assert min(draw_delay(neg, rng) for _ in range(1000)) == 0.0


def test_delays_of_matching_rules_add_up():
    pr = prof(
        'name="x"\n[[rule]]\ndelay={base_ms=10, distribution="constant"}\n'
        '[[rule]]\nchannels=["dsf"]\ndelay={base_ms=5, distribution="constant"}\n'
    )
    assert LinkShim(pr, "dsf", 0, 1).decide(0).copies[0].delay_s == pytest.approx(0.015)
    assert LinkShim(pr, "pose", 0, 1).decide(0).copies[0].delay_s == pytest.approx(0.010)


# ----------------------------------------------------------------------------- duplicate, reorder, corrupt


def test_duplication_rate():
    n, p = 30_000, 0.05
    link = LinkShim(prof(f'name="d"\nseed=5\n[[rule]]\nduplicate={p}'), "dsf", 0, 1)
    copies = [len(link.decide(0).copies) for _ in range(n)]
    assert set(copies) <= {1, 2}
    extra = sum(c - 1 for c in copies)
    assert abs(extra / n - p) < Z * math.sqrt(p * (1 - p) / n)
    assert link.counters.duplicated == extra


def test_reorder_holds_back_a_share():
    n, p = 20_000, 0.1
    link = LinkShim(prof(f'name="r"\nseed=6\n[[rule]]\nreorder={p}\nreorder_gap_ms=25'), "dsf", 0, 1)
    held = [link.decide(0).copies[0] for _ in range(n)]
    share = sum(c.reordered for c in held) / n
    assert abs(share - p) < Z * math.sqrt(p * (1 - p) / n)
    assert {c.delay_s for c in held if c.reordered} == {0.025}
    assert {c.delay_s for c in held if not c.reordered} == {0.0}


def test_corruption_rate_and_flip():
    n, p = 20_000, 0.2
    link = LinkShim(prof(f'name="c"\nseed=8\n[[rule]]\ncorrupt={p}\ncorrupt_bytes=3'), "dsf", 0, 1)
    marks = [link.decide(0).copies[0].corrupt for _ in range(n)]
    share = sum(m is not None for m in marks) / n
    assert abs(share - p) < Z * math.sqrt(p * (1 - p) / n)
    data = bytes(range(64))
    for seed in [m for m in marks if m is not None][:200]:
        out = corrupt_payload(data, seed, 3)
        assert len(out) == len(data)
        assert 1 <= sum(a != b for a, b in zip(out, data, strict=True)) <= 3
    assert corrupt_payload(b"", 1) == b""


# ----------------------------------------------------------------------------- rate, partition, radio


def test_rate_limit_with_bounded_queue():
    link = LinkShim(prof('name="q"\n[[rule]]\nrate={per_s=100, queue=3}'), "dsf", 0, 1)
    burst = [link.decide(1.0) for _ in range(10)]
    passed = [v for v in burst if v.drop is None]
    assert len(passed) == 4  # one on the wire, three queued
    assert [round(v.copies[0].delay_s, 6) for v in passed] == [0.0, 0.01, 0.02, 0.03]
    assert link.counters.dropped["rate_queue_full"] == 6
    # once the queue has drained (mission time), the link carries traffic again
    assert link.decide(2.0).drop is None


def test_partition_drops_exactly_cross_group_messages_in_window():
    pr = prof('name="p"\n[[partition]]\nstart_s=5.0\nend_s=10.0\ngroups=[[0, 1], [2, 3]]\n')
    shim = FaultShim(pr)
    groups = {0: 0, 1: 0, 2: 1, 3: 1}
    for t in (0.0, 4.999, 5.0, 7.5, 9.999, 10.0, 12.0):
        for src in range(5):  # node 4 is in no group: never partitioned
            for dst in range(5):
                if src == dst:
                    continue
                dropped = shim.decide("dsf", src, dst, t).drop == "partition"
                cross = src in groups and dst in groups and groups[src] != groups[dst]
                assert dropped == (cross and 5.0 <= t < 10.0), (t, src, dst)


def test_partition_channels_filter_and_validation():
    pr = prof('name="p"\n[[partition]]\nstart_s=0\nend_s=1\ngroups=[[0],[1]]\nchannels=["region"]\n')
    shim = FaultShim(pr)
    assert shim.decide("region/request", 0, 1, 0.5).drop == "partition"
    assert shim.decide("dsf", 0, 1, 0.5).drop is None
    with pytest.raises(ProfileError, match=r"partition\[0\]"):
        prof('name="p"\n[[partition]]\nstart_s=3\nend_s=1\ngroups=[[0],[1]]\n')
    with pytest.raises(ProfileError, match="overlap"):
        prof('name="p"\n[[partition]]\nstart_s=0\nend_s=1\ngroups=[[0,1],[1]]\n')


def test_radio_range_gating():
    shim = FaultShim(prof('name="r"\n[radio]\nd_com=15.0\n'))
    assert shim.in_range("dsf", (0.0, 0.0), (9.0, 12.0))  # exactly 15
    assert not shim.in_range("dsf", (0.0, 0.0), (9.0, 12.01))
    assert shim.in_range("dsf", None, (100.0, 0.0))  # no stamped position
    assert shim.in_range("dsf", (0.0, 0.0), None)  # receiver does not know where it is
    assert shim.radio_dropped["dsf"] == 1
    assert FaultShim(load_profile("ideal")).in_range("dsf", (0, 0), (1e6, 0))


def test_a_healed_profile_faults_nothing_from_its_heal_on():
    """`heal_s`: loss, partitions and radio range stop at that mission time (a campaign's heal)."""
    text = (
        'name="h"\nheal_s=10.0\n[[rule]]\nchannels=["*"]\nloss={model="bernoulli",p=1.0}\n'
        "[[partition]]\nstart_s=0.0\nend_s=100.0\ngroups=[[0],[1]]\n[radio]\nd_com=15.0\n"
    )
    shim = FaultShim(prof(text))
    assert shim.decide("dsf", 0, 1, 9.99).drop is not None
    assert shim.decide("dsf", 0, 1, 10.0).drop is None and shim.decide("pose", 1, 0, 50.0).drop is None
    assert not shim.in_range("dsf", (0.0, 0.0), (100.0, 0.0), 9.0)
    assert shim.in_range("dsf", (0.0, 0.0), (100.0, 0.0), 10.0)
    assert shim.link("dsf", 0, 1).counters.messages == 2  # healed messages still count as carried


# ----------------------------------------------------------------------------- reproducibility


def _decisions(pr, link, n=2000):
    ln = LinkShim(pr, *link)
    return [(v.drop, tuple(c.delay_s for c in v.copies)) for v in (ln.decide(0) for _ in range(n))]


def test_same_seed_same_decisions_and_links_independent():
    text = (
        'name="x"\nseed={}\n[[rule]]\nloss={{model="gilbert-elliott", p=0.1, r=0.3}}\n'
        'delay={{base_ms=5, jitter_ms=3, distribution="normal"}}\nduplicate=0.05'
    )
    a = prof(text.format(1))
    assert _decisions(a, ("dsf", 0, 1)) == _decisions(prof(text.format(1)), ("dsf", 0, 1))
    assert _decisions(a, ("dsf", 0, 1)) != _decisions(prof(text.format(2)), ("dsf", 0, 1))
    assert _decisions(a, ("dsf", 0, 1)) != _decisions(a, ("dsf", 1, 0))
    assert _decisions(a, ("dsf", 0, 1)) != _decisions(a, ("pose", 0, 1))
    # interleaving traffic of other links, and mission time, change nothing on a link
    shim = FaultShim(a)
    got = []
    for i in range(2000):
        shim.decide("dsf", 2, 1, float(i))
        shim.decide("pose", 0, 1, float(i))
        v = shim.decide("dsf", 0, 1, 1000.0 + i)
        got.append((v.drop, tuple(c.delay_s for c in v.copies)))
    assert got == _decisions(a, ("dsf", 0, 1))


def test_changing_delay_does_not_change_loss_draws():
    t1 = 'name="x"\nseed=4\n[[rule]]\nloss={model="bernoulli", p=0.3}\ndelay={base_ms=1, jitter_ms=1}'
    t2 = (
        'name="x"\nseed=4\n[[rule]]\nloss={model="bernoulli", p=0.3}\n'
        'delay={base_ms=9, jitter_ms=4, distribution="pareto"}'
    )
    drops = [[d for d, _ in _decisions(prof(t), ("dsf", 0, 1))] for t in (t1, t2)]
    assert drops[0] == drops[1]


# ----------------------------------------------------------------------------- profiles


def test_shipped_profiles_load_and_ideal_changes_nothing():
    names = builtin_profiles()
    for required in ("ideal", "lossy-10", "lossy-30", "bursty", "laggy", "radio", "partition"):
        assert required in names
    for n in names:
        assert load_profile(n).name == n
    ideal = load_profile("ideal")
    assert ideal.is_ideal
    shim = FaultShim(ideal)
    for i in range(1000):
        v = shim.decide("dsf", i % 4, 5, float(i))
        assert v.drop is None and len(v.copies) == 1
        c = v.copies[0]
        assert (c.delay_s, c.corrupt, c.duplicate, c.reordered) == (0.0, None, False, False)
    assert all(not load_profile(n).is_ideal for n in names if n != "ideal")


def test_profile_by_path_and_default_name(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('[[rule]]\nloss = { model = "bernoulli", p = 0.2 }\n')
    p = load_profile(str(f))
    assert p.name == "mine" and p.rule[0].channels == ["*"]


@pytest.mark.parametrize(
    "text, field",
    [
        ('name="x"\n[[rule]]\nloss={model="bernoulli", p=1.5}', "rule[0].loss.p"),
        ('name="x"\n[[rule]]\nloss={model="gilbert-elliott", p=0.1, r=0.2, h=2}', "rule[0].loss.h"),
        ('name="x"\n[[rule]]\nloss={model="nope", p=0.1}', "rule[0].loss"),
        ('name="x"\n[[rule]]\ndelay={base_ms=-1}', "rule[0].delay.base_ms"),
        (
            'name="x"\n[[rule]]\ndelay={base_ms=1, distribution="cauchy"}',
            "rule[0].delay.distribution",
        ),
        ('name="x"\n[[rule]]\nduplicat=0.1', "rule[0].duplicat"),
        ('name="x"\nsed=3', "sed"),
        ('name="x"\n[radio]\nd_com=0', "radio.d_com"),
    ],
)
def test_bad_profile_names_the_field(text, field):
    with pytest.raises(ProfileError) as e:
        prof(text)
    assert field in str(e.value)


def test_bad_profile_files():
    with pytest.raises(ProfileError, match="no profile named"):
        load_profile("no-such-profile")
    with pytest.raises(ProfileError, match="cannot read"):
        load_profile("/nonexistent/x.toml")
    with pytest.raises(ProfileError, match="not valid TOML"):
        prof("name = ")


def test_gilbert_elliott_aliases_and_reason():
    for tag in ("gilbert-elliott", "gilbert_elliott", "gemodel"):
        p = prof(f'name="x"\n[[rule]]\nloss={{model="{tag}", p=1.0, r=0.0}}')
        ln = LinkShim(p, "dsf", 0, 1)
        ln.decide(0)  # the first message is drawn in Good, then the chain moves to Bad for good
        assert ln.decide(0).drop == "loss:gilbert-elliott"
