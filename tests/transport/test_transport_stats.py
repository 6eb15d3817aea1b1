"""The benchmarks' statistics (`uavsearch.transport.stats`), shared by the self-test and the bench:
quantiles, the median's interval, ratios with missing figures, throughput, reaping."""

from __future__ import annotations

import math
import multiprocessing as mp

import pytest
from hypothesis import given
from hypothesis import strategies as st

from uavsearch.transport import stats

FLOATS = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


def test_percentile_interpolates_and_is_nan_without_data() -> None:
    assert stats.percentile([3.0, 1.0, 2.0, 4.0], 0.5) == 2.5
    assert stats.percentile([5.0], 0.99) == 5.0
    assert math.isnan(stats.percentile([], 0.5))


@given(st.lists(FLOATS, min_size=2, max_size=200))
def test_the_medians_interval_holds_the_median(xs: list[float]) -> None:
    lo, hi = stats.median_ci(xs)
    assert lo <= stats.percentile(xs, 0.5) <= hi


def test_latency_summary_counts_its_values() -> None:
    s = stats.latency_summary([1.0, 2.0, 3.0])
    assert s == {"p50": 2.0, "p99": 2.98, "mean": 2.0, "n": 3}
    assert stats.latency_summary([])["n"] == 0 and math.isnan(stats.latency_summary([])["p50"])


def test_ratio_is_nan_when_a_figure_is_missing() -> None:
    assert stats.ratio(1.0, 3.0) == 0.3333 and stats.ratio(1.0, 3.0, 3) == 0.333
    for a, b in ((None, 1.0), (1.0, None), (1.0, 0.0), (math.nan, 1.0), (1.0, math.nan)):
        assert math.isnan(stats.ratio(a, b))


def test_throughput_from_first_to_last_receipt() -> None:
    assert stats.throughput([0, 500_000_000, 1_000_000_000]) == 2.0
    assert math.isnan(stats.throughput([7])) and math.isnan(stats.throughput([5, 5]))


@pytest.mark.processes
def test_reap_joins_started_children_and_skips_the_others() -> None:
    ctx = mp.get_context("spawn")
    done = ctx.Process(target=math.sqrt, args=(4.0,))
    never = ctx.Process(target=math.sqrt, args=(4.0,))
    done.start()
    stats.reap([done, never], join_s=30)
    assert done.exitcode == 0 and never.pid is None
