"""Seeing a mission (`uavsearch.agents.view`): a stress row replayed into a Rerun recording, the
recording served on loopback and drawn by the web viewer in a real (headless) browser, and the
one-line answer without Rerun."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import wait_until
from uavsearch.agents.stress import RowSpec, comparable, run_row

# the team's own stopping rule: L_team counts every leg flown (under the paper's rule it stops
# counting at T_end, and the view shows the flights after it too)
ROW = RowSpec(runtime="async", panel="A", scene_seed=3, run_seed=0, method="proposed", profile="lossy-30",
              protocol="robust", params={"termination": "local"})  # fmt: skip
CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--ignore-gpu-blocklist"]


def _missing(what: str) -> None:
    """Skip for a missing optional part, with the reason; under `make test`, which installs it
    (UAVSEARCH_VIEW_REQUIRED=1), its absence is a failure, not a skip."""
    if os.environ.get("UAVSEARCH_VIEW_REQUIRED"):
        pytest.fail(f"{what}, although make test installed it (UAVSEARCH_VIEW_REQUIRED)")
    pytest.skip(what)


def _rerun() -> None:
    from uavsearch.agents.view.adapter import ViewUnavailable, require

    try:
        require()
    except ViewUnavailable as exc:
        _missing(f"{exc} (make test installs it)")


def _last_paths(rrd: Path) -> dict[str, list[list[float]]]:
    """Each UAV's trajectory as the recording last logged it (the latest mission time, and the
    latest row at that time), read back with Rerun's own reader."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    best: dict[str, tuple[int, bytes, list[list[float]]]] = {}
    for ch in RrdReader(str(rrd)).stream():
        if ch.is_static or not re.match(r"^/map/uav\d+/path$", ch.entity_path):
            continue
        rb = ch.to_record_batch()
        if "mission" not in rb.schema.names or "LineStrips2D:strips" not in rb.schema.names:
            continue
        times = rb.column("mission").cast(pa.int64()).to_pylist()
        rows = rb.column("rerun.controls.RowId").to_pylist()
        strips = rb.column("LineStrips2D:strips")
        for i, (t, r) in enumerate(zip(times, rows, strict=True)):
            if t is None or not strips[i].is_valid:
                continue
            if ch.entity_path not in best or (t, r) > best[ch.entity_path][:2]:
                best[ch.entity_path] = (t, r, strips[i].as_py()[0])
    return {e: v[2] for e, v in best.items()}


def _texts(rrd: Path, entity: str) -> list[str]:
    """Every text logged to `entity`, read back with Rerun's own reader."""
    from rerun.chunk import RrdReader

    out: list[str] = []
    for ch in RrdReader(str(rrd)).stream():
        if ch.entity_path == entity:
            for v in ch.to_record_batch().column("TextLog:text").to_pylist():
                out += [str(x) for x in (v or [])]
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    """A stress row flown in the simulation and recorded as its monitor saw it."""
    _rerun()
    out = tmp_path_factory.mktemp("view")
    row = run_row(ROW, record=out / "row.rrd")
    (out / "row.json").write_text(json.dumps(row))
    return out, row


@pytest.mark.timeout(120)
def test_a_stress_row_replays_into_a_recording_and_the_row_is_unchanged(
    recorded: tuple[Path, dict[str, object]],
) -> None:
    out, row = recorded
    assert comparable(run_row(ROW)) == comparable(row)  # recording changes nothing of the mission
    rrd = out / "row.rrd"
    assert rrd.stat().st_size > 50_000
    paths = _last_paths(rrd)  # read back from the file: the trajectories as last recorded
    assert sorted(paths) == [f"/map/uav{u}/path" for u in range(4)]
    flown = sum(float(np.linalg.norm(np.diff(np.asarray(s), axis=0), axis=1).sum()) for s in paths.values())
    assert flown == pytest.approx(row["L_team"], rel=1e-6), (
        flown,
        row["L_team"],
    )  # telemetry rounds positions
    # lossy-30 drops region messages: each one dropped is in the protocol log, named
    dropped = [t for t in _texts(rrd, "/log/protocol") if "DROPPED by the shim" in t]
    assert dropped and all(
        re.match(r"UAV \d -> UAV \d: region (request|grant) \(\d+ cells\)", t) for t in dropped
    )
    verify = subprocess.run(
        [str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(rrd)],
        capture_output=True, text=True, timeout=60, env={**os.environ, "CI": "1"},
    )  # fmt: skip
    assert verify.returncode == 0 and "without error" in verify.stdout + verify.stderr, verify.stderr
    # `uavsearch view ROW.json --no-serve` flies it again: the same row, a new recording
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "view", str(out / "row.json"), "--no-serve", "--out",
         str(out / "again.rrd")], capture_output=True, text=True, timeout=90,
    )  # fmt: skip
    assert r.returncode == 0 and "(identical)" in r.stderr and (out / "again.rrd").stat().st_size > 50_000, (
        r.stderr
    )


