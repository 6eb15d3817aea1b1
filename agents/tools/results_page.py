"""Write `docs/results.md` from the outputs of `make results` (see the Makefile for the commands).

`python -m uavsearch.agents.tools.results_page RESULTS_DIR PAGE`: RESULTS_DIR holds `stress/`,
`sweep/` and `zenoh/` (each a `uavsearch stress --out` folder), `swarm/` (`uavsearch swarm
--out`), `fidelity.json`
(`uavsearch fidelity --json`), and `sensitivity/` and `scalability/` (each a `uavsearch study --out`
folder: Tables 7 and 8); the page gets their tables, the robust protocol's payload overhead,
the figures (copied next to the page) and the time each command took.
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uavsearch.cli.output import format_table

from ..stress import summary_table
from .fidelity import summary_table as fidelity_table

COMMANDS = {
    "compare": "uavsearch compare --panel both --scenes 50 --methods all --seed 1 --out out/results/compare",
    "stress": "uavsearch stress --runtime async --profiles "
    "ideal,lossy-10,lossy-30,bursty,laggy,partition,radio "
    "--protocols paper,robust --scenes 100 --seed 9 --out out/results/stress",
    "sweep": "uavsearch stress --runtime async --loss-sweep 0:0.5:0.1 --protocols paper,robust --scenes 30 "
    "--seed 9 --out out/results/sweep",
    "fidelity": "uavsearch fidelity --panel A --scenes 50 --zenoh-scenes 10 --seed 1 "
    "--json out/results/fidelity.json",
    "zenoh": "uavsearch stress --runtime zenoh --profiles lossy-30,bursty --protocols paper,robust "
    "--scenes 3 --seed 9 --out out/results/zenoh",
    "swarm": "uavsearch swarm --seeds 1000 --protocols robust,paper --out out/results/swarm",
    "termination": "uavsearch stress --runtime async --profiles ideal,lossy-10,lossy-30,bursty,"
    "gilbert-elliott,laggy,constant-30ms,corrupt,partition,radio --protocols robust --scenes 100 --seed 9 "
    "--termination both --out out/results/termination",
    "ablation": "uavsearch study ablation --reps 50 --seed 1 --out out/results/ablation",
    "sensitivity": "uavsearch study sensitivity --reps 20 --seed 1 --workers 2 --out out/results/sensitivity",
    "scalability": "uavsearch study scalability --reps 20 --seed 1 --workers 2 --out out/results/scalability",
}


def _load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def payload_ratios(rows: Sequence[dict[str, Any]]) -> list[tuple[str, int, float, float]]:
    """Per profile: (profile, matched scenes, robust/paper of the summed bytes, mean per-scene ratio)."""
    paper = {(r["profile"], r["scene_seed"]): r for r in rows if r["protocol"] == "paper"}
    out: dict[str, list[tuple[int, int]]] = {}
    for r in rows:
        base = paper.get((r["profile"], r["scene_seed"]))
        if r["protocol"] == "robust" and base is not None:
            out.setdefault(r["profile"], []).append((int(r["payload_bytes"]), int(base["payload_bytes"])))
    return [
        (
            prof,
            len(pairs),
            sum(a for a, _ in pairs) / max(1, sum(b for _, b in pairs)),
            sum(a / b for a, b in pairs if b) / max(1, sum(1 for _, b in pairs if b)),
        )
        for prof, pairs in out.items()
    ]


def degradation(rows: Sequence[dict[str, Any]], protocol: str) -> list[tuple[str, int, str, str, str]]:
    """Per profile, `protocol`'s rows against its own `ideal` rows on the same scenes: paired mean
    change of C_first and C_all with 95% CIs, and the change in success rate."""
    from uavsearch.sim.metrics import paired_difference

    ideal = {r["scene_seed"]: r for r in rows if r["protocol"] == protocol and r["profile"] == "ideal"}
    out = []
    for prof in dict.fromkeys(r["profile"] for r in rows):
        if prof == "ideal":
            continue
        pairs = [
            (r, ideal[r["scene_seed"]])
            for r in rows
            if r["protocol"] == protocol and r["profile"] == prof and r["scene_seed"] in ideal
        ]
        if len(pairs) < 2:
            continue
        cells = []
        for f in ("C_first", "C_all"):
            d = paired_difference([a[f] for a, _ in pairs], [b[f] for _, b in pairs])
            cells.append(f"{d['mean']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]")
        ds = sum(bool(a["success"]) - bool(b["success"]) for a, b in pairs) / len(pairs)
        out.append((prof, len(pairs), cells[0], cells[1], f"{ds:+.2f}"))
    return out


def _degradation_section(rows: Sequence[dict[str, Any]]) -> list[str]:
    header = ("profile", "scenes", "dC_first vs ideal", "dC_all vs ideal", "dP_succ")
    out = ["### Degradation against the same protocol under `ideal` (paired by scene, 95% CIs)", ""]
    for proto in ("paper", "robust"):
        rows_p = degradation(rows, proto)
        if rows_p:
            out += [f"{proto}:", "", "```", format_table(header, rows_p), "```", ""]
    return out


def _invariant_verdict(summary: Sequence[dict[str, Any]]) -> list[str]:
    lines = []
    for s in summary:
        if s["protocol"] != "robust":
            continue
        ok = (
            s["double_owned_max"] == 0
            and s["runs_orphaned"] == 0
            and (s["dsf_consistency_min"] is None or s["dsf_consistency_min"] == 1.0)
        )
        lines.append(
            f"- robust / {s['profile']}: {'all' if ok else 'NOT all'} {s['runs']} runs with "
            f"double_owned_max = 0, orphan_cells_end = 0 and dsf_consistency = 1.0"
            + (
                ""
                if ok
                else f" (double {s['double_owned_max']}, orphaned runs {s['runs_orphaned']}, "
                f"consistency min {s['dsf_consistency_min']})"
            )  # fmt: skip
        )
    return lines


def _stress_section(doc: dict[str, Any], folder: Path, figs: Path) -> list[str]:
    out = [
        "## The paper's protocol against the robust one (async simulation, 100 panel A scenes)",
        "",
        f"`{COMMANDS['stress']}` — {len(doc['rows'])} missions in {doc['wall_s']} s on this 2-core machine.",
        "",
        "```",
        summary_table(doc["summary"]),
        "```",
        "",
        *_invariant_verdict(doc["summary"]),
        "",
        "Under `radio` messages beyond d_com never arrive: a record offered to a peer that flew out of",
        "range before the delivery was acknowledged cannot be completed until they meet again, which",
        "may be after the quiescence. The robust DSF's guarantee covers peers that stay connected long",
        "enough; those do not, so `dsf_consistency` can stay below 1 there (hand-offs still never",
        "orphan or double-own a cell).",
        "",
        "![invariants](figures/invariants.png)",
        "",
        "### The robust protocol's payload overhead (same scenes, same fault streams)",
        "",
    ]
    _copy(folder / "invariants.png", figs / "invariants.png")
    rows = [
        (p, n, f"{a:.2f}x", f"{b:.2f}x") for p, n, a, b in payload_ratios(doc["rows"])
    ]  # fmt: skip
    out += [
        "```",
        format_table(("profile", "scenes", "bytes robust/paper (sums)", "mean per scene"), rows),
        "```",
        "",
        *_degradation_section(doc["rows"]),
    ]
    return out


def _sweep_section(doc: dict[str, Any], folder: Path, figs: Path) -> list[str]:
    _copy(folder / "c_all_vs_loss.png", figs / "c_all_vs_loss.png")
    return [
        "## C_all and orphaned cells against Bernoulli loss, 0 to 50%",
        "",
        f"`{COMMANDS['sweep']}` — {len(doc['rows'])} missions in {doc['wall_s']} s.",
        "",
        "```",
        summary_table(doc["summary"]),
        "```",
        "",
        "![C_all against loss](figures/c_all_vs_loss.png)",
    ]


def _fidelity_section(doc: dict[str, Any]) -> list[str]:
    return [
        "## Three runtimes on the same scenes under `ideal` (paper's protocol)",
        "",
        f"`{COMMANDS['fidelity']}` — {doc.get('wall_s', '?')} s.",
        "",
        "```",
        fidelity_table(doc["summary"]),
        "```",
        "",
        "How to read it. `async` is the agents' own code; `async, instant flights` is the same with",
        "flights that take no time, as in a lockstep cycle (all UAVs reach their waypoints before anyone",
        "senses again). The part of the async-lockstep gap that the instant-flight row removes is",
        "asynchrony itself: while one UAV flies a long leg the others keep sensing, so the order of",
        "sensing actions — which decides C_first and C_all — is not the lockstep order. What remains",
        "with instant flights is the order of events within a cycle (a UAV plans as soon as its own",
        "detection phase ends, not after a team-wide DSF barrier). The runtime artefact the issue named",
        "(no re-planning when a record arrives during a flight) is fixed: a new record that changes",
        "the plan ends the flight early (`agent.fly`).",
    ]


def _swarm_section(doc: dict[str, Any], folder: Path, figs: Path) -> list[str]:
    """`uavsearch swarm`: seeded worlds of random faults, invariants per phase (docs/swarm.md)."""
    from ..swarm.campaign import summary_table as swarm_table

    for name in ("convergence_vs_loss.png", "convergence_vs_partition.png"):
        _copy(folder / name, figs / f"swarm_{name}")
    robust = doc["summary"].get("robust", {})
    return [
        "## Seeded worlds: random fault distributions, process faults and a liveness phase",
        "",
        f"`{COMMANDS['swarm']}` — {doc['seeds']} seeds from {doc['from']} for "
        f"{', '.join(doc['protocols'])} in {doc['wall_s']} s on this 2-core machine. Each seed draws a",
        "scene, a fault distribution, process faults, maybe an outsider and a heal time; safety is",
        "checked on every event, liveness from the heal within the bound (docs/swarm.md). The robust",
        f"protocol broke an invariant in {robust.get('broken_seeds', '-')} of {robust.get('seeds', '-')}",
        "seeds; the paper protocol's failures on the same seeds show that the checks bite. `early_stop`",
        "and `never_stopped` judge a team that ends its own missions (`--termination local`, docs/swarm.md):",
        "under the paper's rule, which this campaign flies, the monitor stops every mission and they cannot",
        "break.",
        "",
        swarm_table(doc["summary"]),
        "![convergence against loss](figures/swarm_convergence_vs_loss.png)",
        "![convergence against partition length](figures/swarm_convergence_vs_partition.png)",
    ]


def _termination_section(doc: dict[str, Any]) -> list[str]:
    """`stress --termination both`: the cost of the team's own stopping rule against the paper's,
    paired on the same scenes and fault streams, and how late each UAV learnt (docs/termination.md)."""
    from ..stress import rule_cost_table, termination_table

    return [
        "## A team that ends its own mission: the local rule against the paper's oracle T_end",
        "",
        f"`{COMMANDS['termination']}` — {len(doc['rows'])} missions in {doc['wall_s']} s on this 2-core "
        "machine. Every row flies twice, once under each rule, on the same scene and fault streams;",
        "C_first, C_all and P_succ are measured up to the paper's T_end under `oracle` and up to the",
        "team's own stop under `local`. The difference is local - oracle with the paired t-test's 95%",
        "CI. The lag is each UAV's stop - the oracle T_end, pooled over the 100 missions of a row.",
        "",
        "```",
        rule_cost_table(doc["local_rule_cost"]).strip(),
        "",
        termination_table(doc["summary"]).strip(),
        "```",
        "",
        "Payload under both rules (`bytes`: the brain messages' msgpack bytes per mission) is in the",
        "summary tables of `out/results/termination/summary.md`: the gossip's cost (docs/termination.md).",
    ]


def _ablation_section(doc: dict[str, Any]) -> list[str]:
    """`study ablation`: where our Proposed, Static Voronoi and Table 7 rows 5 and 8 differ from the
    paper's, against every reading of the text tested (the reading itself: docs/ablation.md)."""
    from uavsearch.sim.ablation import ablation_md

    return [
        "## Where we differ from the paper, and why",
        "",
        f"`{COMMANDS['ablation']}`: every reading of the text where the paper is silent, paired against",
        "today's defaults on the same scenes and sensor outcomes. What each one reads, and what the",
        "figures say, is in [ablation.md](ablation.md#what-the-results-say). In short:",
        "",
        "- **Proposed's C_all (both panels): no tested choice accounts for the gap.** The largest is",
        "  `discovery_check=cycle` (a sixth of it); Static Voronoi and No-DSF sit below the paper on the",
        "  same scenes too, which points to something the region methods share (the scene generators).",
        "- **Static Voronoi's flooded values (558 against the paper's 931, a gap of +373):**",
        "  `dsf_innovation=per_neighbour` with 6-value records accounts for them: +425 [+325, +524]",
        "  against today on the same scenes (paired), the gap inside. It also moves Proposed's panel B",
        "  payload beyond its interval, so it fits one row by breaking another and is not the default;",
        "  `since_session` (+85 [+59, +110]) keeps Proposed's but stays short.",
        "- **Table 7 rows 5 and 8: no tested choice accounts for them**; the undefined repetition design",
        "  (which scene is fixed) moves them far more.",
        "",
        ablation_md(doc).strip(),
    ]


