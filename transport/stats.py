"""The measuring helpers of the transport's two benchmarks: the self-test (`uavsearch.transport.selftest`)
and the receive-path bench (`uavsearch.cli.bench_peers`, part of `uavsearch bench`).

It lives in `transport/` because that is the one room both may import: `transport/` may import
only the core and `uavsearch.cli.output`, so the helpers cannot sit in `uavsearch.cli`; the core
reads no clock and starts no process, so pacing (`sleep_until`) and reaping (`reap`) cannot sit
there either; and `uavsearch.cli` imports transport only lazily, inside a command, which is how the
bench reaches this module (`bench_peers` is loaded by the `bench` command alone). It imports nothing
of the project, so loading it costs nothing more than `math` and `time`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from typing import Any


def percentile(xs: Sequence[float], q: float) -> float:
    """Linear-interpolated quantile q in [0, 1] (NaN for no data)."""
    if not xs:
        return math.nan
    s = sorted(xs)
    pos = q * (len(s) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def latency_summary(ms: Sequence[float]) -> dict[str, Any]:
    """p50, p99 and mean of latencies in milliseconds (4 decimals, NaN for none) and their count."""
    return {
        "p50": round(percentile(ms, 0.50), 4),
        "p99": round(percentile(ms, 0.99), 4),
        "mean": round(sum(ms) / len(ms), 4) if ms else math.nan,
        "n": len(ms),
    }


def median_ci(xs: Sequence[float], z: float = 1.96) -> tuple[float, float]:
    """Distribution-free ~95% confidence interval of the median: the order statistics at ranks
    n/2 -+ z*sqrt(n)/2 (the binomial(n, 1/2) count of values below the median). NaN for < 2 values."""
    n = len(xs)
    if n < 2:
        return (math.nan, math.nan)
    s = sorted(xs)
    half = z * math.sqrt(n) / 2
    lo = max(0, int(math.floor(n / 2 - half)))
    hi = min(n - 1, int(math.ceil(n / 2 + half)) - 1)
    return (s[lo], s[hi])


def ratio(a: float | None, b: float | None, digits: int = 4) -> float:
    """a / b of two figures of the same run, rounded to `digits`; NaN when either is missing (None
    or NaN) or b is zero."""
    if a is None or b is None or not b or math.isnan(a) or math.isnan(b):
        return math.nan
    return round(float(a) / float(b), digits)


def throughput(t_recv_ns: Sequence[int]) -> float:
    """Messages per second from the first to the last receipt time (ns); NaN for fewer than two."""
    if len(t_recv_ns) < 2 or t_recv_ns[-1] == t_recv_ns[0]:
        return math.nan
    return round((len(t_recv_ns) - 1) / ((t_recv_ns[-1] - t_recv_ns[0]) / 1e9), 1)


def sleep_until(t: float) -> None:
    """Block until `time.monotonic()` reaches `t`. A sender paces with it rather than with asyncio:
    `time.sleep` has ~0.1 ms resolution, asyncio's timers only 1 ms; the sender has nothing else to
    do meanwhile but read a few control messages afterwards."""
    d = t - time.monotonic()
    if d > 0:
        time.sleep(d)


def reap(procs: Iterable[Any], join_s: float = 10.0) -> None:
    """Join the benchmark's own child processes (`multiprocessing.Process` handles) that were
    started, `join_s` seconds each; kill, by its handle, any still alive after that."""
    started = [p for p in procs if p.pid is not None]
    for p in started:
        p.join(timeout=join_s)
    for p in started:
        if p.is_alive():
            p.kill()  # only our own child, by its handle
            p.join(timeout=5)
