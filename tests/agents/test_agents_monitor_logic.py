"""The monitor's bookkeeping without a network: causal ordering of region telemetry, double
ownership, orphans, DSF consistency and the Evaluator replay, through the monitor's intake and its
ledger; the telemetry models and their decoder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavsearch.agents import telemetry as C
from uavsearch.agents.monitor import Monitor, MonitorConfig, format_table
from uavsearch.agents.monitor.results import dsf_consistency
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
    cell = next(zip(*np.nonzero(monitor.ledger.regions[0]), strict=True))
    r0 = monitor.ledger.regions[0].copy()
    r1 = monitor.ledger.regions[1].copy()
    r0[cell] = False
    r1[cell] = True
    monitor.intake.push(
        1,
        C.EV_REGION,
        {
            "t": 1.0,
            "region": C.region_to_hex(r1),
            "cause": {"type": "adopt", "peer": 0, "nonce": 7},
        },
    )
    assert monitor.ledger.double_owned_max == 0 and monitor.ledger.causal_waits == 1
    assert not monitor.ledger.regions[1][cell]  # not applied yet
    monitor.intake.push(
        0,
        C.EV_REGION,
        {
            "t": 1.0,
            "region": C.region_to_hex(r0),
            "cause": {"type": "yield", "peer": 1, "nonce": 7},
        },
    )
    assert monitor.ledger.regions[1][cell] and not monitor.ledger.regions[0][cell]
    assert monitor.ledger.double_owned_max == 0
    assert monitor.ledger.region_changes == 2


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
    cell = next(zip(*np.nonzero(monitor.ledger.regions[0]), strict=True))
    r0, r1 = monitor.ledger.regions[0].copy(), monitor.ledger.regions[1].copy()
    r0[cell], r1[cell] = False, True
    adopt = {"t": 5.0, "region": C.region_to_hex(r1), "cause": {"type": "adopt", "peer": 0, "nonce": 3}}
    yield_ = {"t": 4.9, "region": C.region_to_hex(r0), "cause": {"type": "yield", "peer": 1, "nonce": 3}}
    return cell, adopt, yield_


def test_an_adoption_waits_for_a_late_yield_as_long_as_it_can_come(tmp_path: Path) -> None:
    """Under load the owner's telemetry can lag seconds behind the adopter's: the adoption waits for
    the yield it depends on (no wall-clock guess), so no double ownership is reported."""
    monitor, clock = _clocked_monitor(tmp_path)
    cell, adopt, yield_ = _handoff(monitor)
    monitor.intake.push(1, C.EV_REGION, adopt)
    clock.now += 8.0  # the old 2 s timeout would have applied the adoption here
    monitor.intake.push(2, C.EV_LOITER, {"t": 6.0, "loiter": False})
    monitor.intake.pump()
    assert not monitor.ledger.regions[1][cell] and monitor.ledger.causal_timeouts == 0
    monitor.intake.push(0, C.EV_REGION, yield_)
    assert monitor.ledger.regions[1][cell] and not monitor.ledger.regions[0][cell]
    assert monitor.ledger.double_owned_max == 0 and monitor.ledger.causal_timeouts == 0


def test_an_adoption_stops_waiting_when_its_yield_can_no_longer_come(tmp_path: Path) -> None:
    """The owner was lost (or reported its final state without that yield): the adoption applies
    at once. A lost owner does not act, so its last reported region is no double ownership; an
    owner that is still there would make one (the next test)."""
    monitor, clock = _clocked_monitor(tmp_path)
    cell, adopt, _ = _handoff(monitor)
    monitor.intake.push(1, C.EV_REGION, adopt)
    assert not monitor.ledger.regions[1][cell]
    monitor.ledger.lost.append(0)
    monitor.intake.pump()
    assert monitor.ledger.regions[1][cell] and monitor.ledger.regions[0][cell]
    assert monitor.ledger.double_owned_max == 0 and monitor.ledger.causal_timeouts == 0
    assert 0 not in monitor.ledger.acting() and int(monitor.ledger.owner_count()[cell]) == 1


def test_a_resynchronising_agent_owns_nothing_until_it_resumed(tmp_path: Path) -> None:
    """Robust succession: an agent that suspends (restarted, or woken from a freeze) may have been
    declared dead, and its last region may be the team's: it is not an owner until it resumed; then
    a cell it still claims beside another owner is a double ownership."""
    monitor, _ = _clocked_monitor(tmp_path)
    led = monitor.ledger
    cell = next(tuple(int(x) for x in c) for c in np.argwhere(led.regions[0]))
    monitor.intake.push(0, C.EV_RESYNC, {"t": 1.0, "reason": "restarted from its journal"})
    r1 = led.regions[1].copy()
    r1[cell] = True  # the team took it over while 0 was down
    monitor.intake.push(
        1, C.EV_REGION, {"t": 2.0, "region": C.region_to_hex(r1), "cause": {"type": "takeover"}}
    )
    monitor.intake.pump()
    assert led.double_owned_max == 0 and 0 not in led.acting()
    monitor.intake.push(0, C.EV_RESUMED, {"t": 3.0, "life": 1, "voided": False})
    monitor.intake.pump()
    assert 0 in led.acting() and led.double_owned_max == 1


def test_an_adoption_stops_waiting_once_the_owners_telemetry_passed_it(tmp_path: Path) -> None:
    """The owner's telemetry arrives in the order it was sent and its yield would precede the grant:
    once its stream is `causal_margin_s` past the adoption without that yield, there was none."""
    monitor, _ = _clocked_monitor(tmp_path)
    cell, adopt, _ = _handoff(monitor)
    monitor.intake.push(1, C.EV_REGION, adopt)
    monitor.intake.push(0, C.EV_LOITER, {"t": adopt["t"] + monitor.cfg.causal_margin_s, "loiter": False})
    assert not monitor.ledger.regions[1][cell]  # not past it yet
    monitor.intake.push(
        0, C.EV_LOITER, {"t": adopt["t"] + monitor.cfg.causal_margin_s + 0.1, "loiter": False}
    )
    assert monitor.ledger.regions[1][cell] and monitor.ledger.regions[0][cell]
    assert monitor.ledger.double_owned_max == 1 and monitor.ledger.causal_timeouts == 0


def test_measurements_follow_mission_time_not_arrival_order(tmp_path: Path) -> None:
    """UAV 1 found a target at t=1 but its telemetry arrives after UAV 0's sensing up to t=3: C_first
    and T_end are judged in mission-time order, as the lockstep evaluator would judge them."""
    monitor, _ = _clocked_monitor(tmp_path, SearchParams(coverage_stop=0.02))
    target = monitor.setup.scene.truth.targets[0]
    free = [(i, j) for i in range(40) for j in range(40) if (i, j) not in monitor.setup.scene.truth.targets]
    for n, cell in enumerate(free[:40]):  # UAV 0: 40 cells at t = 2.0 .. 3.95
        monitor.intake.push(0, C.EV_SENSE, {"t": 2.0 + n * 0.05, "cell": list(cell), "z": 0, "seq": n})
    late = [{"t": 1.0, "cell": list(target), "z": 1, "seq": 0}]
    late += [{"t": 1.0 + n * 0.01, "cell": list(c), "z": 0, "seq": n} for n, c in enumerate(free[40:80], 1)]
    for data in late:  # UAV 1: its target and 40 cells at t = 1.0 .. 1.4, arriving last
        monitor.intake.push(1, C.EV_SENSE, data)
    assert (
        monitor.ledger.t_end_mission is not None and monitor.ledger.t_end_mission > 3.0
    )  # arrival order's end
    doc = monitor.finish(started=True)
    assert doc["C_first"] == pytest.approx(1 / 1600)  # the first cell sensed in mission time
    threshold = int(0.02 * 1600) + 1  # coverage must exceed 0.02: the 33rd cell, sensed by UAV 1
    assert doc["t_end_mission_s"] == pytest.approx(1.0 + (threshold - 1) * 0.01)
    assert doc["t_end_arrival_order_s"] > 3.0
    assert doc["mission_time_s"] == doc["t_end_mission_s"]


def test_real_double_ownership_is_counted(monitor: Monitor) -> None:
    r1 = monitor.ledger.regions[1] | monitor.ledger.regions[0]
    monitor.intake.push(
        1, C.EV_REGION, {"t": 1.0, "region": C.region_to_hex(r1), "cause": {"type": "initial"}}
    )
    assert monitor.ledger.double_owned_max == int(monitor.ledger.regions[0].sum())
    from uavsearch.agents.monitor.results import _unsafe

    assert f"safety: {monitor.ledger.double_owned_max} cells owned by two" in (_unsafe(monitor.ledger) or "")


def test_an_agent_back_from_down_acts_again_with_its_first_later_measurement(tmp_path: Path) -> None:
    """A token back (a freeze past the lease): the agent is not an owner until its telemetry says
    what it does; a resync keeps it out until it resumed, a later measurement without one (the paper
    protocol has no resync) makes it an owner again, a measurement from before the return does not."""
    monitor, clock = _clocked_monitor(tmp_path)
    led = monitor.ledger
    led.started.update(range(4))
    led.ready.update({k: C.Ready(t=0.0) for k in range(4)})
    led.mission_t = 10.0
    led.on_alive(2, False, clock())
    led.on_alive(2, True, clock())
    assert 2 not in led.acting() and led.returning == {2: 10.0}
    monitor.intake.push(2, C.EV_SENSE, {"t": 9.5, "cell": [0, 0], "z": 0, "seq": 1})
    monitor.intake.pump()
    assert 2 not in led.acting()  # sent before it went down
    monitor.intake.push(2, C.EV_SENSE, {"t": 11.0, "cell": [0, 0], "z": 0, "seq": 2})
    monitor.intake.pump()
    assert 2 in led.acting() and not led.returning


def test_evaluator_replay_and_consistency(monitor: Monitor) -> None:
    target = monitor.setup.scene.truth.targets[0]
    monitor.intake.push(
        0,
        C.EV_SENSE,
        {"t": 0.1, "cell": list(target), "z": 1, "attempt": 0, "seq": 0, "pos": [0, 0]},
    )
    monitor.intake.push(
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
    assert monitor.ledger.ev.c_first is not None and monitor.ledger.ev.n_msg == 1
    for k in range(4):
        held = [[0, 0]] if k in (0, 1) else []
        monitor.intake.push(
            k,
            C.EV_FINAL,
            {
                "t": 1.0,
                "region": C.region_to_hex(monitor.ledger.regions[k]),
                "dsf_records": held,
                "counters": {},
            },
        )
    cons, detail = dsf_consistency(monitor.ledger)
    assert cons == 1.0  # both UAVs that were offered the record hold it
    assert detail["dsf_coverage"] == 0.5  # two of four UAVs hold the one positive record
    monitor.ledger.finals[1] = monitor.ledger.finals[1].model_copy(update={"dsf_records": ()})
    cons, _ = dsf_consistency(monitor.ledger)
    assert cons == 0.5
    doc = monitor.finish(started=True)
    assert doc["runtime"] == "zenoh" and doc["orphan_cells_end"] == 0
    assert "dsf_consistency" in format_table(doc)


def test_malformed_telemetry_is_counted_not_raised(monitor: Monitor) -> None:
    """One bad telemetry event must not stop the instrument: it is counted and the next one applies."""
    target = monitor.setup.scene.truth.targets[0]
    monitor.intake.push(0, C.EV_SENSE, {"t": 0.1, "cell": [1], "z": 1, "attempt": 0, "seq": 0, "pos": [0, 0]})
    monitor.intake.push(
        0, C.EV_SENSE, {"t": "x", "cell": [1, 2], "z": 1, "attempt": 0, "seq": 1, "pos": [0, 0]}
    )
    monitor.intake.push(0, C.EV_REGION, {"t": 1.0, "region": "zz", "cause": {"type": "initial"}})
    assert sum(monitor.ledger.bad_telemetry.values()) == 3
    monitor.intake.push(
        0,
        C.EV_SENSE,
        {"t": 0.2, "cell": list(target), "z": 1, "attempt": 0, "seq": 2, "pos": [0, 0]},
    )
    assert monitor.ledger.ev.c_first is not None


def test_every_brain_message_kind_has_an_agent_channel() -> None:
    from uavsearch.agents.agent import BRAIN_MESSAGE_TYPES, CHANNEL_OF_KIND
    from uavsearch.protocols.messages import BRAIN_MESSAGE_KINDS
    from uavsearch.transport import keys

    assert set(CHANNEL_OF_KIND) == set(BRAIN_MESSAGE_KINDS)
    assert set(CHANNEL_OF_KIND.values()) <= set(keys.AGENT_CHANNELS)
    assert {t.kind for t in BRAIN_MESSAGE_TYPES} == set(BRAIN_MESSAGE_KINDS)


# -- the telemetry models ---------------------------------------------------------------------------


def test_every_kind_has_its_model_and_a_good_body_decodes() -> None:
    from collections import Counter

    bodies = {
        C.EV_READY: {"pid": 7, "host": "h", "position": [1, 2], "heading": 0.5, "startup_s": None},
        C.EV_STARTED: {},
        C.EV_SENSE: {"cell": [3, 4], "z": 1, "attempt": 0, "seq": 2, "pos": [3.0, 4.0]},
        C.EV_MOVE: {"frm": [0, 0], "to": [3, 4], "heading": 0.9, "distance": 5.0},
        C.EV_ARRIVE: {"pos": [1.5, 2.0], "aborted": True, "short": 0.25},
        C.EV_LOITER: {"loiter": True, "reason": "nothing left"},
        C.EV_RESYNC: {"reason": "restarted from its journal"},
        C.EV_RESUMED: {"life": 1, "voided": False},
        C.EV_TEAM_STOP: {"by": 2, "at": 101.5, "estimate": 0.81},
        C.EV_DECLARED_DEAD: {"peer": 2},
        C.EV_REGION: {"region": "ff00", "cause": {"type": "adopt", "peer": 0, "nonce": 3, "tid": None}},
        C.EV_MSG_SENT: {"kind": "dsf", "channel": "dsf", "dst": 1, "body": {"h": 1, "r": []}},
        C.EV_MSG_RECV: {"kind": "dsf", "channel": "dsf", "src": 0},
        C.EV_ERROR: {"what": "protocol", "detail": "x"},
        C.EV_STATS: {"counters": {"dsf": {"sent": 1}}, "brain": {}, "agent": {}, "brain_recv": {"dsf": 2}},
        C.EV_FINAL: {"region": "00", "dsf_records": [[0, 1]], "counters": {}, "rss_mb_max": 80.5},
    }
    assert set(bodies) == set(C.TELEMETRY_KINDS)
    bad: Counter[str] = Counter()
    for kind, data in bodies.items():
        ev = C.decode(kind, {"t": 1.5, **data}, bad)
        assert type(ev) is C.TELEMETRY_KINDS[kind] and ev.t == 1.5, kind
    assert not bad
    msg = C.decode(C.EV_MSG_SENT, bodies[C.EV_MSG_SENT], bad)
    assert isinstance(msg, C.MsgSent) and msg.kind == "dsf" and msg.event == "msg_sent"


@pytest.mark.parametrize(
    ("kind", "data"),
    [
        (C.EV_SENSE, {"t": 1.0, "cell": [1], "z": 1, "seq": 0}),
        (C.EV_SENSE, {"t": float("nan"), "cell": [1, 2], "z": 1, "seq": 0}),
        (C.EV_MOVE, {"t": 1.0, "to": [1, 2], "distance": "far"}),
        (C.EV_REGION, {"t": 1.0, "region": "not hex"}),
        (C.EV_LOITER, {"t": 1.0}),
        (C.EV_MSG_SENT, {"t": 1.0, "kind": "dsf", "channel": "dsf", "dst": None, "body": {}}),
    ],
)
def test_a_bad_body_is_dropped_counted_and_logged_never_raised(kind: str, data: dict) -> None:
    from collections import Counter

    from structlog.testing import capture_logs

    bad: Counter[str] = Counter()
    with capture_logs() as logs:
        assert C.decode(kind, data, bad, src=3) is None
    assert bad == {kind: 1}
    assert [(e["event"], e["src"], e["telemetry_event"]) for e in logs] == [("bad_telemetry", 3, kind)]


def test_an_unknown_kind_only_carries_its_mission_time() -> None:
    from collections import Counter

    ev = C.decode("something_new", {"t": 4.0, "x": 1}, Counter())
    assert type(ev) is C.TelemetryEvent and ev.t == 4.0


@pytest.mark.parametrize(
    ("data", "model"),
    [
        ({"loiter": True, "reason": "r"}, C.Loiter),
        ({"resync": True, "reason": "restarted from its journal"}, C.Resync),
        ({"resync": False, "life": 2, "voided": True}, C.Resumed),
        ({"declared_dead": 1}, C.DeclaredDead),
    ],
)
def test_a_combined_state_event_reads_as_the_kind_its_fields_name(data: dict, model: type) -> None:
    from collections import Counter

    ev = C.decode(C.EV_STATE, {"t": 2.0, **data}, Counter())
    assert type(ev) is model
    if model is C.DeclaredDead:
        assert ev.peer == 1


def test_the_ledger_is_driven_by_models_and_clock_readings(tmp_path: Path) -> None:
    """Sans-IO: events and the clock reading of their application in, measurements out."""
    from uavsearch.agents.config import Host
    from uavsearch.agents.monitor.base import MissionSetup
    from uavsearch.agents.monitor.ledger import Ledger

    scene = generate_scene("A", 3, SearchParams())
    cfg = MonitorConfig(scene=tmp_path / "unused.json", agents=4, progress=False)
    ledger = Ledger(MissionSetup.load(cfg, Host(scene=scene)), 100.0, rejoin_s=5.0)
    assert ledger.last_activity == 100.0
    ledger.apply(2, C.Loiter(t=3.0, loiter=True), 130.0)
    assert ledger.loiter[2] and ledger.last_activity == 130.0 and ledger.mission_t == 3.0
    ledger.apply(1, C.Ready(t=0.0, pid=11), 131.0)
    ledger.apply(1, C.Started(t=0.5), 131.0)
    ledger.on_alive(1, False, 140.0)
    assert ledger.down == {1: 140.0} and not ledger.lost
    ledger.check_down(144.0)
    assert not ledger.lost
    ledger.check_down(145.5)
    assert ledger.lost == [1] and not ledger.down


def test_a_team_whose_every_member_is_down_has_not_stopped(tmp_path: Path) -> None:
    """Local termination: the mission ends when every agent still in it stopped on a decision, not
    when nobody is in it for a moment (swarm seed 94: its three UAVs down at once, two of them
    restarting, ended the mission at coverage 0.19)."""
    from uavsearch.agents.config import Host
    from uavsearch.agents.monitor.base import MissionSetup
    from uavsearch.agents.monitor.ledger import Ledger

    scene = generate_scene("A", 3, SearchParams())
    local = '{"termination": "local"}'
    cfg = MonitorConfig(scene=tmp_path / "unused.json", agents=4, progress=False, params_json=local)
    ledger = Ledger(MissionSetup.load(cfg, Host(scene=scene)), 0.0, rejoin_s=50.0)
    for uav in range(4):
        ledger.apply(uav, C.Ready(t=0.0, pid=10 + uav), 1.0)
        ledger.apply(uav, C.Started(t=0.0), 1.0)
        ledger.on_alive(uav, False, 2.0)
    assert ledger.down.keys() == {0, 1, 2, 3} and not ledger.team_stopped()
    ledger.on_alive(1, True, 3.0)
    ledger.apply(1, C.TeamStopped(t=9.0, by=1, at=9.0, estimate=0.81), 4.0)
    assert ledger.team_stopped()  # the one still in the mission stopped on the decision


def _local_ledger(tmp_path: Path):  # type: ignore[no-untyped-def]
    from uavsearch.agents.config import Host
    from uavsearch.agents.monitor.base import MissionSetup
    from uavsearch.agents.monitor.ledger import Ledger

    scene = generate_scene("A", 3, SearchParams())
    local = '{"termination": "local", "protocol": "robust"}'
    cfg = MonitorConfig(scene=tmp_path / "unused.json", agents=4, progress=False, params_json=local)
    return Ledger(MissionSetup.load(cfg, Host(scene=scene)), 0.0, rejoin_s=50.0, observing=True)


def test_a_monitor_that_missed_the_teams_ready_still_sees_a_killed_agent_go(tmp_path: Path) -> None:
    """A team that starts by itself announces `ready` once; a monitor that came up a moment later
    (a loaded host: `mission --kill 1@8 --freeze 2@20:14`, local rule, hung in two runs of three)
    has every `started` but no `ready`. The killed agent's token vanishing must still make it
    gone, or the team, stopped on its decision, never "stopped" and the mission runs to its
    timeout."""
    ledger = _local_ledger(tmp_path)
    for uav in range(4):
        ledger.on_alive(uav, True, 0.5)
        ledger.apply(uav, C.Started(t=0.0), 1.0)
    ledger.on_alive(1, False, 2.0)  # killed
    assert ledger.down.keys() == {1}
    for uav in (0, 2, 3):
        ledger.apply(uav, C.TeamStopped(t=400.0, by=0, at=400.0, estimate=0.8), 9.0)
    assert ledger.team_stopped()
    ledger.check_down(60.0)
    assert ledger.lost == [1] and ledger.failure() is None  # robust: survived


def test_a_monitor_that_missed_every_start_knows_the_team_by_what_it_does(tmp_path: Path) -> None:
    """The same monitor later still (it missed `started` too): an agent that senses, flies or
    reports its region is in the mission; the monitor does not wait the start-up timeout for
    starts that went out before it listened, and it counts them (`starts_inferred`)."""
    ledger = _local_ledger(tmp_path)
    for uav in range(4):
        ledger.on_alive(uav, True, 0.5)
    ledger.apply(0, C.Ready(t=0.0, pid=10), 1.0)
    assert not ledger.started  # ready is not started
    ledger.apply(0, C.Sense(t=1.8, cell=(16, 24), z=0, seq=6), 1.0)
    ledger.apply(3, C.Stats(t=25.0), 1.0)
    ledger.apply(2, C.Move(t=4.2, to=(5.0, 5.0), distance=3.0), 1.0)
    assert ledger.started == ledger.starts_inferred == {0, 2, 3}
    oracle = _local_ledger(tmp_path)
    oracle.observing = False  # the oracle rule's monitor starts the team; its barrier asks each
    oracle.apply(1, C.Sense(t=1.8, cell=(16, 24), z=0, seq=6), 1.0)
    assert not oracle.started
    ledger.on_alive(1, False, 2.0)  # gone before the monitor heard from it: nothing to wait for
    assert 1 not in ledger.down and 1 not in ledger.lost and 1 not in ledger.started
    ledger.on_alive(2, False, 3.0)  # killed, then restarted from its journal: a new incarnation
    assert ledger.down.keys() == {2}
    ledger.apply(2, C.Ready(t=0.0, pid=2001), 4.0)
    assert ledger.restarts == 1 and ledger.rejoining == {2: 2001} and not ledger.down


def test_a_self_started_team_is_watched_once_every_agent_started_or_is_gone(tmp_path: Path) -> None:
    """`Monitor._await_team` ends when every agent started or had its token vanish before the
    monitor heard it start (not after the start-up timeout, 120 wall s), and not before."""
    import asyncio
    import dataclasses

    scene = generate_scene("A", 3, SearchParams())
    path = tmp_path / "scene.json"
    scene.save(path)
    local = '{"termination": "local"}'
    mon = Monitor(MonitorConfig(scene=path, agents=4, progress=False, params_json=local, observe=True))
    led = mon.ledger
    for uav in range(4):
        led.on_alive(uav, True, 0.0)
    led.apply(0, C.Started(t=0.0), 0.0)
    led.apply(2, C.Sense(t=0.3, cell=(1, 1), z=0, seq=1), 0.0)
    led.apply(3, C.Started(t=0.0), 0.0)

    async def waits(timeout: float) -> bool:
        mon.cfg = dataclasses.replace(mon.cfg, startup_timeout_s=timeout)
        return await asyncio.wait_for(mon._await_team(), 10)

    assert asyncio.run(waits(0.2)) is True  # the timeout passed: UAV 1 is neither started nor gone
    led.on_alive(1, False, 1.0)
    t0 = asyncio.run(_timed(waits(30.0)))
    assert t0 < 1.0, f"waited {t0:.2f} s for an agent gone before it was heard starting"


def test_a_monitor_that_missed_sensing_actions_says_how_many(tmp_path: Path) -> None:
    """A monitor that began listening after a self-started team's first sensing actions (a loaded
    CI host: the secure local-rule mission's monitor heard from t = 10 s on, so its union never
    crossed and it judged all four stops early) counts them by the gaps in each UAV's record seqs,
    and its termination section says so. The simulation's (not observing) adds nothing."""
    from uavsearch.agents.monitor.results import termination

    ledger = _local_ledger(tmp_path)
    quiet = _local_ledger(tmp_path)
    quiet.observing = False
    for led in (ledger, quiet):
        for uav in range(4):
            led.apply(uav, C.Started(t=0.0), 1.0)
        for seq in (3, 4, 6):  # 0, 1, 2 went out before it listened; 5 was lost
            led.apply(0, C.Sense(t=10.0 + seq, cell=(seq, 1), z=0, seq=seq), 2.0)
        led.apply(1, C.Sense(t=11.0, cell=(9, 9), z=0, seq=0), 2.0)
    assert ledger.unseen_senses() == {0: 4}
    assert termination(ledger, None)["unseen_senses"] == {"0": 4}
    assert "unseen_senses" not in termination(quiet, None)


