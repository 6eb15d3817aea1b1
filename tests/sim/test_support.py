"""Positive-event support maps (Figs. 9-10): the math of `uavsearch.sim.support`, the events a
lockstep trial and a mission's telemetry give, and the figure commands."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.cli import main
from uavsearch.sim.support import (
    SIGMA_CORR,
    common_scale,
    held_from_telemetry,
    normalise,
    support_map,
    support_maps,
)

PNG = b"\x89PNG\r\n\x1a\n"


def _prior(shape: tuple[int, int] = (20, 16)) -> np.ndarray:
    x, y = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return 0.1 + 0.01 * x + 0.002 * y  # not flat: the weighting shows


@given(i=st.integers(0, 19), j=st.integers(0, 15), sigma=st.floats(0.5, 5.0))
@settings(max_examples=30, deadline=None)
def test_one_event_is_a_gaussian_bump_at_its_cell_weighted_by_the_prior(i: int, j: int, sigma: float) -> None:
    prior = _prior()
    s = support_map([(1, 7, i, j)], prior, sigma)
    x, y = np.meshgrid(np.arange(20), np.arange(16), indexing="ij")
    expected = prior * np.exp(-((x - i) ** 2 + (y - j) ** 2) / (2 * sigma**2))
    np.testing.assert_allclose(s, expected, rtol=1e-12)
    assert s[i, j] == pytest.approx(prior[i, j])  # unit peak kernel, times the prior
    assert np.unravel_index(np.argmax(s / prior), s.shape) == (i, j)


def test_events_count_once_per_record_and_again_per_repeat() -> None:
    prior = np.ones((10, 10))
    once = support_map([(0, 1, 4, 4)], prior)
    assert np.array_equal(support_map([(0, 1, 4, 4), (0, 1, 4, 4)], prior), once)  # the same record
    np.testing.assert_allclose(support_map([(0, 1, 4, 4), (0, 2, 4, 4)], prior), 2 * once)  # a repeat
    assert support_map([], prior).max() == 0.0
    assert SIGMA_CORR == 2.2
    assert once[4, 6] == pytest.approx(math.exp(-4 / (2 * 2.2**2)))


def test_the_team_average_is_the_mean_of_the_uav_maps_and_one_scale_normalises_all() -> None:
    prior = _prior()
    held = {0: [(0, 0, 3, 3)], 1: [(0, 0, 3, 3), (1, 4, 12, 9)], 2: []}
    maps = support_maps(held, prior)
    np.testing.assert_allclose(maps.team, sum(maps.per_uav.values()) / 3)
    assert maps.events == {0: 1, 1: 2, 2: 0}
    panels = {**maps.per_uav, "team": maps.team}
    scaled, scale = normalise(panels)
    assert scale == pytest.approx(max(float(m.max()) for m in panels.values()))
    assert max(float(m.max()) for m in scaled.values()) == pytest.approx(1.0)
    np.testing.assert_allclose(scaled[1], maps.per_uav[1] / scale)  # one number for every panel
    assert common_scale([np.zeros((3, 3))]) == 1.0


def test_telemetry_gives_own_positives_and_the_records_a_uav_reports_holding() -> None:
    ev = [
        {"src": 0, "event": "ready", "data": {}},
        {"src": 0, "event": "sense", "data": {"cell": [1, 2], "z": 1, "seq": 0}},
        {"src": 0, "event": "sense", "data": {"cell": [1, 3], "z": 0, "seq": 1}},
        {"src": 1, "event": "sense", "data": {"cell": [5, 5], "z": 1, "seq": 0}},
        {"src": 1, "event": "final", "data": {"dsf_records": [[0, 0], [1, 0]]}},
        {"src": 9999, "event": "sense", "data": {"cell": [0, 0], "z": 1, "seq": 0}},  # not a UAV
    ]
    assert held_from_telemetry(ev, k=3) == {0: [(0, 0, 1, 2)], 1: [(0, 0, 1, 2), (1, 0, 5, 5)], 2: []}


def test_a_lockstep_trace_holds_each_uavs_positive_records() -> None:
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.lockstep import Trace, run_trial
    from uavsearch.sim.scenes import generate_scene

    scene, params = generate_scene("A", 3), SearchParams()
    held = {}
    for m in ("proposed", "no-dsf"):
        trace = Trace(paths=[], initial_owner=np.zeros(1))
        assert run_trial(scene, m, params, trace=trace) == run_trial(scene, m, params)  # unchanged
        held[m] = trace.held_positives
    assert all(o == k for k, evs in held["no-dsf"].items() for o, *_ in evs)  # no flooding: own only
    assert any(o != k for k, evs in held["proposed"].items() for o, *_ in evs)  # DSF brought others'
    assert all(evs for evs in held["proposed"].values())


def test_the_figure_commands_write_pngs(tmp_path: Path, capsys) -> None:
    out = tmp_path / "f9"
    assert main(["figures", "fig9", "--seed", "3", "--out", str(out)]) == 0
    assert (out / "fig9_support.png").read_bytes()[:8] == PNG
    doc = json.loads((out / "no-dsf" / "positives.json").read_text())
    assert doc["method"] == "no-dsf" and set(doc["held"]) == {"0", "1", "2", "3"}
    again = tmp_path / "again"
    assert main(["figures", "support", str(out / "proposed"), "--out", str(again)]) == 0
    assert (again / "support.png").read_bytes()[:8] == PNG
    assert main(["figures", "fig10", "--seed", "3", "--out", str(tmp_path / "f10")]) == 0
    assert (tmp_path / "f10" / "fig10_support.png").read_bytes()[:8] == PNG
    capsys.readouterr()
    assert main(["figures", "support", str(tmp_path / "nothing")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_telemetry_in_batches_gives_the_same_records() -> None:
    # an agent sends a search cycle as one `batch` (`uavsearch.agents.outbox`): the same map
    from uavsearch.agents import telemetry as tm

    def sense(cell: list[int], z: int, seq: int) -> list[Any]:
        return tm.batch_item("sense", {"t": 1.0, "cell": cell, "z": z, "seq": seq, "pos": [0.0, 0.0]})

    ev = [
        {"src": 0, "event": "ready", "data": {}},
        {"src": 0, "event": "batch", "data": {"t": 1.0, "e": [["move", {"t": 0.5}], sense([1, 2], 1, 0)]}},
        {"src": 0, "event": "batch", "data": {"t": 2.0, "e": [sense([1, 3], 0, 1), ["junk"]]}},
        {"src": 1, "event": "batch", "data": {"t": 1.0, "e": [sense([5, 5], 1, 0)]}},
        {"src": 1, "event": "final", "data": {"dsf_records": [[0, 0], [1, 0]]}},
    ]
    assert held_from_telemetry(ev, k=3) == {0: [(0, 0, 1, 2)], 1: [(0, 0, 1, 2), (1, 0, 5, 5)], 2: []}