def _zenoh_section(doc: dict[str, Any]) -> list[str]:
    rows = [
        (r["profile"], r["protocol"], r["scene_seed"], r["double_owned_max"], r["orphan_cells_end"],
         _f(r["dsf_consistency"]), _f(r["C_all"]), r["N_msg"], r["payload_bytes"], _f(r["wall_s"], 1))
        for r in doc["rows"]
    ]  # fmt: skip
    header = (
        "profile",
        "protocol",
        "scene",
        "double",
        "orphans",
        "dsf_cons",
        "C_all",
        "N_msg",
        "bytes",
        "wall s",
    )
    return [
        "## Real agent processes over Zenoh through the shim (speed x50)",
        "",
        f"`{COMMANDS['zenoh']}` — {len(doc['rows'])} missions in {doc['wall_s']} s.",
        "",
        "```",
        format_table(header, rows),
        "```",
    ]


# why ours differs from the paper, per method (written from the committed run; see the README's
# "choices" for each adaptation)
EXPLANATIONS: dict[str, str] = {
    "proposed": "Our C_all is lower on both panels; no tested reading of the text accounts for it "
    "([ablation.md](ablation.md#what-the-results-say), and the section 'Where we differ from the paper, "
    "and why'). N_msg and payload values "
    "match the paper, bytes do not because msgpack packs a 7-value record into about 20 bytes where the "
    "paper counts 8 per value.",
    "static-voronoi": "It runs the Proposed code with adaptation off; it floods fewer values than the "
    "paper's (558 against 931 per trial). The DSF innovation rule moves them: `per_neighbour` with 6-value "
    "records fits 931, but moves Proposed's payload beyond its interval ([ablation.md](ablation.md)).",
    "no-dsf": "Slightly shorter flights, as for Proposed; bytes are msgpack (see Proposed).",
    "global-greedy": "Ours is far stronger than the paper's: each UAV runs the Proposed planner over the "
    "whole grid on its own belief, all four converge on the same high-belief area (rho_rev 0.59), and "
    "unique-cell coverage does not charge for a look at a cell another UAV saw; the longer flights are "
    "the same crowding. The paper's one sentence leaves the candidate set, horizon and sensing rule "
    "open; we did not weaken it.",
    "lawnmower": "Our sweep is sparser than the paper's seems to be (about 410 cells flown against 1028): "
    "lanes 4 cells apart and waypoints that show nothing new skipped, so it overlaps little across region "
    "borders (rho_rev 0.13 against 0.41) and finds targets at lower coverage; the paper gives no lane "
    "spacing or pattern.",
    "random-waypoint": "Our waypoints are drawn among the cells this UAV has not inspected, so every leg "
    "sees new ground: more cross-UAV revisits (0.52 against 0.40) and, on panel A, more successes; the "
    "paper leaves 'admissible' undefined.",
    "hollinger": "More revisits than the paper's (0.34 against 0.23): each UAV senses every visible cell "
    "it has not inspected itself, and the fused map steers its planning but does not stop it sensing a "
    "cell another UAV saw. More messages: the map goes to every neighbour within d_com every step. In "
    "values it sends 105x Proposed (paper 90x); in bytes more, as msgpack floats take 9 bytes.",
    "hou": "Fewer, larger messages than the paper's (552 at about 28 values against 981 at 17): ours "
    "carry the whole claim table and done set once per step to each neighbour, so the values per trial "
    "are close (15,305 against 16,760; 5.4x Proposed, paper 6.1x) while bytes are lower; one-cell steps "
    "under the 45 degree limit fly a little further. On panel A it finds all targets at lower coverage "
    "than the paper's (C_all 0.185 against 0.225).",
}