async def _timed(coro) -> float:  # type: ignore[no-untyped-def]
    import time

    t0 = time.monotonic()
    await coro
    return time.monotonic() - t0


def test_the_journal_is_stamped_with_the_hosts_wall_clock(tmp_path: Path) -> None:
    import io
    import json

    from uavsearch.agents.config import Host

    scene = generate_scene("A", 3, SearchParams())
    cfg = MonitorConfig(scene=tmp_path / "unused.json", agents=4, progress=False)
    monitor = Monitor(cfg, Host(scene=scene, clock=Clock(monotonic=lambda: 5.0, wall=lambda: 1234.5)))
    journal = io.StringIO()
    monitor.intake.telemetry_file = journal
    monitor.intake.push(0, C.EV_LOITER, {"t": 1.0, "loiter": True, "reason": ""})
    line = json.loads(journal.getvalue())
    assert line == {
        "wall": 1234.5,
        "src": 0,
        "event": "loiter",
        "data": {"t": 1.0, "loiter": True, "reason": ""},
    }


def test_the_replay_reads_the_split_kinds_and_the_combined_one(tmp_path: Path) -> None:
    """A log of the split kinds (loiter, resync, resumed, declared_dead) and one of the combined
    `state` kind rebuild the same measurements."""
    import json

    from uavsearch.agents.monitor.replay import rebuild_from_telemetry

    scene = generate_scene("A", 3, SearchParams())
    path = tmp_path / "scene.json"
    scene.save(path)
    target = scene.truth.targets[0]
    split = [
        ("started", {"t": 0.0}),
        ("sense", {"t": 0.5, "cell": list(target), "z": 1, "attempt": 0, "seq": 0, "pos": [0, 0]}),
        ("loiter", {"t": 1.0, "loiter": True, "reason": "done"}),
        ("resync", {"t": 1.1, "reason": "restarted from its journal"}),
        ("resumed", {"t": 1.2, "life": 1, "voided": False}),
        ("declared_dead", {"t": 1.3, "peer": 2}),
    ]
    combined = split[:2] + [
        ("state", {"t": 1.0, "loiter": True, "reason": "done"}),
        ("state", {"t": 1.1, "resync": True, "reason": "restarted from its journal"}),
        ("state", {"t": 1.2, "resync": False, "life": 1, "voided": False}),
        ("state", {"t": 1.3, "declared_dead": 2}),
    ]
    docs = []
    for name, events in (("split", split), ("combined", combined)):
        log = tmp_path / f"{name}.jsonl"
        lines = [{"wall": 10.0 + i, "src": 0, "event": e, "data": d} for i, (e, d) in enumerate(events)]
        log.write_text("".join(json.dumps(x) + "\n" for x in lines))
        cfg = MonitorConfig(scene=path, agents=4, progress=False, figures=False)
        docs.append(rebuild_from_telemetry(cfg, log, "replayed", started_wall=10.0))
    for doc in docs:
        assert doc["bad_telemetry"] == {} and doc["telemetry_lines_replayed"] == 6
        assert doc["C_first"] is not None and doc["mission_time_s"] == 1.3
    assert docs[0] == docs[1]


