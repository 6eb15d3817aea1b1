"""Readable tables and JSON documents for results (shared by the CLI commands)."""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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


def write_json(doc: Any, dest: str) -> None:
    text = json.dumps(doc, indent=1, default=str)
    if dest == "-":
        sys.stdout.write(text + "\n")
    else:
        Path(dest).parent.mkdir(parents=True, exist_ok=True)
        Path(dest).write_text(text + "\n")


def _ms(d: dict[str, float], fmt: str = ".3f") -> str:
    return f"{d['mean']:{fmt}} ± {d['sd']:{fmt}}"


def summary_table(rows: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """Table 5 and 6 style rows: one per (label, summary)."""
    head = (
        f"{'method':<16} {'C_first':>15} {'C_all':>15} {'P_succ [95% CI]':>20} {'rho_rev':>7} "
        f"{'L_team':>14} {'N_msg':>13} {'values':>13} {'bytes':>15}"
    )
    lines = [head, "-" * len(head)]
    for label, s in rows:
        ps = s["P_succ"]
        succ = f"{ps['value']:.2f} [{ps['ci95'][0]:.3f}, {ps['ci95'][1]:.3f}]"
        lines.append(
            f"{label:<16} {_ms(s['C_first']):>15} {_ms(s['C_all']):>15} {succ:>20} {s['rho_rev']['mean']:>7.3f} "
            f"{_ms(s['L_team'], '.1f'):>14} {_ms(s['N_msg'], '.1f'):>13} {_ms(s['payload_values'], '.0f'):>13} "
            f"{_ms(s['payload_bytes'], '.0f'):>15}"
        )
    return "\n".join(lines)


def trials_table(trials: Sequence[TrialMetrics]) -> str:
    head = f"{'scene':>6} {'C_first':>8} {'C_all':>7} {'ok':>3} {'rho_rev':>7} {'L_team':>8} {'N_msg':>6} {'values':>7} {'bytes':>7}"
    lines = [head]
    for t in trials:
        lines.append(
            f"{t.scene_seed:>6} {t.C_first:>8.3f} {t.C_all:>7.3f} {'y' if t.success else 'n':>3} {t.rho_rev:>7.3f}"
            f" {t.L_team:>8.1f} {t.N_msg:>6} {t.payload_values:>7} {t.payload_bytes:>7}"
        )
    return "\n".join(lines)


def paired_table(base: str, results: Mapping[str, Sequence[TrialMetrics]]) -> str:
    """Paired differences (method - base) over matched scenes with 95% CIs."""
    lines = [
        f"paired differences against {base} (mean [95% CI])",
        f"{'method':<16} {'dC_first':>28} {'dC_all':>28}",
    ]
    ref = results[base]
    for name, trials in results.items():
        if name == base:
            continue
        cells = []
        for f in ("C_first", "C_all"):
            d = paired_difference([getattr(t, f) for t in trials], [getattr(t, f) for t in ref])
            cells.append(f"{d['mean']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]")
        lines.append(f"{name:<16} {cells[0]:>28} {cells[1]:>28}")
    return "\n".join(lines)
