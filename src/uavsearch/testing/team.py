"""A team as real processes: `uavsearch mission` (a Zenoh router, the monitor and K agent processes)
launched on a free loopback port, waited for with a bound, and stopped by the pids it started.

Every Zenoh session of the mission listens and connects on explicit `tcp/127.0.0.1:PORT` endpoints
with multicast scouting off (`uavsearch.transport.session`). Zenoh and the agents run in the
launched processes only; this module imports neither.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavsearch.testing.results import MissionResult

if TYPE_CHECKING:
    from uavsearch.methods import MethodSpec
    from uavsearch.sim.scenes import Panel, Scene

GRACE_S = 60.0  # beyond the mission's own bound: start-up of K + 2 interpreters and the shutdown
STOP_S = 20.0  # how long the launcher has to stop its children after SIGTERM


def fault_arguments(faults: Sequence[str], restart: bool = False) -> list[str]:
    """The mission command's fault flags for `faults`: each "kill WHO@SECONDS" (WHO a UAV index,
    router or monitor) or "freeze UAV@SECONDS:WALL_SECONDS", checked as the command checks them;
    `restart`: start every killed agent again at once (it carries on from its crash journal)."""
    from uavsearch.agents.chaos import parse_freeze, parse_kill

    parsers = {"kill": parse_kill, "freeze": parse_freeze}
    args: list[str] = []
    for fault in faults:
        kind, _, value = fault.strip().partition(" ")
        if kind not in parsers:
            raise ValueError(f"fault {fault!r}: give 'kill WHO@SECONDS' or 'freeze UAV@SECONDS:WALL'")
        parsers[kind](value.strip())
        args += [f"--{kind}", value.strip()]
    if restart:
        args.append("--restart")
    return args


def _alive(pid: int) -> bool:
    """True while `pid` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    except OSError:  # no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True


def _is_mission_process(pid: int) -> bool:
    """Whether `pid` still runs a mission process (a recycled pid is left alone)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"uavsearch.agents" in f.read()
    except OSError:
        return _alive(pid)


class ZenohTeam:
    """One mission of real processes: `start()` launches it, `wait()` returns its `MissionResult`
    within `timeout_s` + GRACE_S wall seconds, `stop()` ends whatever of it still runs."""

    def __init__(
        self,
        out: Path,
        scene: Scene,
        *,
        method: str,
        profile: str,
        protocol: str,
        speed: float,
        params: Mapping[str, Any],
        fault_args: Sequence[str],
        timeout_s: float,
    ) -> None:
        self.out = out
        self.scene = scene
        self.method, self.profile, self.protocol, self.speed = method, profile, protocol, speed
        self.params = dict(params)
        self.fault_args = list(fault_args)
        self.timeout_s = timeout_s
        self.proc: subprocess.Popen[bytes] | None = None

    def command(self, endpoint: str) -> list[str]:
        """The `uavsearch mission` command line of this team."""
        cmd = [sys.executable, "-m", "uavsearch.agents", "mission", "--endpoint", endpoint]
        cmd += ["--scene", str(self.out / "team-scene.json"), "--agents", str(len(self.scene.starts))]
        cmd += ["--method", self.method, "--profile", self.profile, "--protocol", self.protocol]
        cmd += ["--speed", repr(self.speed), "--mission-timeout", repr(self.timeout_s)]
        cmd += ["--out", str(self.out / "mission"), "--no-figures", "--quiet", "--log-level", "error"]
        # the paper's rule unless the test asks for the team's own (`params={"termination": "local"}`):
        # a method is compared with the paper's at its T_end
        cmd += ["--termination", str(self.params.get("termination", "oracle"))]
        for name, value in self.params.items():
            if name == "termination":
                continue
            text = str(value).lower() if isinstance(value, bool) else str(value)
            cmd += ["--set", f"{name}={text}"]
        return cmd + self.fault_args

    def start(self) -> ZenohTeam:
        from uavsearch.transport.session import free_port

        self.out.mkdir(parents=True, exist_ok=True)
        self.scene.save(self.out / "team-scene.json")
        cmd = self.command(f"tcp/127.0.0.1:{free_port()}")
        with open(self.out / "launcher.out", "wb") as so, open(self.out / "launcher.err", "wb") as se:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=so, stderr=se)
        return self

    def pids(self) -> dict[str, int]:
        """The mission's processes the launcher started (router, monitor, agents), by name."""
        path = self.out / "mission" / "processes.json"
        try:
            return {str(k): int(v) for k, v in json.loads(path.read_text()).items()}
        except (OSError, ValueError):
            return {}

    def wait(self) -> MissionResult:
        """The mission's result once the launcher exits; AssertionError (after stopping it) when it
        outlasts its bound, or when it wrote no metrics."""
        assert self.proc is not None, "start() the team first"
        bound = self.timeout_s + GRACE_S
        try:
            rc = self.proc.wait(bound)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(
                f"the Zenoh mission outlasted its bound of {bound:.0f} s; {self._tail()}"
            ) from None
        path = self.out / "mission" / "metrics.json"
        if not path.exists():
            raise AssertionError(f"the Zenoh mission wrote no metrics.json (exit code {rc}); {self._tail()}")
        return MissionResult(
            runtime="zenoh",
            method=self.method,
            profile=self.profile,
            protocol=self.protocol,
            scene=self.scene,
            doc=json.loads(path.read_text()),
            params=self.params,
            exit_code=rc,
            out=self.out / "mission",
        )

    def _tail(self) -> str:
        err = (self.out / "launcher.err").read_text(errors="replace").strip().splitlines()[-15:]
        return "launcher stderr:\n" + "\n".join(err) if err else "the launcher printed nothing on stderr"

    def stop(self) -> list[int]:
        """End the launcher (SIGTERM, which stops its children; SIGKILL after STOP_S), then kill any
        process of the mission it recorded that is still running. The pids still alive after that."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(STOP_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(STOP_S)
        left = [p for p in self.pids().values() if _alive(p) and _is_mission_process(p)]
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + 10.0
        while any(_alive(p) for p in left) and time.monotonic() < deadline:
            time.sleep(0.05)  # a killed child of the launcher is reaped by init: wait for it
        return [p for p in left if _alive(p)]


def launch_team(
    out: Path,
    method: str | MethodSpec = "proposed",
    *,
    scene: Scene | None = None,
    panel: Panel = "A",
    scene_seed: int = 3,
    profile: str = "ideal",
    protocol: str = "robust",
    speed: float = 50.0,
    params: Mapping[str, Any] | None = None,
    faults: Sequence[str] = (),
    restart: bool = False,
    timeout_s: float = 120.0,
) -> ZenohTeam:
    """Start a team of real processes (see `ZenohTeam`); its files under `out`. The arguments are
    those of `run_simulated`, with `speed` (mission seconds per wall second), process `faults`
    ("kill 1@20", "freeze 2@10:15"; mission seconds), `restart` and `timeout_s` (wall seconds
    before the monitor gives up)."""
    from uavsearch.testing.simulated import method_name, mission_values, panel_scene

    values = mission_values(params, protocol)
    values.pop("protocol", None)  # the mission command takes it as --protocol
    team = ZenohTeam(
        out,
        scene if scene is not None else panel_scene(panel, scene_seed, values),
        method=method_name(method),
        profile=profile,
        protocol=protocol,
        speed=speed,
        params=values,
        fault_args=fault_arguments(faults, restart),
        timeout_s=timeout_s,
    )
    return team.start()
