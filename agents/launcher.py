"""`uavsearch mission`: a Zenoh router, the monitor and K agent processes on this host, supervised.

Every child is a fresh interpreter (`subprocess`, never fork after a Zenoh session exists) in its
own session so that a terminal Ctrl-C reaches only the launcher, which then stops the children in
order. Children also carry PR_SET_PDEATHSIG (see `uavsearch.transport.process.die_with_parent`), so
a launcher killed with SIGKILL still leaves none behind. On every exit path — success, an agent
failing, Ctrl-C, SIGTERM — every child still running is terminated (SIGTERM), then killed after a
grace period.

The router's death ends a `--secure` mission (every process is its client). In peer mode it does
not: the agents and the monitor have connected to each other directly (Zenoh gossip, which the
router relays), so they go on without it and `metrics.json` records `router_exit`. A monitor that
dies without writing its metrics (a signal, a crash) has its measurements rebuilt from the
`telemetry.jsonl` it wrote as it went (`uavsearch.agents.monitor.replay`).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.cli.output import Progress, one_line, write_json
from uavsearch.model.params import SearchParams
from uavsearch.sim.exits import EXIT_FAILED, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM  # `uavsearch mission`'s
from uavsearch.sim.scenes import Scene, generate_scene
from uavsearch.transport.clock import Clock
from uavsearch.transport.process import PARENT_ENV

from .chaos import Chaos, Fault, check_faults
from .config import DEFAULT_ENDPOINT, KEY_ENV, LISTENING_FILE
from .mission_record import MissionRecord, describe_exit, started_wall

AGENT_NICENESS = 5  # the agents' scheduling niceness (os.nice) on the launcher's host
AWAIT_MONITOR_S = 30.0  # wall: longest a self-starting team waits for its watcher to listen


class Terminated(Exception):
    """SIGTERM reached the launcher."""


class MissionAborted(RuntimeError):
    """The mission could not go on (the router of a secure mission failed); what was flown so far is
    still written."""


@dataclass
class MissionOptions:
    agents: int = 4
    panel: str | None = "A"
    seed: int | None = 3
    scene: Path | None = None
    method: str = "proposed"
    profile: str = "ideal"
    speed: float = 50.0
    endpoint: str = DEFAULT_ENDPOINT
    mission_id: str | None = None
    out: Path | None = None
    params_json: str | None = None
    progress: bool = True
    figures: bool = True
    mission_timeout_s: float = 600.0
    startup_timeout_s: float = 120.0
    rejoin_s: float = 20.0  # wall: the monitor's wait for an agent whose token vanished (MonitorConfig)
    log_level: str = "warning"
    extra_agent_args: list[str] = field(default_factory=list)
    secure: bool = False  # mutual TLS and the access policy (uavsearch.transport.secure)
    certs: Path | None = None  # with secure: the certificates; None: fresh ones in out/certs
    faults: list[Fault] = field(default_factory=list)  # --kill / --freeze (uavsearch.agents.chaos)
    design: Any = None  # a `uavsearch.sim.designs.SceneDesign` to generate scene `seed` from
    monitor: bool = True  # False (--no-monitor): a team that needs nobody flies alone (local termination)
    record: bool = True  # the monitor writes OUT/mission.rrd when Rerun is installed (uavsearch[view])
    view_url: str | None = None  # --view: the Rerun server the monitor streams the recording to


def _endpoint_addr(endpoint: str) -> tuple[str, int]:
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        raise ValueError(
            f"--endpoint {endpoint!r}: the launcher's router listens on tcp/HOST:PORT (tls/ with --secure)"
        )
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    if host in ("", "0.0.0.0", "::"):
        raise ValueError(f"--endpoint {endpoint!r}: give an explicit address such as tcp/127.0.0.1:7447")
    return host, int(port)


def _check_local(endpoint: str, host: str) -> None:
    """The router must listen on an address of this host: binding a socket there tells."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
    except OSError as exc:
        raise ValueError(
            f"--endpoint {endpoint!r}: {host} is not an address of this host ({exc.strerror})"
        ) from None


