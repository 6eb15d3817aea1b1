"""`uavsearch view TARGET`: open a recording in the browser (Rerun's web viewer, on loopback)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path

from pydantic import ValidationError

from .adapter import ViewUnavailable


def recording_of(
    target: Path, out: Path | None, protocol: str = "robust", termination: str = "oracle"
) -> Path:
    """The `.rrd` to open for `target`, made first when it is not one (see `register_view`); a
    `ValueError` names what is wrong with the target."""
    from .adapter import require

    require()
    if out is not None:
        _writable(out)
    try:
        rrd = _recording_of(target, out, protocol, termination)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        where = ".".join(str(x) for x in err.get("loc", ()))
        raise ValueError(
            f"{target}: {where}: {err.get('msg', '')}" if where else f"{target}: {err.get('msg')}"
        ) from None
    except (KeyError, TypeError) as exc:
        raise ValueError(
            f"{target}: not a stress row, a corpus entry or a mission ({type(exc).__name__}: {exc})"
        ) from None
    if not rrd.exists() or rrd.stat().st_size == 0:
        raise ValueError(f"{rrd}: the recording was not written")
    with rrd.open("rb") as f:
        if f.read(3) != b"RRF":
            raise ValueError(f"{rrd}: not a Rerun recording")
    return rrd


def _writable(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise ValueError(f"--out {path}: cannot write there")


def _recording_of(target: Path, out: Path | None, protocol: str, termination: str) -> Path:
    if target.is_dir():
        rrd = out or target / "mission.rrd"
        if out is None and rrd.exists():
            return rrd
        logs = (target / "telemetry.jsonl", target / "observer" / "telemetry.jsonl")
        if not any(p.exists() for p in logs) or not (target / "scene.json").exists():
            raise ValueError(
                f"{target}: no mission.rrd, and no telemetry.jsonl and scene.json to make one of (a mission "
                "flown with --no-monitor --no-record keeps no telemetry)"
            )
        _writable(rrd)
        n = record_telemetry(target, rrd)
        if n == 0:
            raise ValueError(f"{target}/telemetry.jsonl: no telemetry events to record")
        print(f"recorded {n} telemetry events to {rrd}", file=sys.stderr)
        return rrd
    if target.suffix == ".rrd":
        if not target.exists():
            raise ValueError(f"{target}: no such file")
        return target
    if str(target).startswith("seed:"):
        return _replay_seed(str(target), protocol, termination, out or Path(f"swarm-{str(target)[5:]}.rrd"))
    if target.suffix == ".json":
        if not target.is_file():
            raise ValueError(f"{target}: no such file")
        return _replay_json(target, out or Path(target.with_suffix(".rrd").name))  # here, not beside it
    raise ValueError(
        f"{target}: give a mission folder, a .rrd recording, a stress row or a swarm corpus entry "
        "(.json), or seed:N"
    )


def _replay_seed(target: str, protocol: str, termination: str, rrd: Path) -> Path:
    """`seed:N`: the swarm's seed N (its world drawn from the seed alone), flown and recorded."""
    from ..swarm.run import fly_world, quiet
    from ..swarm.world import draw_world

    quiet()
    try:
        seed = int(target[5:])
    except ValueError:
        seed = -1
    if seed < 0:
        raise ValueError(f"{target}: seed:N with N a whole number >= 0")
    world = draw_world(seed, protocol, termination)  # type: ignore[arg-type]
    row = fly_world(world, record=rrd)
    print(f"flew swarm seed {seed} ({protocol}, {termination}): broken {row['broken'] or 'nothing'}; "
          f"recorded to {rrd}", file=sys.stderr)  # fmt: skip
    return rrd


