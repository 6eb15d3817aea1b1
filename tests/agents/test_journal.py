"""The crash journal: what it keeps, a torn last line, and a brain carrying on from it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uavsearch.agents import telemetry as tm
from uavsearch.agents.journal import Journal, carry_on
from uavsearch.brain import make_brain
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import Record
from uavsearch.sim.scenes import generate_scene


def test_journal_round_trip_and_a_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "state" / "uav-1.jsonl"
    j = Journal(path)
    recs = [Record(origin=1, seq=i, cell=(i, 2), z=i % 2, pd=0.9, pf=0.03) for i in range(4)]
    region = np.zeros((40, 40), dtype=bool)
    region[:5] = True
    j.region(tm.region_to_hex(region))
    for r in recs:
        j.record(r)
    j.pose((3.0, 4.0), 1.5)
    j.close()
    with path.open("ab") as fh:
        fh.write(b'{"e":"rec","r":[1,9,')  # the process died mid-write
    back = Journal.load(path)
    assert back.records == recs and back.pose == ((3.0, 4.0), 1.5)
    assert (tm.region_from_hex(back.region_hex or "", (40, 40)) == region).all()
    assert back.entries == 6 and back.torn == 1
    assert Journal.load(tmp_path / "none.jsonl").entries == 0


def test_a_restored_brain_carries_on() -> None:
    params = SearchParams()
    spec = generate_scene("A", 2, params).mission_spec(params)
    first = make_brain(2, spec, "proposed")
    journal: list[Record] = []
    for _ in range(12):
        s = first.next_sense()
        assert s is not None
        journal.append(first.observe(s.cell, 1 if len(journal) == 3 else 0))
    remote = Record(origin=0, seq=5, cell=(1, 1), z=1, pd=0.9, pf=0.03)
    journal.append(remote)
    region = first.region.copy()
    region[np.nonzero(region)[0][0], np.nonzero(region)[1][0]] = False  # one cell was yielded
    again = make_brain(2, spec, "proposed")
    again.restore(journal, region, (7.0, 8.0), 0.5)
    np.testing.assert_allclose(again.belief[first.inspected], first.belief[first.inspected], atol=0.3)
    assert (again.inspected >= first.inspected).all() and again.inspected[1, 1]
    assert (again.region == region).all() and again.position == (7.0, 8.0)
    assert set(again.dsf.records) == {journal[3].id, remote.id}  # positives held for DSF again
    assert again.observe((0, 0), 0).seq == 12  # its sequence goes on: no record id reused


def test_carry_on_starts_a_journal_or_carries_a_brain_on_from_one(tmp_path: Path) -> None:
    params = SearchParams()
    spec = generate_scene("A", 2, params).mission_spec(params)
    path = tmp_path / "state" / "uav-1.jsonl"
    first = make_brain(1, spec, "proposed")
    journal, restored, _ = carry_on(first, path, params.grid_size, [0, 2, 3])
    assert restored == 0  # a fresh start: its region and pose are the journal's first entries
    s = first.next_sense()
    assert s is not None
    journal.record(first.observe(s.cell, 1))
    journal.pose((6.0, 7.0), 0.25)
    journal.close()
    again = make_brain(1, spec, "proposed")
    journal, restored, _ = carry_on(again, path, params.grid_size, [0, 2, 3])
    journal.close()
    assert restored == 4 and again.position == (6.0, 7.0) and again.heading == 0.25
    assert (again.region == first.region).all() and again.inspected[s.cell]
