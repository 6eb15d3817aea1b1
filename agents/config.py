"""Start-up arguments of the mission processes (agent, monitor), the mission parameters they derive and
the host they run on."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import Scene
from uavsearch.transport.clock import Clock
from uavsearch.transport.faults import Profile, load_profile

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_SECURE_ENDPOINT = "tls/127.0.0.1:7447"
DEFAULT_MISSION = "m1"


KEY_ENV = "UAVSEARCH_MISSION_KEY"  # the launcher hands the mission key to its children in this variable
# the monitor writes it to its `out` once its subscriptions are declared: `uavsearch mission` starts
# a team that starts by itself only after it, so that the monitor sees the mission from its start
LISTENING_FILE = "listening.json"


@dataclass(frozen=True, kw_only=True)
class ProcessConfig:
    """Start-up arguments every mission process (agent, monitor) takes: the scene, the Zenoh
    endpoints and mode, the mission id, the method, the fault profile and the speed-up."""

    scene: Path
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    mode: str = "peer"
    zenoh_config: Path | None = None
    mission: str = DEFAULT_MISSION
    method: str = "proposed"
    profile: str = "ideal"
    speed: float = 1.0
    params_json: str | None = None
    mission_key: str | None = None  # hex of the mission key (see `uavsearch.transport.wire`); None: no tags
    zenoh_extra: str = "{}"  # JSON: Zenoh config paths -> values set last (--secure's TLS settings)

    @property
    def key(self) -> bytes | None:
        return bytes.fromhex(self.mission_key) if self.mission_key else None


def mission_params(scene: Scene, overrides: str | None = None) -> SearchParams:
    """Table 3 defaults fitted to the scene (grid, UAV count, a generated case's own values such as
    the 60x60 case's d_com), with JSON overrides from the launcher."""
    values: dict[str, Any] = json.loads(overrides) if overrides else {}
    for name, value in scene.params_defaults().items():
        values.setdefault(name, value)
    return SearchParams(**values)


@dataclass(frozen=True, kw_only=True)
class AgentConfig(ProcessConfig):
    """Start-up arguments of one agent process: the only thing agents share. Its times are mission
    seconds where a field says so and wall seconds (of the process's monotonic clock) elsewhere."""

    uav: int
    # mission seconds at most between two pose beacons (the keep-alive); a flight's start and end
    # send one at once as well (`uavsearch.agents.beacons`), so a peer's dead reckoning is exact
    beacon_period_s: float = 1.0
    # mission seconds between two refreshes of the neighbour set (the tick that also sends the
    # keep-alive beacon when it is due, and looks for the monitor)
    neighbour_refresh_s: float = 0.5
    # at most this many beacons reach an agent per wall second, whatever the team size: a team of K
    # beacons at least (K - 1) / budget wall seconds apart (beacons are all-to-all, K^2 deliveries)
    beacon_budget_per_s: float = 200.0
    # mission seconds after which an unheard neighbour is dropped (never under 3 beacon periods)
    neighbour_timeout_s: float = 2.0
    grant_timeout_s: float = 1.0  # mission seconds to wait for the grants of one request round
    loiter_retry_s: float = 2.0  # mission seconds between request retries while loitering
    min_wall_s: float = 0.02  # floor of the beacon and loiter periods in wall seconds
    neighbour_timeout_min_wall_s: float = 0.5  # a loaded host delays beacons: never expire faster
    grant_timeout_min_wall_s: float = 0.25  # a grant round trip through the router on a loaded host
    drain_timeout_s: float = 120.0  # wall seconds the agent waits for `report` after `stop`
    start_timeout_s: float = 120.0  # wall seconds the agent waits for `start`
    ready_period_s: float = 0.25  # wall seconds between `ready` announcements until `start` arrives
    exit_timeout_s: float = 10.0  # wall seconds the agent waits for `exit` after its final report
    # robust: wall seconds a suspended UAV waits for its peers' word before its final report (then it
    # reports, saying it is still suspended)
    resync_settle_s: float = 10.0
    # robust: wall seconds at least between two runs of the brain's timers, so that a deadline still
    # due after a run (a rounding of the clock) waits a little instead of spinning the loop
    timer_floor_s: float = 0.001
    warm_up: bool = True  # compile the brain's kernels before reporting ready (once per process)
    flight_time_scale: float = 1.0  # ablation only: 0 makes flights instant, as the lockstep cycle's
    state_dir: Path | None = None  # the crash journal's folder (`uavsearch.agents.journal`); None: none
    journal_fsync: bool = True  # fsync every journal entry (a simulation of one machine needs none)
    # a restarted UAV refuses what was sent before its start minus this (mission s): under any restart
    # delay, and over the senders' clock skew, so nothing sent to its earlier incarnation gets in
    incarnation_margin_s: float = 0.25
    takeover_after_s: float = 3.0  # robust: wall seconds a vanished peer has to come back or speak
    # robust: the succession watchdog wakes at each vanished peer's deadline (so a takeover is never
    # late) and at least every watch_period_s wall seconds to look at its own clock (a freeze; every
    # message, sensing and command looks too); well under freeze_gap_s
    watch_period_s: float = 1.0
    # robust: a wall-clock jump this long means this process was frozen; below the session lease
    # (10 s) plus takeover_after_s, so every freeze that can get it declared dead is noticed
    freeze_gap_s: float = 5.0
    monitor_grace_s: float = 2.0  # wall seconds the monitor's token may vanish before the agent stops
    # the kernels' backend in this process (`uavsearch.model.kernels`, same bits either way), set by
    # `run_agent`: numpy keeps numba (about 60 MiB) out of an agent process
    kernels: str = "numpy"
    nice: int = 0  # added to the process's niceness by `run_agent`
    max_start_lag_s: float = 60.0  # a longer lag behind the monitor's `start` means unsynchronised clocks
    # between periodic stats: `stats_period_s` mission seconds, at least `stats_min_period_s` wall
    # seconds, and longer for big teams, so that the monitor gets at most `stats_budget_per_s` of them
    # per wall second from the whole team (a mission at speed 50 reports every 25 mission s, a
    # simulated one at speed 1 every 5)
    stats_period_s: float = 5.0
    stats_min_period_s: float = 0.5
    stats_budget_per_s: float = 16.0
    # a team that needs nobody (`uavsearch.agents.standalone`): it starts by itself, from hellos
    # (`uavsearch.protocols.assembly`), instead of at the monitor's `start`
    self_start: bool = False
    start_at: float | None = None  # a start time of day from the mission file (then no proposal counts)
    assemble_margin_s: float = 1.0  # wall seconds from ready to the origin this UAV proposes
    assemble_deadline_s: float = 60.0  # wall seconds from ready after which a quorum may start
    quorum: int | None = None  # members (this one counted) that may start at the deadline; None: a majority
    # wall seconds to wait, before saying it is ready, for a monitor's liveliness token (the mission
    # file's `await_monitor_s`): a watched team starts only once its monitor hears it; 0: no wait
    await_monitor_s: float = 0.0
    hello_period_s: float = 0.25  # wall seconds between hellos before the start
    hello_running_s: float = 1.0  # after it (a late or restarted UAV joins on them)
    # write `uav-K.summary.json` beside the journal (needs state_dir): what `uavsearch collect` merges
    summary: bool = False
    # local termination: mission seconds a stopped UAV goes on flooding and gossiping before it
    # leaves by itself, when no monitor watches (the monitor's quiescence, by default)
    linger_s: float = 30.0
    # the view (`uavsearch.agents.view`): each stats report carries this UAV's belief map, max-pooled
    # to at most 32 x 32 cells and quantised on a log scale to one byte a cell (`belief_telemetry`),
    # and the region requests and grants its shim dropped since the last report, one by one
    belief_telemetry: bool = False
    # mission seconds between the DSF sessions of the quiescence after `stop` (records keep flooding)
    drain_period_s: float = 0.5
    # sense, move and arrive events per `batch` telemetry message (1: each event alone); a batch also
    # goes at the end of each detection phase and before any other event, so a search cycle (fly,
    # arrive, sense) is one message, and the monitor hears of an event at most a cycle late
    telemetry_batch: int = 16


@dataclass(frozen=True)
class Host:
    """What a mission process takes from whatever hosts it: its clock, its network and its scene.

    The defaults are the real ones: the real `Clock`, a Zenoh session built from the process's
    `ProcessConfig`, the scene file named there. The deterministic simulation
    (`uavsearch.agents.simulate`) hands the same agent and monitor code a virtual clock
    (`uavsearch.transport.clock.virtual_clock`), sessions of a loop-scheduled in-memory network and
    a scene already loaded. Agent and monitor code read time only through `clock`: its monotonic
    clock for timeouts, and its time of day (the clock every process of a mission shares) only to
    agree on when the mission started.
    """

    clock: Clock = field(default_factory=Clock)
    open_session: Callable[[], Any] | None = None  # None: Zenoh, from the ProcessConfig
    scene: Scene | None = None  # None: loaded from ProcessConfig.scene
    epoch: int | None = None  # the Bus's incarnation id; None: wall time in ns
    profile: Profile | None = None  # None: ProcessConfig.profile loaded by name or path
    pid: int | None = None  # the process id the agent reports; None: this OS process's
    observer: Any = None  # a simulated mission's observer (`uavsearch.agents.processes.Observer`)

    def load_profile(self, cfg: ProcessConfig) -> Profile:
        return self.profile if self.profile is not None else load_profile(cfg.profile)

    def load_scene(self, cfg: ProcessConfig) -> Scene:
        return self.scene if self.scene is not None else Scene.load(cfg.scene)


REAL_HOST = Host()
