"""Helpers of the multi-process tests: free ports, launching `uavsearch mission` as a child process,
waiting for conditions with deadlines, and checking that no process is left behind."""

from __future__ import annotations

import asyncio
import json
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from uavsearch.transport.session import free_port


def pid_alive(pid: int) -> bool:
    """True while `pid` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


async def wait_until(cond, timeout: float, what: str, step: float = 0.05) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        await asyncio.sleep(step)


@dataclass
class Launched:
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

    def metrics(self) -> dict:  # type: ignore[type-arg]
        return json.loads((self.out / "metrics.json").read_text())


async def _pump(stream: asyncio.StreamReader, sink: list[str], echo: bool) -> None:
    while line := await stream.readline():
        text = line.decode(errors="replace").rstrip()
        sink.append(text)
        if echo:
            print(text, file=sys.stderr)


async def launch_mission(tmp: Path, *args: str, echo: bool = False) -> Launched:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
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
