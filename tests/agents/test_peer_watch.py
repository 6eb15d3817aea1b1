"""The watch over peers' liveliness and silence and over this process's clock, at times handed in."""

from __future__ import annotations

from uavsearch.agents.peer_watch import Due, PeerWatch


def watch() -> PeerWatch:
    return PeerWatch([0, 2, 3], takeover_after_s=3.0, freeze_gap_s=5.0, monitor_grace_s=2.0)


def test_a_peer_never_seen_or_vanished_and_silent_is_due_after_the_takeover_time() -> None:
    w = watch()
    w.token(0, True, now=0.0)
    w.token(2, True, now=0.0)
    w.watch(now=1.0)  # 3 was never seen: gone from the start
    assert w.due(3.9) == [] and w.due(4.0) == [Due(3, 3.0)]
    w.token(2, False, now=2.0)
    assert [d.peer for d in w.due(5.0)] == [2, 3]
    w.spoke(2, now=4.0)  # a late message without its token restarts its time
    assert [d.peer for d in w.due(6.5)] == [3] and [d.peer for d in w.due(7.0)] == [2, 3]
    w.token(2, True, now=7.0)  # its token came back: not gone
    w.spoke(0, now=7.0)  # a live peer speaking changes nothing
    assert [d.peer for d in w.due(100.0)] == [3]


def test_a_message_from_a_peer_whose_token_is_present_ends_its_absence() -> None:
    w = watch()
    w.watch(now=0.0)
    w.token(2, True, now=1.0)
    w.gone_since[2] = 1.0  # its token is back but a vanish was recorded meanwhile
    w.spoke(2, now=2.0)
    assert 2 not in w.gone_since


def test_a_clock_jump_is_a_freeze_and_everyone_gets_the_full_timeout_again() -> None:
    w = watch()
    assert w.look(0.0) is None  # not watching yet
    w.watch(now=0.0)
    assert w.look(5.0) is None  # a gap of exactly freeze_gap_s is not a freeze
    w.monitor_token(False, now=5.0)
    assert w.look(20.0) == 15.0
    assert w.gone_since == {0: 20.0, 2: 20.0, 3: 20.0} and w.monitor_gone_since == 20.0
    assert w.due(22.9) == [] and not w.monitor_lost(21.9) and w.monitor_lost(22.0)
    assert w.look(21.0) is None


def test_after_a_freeze_a_peer_whose_token_is_present_is_not_declared_dead_for_its_silence() -> None:
    """Swarm seed 7 (robust): UAV 0 woke from a 5.4 s freeze inside a partition that cut it off
    from UAVs 1 and 2, whose tokens stayed present. Marking every peer gone at the wake made it
    declare both dead 3 s later, take the whole grid in a round of one, and own 1015 cells that
    live UAVs owned. Only the peers already gone get their timeout again."""
    w = watch()
    w.watch(now=0.0)
    for k in (0, 2, 3):
        w.token(k, True, now=0.5)
    assert w.look(3.0) is None
    w.token(3, False, now=6.0)  # 3 vanished before the freeze
    assert w.look(6.0) is None
    assert w.look(20.0) == 14.0
    assert w.gone_since == {3: 20.0}  # 0 and 2 are alive: silence alone never makes them gone
    assert [d.peer for d in w.due(60.0)] == [3]


def test_the_monitor_is_lost_only_after_its_grace() -> None:
    w = watch()
    assert not w.monitor_lost(100.0)
    w.monitor_token(False, now=10.0)
    assert not w.monitor_lost(11.9) and w.monitor_lost(12.0)
    w.monitor_token(True, now=12.5)
    assert not w.monitor_lost(50.0)


def test_the_next_deadline_is_the_earliest_gone_peer_not_yet_declared_dead() -> None:
    """The watchdog sleeps until it: a takeover is never late, however rarely it looks otherwise."""
    w = PeerWatch([1, 2, 3], takeover_after_s=3.0, freeze_gap_s=5.0, monitor_grace_s=2.0)
    for k in (1, 2, 3):
        w.token(k, True, 0.0)
    w.watch(0.0)
    assert w.next_due() is None  # nobody gone
    w.token(2, False, 4.0)
    w.token(3, False, 5.5)
    assert w.next_due() == 7.0 and w.next_due(skip={2}) == 8.5
    assert [d.peer for d in w.due(7.0)] == [2]