def validate(opts: MissionOptions) -> None:
    """Every argument and file of a mission, checked before anything starts: ValueError naming the
    argument (the CLI prints it and exits with code 2)."""
    from uavsearch.transport.faults import ProfileError, load_profile

    if opts.agents < 1:
        raise ValueError(f"--agents {opts.agents}: must be at least 1")
    for name, v in (
        ("--speed", opts.speed),
        ("--mission-timeout", opts.mission_timeout_s),
        ("--rejoin-s", opts.rejoin_s),
    ):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} {v}: must be a positive finite number")
    try:
        load_profile(opts.profile)
    except ProfileError as exc:
        raise ValueError(f"--profile: {exc}") from None
    if opts.params_json:
        try:
            SearchParams(**json.loads(opts.params_json))
        except ValueError as exc:
            raise ValueError(f"--set: {exc}") from None
    if opts.scene is not None:
        try:
            Scene.load(opts.scene)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--scene {opts.scene}: {one_line(exc)}") from None
    host, _ = _endpoint_addr(opts.endpoint)
    _check_local(opts.endpoint, host)
    _validate_secure(opts)
    check_faults(opts.faults, opts.agents)


def _validate_secure(opts: MissionOptions) -> None:
    """tls/ exactly when secure; given certificates cover the router, the monitor and every agent."""
    if opts.secure != opts.endpoint.startswith("tls/"):
        raise ValueError(f"--endpoint {opts.endpoint}: a secure mission uses tls/, any other tcp/")
    if opts.certs is None:
        return
    if not opts.secure:
        raise ValueError("--certs is for --secure missions")
    from uavsearch.transport.secure import MONITOR_CN, ROUTER_CN, Certs, uav_cn

    try:
        for name in (MONITOR_CN, ROUTER_CN, *(uav_cn(k) for k in range(opts.agents))):
            Certs(opts.certs).identity(name)
    except FileNotFoundError as exc:
        raise ValueError(f"--certs {opts.certs}: {exc}") from None