def _compare_section(doc: dict[str, Any]) -> list[str]:
    """Tables 5 and 6 of all eight methods beside the paper's rows, and where ours differs."""
    from uavsearch.cli.compare import beyond_ci, table5_md, table6_md
    from uavsearch.methods import get_method

    n = sum(len(p["methods"]) * p["scenes"] for p in doc["panels"].values())
    out = [
        "## The paper's comparison: all eight methods (Tables 5 and 6)",
        "",
        f"`{COMMANDS['compare']}` — {n} lockstep trials in {doc['wall_s']} s on this 2-core machine "
        f"(every core). Each method runs on the same scenes and the same potential sensor outcomes; the "
        f"paper's row is under each of ours. Paired differences against `{doc['baseline']}` (t-test) "
        "for every metric are in `out/results/compare/paired.md`, every trial in `trials.csv`.",
        "",
    ]
    for md in (table5_md(doc), table6_md(doc)):
        out += ["#" + line if line.startswith("#") else line for line in md.splitlines()]
        out.append("")
    out += ["### Where ours differs from the paper beyond our 95% CI, and why", ""]
    for m, notes in beyond_ci(doc).items():
        what = "; ".join(notes) if notes else "nothing"
        why = EXPLANATIONS.get(m, "")
        out.append(f"- **{get_method(m).paper_name}**: {what}.{' ' + why if why else ''}")
    return out


