"""The monitor's bookkeeping without a network: causal ordering of region telemetry, double
ownership, orphans, DSF consistency and the Evaluator replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavsearch.agents import telemetry as C
from uavsearch.agents.monitor import Monitor, MonitorConfig, format_table
from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import generate_scene
from uavsearch.transport.clock import Clock


@pytest.fixture()
def monitor(tmp_path: Path) -> Monitor:
    scene = generate_scene("A", 3, SearchParams())
    path = tmp_path / "scene.json"
    scene.save(path)
    return Monitor(MonitorConfig(scene=path, agents=4, progress=False))


def test_region_hex_roundtrip() -> None:
    rng = np.random.default_rng(1)
    r = rng.random((40, 40)) < 0.3
    assert np.array_equal(C.region_from_hex(C.region_to_hex(r), (40, 40)), r)
    r2 = rng.random((7, 5)) < 0.5  # not a multiple of 8 bits
    assert np.array_equal(C.region_from_hex(C.region_to_hex(r2), (7, 5)), r2)


def test_adoption_waits_for_its_yield(monitor: Monitor) -> None:
    """Telemetry of the adopter can overtake the owner's: the adoption is held until the yield."""
    cell = next(zip(*np.nonzero(monitor.regions[0]), strict=True))
    r0 = monitor.regions[0].copy()
    r1 = monitor.regions[1].copy()
    r0[cell] = False
    r1[cell] = True
    monitor.push(
        1,
        C.EV_REGION,
        {
            "t": 1.0,
            "region": C.region_to_hex(r1),
            "cause": {"type": "adopt", "peer": 0, "nonce": 7},
        },
    )
    assert monitor.double_owned_max == 0 and monitor.causal_waits == 1
    assert not monitor.regions[1][cell]  # not applied yet
    monitor.push(
        0,
        C.EV_REGION,
        {
            "t": 1.0,
            "region": C.region_to_hex(r0),
            "cause": {"type": "yield", "peer": 1, "nonce": 7},
        },
    )
    assert monitor.regions[1][cell] and not monitor.regions[0][cell]
    assert monitor.double_owned_max == 0
    assert monitor.region_changes == 2


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _clocked_monitor(tmp_path: Path, params: SearchParams | None = None) -> tuple[Monitor, _Clock]:
    from uavsearch.agents.config import Host

    scene = generate_scene("A", 3, params or SearchParams())
    path = tmp_path / "scene.json"
    scene.save(path)
    clock = _Clock()
    params_json = None if params is None else params.model_dump_json(exclude_defaults=True)
    cfg = MonitorConfig(scene=path, agents=4, progress=False, params_json=params_json)
    return Monitor(cfg, Host(clock=Clock(monotonic=clock))), clock


def _handoff(monitor: Monitor) -> tuple[tuple[int, int], dict, dict]:
    """A cell of UAV 0 handed to UAV 1: the adopter's and the owner's region events."""
    cell = next(zip(*np.nonzero(monitor.regions[0]), strict=True))
    r0, r1 = monitor.regions[0].copy(), monitor.regions[1].copy()
    r0[cell], r1[cell] = False, True
    adopt = {"t": 5.0, "region": C.region_to_hex(r1), "cause": {"type": "adopt", "peer": 0, "nonce": 3}}
    yield_ = {"t": 4.9, "region": C.region_to_hex(r0), "cause": {"type": "yield", "peer": 1, "nonce": 3}}
    return cell, adopt, yield_


def test_an_adoption_waits_for_a_late_yield_as_long_as_it_can_come(tmp_path: Path) -> None:
    """Under load the owner's telemetry can lag seconds behind the adopter's: the adoption waits for
    the yield it depends on (no wall-clock guess), so no double ownership is reported."""
    monitor, clock = _clocked_monitor(tmp_path)
    cell, adopt, yield_ = _handoff(monitor)
    monitor.push(1, C.EV_REGION, adopt)
    clock.now += 8.0  # the old 2 s timeout would have applied the adoption here
    monitor.push(2, C.EV_STATE, {"t": 6.0, "loiter": False})
    monitor.pump()
    assert not monitor.regions[1][cell] and monitor.causal_timeouts == 0
    monitor.push(0, C.EV_REGION, yield_)
    assert monitor.regions[1][cell] and not monitor.regions[0][cell]
    assert monitor.double_owned_max == 0 and monitor.causal_timeouts == 0


def test_an_adoption_stops_waiting_when_its_yield_can_no_longer_come(tmp_path: Path) -> None:
    """The owner was lost (or reported its final state without that yield): the adoption applies
    at once, and the double ownership it makes is real and counted."""
    monitor, clock = _clocked_monitor(tmp_path)
    cell, adopt, _ = _handoff(monitor)
    monitor.push(1, C.EV_REGION, adopt)
    assert not monitor.regions[1][cell]
    monitor.lost.append(0)
    monitor.pump()
    assert monitor.regions[1][cell] and monitor.regions[0][cell]
    assert monitor.double_owned_max == 1 and monitor.causal_timeouts == 0


def test_an_adoption_stops_waiting_once_the_owners_telemetry_passed_it(tmp_path: Path) -> None:
    """The owner's telemetry arrives in the order it was sent and its yield would precede the grant:
    once its stream is `causal_margin_s` past the adoption without that yield, there was none."""
    monitor, _ = _clocked_monitor(tmp_path)
    cell, adopt, _ = _handoff(monitor)
    monitor.push(1, C.EV_REGION, adopt)
    monitor.push(0, C.EV_STATE, {"t": adopt["t"] + monitor.cfg.causal_margin_s, "loiter": False})
    assert not monitor.regions[1][cell]  # not past it yet
    monitor.push(0, C.EV_STATE, {"t": adopt["t"] + monitor.cfg.causal_margin_s + 0.1, "loiter": False})
    assert monitor.regions[1][cell] and monitor.regions[0][cell]
    assert monitor.double_owned_max == 1 and monitor.causal_timeouts == 0


