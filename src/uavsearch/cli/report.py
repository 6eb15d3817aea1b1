"""Readable tables and JSON documents for results (shared by the CLI commands)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from uavsearch.cli.output import format_table
from uavsearch.sim.metrics import TrialMetrics, paired_difference, summarize

TRIAL_FIELDS = (
    "scene_seed",
    "C_first",
    "C_all",
    "success",
    "rho_rev",
    "L_team",
    "N_msg",
    "payload_values",
    "payload_bytes",
)


def experiment_document(
    method: str, panel: str, scenes: int, seed: int, trials: Sequence[TrialMetrics]
) -> dict[str, Any]:
    return {
        "method": method,
        "panel": panel,
        "scenes": scenes,
        "seed": seed,
        "summary": summarize(trials),
        "trials": [t.model_dump() for t in trials],
    }


def _ms(d: dict[str, float], fmt: str = ".3f") -> str:
    return f"{d['mean']:{fmt}} ± {d['sd']:{fmt}}"


SUMMARY_HEADER = (
    "method",
    "C_first",
    "C_all",
    "P_succ [95% CI]",
    "rho_rev",
    "L_team",
    "N_msg",
    "values",
    "bytes",
)
SUMMARY_WIDTHS = (16, 15, 15, 20, 7, 14, 13, 13, 15)


def summary_table(rows: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """Table 5 and 6 style rows: one per (label, summary)."""
    cells = []
    for label, s in rows:
        ps = s["P_succ"]
        cells.append(
            (
                label,
                _ms(s["C_first"]),
                _ms(s["C_all"]),
                f"{ps['value']:.2f} [{ps['ci95'][0]:.3f}, {ps['ci95'][1]:.3f}]",
                f"{s['rho_rev']['mean']:.3f}",
                _ms(s["L_team"], ".1f"),
                _ms(s["N_msg"], ".1f"),
                _ms(s["payload_values"], ".0f"),
                _ms(s["payload_bytes"], ".0f"),
            )
        )
    return format_table(SUMMARY_HEADER, cells, widths=SUMMARY_WIDTHS, rule=True)


TRIALS_HEADER = ("scene", "C_first", "C_all", "ok", "rho_rev", "L_team", "N_msg", "values", "bytes")
TRIALS_WIDTHS = (6, 8, 7, 3, 7, 8, 6, 7, 7)


def trials_table(trials: Sequence[TrialMetrics]) -> str:
    """One row per trial."""
    cells = [
        (
            t.scene_seed,
            f"{t.C_first:.3f}",
            f"{t.C_all:.3f}",
            "y" if t.success else "n",
            f"{t.rho_rev:.3f}",
            f"{t.L_team:.1f}",
            t.N_msg,
            t.payload_values,
            t.payload_bytes,
        )
        for t in trials
    ]
    return format_table(TRIALS_HEADER, cells, widths=TRIALS_WIDTHS, align=">" * len(TRIALS_HEADER))


def paired_table(base: str, results: Mapping[str, Sequence[TrialMetrics]]) -> str:
    """Paired differences (method - base) over matched scenes with 95% CIs."""
    ref = results[base]
    rows = []
    for name, trials in results.items():
        if name == base:
            continue
        cells = [name]
        for f in ("C_first", "C_all"):
            d = paired_difference([getattr(t, f) for t in trials], [getattr(t, f) for t in ref])
            cells.append(f"{d['mean']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]")
        rows.append(cells)
    table = format_table(("method", "dC_first", "dC_all"), rows, widths=(16, 28, 28))
    return f"paired differences against {base} (mean [95% CI])\n{table}"