def _study_section(doc: dict[str, Any], name: str) -> list[str]:
    """Table 7 or 8 beside the paper's, the time it took, and a sentence on every row where a figure
    of the paper lies outside our 95% CI (generated from the data; see `difference_sentences`)."""
    from uavsearch.sim.studies import difference_sentences, study_table_md

    n_rows = len(doc["rows"])
    where = f"{doc['workers']} worker processes" if "workers" in doc else f"the Dask cluster {doc['cluster']}"
    out = [
        f"## The paper's Table {doc['table']} ({name}, Proposed only)",
        "",
        f"`{COMMANDS[name]}` — {n_rows} rows x {doc['reps']} repetitions ({doc['distinct_trials']} distinct "
        f"{doc['runtime']} trials) in {doc['wall_s']} s on {where}. Every trial is in "
        f"`out/results/{name}/trials.csv`.",
        "",
    ]
    out += study_table_md(doc, heading="###").splitlines()
    out += ["", f"### Rows of Table {doc['table']} that differ from the paper beyond our 95% CI", ""]
    sentences = difference_sentences(doc)
    out += [f"- {s}" for s in sentences] or ["- none: every figure of the paper lies inside our 95% CI."]
    return out


def _f(v: Any, digits: int = 3) -> str:
    return "-" if v is None else f"{float(v):.{digits}f}"