def test_measurements_follow_mission_time_not_arrival_order(tmp_path: Path) -> None:
    """UAV 1 found a target at t=1 but its telemetry arrives after UAV 0's sensing up to t=3: C_first
    and T_end are judged in mission-time order, as the lockstep evaluator would judge them."""
    monitor, _ = _clocked_monitor(tmp_path, SearchParams(coverage_stop=0.02))
    target = monitor.scene.truth.targets[0]
    free = [(i, j) for i in range(40) for j in range(40) if (i, j) not in monitor.scene.truth.targets]
    for n, cell in enumerate(free[:40]):  # UAV 0: 40 cells at t = 2.0 .. 3.95
        monitor.push(0, C.EV_SENSE, {"t": 2.0 + n * 0.05, "cell": list(cell), "z": 0, "seq": n})
    late = [{"t": 1.0, "cell": list(target), "z": 1, "seq": 0}]
    late += [{"t": 1.0 + n * 0.01, "cell": list(c), "z": 0, "seq": n} for n, c in enumerate(free[40:80], 1)]
    for data in late:  # UAV 1: its target and 40 cells at t = 1.0 .. 1.4, arriving last
        monitor.push(1, C.EV_SENSE, data)
    assert monitor.t_end_mission is not None and monitor.t_end_mission > 3.0  # arrival order's end
    doc = monitor.finish(started=True)
    assert doc["C_first"] == pytest.approx(1 / 1600)  # the first cell sensed in mission time
    threshold = int(0.02 * 1600) + 1  # coverage must exceed 0.02: the 33rd cell, sensed by UAV 1
    assert doc["t_end_mission_s"] == pytest.approx(1.0 + (threshold - 1) * 0.01)
    assert doc["t_end_arrival_order_s"] > 3.0
    assert doc["mission_time_s"] == doc["t_end_mission_s"]


def test_real_double_ownership_is_counted(monitor: Monitor) -> None:
    r1 = monitor.regions[1] | monitor.regions[0]
    monitor.push(1, C.EV_REGION, {"t": 1.0, "region": C.region_to_hex(r1), "cause": {"type": "initial"}})
    assert monitor.double_owned_max == int(monitor.regions[0].sum())


def test_evaluator_replay_and_consistency(monitor: Monitor) -> None:
    target = monitor.scene.truth.targets[0]
    monitor.push(
        0,
        C.EV_SENSE,
        {"t": 0.1, "cell": list(target), "z": 1, "attempt": 0, "seq": 0, "pos": [0, 0]},
    )
    monitor.push(
        0,
        C.EV_MSG_SENT,
        {
            "t": 0.2,
            "kind": "dsf",
            "channel": "dsf",
            "dst": 1,
            "body": {"h": 1, "r": [[0, 0, target[0], target[1], 1, 0.9, 0.03]]},
        },
    )
    assert monitor.ev.c_first is not None and monitor.ev.n_msg == 1
    for k in range(4):
        held = [[0, 0]] if k in (0, 1) else []
        monitor.push(
            k,
            C.EV_FINAL,
            {
                "t": 1.0,
                "region": C.region_to_hex(monitor.regions[k]),
                "dsf_records": held,
                "counters": {},
            },
        )
    cons, detail = monitor.dsf_consistency()
    assert cons == 1.0  # both UAVs that were offered the record hold it
    assert detail["dsf_coverage"] == 0.5  # two of four UAVs hold the one positive record
    monitor.finals[1]["dsf_records"] = []
    cons, _ = monitor.dsf_consistency()
    assert cons == 0.5
    doc = monitor.finish(started=True)
    assert doc["runtime"] == "zenoh" and doc["orphan_cells_end"] == 0
    assert "dsf_consistency" in format_table(doc)


def test_malformed_telemetry_is_counted_not_raised(monitor: Monitor) -> None:
    """One bad telemetry event must not stop the instrument: it is counted and the next one applies."""
    target = monitor.scene.truth.targets[0]
    monitor.push(0, C.EV_SENSE, {"t": 0.1, "cell": [1], "z": 1, "attempt": 0, "seq": 0, "pos": [0, 0]})
    monitor.push(0, C.EV_SENSE, {"t": "x", "cell": [1, 2], "z": 1, "attempt": 0, "seq": 1, "pos": [0, 0]})
    monitor.push(0, C.EV_REGION, {"t": 1.0, "region": "zz", "cause": {"type": "initial"}})
    assert sum(monitor.bad_telemetry.values()) == 3
    monitor.push(
        0,
        C.EV_SENSE,
        {"t": 0.2, "cell": list(target), "z": 1, "attempt": 0, "seq": 2, "pos": [0, 0]},
    )
    assert monitor.ev.c_first is not None


def test_every_brain_message_kind_has_an_agent_channel() -> None:
    from uavsearch.agents.agent import BRAIN_MESSAGE_TYPES, CHANNEL_OF_KIND
    from uavsearch.protocols.messages import BRAIN_MESSAGE_KINDS
    from uavsearch.transport import keys

    assert set(CHANNEL_OF_KIND) == set(BRAIN_MESSAGE_KINDS)
    assert set(CHANNEL_OF_KIND.values()) <= set(keys.AGENT_CHANNELS)
    assert {t.kind for t in BRAIN_MESSAGE_TYPES} == set(BRAIN_MESSAGE_KINDS)
