"""Telemetry batches (a search cycle's sense, move and arrive events in one message) and the pose
beacons at a flight's start and end: what the agents send, what the monitor makes of it."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from uavsearch.agents import telemetry as tm
from uavsearch.agents.config import AgentConfig
from uavsearch.agents.simulate import SimulatedMission, simulate_mission
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import _count_scalars
from uavsearch.sim.scenes import generate_scene
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus

_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**40), 2**40),
    st.booleans(),
    st.none(),
    st.text(max_size=3),
)


@settings(max_examples=600, deadline=None)
@given(
    t=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5), st.booleans(), st.none()),
    cell=st.tuples(_values, _values),
    zs=st.tuples(_values, _values, _values),
    pos=st.one_of(st.just((None, None)), st.tuples(_values, _values)),
)
def test_a_batched_sensing_action_decodes_as_the_model_would(t, cell, zs, pos) -> None:
    """The batch's fast path (exact types, no validation call) and its fallback give exactly what
    validating the same fields as a `sense` event gives, and refuse what it refuses."""
    z, attempt, seq = zs
    item = [t, cell[0], cell[1], z, attempt, seq, pos[0], pos[1]]
    fields = {"t": t, "cell": list(cell), "z": z, "attempt": attempt, "seq": seq}
    fields["pos"] = None if pos == (None, None) else list(pos)
    try:
        expected: tm.Sense | None = tm.Sense.model_validate(fields)
    except (ValidationError, ValueError, TypeError):
        expected = None
    rejected: Counter[str] = Counter()
    got = tm.decode_batch({"t": 1.0, "e": [["sense", item]]}, rejected)
    if expected is None:
        assert got == [] and rejected == {"sense": 1}
    else:
        assert rejected == {} and len(got) == 1
        name, ev = got[0]
        assert name == "sense" and type(ev) is tm.Sense
        assert repr(ev) == repr(expected)  # (repr: a NaN position equals itself there)
        assert ev.model_fields_set == expected.model_fields_set
        assert [type(v) for v in ev.__dict__.values()] == [type(v) for v in expected.__dict__.values()]


def test_a_batch_item_is_the_sense_event_it_stands_for() -> None:
    data = {"t": 2.5, "cell": [3, 4], "z": 1, "attempt": 2, "seq": 9, "pos": [3.0, 4.5]}
    item = tm.batch_item("sense", data)
    assert item == ["sense", [2.5, 3, 4, 1, 2, 9, 3.0, 4.5]]
    ((name, ev),) = tm.decode_batch({"t": 2.5, "e": [item]}, Counter())
    assert ev == tm.Sense.model_validate(data)
    move = {"t": 3.0, "frm": [3.0, 4.5], "to": [9.0, 9.0], "heading": 0.7, "distance": 7.4}
    assert tm.batch_item("move", move) == ["move", move]


def test_what_is_not_a_batch_is_counted_and_dropped_and_the_rest_kept_in_order() -> None:
    rejected: Counter[str] = Counter()
    assert tm.decode_batch({"t": 1.0, "e": "senses"}, rejected) == []
    assert tm.decode_batch({"t": 1.0}, rejected) == []
    assert rejected == {"batch": 2}
    rejected.clear()
    good = ["sense", [1.0, 2, 3, 0, 0, 5, 2.0, 3.0]]
    items = [
        ["move", {"t": 0.5, "to": [1.0, 1.0], "distance": 1.0}],
        ["sense", [1.0, 2, 3]],  # too short: counted as the sense it was meant to be
        ["ready", {"t": 0.0}],  # not a batched kind
        ["arrive", "here"],  # data that is not a map
        ["sense", [1.0, 2, 3, "z", 0, 5, None, None]],  # the model refuses it
        good,
        ["arrive", {"t": 1.5, "pos": [2.0, 3.0]}],
    ]
    got = tm.decode_batch({"t": 1.5, "e": items}, rejected)
    assert [name for name, _ in got] == ["move", "sense", "arrive"]
    assert got[1][1].seq == 5
    assert rejected == {"sense": 2, "batch": 1, "arrive": 1}


def _nested() -> st.SearchStrategy[Any]:
    leaves = st.one_of(
        st.integers(), st.floats(allow_nan=False), st.text(max_size=2), st.none(), st.booleans()
    )
    return st.recursive(
        leaves,
        lambda inner: st.one_of(
            st.lists(inner, max_size=5),
            st.lists(inner, max_size=5).map(tuple),
            st.dictionaries(st.text(max_size=2), inner, max_size=4),
        ),
        max_leaves=30,
    )


def _count_recursive(v: Any) -> int:
    """The definition the iterative `_count_scalars` replaced (kept as the oracle)."""
    if isinstance(v, dict):
        return sum(_count_recursive(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        if not any(isinstance(x, (list, tuple, dict)) for x in v):
            return len(v)
        return sum(_count_recursive(x) for x in v)
    return 1


@settings(max_examples=400, deadline=None)
@given(_nested())
def test_payload_values_count_as_before(v: Any) -> None:
    assert _count_scalars(v) == _count_recursive(v)


@pytest.fixture(scope="module")
def flown() -> dict[str, Any]:
    """One simulated panel A mission, with every telemetry body and pose beacon each UAV sent."""
    sent: dict[int, list[tuple[str, dict[str, Any]]]] = defaultdict(list)
    poses: dict[int, list[tuple[float, list[float]]]] = defaultdict(list)
    send_telemetry, send = Bus.send_telemetry, Bus.send

    def telemetry(self: Bus, body: Any) -> int:
        wire = body.to_wire()
        sent[self.me].append((wire["e"], wire["d"]))
        return send_telemetry(self, body)

    def brain_or_pose(self: Bus, channel: str, body: Any, dst: int | None = None) -> int:
        if channel == keys.POSE:
            poses[self.me].append((self.clock.mission(), body.to_wire()))
        return send(self, channel, body, dst)

    mp = pytest.MonkeyPatch()
    mp.setattr(Bus, "send_telemetry", telemetry)
    mp.setattr(Bus, "send", brain_or_pose)
    try:
        doc = simulate_mission(SimulatedMission(scene=generate_scene("A", 11, SearchParams())))
    finally:
        mp.undo()
    return {"doc": doc, "sent": dict(sent), "poses": dict(poses)}


def _events(msgs: list[tuple[str, dict[str, Any]]]) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for event, data in msgs:
        out += [tuple(i) for i in data["e"]] if event == tm.EV_BATCH else [(event, data)]  # type: ignore[misc]
    return out


def test_a_cycle_goes_as_one_batch_and_the_monitor_hears_every_sensing_action(flown) -> None:
    cap = AgentConfig.telemetry_batch
    senses = 0
    for uav, msgs in flown["sent"].items():
        if uav == tm.MONITOR_ID:
            continue
        batches = [d["e"] for e, d in msgs if e == tm.EV_BATCH]
        assert batches and all(1 <= len(b) <= cap for b in batches)
        for b in batches:
            names = [name for name, _ in b]
            assert set(names) <= tm.BATCHED
            # the detection phase's end sends the batch: no flight of the next cycle after its senses
            if "sense" in names:
                last = max(i for i, n in enumerate(names) if n == "sense")
                assert all(n == "sense" for n in names[names.index("sense") : last + 1])
                assert names[last + 1 :] == [] or len(b) == cap
        events = _events(msgs)
        assert not any(name == tm.EV_SENSE for name, _ in msgs)  # never alone: always batched
        seqs = [data[5] for name, data in events if name == "sense"]
        assert seqs == list(range(len(seqs)))  # in the order they were sensed, none left out
        ts = [data[0] if name == "sense" else data["t"] for name, data in events]
        assert ts == sorted(ts)  # the stream keeps its order across batches and single events
        senses += len(seqs)
        assert len(msgs) < len(events) / 3  # and it is several times fewer messages
    doc = flown["doc"]
    # (the paper's count stops at T_end; the rest arrived after it)
    assert doc["sensing_actions"] + doc["after_t_end"]["sense"] == senses == doc["brain_stats"]["sensed"]
    assert not doc.get("unseen_senses")


def test_a_flight_start_and_end_send_a_beacon_and_the_beacons_never_lapse(flown) -> None:
    period, tick = AgentConfig.beacon_period_s, AgentConfig.neighbour_refresh_s
    k = len(flown["poses"])
    gap = (k - 1) / AgentConfig.beacon_budget_per_s  # (speed 1: wall s are mission s)
    for uav, msgs in flown["sent"].items():
        if uav == tm.MONITOR_ID:
            continue
        poses = flown["poses"][uav]

        def beacons_at(t: float, poses: list[tuple[float, list[float]]] = poses) -> list[list[float]]:
            # at the event's time (telemetry stamps t to 4 decimals), or deferred by the budget's gap
            return [wire for tp, wire in poses if t - 6e-5 <= tp <= t + gap + 6e-5]

        moves = [d for name, d in _events(msgs) if name == "move"]
        arrivals = [d for name, d in _events(msgs) if name == "arrive"]
        assert moves and arrivals
        reach = SearchParams().v_max * gap + 1e-9  # how far a flight gets while its beacon is deferred
        for m in moves:  # a beacon when the flight starts: where it starts, at v_max
            assert any(w[3] > 0 and math.dist(w[:2], m["frm"]) <= reach for w in beacons_at(m["t"]))
        for a in arrivals:  # and when it ends: hovering where it arrived (or off on its next flight)
            assert any(math.dist(w[:2], a["pos"]) <= reach for w in beacons_at(a["t"]))
        times = [t for t, _ in poses]
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        assert max(gaps) <= period + tick / 2 + 1e-9  # the keep-alive goes at the tick that is due
        assert min(gaps) >= gap - 1e-9  # and no beacon comes sooner than the budget allows
        assert len(poses) < times[-1] / period + len(moves) + len(arrivals)  # keep-alives skipped


def test_a_logged_line_decodes_as_its_events() -> None:
    # what reads `telemetry.jsonl` (the monitor's replay, `uavsearch view FOLDER`) sees a batch's events
    rejected: Counter[str] = Counter()
    move = {"t": 1.0, "to": [2.0, 2.0], "distance": 1.0}
    batch = {"t": 2.0, "e": [["move", move], ["sense", [1.5, 2, 2, 1, 0, 0, 2.0, 2.0]]]}
    assert [(n, type(e)) for n, e in tm.decode_events("batch", batch, rejected)] == [
        ("move", tm.Move),
        ("sense", tm.Sense),
    ]
    assert tm.decode_events("arrive", {"t": 3.0, "pos": [2.0, 2.0]}, rejected)[0][0] == "arrive"
    assert tm.decode_events("arrive", {"t": "late"}, rejected) == [] and rejected == {"arrive": 1}


def test_a_uav_stopped_mid_flight_says_it_hovers_where_it_landed() -> None:
    # `stop` during a flight: the quiescence is spent where the UAV is, and its peers are told at
    # once (a beacon), not left to dead-reckon it along the flight for up to two periods
    from types import SimpleNamespace

    from uavsearch.agents.flight import Flight
    from uavsearch.agents.search import SearchLoop

    calls: list[str] = []
    arrived: list[tuple[float, float]] = []
    host = SimpleNamespace(motion_changed=lambda: calls.append("beacon"))
    brain = SimpleNamespace(arrived=lambda pos, heading: arrived.append(pos))
    clock = SimpleNamespace(monotonic=lambda: 2.0)
    loop = SearchLoop.__new__(SearchLoop)
    loop.host, loop.brain, loop.clock, loop.journal = host, brain, clock, None  # type: ignore[assignment]
    loop.flight = Flight((0.0, 0.0), (10.0, 0.0), 0.0, 10.0)  # 1 cell a second since t = 0
    loop.land()
    assert loop.flight is None and calls == ["beacon"]
    assert math.isclose(arrived[0][0], 2.0) and math.isclose(arrived[0][1], 0.0)
    loop.land()  # not flying: nothing to say
    assert calls == ["beacon"]