def _copy(src: Path, dst: Path) -> None:
    if src.is_file():
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)


def write_page(results: Path, page: Path) -> Path:
    figs = page.parent / "figures"
    parts = [
        "# Results: the paper's comparison and secondary studies (Tables 7, 8), and the runtime under faults",
        "",
        "Regenerated by `make results` (the commands below, in this order); each section says what it",
        "ran and how long it took. Invariants are judged as",
        "[the choices](choices.md#async-runtime-and-stress) say: double ownership",
        "over the whole run, orphaned cells and DSF consistency after the 30-mission-second quiescence",
        "that follows T_end. Rows are replayable: `uavsearch stress --replay ROW.json` with a line of",
        "`rows.jsonl`.",
        "",
    ]
    sections = (
        ("compare", _compare_section, results / "compare" / "compare.json"),
        (
            "stress",
            lambda d: _stress_section(d, results / "stress", figs),
            results / "stress" / "stress.json",
        ),
        ("sweep", lambda d: _sweep_section(d, results / "sweep", figs), results / "sweep" / "stress.json"),
        ("fidelity", _fidelity_section, results / "fidelity.json"),
        ("zenoh", _zenoh_section, results / "zenoh" / "stress.json"),
        ("swarm", lambda d: _swarm_section(d, results / "swarm", figs), results / "swarm" / "summary.json"),
        ("termination", _termination_section, results / "termination" / "stress.json"),
        ("ablation", _ablation_section, results / "ablation" / "ablation.json"),
        (
            "sensitivity",
            lambda d: _study_section(d, "sensitivity"),
            results / "sensitivity" / "study.json",
        ),
        (
            "scalability",
            lambda d: _study_section(d, "scalability"),
            results / "scalability" / "study.json",
        ),
    )
    for name, render, path in sections:
        doc = _load(path)
        parts += render(doc) if doc is not None else [f"## {name}", "", f"(not run: `{COMMANDS[name]}`)"]
        parts.append("")
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text("\n".join(parts), encoding="utf-8")
    return page


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m uavsearch.agents.tools.results_page RESULTS_DIR PAGE")
    print(write_page(Path(sys.argv[1]), Path(sys.argv[2])))