def _replay_json(path: Path, rrd: Path) -> Path:
    """A stress row of `--runtime async` (`_replay_row`) or a swarm corpus entry (its world)."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    if isinstance(doc, dict) and isinstance(doc.get("world"), dict):
        from ..swarm.run import fly_world, quiet
        from ..swarm.world import World

        quiet()
        row = fly_world(World.model_validate(doc["world"]), record=rrd)
        print(f"flew corpus entry {path.name}: broken {row['broken'] or 'nothing'} (when found: "
              f"{doc.get('broke_when_found')}); recorded to {rrd}", file=sys.stderr)  # fmt: skip
        return rrd
    if not isinstance(doc, dict) or "runtime" not in doc:
        raise ValueError(f"{path}: neither a stress row (one line of rows.jsonl) nor a swarm corpus entry")
    return _replay_row(path, doc, rrd)


def _replay_row(path: Path, row: object, rrd: Path) -> Path:
    """A stress row of `--runtime async`, flown again in the deterministic simulation and recorded
    as its simulated monitor saw it; the replay must give the row again (else: an error)."""
    from .. import stress

    if not isinstance(row, dict) or row.get("runtime") != "async":
        raise ValueError(f"{path}: not a stress row of --runtime async (zenoh rows are measurements)")
    spec = stress.RowSpec.model_validate({**row, "profile": row.get("profile_source", row.get("profile"))})
    new = stress.run_row(spec, record=rrd)
    a, b = (json.loads(json.dumps(stress.comparable(r))) for r in (row, new))
    differ = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    if differ:
        raise ValueError(f"{path}: the replay differs from the row in {differ}")
    print(f"replayed {path} (identical) and recorded it to {rrd}", file=sys.stderr)
    return rrd


def record_telemetry(out: Path, rrd: Path, url: str | None = None) -> int:
    """Record the mission in `out` (its `scene.json`, `telemetry.jsonl` (or its passive observer's,
    `observer/telemetry.jsonl`) and, when there, `chaos.json` and `mission.json`) to `rrd`; returns
    how many events went in."""
    from uavsearch.sim.scenes import Scene

    from .. import telemetry as tm
    from ..config import mission_params
    from ..mission_file import load_mission_file
    from ..monitor.replay import telemetry_lines
    from .adapter import Canvas
    from .recorder import MissionRecorder

    scene = Scene.load(out / "scene.json")
    params_json = None
    mission = out / "mission.json"
    if mission.exists():
        params_json = load_mission_file(mission).params_json()
    params = mission_params(scene, params_json)
    log = out / "telemetry.jsonl"
    if not log.exists():  # a mission with no monitor: its passive observer's
        log = out / "observer" / "telemetry.jsonl"
    lines = [ln for ln in telemetry_lines(log) if ln is not None]
    events: list[tuple[float, int, int, tm.TelemetryEvent]] = []
    bad: Counter[str] = Counter()
    for ln in lines:  # (a batch is its events, in order)
        for _, ev in tm.decode_events(ln["event"], ln["data"], bad, ln["src"]):
            events.append((float(ev.t), len(events), int(ln["src"]), ev))
    events.sort(key=lambda e: (e[0], e[1]))
    rec = MissionRecorder(Canvas(out.name, rrd, url), scene, params, len(scene.starts))
    try:
        chaos = json.loads((out / "chaos.json").read_text()) if (out / "chaos.json").exists() else []
    except ValueError:
        chaos = []
    for f in chaos if isinstance(chaos, list) else []:
        at = f.get("at_s") if isinstance(f, dict) else None
        if isinstance(at, (int, float)):
            rec.fault(float(at), f"{f.get('kind', 'fault')} of {f.get('who', '?')}")
    for _, _, src, ev in events:
        rec.event(src, ev)
    rec.close()
    return len(events)


def cmd_view(args: argparse.Namespace) -> int:
    from .adapter import stream_file
    from .serve import keep_up, start_view

    if args.seconds is not None and args.seconds < 0:
        print(f"uavsearch view: --for {args.seconds:g}: give SECONDS >= 0", file=sys.stderr)
        return 2
    try:
        rrd = recording_of(args.target, args.out, args.protocol, args.termination)
    except (ViewUnavailable, ValueError) as exc:
        print(f"uavsearch view: {exc}", file=sys.stderr)
        return 2
    if args.no_serve:
        print(rrd)
        return 0
    server = start_view("view")
    if server is None:
        return 2
    try:
        stream_file(rrd, server.grpc_url, name=rrd.stem)
        keep_up(server, args.seconds)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # the server went away, or refused the file
        print(f"uavsearch view: could not send {rrd} to the viewer: {exc}", file=sys.stderr)
        return 1
    finally:
        server.stop()
    return 0


def register_view(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "view",
        help="watch a mission, a stress row or a recording in the browser (Rerun, uavsearch[view])",
        description="Open a recording in Rerun's web viewer, served on 127.0.0.1 (the URL is printed). "
        "TARGET is a .rrd file; a mission folder (its mission.rrd, or one recorded from its "
        "telemetry.jsonl); a stress row ROW.json of --runtime async, flown again in the "
        "deterministic simulation and recorded as its monitor saw it (the replay must match the row); "
        "a swarm corpus entry (.json); or seed:N, the swarm's seed N (with --protocol, --termination). "
        "Needs pip install 'uavsearch[view]' (exit 2 without it). docs/view.md",
        epilog="Examples: uavsearch view out/demo   uavsearch view seed:94 --termination local   "
        "uavsearch view tests/agents/swarm_corpus/robust-local-94.json",
    )
    p.add_argument("target", type=Path, metavar="TARGET", help="FILE.rrd, a mission folder or ROW.json")
    p.add_argument("--out", type=Path, metavar="FILE.rrd", help="where to write the recording it makes")
    p.add_argument(
        "--for", dest="seconds", type=float, metavar="SECONDS", help="serve this long (default: until Ctrl-C)"
    )
    p.add_argument("--no-serve", action="store_true", help="only make the recording and print its path")
    p.add_argument("--protocol", choices=("robust", "paper"), default="robust", help="seed:N: the protocol")
    p.add_argument(
        "--termination", choices=("oracle", "local"), default="oracle", help="seed:N: the stopping rule"
    )
    p.set_defaults(func=cmd_view)
