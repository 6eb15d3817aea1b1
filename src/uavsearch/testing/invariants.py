"""Assertions of the invariants the robust protocols keep, on a mission's metrics document.

Each helper takes a `MissionResult` or a plain mapping (a metrics document as `uavsearch mission
--json` writes it, or a row of `uavsearch stress`) and raises AssertionError naming the mission, the
invariant and the figures that break it. The figures are the monitor's (`uavsearch.agents.monitor`):

- `double_owned_max`: the most cells owned by two or more UAVs at once over the whole mission;
- `orphan_cells_end`: cells owned by no surviving UAV in the final regions;
- `dsf_consistency`: of the (UAV, positive record) pairs that could be held at the end (the UAV
  sensed the record or a DSF message carrying it was sent to it), the share actually held;
  None for a method without DSF.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from uavsearch.testing.results import MissionResult

_LABEL_KEYS = ("runtime", "method", "profile", "protocol", "scene_seed", "run_seed")

Result = MissionResult | Mapping[str, Any]


def _doc_and_label(result: Result) -> tuple[Mapping[str, Any], str]:
    if isinstance(result, MissionResult):
        return result.doc, result.label
    named = " ".join(f"{k}={result[k]}" for k in _LABEL_KEYS if result.get(k) is not None)
    return result, f"mission {named}" if named else "mission (no method, profile or seeds in it)"


def _fail(label: str, invariant: str, figures: str) -> AssertionError:
    return AssertionError(f"{label}: {invariant} violated: {figures}")


def _figure(doc: Mapping[str, Any], label: str, key: str, invariant: str) -> Any:
    if key not in doc:
        raise _fail(label, invariant, f"the document has no {key!r} (is it a mission's metrics?)")
    return doc[key]


def assert_no_double_ownership(result: Result) -> None:
    """No cell was ever owned by two UAVs at once (`double_owned_max` == 0)."""
    doc, label = _doc_and_label(result)
    inv = "no double ownership"
    n = _figure(doc, label, "double_owned_max", inv)
    if n is None or n != 0:
        raise _fail(label, inv, f"double_owned_max={n} (cells owned by two or more UAVs at once; must be 0)")


def assert_no_orphaned_cells(result: Result) -> None:
    """Every cell has a surviving owner in the final regions (`orphan_cells_end` == 0)."""
    doc, label = _doc_and_label(result)
    inv = "no orphaned cell"
    n = _figure(doc, label, "orphan_cells_end", inv)
    if n is None or n != 0:
        failed = doc.get("orphan_cells_of_failed_agents")
        of_failed = "" if failed is None else f", {failed} of them a failed agent's"
        raise _fail(
            label, inv, f"orphan_cells_end={n} (cells without a surviving owner{of_failed}; must be 0)"
        )


def assert_dsf_consistent(result: Result, minimum: float = 1.0) -> None:
    """Every positive record offered to a UAV by the flood is held by it at the end
    (`dsf_consistency` >= `minimum`, 1.0 by default). A method without DSF passes (None); a method
    with DSF whose document has no consistency (no UAV's final report) fails."""
    doc, label = _doc_and_label(result)
    inv = "DSF consistency"
    value = _figure(doc, label, "dsf_consistency", inv)
    if value is None:
        if _has_dsf(doc):
            detail = doc.get("dsf_detail") or {}
            raise _fail(label, inv, f"dsf_consistency=None with DSF ({detail.get('holders')} final reports)")
        return
    if value < minimum:
        detail = doc.get("dsf_detail") or {}
        pairs = f"{detail.get('held_pairs')} of {detail.get('could_pairs')} (UAV, record) pairs held"
        raise _fail(label, inv, f"dsf_consistency={value:.4f} < {minimum} ({pairs})")


def _has_dsf(doc: Mapping[str, Any]) -> bool:
    from uavsearch.methods import get_method

    name = doc.get("method")
    try:
        return name is None or get_method(str(name)).dsf
    except ValueError:
        return True  # an unknown method: its document should have said


def assert_completed(result: Result) -> None:
    """The mission ended normally: no `failure`, and (a Zenoh mission) the launcher's exit code 0."""
    doc, label = _doc_and_label(result)
    failure = doc.get("failure")
    if failure:
        raise _fail(label, "completion", f"failure={failure!r} (end: {doc.get('end_reason')})")
    if isinstance(result, MissionResult) and result.exit_code != 0:
        raise _fail(label, "completion", f"exit code {result.exit_code} (end: {doc.get('end_reason')})")


def assert_invariants(result: Result, *, dsf_minimum: float = 1.0, completed: bool = True) -> None:
    """No double ownership, no orphaned cell, DSF consistency >= `dsf_minimum`, and (`completed`)
    a mission that ended normally. One AssertionError names every invariant broken."""
    checks: list[Callable[[], None]] = [
        lambda: assert_no_double_ownership(result),
        lambda: assert_no_orphaned_cells(result),
        lambda: assert_dsf_consistent(result, dsf_minimum),
    ]
    if completed:
        checks.append(lambda: assert_completed(result))
    problems = []
    for check in checks:
        try:
            check()
        except AssertionError as exc:
            problems.append(str(exc))
    if problems:
        raise AssertionError("\n".join(problems))