def _make_out(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write there ({exc.strerror})") from None


def _port_open(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


class Mission:
    def __init__(self, opts: MissionOptions, clock: Clock | None = None) -> None:
        self.opts = opts
        self.clock = Clock() if clock is None else clock
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.say = Progress("mission", enabled=opts.progress, clock=self.clock.monotonic)
        self.secure_args: list[str] = []
        self.mission = ""
        self.chaos: Chaos | None = None
        self.agent_args: dict[int, list[str]] = {}
        self.restarted: list[int] = []
        self.out = Path(".")
        # a fresh mission key per mission (never written to disk): outsiders cannot put messages
        self.key = os.environ.get(KEY_ENV) or secrets.token_hex(32)
        self.rc_monitor: int | None = None
        self.record = MissionRecord(opts, self.procs, self.clock, self.say)

    def spawn(self, name: str, args: list[str]) -> subprocess.Popen[bytes]:
        env = dict(os.environ)
        env[PARENT_ENV] = str(os.getpid())
        env[KEY_ENV] = self.key  # every process of the mission tags and checks messages with it
        env.setdefault("PYTHONUNBUFFERED", "1")
        p = subprocess.Popen(
            [sys.executable, "-m", "uavsearch.agents", *args],
            env=env,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        self.procs[name] = p
        self.say(f"started {name} (pid {p.pid})")
        return p

    def cleanup(self, grace_s: float = 5.0) -> None:
        """Terminate every child still running, then kill what is left after the grace period."""
        live = {n: p for n, p in self.procs.items() if p.poll() is None}
        # agents and monitor first, the router last, so that they can say goodbye through it
        order = [n for n in live if n != "router"] + [n for n in live if n == "router"]
        for n in order:
            try:
                live[n].send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = self.clock.monotonic() + grace_s
        for n in order:
            p = live[n]
            try:
                p.wait(max(0.0, deadline - self.clock.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"{n} (pid {p.pid}) ignored SIGTERM: killing it")
                p.kill()
                p.wait(5.0)

    def run(self) -> tuple[dict[str, Any], int]:
        """Start the router, the monitor and the agents, supervise them, collect the results."""
        validate(self.opts)
        self.mission = mission = self.opts.mission_id or f"m{os.getpid()}"
        self.out = out = self.opts.out or Path("out") / f"mission-{mission}"
        _make_out(out)
        shutil.rmtree(out / "state", ignore_errors=True)  # a new mission starts with no journal
        shutil.rmtree(out / "observer", ignore_errors=True)
        for stale in (
            "metrics.json",
            "started.json",
            LISTENING_FILE,
            "chaos.json",
            "collected.json",
            "mission.json",
            "mission.rrd",
        ):
            (out / stale).unlink(missing_ok=True)
        scene_path = self._prepare_scene(out)
        if self.record.local:
            self._write_mission_file(out, scene_path)
        self._check_endpoint()
        common = self._common_args(mission, scene_path, self._certs(out))
        interrupted = aborted = ""
        # signal handlers belong to the main thread; from another thread (a library caller) the
        # caller owns signals and the finally-cleanup still runs on every exception
        in_main = threading.current_thread() is threading.main_thread()
        old_term = signal.signal(signal.SIGTERM, _on_term) if in_main else None
        # Ctrl-C is KeyboardInterrupt even where the launcher inherited SIGINT ignored (a background
        # job of a non-interactive shell): the README's exit code 130 holds wherever it runs
        old_int = signal.signal(signal.SIGINT, signal.default_int_handler) if in_main else None
        try:
            self._launch_and_supervise(common, out)
        except KeyboardInterrupt:
            interrupted = "interrupted (SIGINT)"
        except Terminated:
            interrupted = "terminated (SIGTERM)"
        except MissionAborted as exc:
            aborted = str(exc)
        finally:
            if self.chaos is not None:
                self.record.faults_done = self.chaos.finish()
            self.cleanup()
            if in_main:
                signal.signal(signal.SIGTERM, old_term)
                signal.signal(signal.SIGINT, old_int)
        doc = self.record.collect(mission, out, interrupted or aborted)
        if aborted:
            return doc, EXIT_FAILED
        if interrupted:
            return doc, EXIT_SIGTERM if interrupted.startswith("terminated") else EXIT_SIGINT
        # a team that ends its own mission needs no monitor at its end: the agents' summaries tell
        ok = (self.rc_monitor == 0 or self.record.local) and not doc.get("failure")
        return doc, EXIT_OK if ok else EXIT_FAILED

    # -- preparation -----------------------------------------------------------------------------------
    def _prepare_scene(self, out: Path) -> Path:
        """The mission's scene (loaded, or generated from panel and seed), saved to `out/scene.json`."""
        o = self.opts
        if o.scene is not None:
            scene = Scene.load(o.scene)
        elif o.design is not None:
            from uavsearch.sim.scenes import design_scene

            values = {**o.design.params, **(json.loads(o.params_json) if o.params_json else {})}
            values.update(grid_size=o.design.grid, n_uavs=o.design.agents, n_targets=o.design.targets)
            scene = design_scene(o.design, 3 if o.seed is None else o.seed, SearchParams(**values))
        else:
            if o.panel is None or o.seed is None:
                raise ValueError("give --scene FILE or --panel A|B with --seed S")
            base = SearchParams(**(json.loads(o.params_json) if o.params_json else {}))
            scene = generate_scene(o.panel, o.seed, base)  # type: ignore[arg-type]
        if o.agents != len(scene.starts):
            raise ValueError(
                f"--agents {o.agents}: the scene places {len(scene.starts)} UAVs (panel scenes have 4)"
            )
        scene_path = out / "scene.json"
        scene.save(scene_path)
        return scene_path

    def _write_mission_file(self, out: Path, scene_path: Path) -> None:
        """`out/mission.json`: what a team that needs nobody shares (`uavsearch.agents.mission_file`);
        every agent starts from it, as `uavsearch agent --mission FILE --uav K` does by hand."""
        from .mission_file import MissionFile, write_mission_file

        o = self.opts
        mf = MissionFile(
            mission=self.mission,
            scene=scene_path.name,
            method=o.method,
            profile=o.profile,
            speed=o.speed,
            params=json.loads(o.params_json) if o.params_json else {},
            # watched: each UAV is ready only once the monitor listens (it would miss the start)
            await_monitor_s=AWAIT_MONITOR_S if o.monitor else 0.0,
        )
        write_mission_file(out / "mission.json", mf)

    def _check_endpoint(self) -> None:
        host, port = _endpoint_addr(self.opts.endpoint)
        if _port_open(host, port):
            raise ValueError(f"--endpoint {self.opts.endpoint}: the port is in use; choose another")

    def _certs(self, out: Path) -> Path | None:
        """With --secure: the certificate directory (made fresh in out/certs unless given)."""
        if not self.opts.secure:
            return None
        if self.opts.certs is not None:
            return self.opts.certs
        from uavsearch.transport.secure import make_certs

        made = make_certs(out / "certs", self.opts.agents)
        self.say(
            f"certificates for {self.opts.agents} agents, the monitor and the router in {made.directory}"
        )
        return made.directory

    def _common_args(self, mission: str, scene_path: Path, certs: Path | None = None) -> list[str]:
        """The arguments the monitor and every agent share (the router takes the secure ones too)."""
        o = self.opts
        self.secure_args = [] if certs is None else ["--secure", "--certs", str(certs)]
        common = [
            "--mission-id",
            mission,
            "--scene",
            str(scene_path),
            "--connect",
            o.endpoint,
            *self.secure_args,
        ]
        common += ["--method", o.method, "--profile", o.profile, "--speed", repr(o.speed)]
        common += ["--log-level", o.log_level]
        if o.params_json:
            common += ["--params-json", o.params_json]
        return common

    # -- the processes -----------------------------------------------------------------------------------
    def _launch_and_supervise(self, common: list[str], out: Path) -> None:
        quiet = [] if self.opts.progress else ["--quiet"]
        router = self._start_router(quiet)
        monitor = self._start_monitor(common, out, quiet) if self.opts.monitor else None
        watched = not self.opts.monitor and self.recording
        observer = _start_observer(self, common, out, quiet) if watched else None
        if observer is not None:  # the team cannot see it (no token): started once it listens
            _await_listening(self, observer, out / "observer")
        agents = self._start_agents(common)
        write_json({n: p.pid for n, p in self.procs.items()}, out / "processes.json", indent=None)
        if self.opts.faults:
            self.chaos = Chaos(
                self.opts.faults, self.procs, out, self.opts.speed, self.say, self.respawn, self.clock
            )
            self.chaos.start()
        self._supervise(router, monitor, agents)
        self._await_agents(agents)
        if observer is not None:
            _end_observer(self, observer)

    def _start_router(self, quiet: list[str]) -> subprocess.Popen[bytes]:
        """The router, once it listens on the endpoint (15 s at most)."""
        endpoint = self.opts.endpoint
        host, port = _endpoint_addr(endpoint)
        secure = (
            [*self.secure_args, "--agents", str(self.opts.agents), "--mission-id", self.mission]
            if self.secure_args
            else []
        )
        router = self.spawn("router", ["router", "--listen", endpoint, *secure, *quiet])
        deadline = self.clock.monotonic() + 15.0
        while not _port_open(host, port):
            if router.poll() is not None:
                raise MissionAborted(
                    f"the router exited with code {router.returncode} before listening on {endpoint}"
                )
            if self.clock.monotonic() > deadline:
                raise MissionAborted(f"the router did not listen on {endpoint} within 15 s")
            self.clock.sleep(0.05)
        self.say(f"router listening on {endpoint}")
        return router

    @property
    def recording(self) -> bool:
        """The mission is recorded, to OUT/mission.rrd or live to `view_url` (or both), by the
        monitor or, with no monitor, by a passive observer: the agents then send their belief maps."""
        return self.records_file or self.opts.view_url is not None

    @property
    def records_file(self) -> bool:
        """OUT/mission.rrd is written: `record` is on and Rerun is installed."""
        return self.opts.record and importlib.util.find_spec("rerun") is not None

    def _start_monitor(self, common: list[str], out: Path, quiet: list[str]) -> subprocess.Popen[bytes]:
        o = self.opts
        args = ["monitor", *common, "--agents", str(o.agents), "--out", str(out)]
        if self.record.local:
            args.append("--observe")  # the team starts by itself
        args += [
            "--mission-timeout",
            repr(o.mission_timeout_s),
            "--startup-timeout",
            repr(o.startup_timeout_s),
            "--rejoin-s",
            repr(o.rejoin_s),
        ]
        if not o.figures:
            args.append("--no-figures")
        return self.spawn("monitor", [*args, *_recording_args(self, out), *quiet])

    def _start_agents(self, common: list[str]) -> dict[int, subprocess.Popen[bytes]]:
        if self.record.local:  # the mission file, and the network this host gives
            net = ["--connect", self.opts.endpoint, *self.secure_args, "--log-level", self.opts.log_level]
            common = ["--mission", str(self.out / "mission.json"), *net]
        self.agent_args = {
            k: [
                "agent",
                "--uav",
                str(k),
                *common,
                "--state-dir",
                str(self.out / "state"),
                # on one host the monitor takes every agent's telemetry and the router routes it
                # all: under contention they go first, or the instrument falls behind the team
                "--nice",
                str(AGENT_NICENESS),
                *(["--belief-telemetry"] if self.recording else []),
                *self.opts.extra_agent_args,
            ]
            for k in range(self.opts.agents)
        }
        return {k: self.spawn(f"agent {k}", args) for k, args in self.agent_args.items()}

    def respawn(self, who: str) -> subprocess.Popen[bytes]:
        """Start agent `who` ("agent K") again with the same arguments: it carries on from its journal."""
        k = int(who.split()[1])
        self.restarted.append(k)
        return self.spawn(who, self.agent_args[k])

    def _supervise(
        self,
        router: subprocess.Popen[bytes],
        monitor: subprocess.Popen[bytes] | None,
        agents: dict[int, subprocess.Popen[bytes]],
    ) -> None:
        """Until the monitor exits. A failed agent leaves the monitor `rejoin_s` + 10 s to end the
        mission (it waits `rejoin_s` for the agent to come back before it counts it lost), except
        under the robust protocol (the team goes on without it). The router's death ends a secure
        mission; in peer mode the peers go on without it."""
        grace_until: float | None = None
        router_gone = False
        while True:
            self.rc_monitor = None if monitor is None else monitor.poll()
            if self.rc_monitor is not None and self.rc_monitor < 0 and self.record.monitor_death_t is None:
                self.record.monitor_death_t = self._death_t("monitor")
            if monitor is None or self.record.local and self.rc_monitor is not None and self.rc_monitor != 0:
                self._supervise_team(agents)  # no monitor (any longer): the team ends by itself
                return
            if self.rc_monitor is not None:
                return
            if self._note_failed_agents(agents) and not self._robust():
                grace_until = self.clock.monotonic() + self.opts.rejoin_s + 10.0
            if not router_gone and router.poll() is not None:
                self._router_died(router.returncode)
                router_gone = True
            if grace_until is not None and self.clock.monotonic() > grace_until:
                self.say("the monitor did not end the mission after an agent failed: stopping everything")
                return
            self.clock.sleep(0.1)

    def _supervise_team(self, agents: dict[int, subprocess.Popen[bytes]]) -> None:
        """A team that ends its own mission, with no monitor: until every agent exited (each leaves
        by itself once the team has stopped), or the mission timeout."""
        if self.procs.get("monitor") is not None:
            self.say("the monitor is gone: the team goes on and ends its mission by itself")
        deadline = self.clock.monotonic() + self.opts.startup_timeout_s + self.opts.mission_timeout_s
        while any(self.procs[f"agent {k}"].poll() is None for k in agents):
            self._note_failed_agents(agents)
            if self.clock.monotonic() > deadline:
                self.say(f"mission timeout ({self.opts.mission_timeout_s:.0f}s wall): stopping the team")
                self.record.notes.append("mission timeout: the team had not ended its mission")
                return
            self.clock.sleep(0.1)

    def _router_died(self, rc: int) -> None:
        """Fatal where every process is the router's client (--secure); in peer mode the agents and
        the monitor have connected to each other directly (gossip), so they go on without it."""
        self.record.router_exit = how = describe_exit(rc)
        if self.opts.secure:
            raise MissionAborted(f"the router {how} during the mission")
        t = self._death_t("router")
        at = "" if t is None else f" at mission t={t:.1f}s"
        self.record.notes.append(
            f"the router {how}{at}; the agents and the monitor, Zenoh peers connected to each other, "
            "went on without it (no process could join the mission after that)"
        )
        self.say(f"the router {how}{at}: the agents and the monitor are peers and go on without it")

    def _death_t(self, who: str) -> float | None:
        """Mission seconds when `who` died: when the chaos killed it, else now (it was just seen dead);
        None before the monitor's start (`started.json`)."""
        started = started_wall(self.out)
        if started is None:
            return None
        done = list(self.chaos.done) if self.chaos is not None else []
        kills = [f["wall_time"] for f in done if f["who"] == who and f["kind"] == "kill"]
        wall = float(kills[-1]) if kills else self.clock.wall()  # type: ignore[arg-type]
        return (wall - started) * self.opts.speed

    def _robust(self) -> bool:
        """The mission runs the robust protocol (`--protocol robust` reaches us as params_json)."""
        values = json.loads(self.opts.params_json) if self.opts.params_json else {}
        return bool(values.get("protocol") == "robust")

    def _note_failed_agents(self, agents: dict[int, subprocess.Popen[bytes]]) -> bool:
        """Record the agents that exited with an error since the last look; True if there were any."""
        new = False
        for k in agents:
            p = self.procs[f"agent {k}"]  # the current incarnation (a restarted agent is a new process)
            rc = p.poll()
            planned = k in self.restarted or any(
                f.restart and f.who == f"agent {k}" for f in self.opts.faults
            )  # the chaos thread restarts it right after the kill: the launcher may look in between
            if rc is not None and planned and p is agents[k]:
                continue  # the incarnation that was killed on purpose, about to be replaced
            if rc is not None and rc != 0 and k not in self.record.failed:
                self.record.failed[k] = describe_exit(rc)
                then = "the robust team may go on without it" if self._robust() else "waiting for the monitor"
                self.say(f"agent {k} (pid {p.pid}) {self.record.failed[k]}; {then}")
                new = True
        return new

    def _await_agents(self, agents: dict[int, subprocess.Popen[bytes]]) -> None:
        """The agents exit by themselves after the monitor's `exit` (10 s at most)."""
        deadline = self.clock.monotonic() + 10.0
        for k in agents:
            p = self.procs[f"agent {k}"]
            try:
                rc = p.wait(max(0.0, deadline - self.clock.monotonic()))
                if rc != 0 and k not in self.record.failed:
                    self.record.failed[k] = describe_exit(rc)
            except subprocess.TimeoutExpired:
                pass


def _on_term(signum: int, frame: Any) -> None:
    raise Terminated()


def run_mission(opts: MissionOptions) -> tuple[dict[str, Any], int]:
    """Run one mission on this host; returns (metrics document, exit code)."""
    return Mission(opts).run()


def _recording_args(m: Mission, out: Path) -> list[str]:
    """The monitor's (or the observer's) recording arguments: OUT/mission.rrd and the live view."""
    o = m.opts
    args = ["--record", str(out / "mission.rrd")] if m.records_file else []
    return args + (["--view-url", o.view_url] if o.view_url is not None else [])


def _start_observer(m: Mission, common: list[str], out: Path, quiet: list[str]) -> subprocess.Popen[bytes]:
    """With no monitor: a passive observer (`monitor --passive`), which the team cannot see (no
    liveliness token, no command), records the mission. Its own metrics go to OUT/observer; the
    mission's come from the agents' summaries (`uavsearch collect`)."""
    o = m.opts
    args = ["monitor", *common, "--agents", str(o.agents), "--out", str(out / "observer"), "--passive"]
    args += ["--mission-timeout", repr(o.mission_timeout_s)]
    args += ["--startup-timeout", repr(o.startup_timeout_s)]
    return m.spawn("observer", [*args, "--no-figures", *_recording_args(m, out), *quiet])


def _await_listening(m: Mission, proc: subprocess.Popen[bytes], where: Path) -> None:
    """Until the passive observer has declared its subscriptions (its `listening.json` in `where`):
    a team that starts by itself announces `ready` and `started` once and senses from its first
    second, and the team cannot wait for an observer it cannot see (a monitor it waits for itself:
    the mission file's `await_monitor_s`). One that exits or takes longer than `AWAIT_MONITOR_S`
    does not hold the team back."""
    deadline = m.clock.monotonic() + AWAIT_MONITOR_S
    while not (where / LISTENING_FILE).exists():
        if proc.poll() is not None:
            m.say(f"the observer exited with code {proc.returncode} before listening: the team starts")
            return
        if m.clock.monotonic() > deadline:
            m.say(f"the observer did not listen within {AWAIT_MONITOR_S:g} s: the team starts anyway")
            return
        m.clock.sleep(0.05)


OBSERVER_GRACE_S = 2.0  # wall: after the team exited, no telemetry can come any more


def _end_observer(m: Mission, observer: subprocess.Popen[bytes]) -> None:
    """The observer ends by itself once every agent's final report is in. After the team exited
    nothing more can come (a final report lost as its agent closed its session, or an agent killed
    for good, would keep it waiting): `OBSERVER_GRACE_S`, then SIGTERM (it closes its recording),
    then 10 s more."""
    try:
        observer.wait(OBSERVER_GRACE_S)
        return
    except subprocess.TimeoutExpired:
        observer.terminate()
    try:
        observer.wait(10.0)
    except subprocess.TimeoutExpired:
        m.record.notes.append("the passive observer did not stop: its recording may be cut short")
