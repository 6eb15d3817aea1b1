"""A mission as a Rerun recording, made from what the monitor sees: the telemetry plane (each UAV's
sensing actions, flights, regions, messages sent, stats and decisions) and the observer's side (the
scene, the fault schedule). Nothing here runs in an agent, and no agent does extra work for it.

Entities, on one timeline `mission` (mission seconds):

- `/map/regions` — who owns each cell (each UAV's colour, pale), as they change;
- `/map/inspection` — the inspection status of Fig. 8: never inspected, inspected once, by two or
  more UAVs;
- `/map/uav<K>` — each UAV's position and heading, `/map/uav<K>/path` its trajectory (the legs
  L_team counts), `/map/uav<K>/after_t_end` its flights after the monitor's T_end (under the
  paper's rule L_team stops counting there; dimmer) and `/map/uav<K>/fov` its detection disc
  (R_max);
- `/map/found` — targets as they are found; `/map/truth` — every target, hidden in the default
  view (add it to the view to show them);
- `/map/records` — the cells of positive DSF records as they spread (one point per record and
  holder: the more UAVs hold it, the more points);
- `/belief/uav<K>` — each UAV's belief map as its stats reports carry it (`belief_telemetry`: at
  most 32 x 32 cells, max-pooled, log scale, one byte a cell), and `/belief/team` the max of the
  latest of every UAV;
- `/plots/coverage/team` and `/plots/targets/found`; `/plots/messages/<channel>` — messages sent;
- `/log/protocol` (region requests and grants, decisions, resyncs), `/log/records` (DSF records
  sent), `/log/faults` (process faults, partitions, drops counted by the receivers); a region
  request or grant the receiver's shim dropped is logged in `/log/protocol` one by one, at the
  time it was dropped, named after the latest such message its sender sent it.

Map images are logged at most every `frame_s` mission seconds (0.5), and at the end.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable
from typing import Any

import numpy as np
import structlog

from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import Scene

from .. import telemetry as tm
from .adapter import Canvas

log = structlog.get_logger("uavsearch.view")


def palette(k: int) -> list[tuple[int, int, int]]:
    out = []
    for u in range(k):
        r, g, b = colorsys.hsv_to_rgb(u / max(k, 1), 0.75, 0.95)
        out.append((int(r * 255), int(g * 255), int(b * 255)))
    return out


def heat(q: np.ndarray) -> np.ndarray:
    """One byte a cell (0 low, 255 high) as RGB: black, red, yellow, white."""
    x = q.astype(float) / 255.0
    r = np.clip(3 * x, 0, 1)
    g = np.clip(3 * x - 1, 0, 1)
    b = np.clip(3 * x - 2, 0, 1)
    return (np.stack([r, g, b], axis=-1) * 255).astype(np.uint8)


def _xy(pos: tuple[float, float]) -> list[float]:
    """A grid position (row, column) as the image's (x, y) of the cell's centre."""
    return [float(pos[1]) + 0.5, float(pos[0]) + 0.5]


class MissionRecorder:
    """Feed it the monitor's telemetry events in causal order (`event`), and `close` it at the end."""

    def __init__(
        self,
        canvas: Canvas,
        scene: Scene,
        params: SearchParams,
        k: int,
        *,
        frame_s: float = 0.5,
    ) -> None:
        self.c = canvas
        self.k = k
        self.grid = scene.grid_size
        self.params = params
        self.colors = palette(k)
        self.frame_s = frame_s
        self.owner = np.full(self.grid, -1, dtype=int)
        self.inspectors = np.zeros(self.grid, dtype=np.uint8)  # how many UAVs inspected a cell (capped)
        self.seen_by = np.zeros((k, *self.grid), dtype=bool)
        self.targets = {(int(t[0]), int(t[1])) for t in scene.truth.targets}
        self.found: set[tuple[int, int]] = set()
        self.paths: list[list[list[float]]] = [[] for _ in range(k)]  # the legs L_team counts
        # the flights after T_end (under the paper's rule L_team stops counting there): their own
        # strips, one per stretch, and whether the current leg is one of them
        self.after: list[list[list[list[float]]]] = [[] for _ in range(k)]
        self.late_leg: dict[int, bool] = {}
        self.here: list[list[float]] = [_xy(s) for s in scene.starts]
        self.here0 = [_xy(s) for s in scene.starts]
        # whether the monitor's T_end has passed (its ledger's, set by the monitor); never, by default
        self.ended: Callable[[], bool] = lambda: False
        self.records: dict[tuple[int, int], tuple[int, int]] = {}  # record id -> cell (positives)
        self.holders: dict[tuple[int, int], set[int]] = {}
        self.sent: dict[str, int] = {}
        self.beliefs: dict[int, np.ndarray] = {}
        self.flying: dict[int, bool] = {}
        self.legs: list[list[tm.Move | tm.Arrive]] = [[] for _ in range(k)]  # each UAV's, as they came
        # None while live (the split at T_end follows `ended`); then `settle_paths`' T_end
        self._settled: tuple[float | None] | None = None
        self.dropped: dict[tuple[int, str, str], int] = {}
        # region messages sent, per (sender, receiver, channel): (mission t, what), to name a drop
        self.region_sent: dict[tuple[int, int, str], list[tuple[float, str]]] = {}
        self.t = 0.0
        self._frame_at = -np.inf
        self._dirty = False
        canvas.blueprint(k)
        canvas.at(0.0)
        truth = sorted(self.targets)
        if truth:
            canvas.points("/map/truth", [_xy(t) for t in truth], (255, 255, 255), 0.45, static=True)
        for u, start in enumerate(scene.starts):
            self.paths[u].append(_xy(start))
        self._frame(force=True)

    # -- the events --------------------------------------------------------------------------------
    def event(self, src: int, ev: tm.TelemetryEvent) -> None:
        if not 0 <= src < self.k:
            return
        self.t = max(self.t, float(ev.t))
        self.c.at(ev.t)
        if isinstance(ev, tm.Sense):
            self._sense(src, ev)
        elif isinstance(ev, (tm.Move, tm.Arrive)):
            self._fly(src, ev)
        elif isinstance(ev, tm.Ready) and ev.region is not None:
            self._region(src, ev.region)
        elif isinstance(ev, tm.Region):
            self._region(src, ev.region)
            cause = ev.cause
            if cause.type not in (None, "initial"):
                peer = "" if cause.peer is None else f" with UAV {cause.peer}"
                self.c.text(
                    "/log/protocol", f"UAV {src}: region {cause.type}{peer} ({int(self._owned(src))} cells)"
                )
        elif isinstance(ev, tm.MsgSent):
            self._message(src, ev)
        elif isinstance(ev, tm.Stats):  # Final too
            self._drops(src, ev)
            if ev.belief is not None and ev.belief_shape is not None:
                self._belief(src, tm.belief_from_hex(ev.belief, ev.belief_shape))
        elif isinstance(ev, tm.TeamStopped):
            self.c.text(
                "/log/protocol",
                f"UAV {src} stops: UAV {ev.by} decided at {ev.at:.1f} s (estimate {ev.estimate:.3f})",
                "WARN",
            )
        elif isinstance(ev, (tm.Resync, tm.Resumed, tm.DeclaredDead, tm.Error)):
            self.c.text("/log/protocol", f"UAV {src}: {ev.event} {ev.model_dump(exclude={'t'})}", "WARN")
        self._frame()

    def fault(self, t: float, line: str) -> None:
        """A process fault or a partition as the observer saw it happen."""
        self.c.at(t)
        self.c.text("/log/faults", line, "WARN")

    def partitions(self, profile: Any) -> None:
        """The profile's partitions (`uavsearch.transport.faults.Profile`), when they start and heal."""
        for p in getattr(profile, "partition", ()):
            groups = " | ".join(",".join(str(u) for u in g) for g in p.groups)
            self.fault(p.start_s, f"partition {groups} on {','.join(p.channels)}")
            self.fault(p.end_s, f"partition {groups} healed")

    def _owned(self, src: int) -> int:
        return int((self.owner == src).sum())

    def _sense(self, src: int, ev: tm.Sense) -> None:
        cell = (int(ev.cell[0]), int(ev.cell[1]))
        if not (0 <= cell[0] < self.grid[0] and 0 <= cell[1] < self.grid[1]):
            return
        if not self.seen_by[src][cell]:
            self.seen_by[src][cell] = True
            self.inspectors[cell] = min(2, int(self.inspectors[cell]) + 1)
            self._dirty = True
        if ev.z == 1 and cell in self.targets and cell not in self.found:
            self.found.add(cell)
            self.c.points("/map/found", [_xy(t) for t in sorted(self.found)], (255, 215, 0), 0.6)
            self.c.text("/log/protocol", f"UAV {src} found the target at {cell}", "WARN")
            self.c.scalar("/plots/targets/found", len(self.found))
        if ev.z == 1:
            self.records[(src, ev.seq)] = cell
            self._hold(src, (src, ev.seq))

    def _fly(self, src: int, ev: tm.Move | tm.Arrive) -> None:
        """A leg, as L_team counts it: the trajectory takes it in whole when the UAV sets off, and
        its end is moved to where the UAV stopped when a flight is cut short. After T_end (the
        ledger's, `ended`) L_team counts no more: a leg begun then goes to `/after_t_end`, and a
        counted leg cut short then stays whole in the trajectory, as in L_team."""
        if self._settled is None:
            self.legs[src].append(ev)
            late = self.ended()
        else:
            (t_end,) = self._settled
            late = t_end is not None and ev.t >= t_end
        path = self.paths[src]
        if isinstance(ev, tm.Move):
            target: list[float] | None = _xy(ev.to)
            here = self.here[src] if ev.frm is None else _xy(ev.frm)
            if late:
                stretches = self.after[src]
                if not stretches or stretches[-1][-1] != here:
                    stretches.append([here])
                stretches[-1].append(_xy(ev.to))
            else:
                if ev.frm is not None and (not path or path[-1] != here):
                    path.append(here)
                path.append(_xy(ev.to))
            self.flying[src], self.late_leg[src] = True, late
        else:
            target, here = None, _xy(ev.pos)
            if self.flying.get(src) and self.late_leg.get(src) and self.after[src]:
                self.after[src][-1][-1] = here
            elif self.flying.get(src) and path:
                if not late:
                    path[-1] = here
            elif late:
                self.after[src].append([here])
            else:
                path.append(here)
            self.flying[src] = False
        self.here[src] = here
        if self._settled is not None:  # (`settle_paths` draws each trajectory once, at the end)
            return
        color = self.colors[src]
        self.c.points(f"/map/uav{src}", [here], color, 0.7, labels=[f"UAV {src}"])
        self._trajectory(src)
        r = self.params.r_max
        ring = [[here[0] + r * np.cos(a), here[1] + r * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 33)]
        self.c.strips(f"/map/uav{src}/fov", [ring], color, 0.06)
        if target is not None:
            self.c.strips(f"/map/uav{src}/heading", [[here, target]], color, 0.05)
        else:
            self.c.clear(f"/map/uav{src}/heading")

    def settle_paths(self, t_end: float | None) -> None:
        """Draw every UAV's trajectory again from its legs, split at the mission's `t_end` by mission
        time, as L_team counts them (None: nothing after it). Live, the split follows the ledger's
        `ended`, in the order telemetry arrived: a leg that arrived in a batch after another UAV's
        sensing crossed the threshold can be on the wrong side of it there."""
        self._settled = (t_end,)
        for u in range(self.k):
            self.paths[u], self.after[u] = [self.here0[u]], []
            self.flying.pop(u, None)
            self.late_leg.pop(u, None)
            self.here[u] = self.here0[u]
            for ev in self.legs[u]:
                self._fly(u, ev)
            self._trajectory(u)

    def _trajectory(self, src: int) -> None:
        color = self.colors[src]
        self.c.strips(f"/map/uav{src}/path", [self.paths[src]], color, 0.12)
        if self.after[src]:
            dim = (color[0] // 2 + 64, color[1] // 2 + 64, color[2] // 2 + 64)
            self.c.strips(f"/map/uav{src}/after_t_end", self.after[src], dim, 0.06)
        else:
            self.c.clear(f"/map/uav{src}/after_t_end")

    def _region(self, src: int, text: str) -> None:
        region = tm.region_from_hex(text, self.grid)
        self.owner[(self.owner == src) & ~region] = -1
        self.owner[region] = src
        self._dirty = True

    def _message(self, src: int, ev: tm.MsgSent) -> None:
        self.sent[ev.channel] = self.sent.get(ev.channel, 0) + 1
        self.c.scalar(f"/plots/messages/{ev.channel.replace('/', '_')}", self.sent[ev.channel])
        body = ev.body
        to = "everyone" if ev.dst >= 65535 else f"UAV {ev.dst}"
        if ev.kind == "dsf":
            recs = [r for r in body.get("r", []) if isinstance(r, list) and len(r) >= 5]
            for r in recs:
                rid, cell = (int(r[0]), int(r[1])), (int(r[2]), int(r[3]))
                if int(r[4]) == 1:
                    self.records.setdefault(rid, cell)
                    self._hold(ev.dst, rid)
            if recs:
                ids = ", ".join(f"{r[0]}:{r[1]}" for r in recs[:6])
                self.c.text("/log/records", f"UAV {src} -> {to}: {len(recs)} records ({ids})")
        elif ev.kind in ("region_request", "region_grant"):
            cells = body.get("c") or body.get("y") or []
            what = f"{ev.kind.replace('_', ' ')} ({len(cells)} cells)"
            self.c.text("/log/protocol", f"UAV {src} -> {to}: {what}")
            self.region_sent.setdefault((src, ev.dst, ev.channel), []).append((float(ev.t), what))
        elif ev.kind == "coverage" and body.get("s") is not None:
            self.c.text("/log/protocol", f"UAV {src} -> {to}: the team's stop decision {body['s']}")

    def _hold(self, uav: int, rid: tuple[int, int]) -> None:
        """A record offered to (or made by) `uav`: shown as held (the shim may still drop it: the
        receivers' drop counters are in `/log/faults`)."""
        if not 0 <= uav < self.k:
            return
        held = self.holders.setdefault(rid, set())
        if uav in held:
            return
        held.add(uav)
        xy, colors = [], []
        for r, holders in sorted(self.holders.items()):
            cell = self.records.get(r)
            if cell is None:
                continue
            for i, h in enumerate(sorted(holders)):  # one point per holder, side by side in the cell
                xy.append([cell[1] + 0.2 + 0.15 * i, cell[0] + 0.8])
                colors.append(self.colors[h])
        self.c.points("/map/records", xy, colors, 0.08)

    def _drops(self, src: int, ev: tm.Stats) -> None:
        for t, channel, sender, reason in ev.drops:  # region messages, one by one, at their time
            sent = [w for ts, w in self.region_sent.get((sender, src, channel), []) if ts <= t + 1e-3]
            what = sent[-1] if sent else channel.replace("/", " ")  # the latest it can have been
            self.c.at(t)
            self.c.text("/log/protocol", f"UAV {sender} -> UAV {src}: {what} DROPPED by the shim ({reason})")
        if ev.drops:
            self.c.at(ev.t)
        for channel, counters in ev.counters.items():
            for reason, n in dict(counters.get("dropped", {})).items():
                key = (src, channel, reason)
                new = int(n) - self.dropped.get(key, 0)
                if new > 0:
                    self.c.text("/log/faults", f"UAV {src} dropped {new} {channel} messages ({reason})")
                    self.dropped[key] = int(n)

    def _belief(self, src: int, q: np.ndarray) -> None:
        """A UAV's belief (log scale, one byte a cell) as a heat map, and the team's max of the
        latest ones."""
        self.beliefs[src] = q
        self.c.image(f"/belief/uav{src}", heat(q))
        team = np.maximum.reduce([b for b in self.beliefs.values() if b.shape == q.shape])
        self.c.image("/belief/team", heat(team))

    # -- the maps --------------------------------------------------------------------------------
    def _frame(self, force: bool = False) -> None:
        if not force and (not self._dirty or self.t - self._frame_at < self.frame_s):
            return
        self._frame_at, self._dirty = self.t, False
        m, n = self.grid
        regions = np.full((m, n, 3), 40, dtype=np.uint8)
        for u, color in enumerate(self.colors):
            regions[self.owner == u] = [int(40 + 0.45 * c) for c in color]
        self.c.image("/map/regions", regions, layer=-20.0)
        status = np.zeros((m, n, 4), dtype=np.uint8)  # over the regions: once pale, twice orange
        status[self.inspectors == 1] = (255, 255, 255, 90)
        status[self.inspectors >= 2] = (255, 140, 0, 170)
        self.c.image("/map/inspection", status)
        self.c.scalar("/plots/coverage/team", float((self.inspectors > 0).mean()))

    def close(self) -> None:
        self._frame(force=True)
        self.c.close()


def open_recorder(cfg: Any, setup: Any, host: Any) -> MissionRecorder | None:
    """The monitor's recorder (`MonitorConfig.record` / `view_url`), or None when Rerun is not
    installed or the server cannot be reached (logged: the mission goes on unrecorded)."""
    from .adapter import ViewUnavailable

    try:
        canvas = Canvas(cfg.mission, cfg.record, cfg.view_url)
        rec = MissionRecorder(canvas, setup.scene, setup.params, setup.k)
        try:
            rec.partitions(host.load_profile(cfg))  # a simulated host holds the drawn profile
        except (OSError, ValueError):  # the profile is the agents' business: the view goes on without
            pass
        return rec
    except ViewUnavailable as exc:
        log.warning("not_recorded", reason=str(exc))
    except Exception as exc:  # a file that cannot be written, a server that refuses
        log.warning("not_recorded", reason=f"{type(exc).__name__}: {exc}"[:200])
    return None