def test_a_robust_team_is_unsettled_while_a_takeover_or_a_return_is_under_way(tmp_path: Path) -> None:
    """After the quiescence the monitor waits for the team to settle (a fault near the stop): an
    agent gone and not yet lost, then the cells of a lost one that nobody acting owns, then none."""
    monitor, clock = _clocked_monitor(tmp_path, SearchParams(protocol="robust"))
    led = monitor.ledger
    led.started.update(range(4))
    led.ready.update({k: C.Ready(t=0.0) for k in range(4)})
    assert led.unsettled() is None
    led.on_alive(1, False, clock())
    assert "agents [1] gone" in (led.unsettled() or "")
    clock.now = led.rejoin_s + 1.0
    led.check_down(clock())
    cells = int(led.regions[1].sum())
    assert led.lost == [1] and led.unsettled() == f"{cells} cells without an acting owner"
    r0 = led.regions[0] | led.regions[1]  # the takeover round gave them all to UAV 0
    takeover = {"t": 9.0, "region": C.region_to_hex(r0), "cause": {"type": "takeover"}}
    monitor.intake.push(0, C.EV_REGION, takeover)
    monitor.intake.pump()
    assert led.unsettled() is None
    (tmp_path / "p").mkdir()
    paper, _ = _clocked_monitor(tmp_path / "p")
    paper.ledger.started.add(1)
    paper.ledger.ready[1] = C.Ready(t=0.0)
    paper.ledger.on_alive(1, False, 0.0)
    assert paper.ledger.unsettled() is None  # the paper's protocol has no succession to wait for


def test_a_restarted_agent_is_told_the_teams_time_from_the_monitors_clock(tmp_path: Path) -> None:
    """`Monitor.mission_now`: the mission time a restarted agent starts its clock at. From the
    monitor's clock since it read the start's wall time, times the speed, when the team has been
    quiet; the ledger's time when its telemetry is later; the ledger's alone for a team that
    started by itself (no start barrier)."""
    scene = generate_scene("A", 3, SearchParams())
    path = tmp_path / "scene.json"
    scene.save(path)
    mon = Monitor(MonitorConfig(scene=path, agents=4, progress=False, speed=50.0))
    now = [100.0]
    mon.clock = lambda: now[0]
    assert mon.mission_now() == mon.ledger.mission_t == 0.0  # no barrier: the ledger's time
    mon.ledger.mission_t = 12.0
    assert mon.mission_now() == 12.0
    mon.start_mono = 100.0  # the barrier read the start's wall time at monotonic 100 s
    now[0] = 101.0  # one wall second later: 50 mission seconds at speed 50, the ledger quiet at 12
    assert mon.mission_now() == 50.0
    mon.ledger.mission_t = 50.5  # telemetry stamped later than the monitor's estimate
    assert mon.mission_now() == 50.5