@pytest.mark.timeout(120)
def test_under_the_papers_rule_the_trajectories_are_l_team_and_the_flights_after_t_end_apart(
    tmp_path: Path,
) -> None:
    # under the oracle rule L_team stops at T_end: the flights after it (until the stop reached
    # the UAV) are recorded under /after_t_end, and a leg begun before it stays whole, as L_team has it
    from rerun.chunk import RrdReader

    _rerun()
    spec = ROW.model_copy(update={"params": {}})  # ROW under the paper's rule
    rrd = tmp_path / "oracle.rrd"
    row = run_row(spec, record=rrd)
    paths = _last_paths(rrd)
    flown = sum(float(np.linalg.norm(np.diff(np.asarray(s), axis=0), axis=1).sum()) for s in paths.values())
    assert flown == pytest.approx(row["L_team"], rel=1e-6), (flown, row["L_team"])
    after = {c.entity_path for c in RrdReader(str(rrd)).stream() if "after_t_end" in c.entity_path}
    assert after, "this row flies after T_end (the stop takes time to arrive): the view must show it"


def test_without_rerun_the_view_says_what_to_install(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['rerun'] = None\n"  # as if it were not installed
        "from uavsearch.cli import main\n"
        f"sys.exit(main(['view', {str(tmp_path)!r}]))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "pip install 'uavsearch[view]'" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def _tints() -> np.ndarray:
    """The regions' colours on the map (`MissionRecorder._frame`), with no inspection over them."""
    from uavsearch.agents.view.recorder import palette

    return np.array([[int(40 + 0.45 * c) for c in color] for color in palette(4)])


def _map_pixels(png: bytes) -> int:
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    tints = _tints()
    near = np.zeros(a.shape[:2], dtype=bool)
    for t in tints:  # the pale overlay of inspected cells shifts them; count both
        for c in (t, (t * (255 - 90) + 255 * 90) // 255):
            near |= np.abs(a - c).max(axis=2) <= 12
    return int(near.sum())


@pytest.mark.timeout(240)
def test_the_browser_draws_the_recorded_map(recorded: tuple[Path, dict[str, object]], tmp_path: Path) -> None:
    """The recording served on loopback, opened in headless Chromium through Playwright: within
    150 s the viewer's canvas shows the map's region colours (not a blank or an error page), and
    the page made no request that left the machine."""
    if not os.path.exists(CHROMIUM):
        if os.geteuid() == 0 and shutil.which("apt-get"):
            subprocess.run(["apt-get", "install", "-y", "-q", "chromium"], capture_output=True, timeout=600)
        if not os.path.exists(CHROMIUM):
            pytest.skip("Debian's chromium is not installed (apt-get install chromium, as root)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("Playwright for Python is not installed (pip install 'uavsearch[browser]')")
    from uavsearch.agents.view.adapter import ViewServer, stream_file

    out, _ = recorded
    server = ViewServer(log=tmp_path / "rerun.log")
    outside: list[str] = []
    try:
        stream_file(out / "row.rrd", server.grpc_url)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
            page = browser.new_page(viewport={"width": 800, "height": 500})

            def route(r):  # type: ignore[no-untyped-def]
                url = r.request.url
                if url.startswith(("http://127.0.0.1", "data:", "blob:")):
                    return r.continue_()
                outside.append(url)
                return r.abort()

            page.context.route("**/*", route)
            page.goto(server.url, wait_until="load", timeout=60_000)
            canvas = page.locator("#the_canvas_id")
            deadline, best = time.monotonic() + 150, 0
            while time.monotonic() < deadline:
                box = canvas.bounding_box() if canvas.is_visible() else None
                if box is not None and box["width"] > 100:
                    best = max(best, _map_pixels(page.screenshot(clip=box)))
                    if best > 5000:
                        break
                time.sleep(1.0)
            page.screenshot(path=str(tmp_path / "view.png"))
            browser.close()
    finally:
        server.stop()
    assert best > 5000, (
        f"the map never showed (at most {best} map pixels); screenshot {tmp_path / 'view.png'}"
    )
    assert not outside, f"the viewer page asked for outside addresses: {outside[:5]}"


@pytest.mark.processes
@pytest.mark.timeout(150)
async def test_every_mission_with_a_monitor_records_itself(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    """With Rerun installed, a Zenoh mission writes OUT/mission.rrd (a valid recording), and its agents
    send their belief maps with their stats reports."""
    _rerun()
    from tests.helpers import launch_mission, no_process_left

    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--profile", "ideal", "--speed", "50",
        "--no-figures",
    )  # fmt: skip
    cleanup_launched.append(lm)
    assert await lm.wait(120) == 0, "\n".join(lm.stderr[-30:])
    rrd = lm.out / "mission.rrd"
    assert rrd.stat().st_size > 100_000
    verify = subprocess.run(
        [str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(rrd)],
        capture_output=True, text=True, timeout=60, env={**os.environ, "CI": "1"},
    )  # fmt: skip
    assert verify.returncode == 0, verify.stderr
    beliefs = [json.loads(line) for line in (lm.out / "telemetry.jsonl").open() if '"belief"' in line]
    assert {b["src"] for b in beliefs} == {0, 1, 2, 3} and all(
        b["data"]["belief_shape"] == [20, 20] for b in beliefs
    )
    await no_process_left(lm.processes())


def _listening(pids: set[int]) -> list[tuple[str, int]]:
    """The TCP sockets in LISTEN state that the processes `pids` hold: (address, port)."""
    inodes: set[str] = set()
    for pid in pids:
        fd_dir = Path(f"/proc/{pid}/fd")
        for fd in fd_dir.iterdir() if fd_dir.exists() else ():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out = []
    for table, family in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 6)):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] != "0A" or cols[9] not in inodes:  # 0A: LISTEN
                continue
            addr, port = cols[1].split(":")
            if family == 4:
                ip = ".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0))
            else:
                ip = "::1" if addr == "00000000000000000000000001000000" else addr
            out.append((ip, int(port, 16)))
    return out


