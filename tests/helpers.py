"""Helpers shared by the test folders, each written once: waiting for a condition with a deadline
(sync and async), receiving messages with a timeout, fault profiles from TOML text, and launching
`uavsearch mission` as a child process with a check that no process is left behind.

Transport imports are done inside the helpers that need them, so the core tests do not load Zenoh.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# ----------------------------------------------------------------------------- waiting


def _timed_out(timeout: float, what: str) -> AssertionError:
    return AssertionError(f"timed out after {timeout}s waiting for {what}")


def wait_until(
    cond: Callable[[], Any],
    timeout: float = 5.0,
    step: float = 0.005,
    what: str = "the condition",
    poke: Callable[[], Any] | None = None,
) -> None:
    """Poll `cond` every `step` s until it is truthy; AssertionError after `timeout` s.

    `poke`, if given, runs before each sleep: e.g. a put repeated until a subscription has propagated.
    """
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise _timed_out(timeout, what)
        if poke is not None:
            poke()
        time.sleep(step)


async def async_wait_until(
    cond: Callable[[], Any],
    timeout: float = 5.0,
    step: float = 0.005,
    what: str = "the condition",
) -> None:
    """`wait_until` on the event loop: the loop keeps running while the condition is polled."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise _timed_out(timeout, what)
        await asyncio.sleep(step)


# ----------------------------------------------------------------------------- messages


async def recv_n(sub: Any, n: int, timeout: float = 5.0) -> list[Any]:
    """The next `n` messages of a Bus subscription, all of them within `timeout` s."""
    out: list[Any] = []

    async def go() -> None:
        while len(out) < n:
            out.append(await sub.recv())

    await asyncio.wait_for(go(), timeout)
    return out


async def next_item(queue: asyncio.Queue[Any], item: Any, timeout: float = 5.0) -> None:
    """Take items off `queue` until `item` comes, within `timeout` s (e.g. a liveliness change)."""

    async def go() -> None:
        while (await queue.get()) != item:
            pass

    await asyncio.wait_for(go(), timeout)


def prof(text: str, seed: int | None = None) -> Any:
    """A fault profile from TOML text; with `seed`, the text gets a `name="t"` and `seed` header."""
    from uavsearch.transport.faults import parse_profile

    if seed is not None:
        text = f'name="t"\nseed={seed}\n' + text
    return parse_profile(text, origin="test")


# ----------------------------------------------------------------------------- processes


def pid_alive(pid: int) -> bool:
    """True while `pid` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


@dataclass
class Launched:
    """A `uavsearch mission` child process, its output directory and the lines it printed."""

    proc: asyncio.subprocess.Process
    out: Path
    endpoint: str
    stdout: list[str] = field(default_factory=list)
    stderr: list[str] = field(default_factory=list)
    readers: list[asyncio.Task[None]] = field(default_factory=list)

    def processes(self) -> dict[str, int]:
        p = self.out / "processes.json"
        return json.loads(p.read_text()) if p.exists() else {}

    def saw(self, pattern: str) -> bool:
        rx = re.compile(pattern)
        return any(rx.search(line) for line in self.stderr + self.stdout)

    async def wait(self, timeout: float) -> int:
        rc = await asyncio.wait_for(self.proc.wait(), timeout)
        await asyncio.gather(*self.readers, return_exceptions=True)
        return rc

    def metrics(self) -> dict[str, Any]:
        return json.loads((self.out / "metrics.json").read_text())


async def _pump(stream: asyncio.StreamReader, sink: list[str], echo: bool) -> None:
    while line := await stream.readline():
        text = line.decode(errors="replace").rstrip()
        sink.append(text)
        if echo:
            print(text, file=sys.stderr)


async def launch_mission(tmp: Path, *args: str, echo: bool = False, scheme: str = "tcp") -> Launched:
    """Start `python -m uavsearch.agents mission` on a free loopback port (`scheme` tls for a
    `--secure` mission), its output under `tmp`. A test that names no `--termination` runs under the
    paper's oracle rule, the monitor ending the mission at T_end (what most of them check); `mission`
    itself defaults to the team's own rule."""
    from uavsearch.transport.session import free_port

    if "--termination" not in args:
        args = (*args, "--termination", "oracle")
    endpoint = f"{scheme}/127.0.0.1:{free_port()}"
    out = tmp / "mission"
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "uavsearch.agents",
        "mission",
        "--endpoint",
        endpoint,
        "--out",
        str(out),
        *args,
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lm = Launched(proc, out, endpoint)
    assert proc.stdout is not None and proc.stderr is not None
    lm.readers = [
        asyncio.create_task(_pump(proc.stdout, lm.stdout, echo)),
        asyncio.create_task(_pump(proc.stderr, lm.stderr, echo)),
    ]
    return lm


async def no_process_left(procs: dict[str, int], timeout: float = 10.0) -> None:
    """Wait until none of the recorded pids is alive."""
    await async_wait_until(
        lambda: not any(pid_alive(p) for p in procs.values()), timeout, 0.05, "no process left"
    )


# ----------------------------------------------------------------------------- brains


def deliver(brain: Any, msg: Any, now: float = 0.0) -> list[Any]:
    """Hand one message to a brain (the Step API); the messages it answers with."""
    return list(brain.handle(msg, now).messages)


def flushed(brain: Any, now: float = 0.0) -> list[Any]:
    """A brain's DSF session start (and its method's messages of the cycle)."""
    return list(brain.flush(now).messages)


def requested(brain: Any, now: float = 0.0) -> list[Any]:
    """A brain's region requests of this cycle."""
    return list(brain.request_regions(now).messages)


def answered(brain: Any, requests: list[Any], now: float = 0.0) -> list[Any]:
    """An owner brain's grants for a batch of requests."""
    return list(brain.answer_requests(requests, now).messages)


# ----------------------------------------------------------------------------- a mission's search


def detections_kept(out: Path, doc: dict[str, Any]) -> str | None:
    """Why a Zenoh mission lost a detection, or None: every target some UAV sensed with z = 1 before
    T_end is among the targets the monitor counted found, and at least one was found.

    Whether a mission finds *every* target is not a property of the runtime: a real-time schedule
    can fly a UAV past a target cell on a heading that leaves it outside the field of view, the
    negatives around it lower its belief, and the team reaches 0.8 coverage first (panel A seed 12:
    2 missions of 53; seed 56 once in a suite run on a loaded machine). So the Zenoh tests ask that
    no detection made was lost, and the deterministic simulated runtime asks for the targets."""
    scene = json.loads((out / "scene.json").read_text())
    targets = {tuple(t) for t in scene["truth"]["targets"]}
    t_end = doc.get("t_end_mission_s") or float("inf")
    detected: set[tuple[int, int]] = set()
    from collections import Counter

    from uavsearch.agents import telemetry as tm

    with (out / "telemetry.jsonl").open() as f:
        for line in f:
            if '"sense"' not in line:  # (alone, or in an agent's batch)
                continue
            ln = json.loads(line)
            for _, ev in tm.decode_events(ln.get("event", ""), ln.get("data", {}), Counter()):
                if isinstance(ev, tm.Sense) and ev.z == 1 and ev.t <= t_end and ev.cell in targets:
                    detected.add(ev.cell)
    found = int(doc.get("targets_found") or 0)
    if found < len(detected) or found == 0:
        return f"targets detected before T_end {sorted(detected)}, counted found {found} of {len(targets)}"
    return None
