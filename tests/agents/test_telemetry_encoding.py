"""What an agent puts in its telemetry is the same however cheaply it is built."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.agents.agent import _Counters, flat_asdict
from uavsearch.protocols.notices import BrainStats


@settings(max_examples=200, deadline=None)
@given(
    st.dictionaries(st.text(max_size=6), st.integers(0, 10**6), max_size=5),
    st.dictionaries(st.text(max_size=6), st.integers(0, 10**6), max_size=5),
    st.integers(0, 10**9),
)
def test_flat_asdict_is_asdict_for_the_stats_counters(rejected, extra, n):
    stats = BrainStats(sensed=n, rejected=rejected)
    counters = _Counters(loiters=n, extra=extra)
    for obj in (stats, counters):
        out = flat_asdict(obj)
        assert out == asdict(obj) and list(out) == list(asdict(obj))
        for name, v in out.items():  # a copy: the report does not change with the live counters
            if isinstance(v, dict):
                assert v is not getattr(obj, name)


@dataclass
class _Nested:
    inner: BrainStats = field(default_factory=BrainStats)
    items: list[int] = field(default_factory=lambda: [1, 2])


def test_flat_asdict_hands_other_dataclasses_to_asdict():
    obj = _Nested()
    assert flat_asdict(obj) == asdict(obj)
    assert flat_asdict(obj)["items"] is not obj.items