def _group(pgid: int) -> set[int]:
    pids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid:  # the 5th field of /proc/PID/stat: the process group
            pids.add(int(stat.parent.name))
    return pids


@pytest.mark.timeout(60)
def test_the_view_server_listens_on_loopback_only() -> None:
    """The `rerun` server's processes (the wrapper and the binary it runs, one process group) and
    the gate hold listening sockets on 127.0.0.1 only, and they are gone after `stop`."""
    _rerun()
    from uavsearch.agents.view.adapter import ViewServer

    server = ViewServer()
    try:
        pids = _group(server.proc.pid)
        sockets = _listening(pids)
        ports = {port for _, port in sockets}
        assert {server.grpc_port, server.viewer_port} <= ports, (
            sockets,
            server.grpc_port,
            server.viewer_port,
        )
        assert all(ip == "127.0.0.1" for ip, _ in sockets), sockets
        assert server.gate is not None and server.gate.httpd.server_address[0] == "127.0.0.1"
    finally:
        server.stop()
    wait_until(lambda: not any(_alive(p) for p in pids), 10, what="the server's processes to end after stop")


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (one its new parent has yet to reap)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_without_rerun_mission_view_says_what_to_install(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['rerun'] = None\n"
        "from uavsearch.cli import main\n"
        f"sys.exit(main(['mission', '--view', '--out', {str(tmp_path / 'm')!r}]))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "pip install 'uavsearch[view]'" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "m").exists()
