"""The watch over the peers' liveliness and silence, and over this process's own clock (sans-IO).

Every time is monotonic seconds handed in. A peer is `gone` from when its liveliness token vanished
(or from this start, when it was never seen); a message from it while its token is missing restarts
that time, its token coming back ends it. A peer gone for `takeover_after_s` is due to be declared
dead (robust succession). A jump of this process's clock by more than `freeze_gap_s` between two
looks means this process was frozen (SIGSTOP, a suspended VM): the peers then get the full timeout
again, since this process was away, not they. The monitor's token may vanish for `monitor_grace_s`
before this UAV takes the monitor for lost.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass


@dataclass(frozen=True)
class Due:
    """A peer gone for `after_s` seconds, at least the takeover timeout."""

    peer: int
    after_s: float


class PeerWatch:
    """Liveliness and silence of `peers` (every UAV of the team but this one) and of the monitor."""

    def __init__(
        self, peers: Collection[int], takeover_after_s: float, freeze_gap_s: float, monitor_grace_s: float
    ) -> None:
        self.peers = sorted(peers)
        self.takeover_after_s = takeover_after_s
        self.freeze_gap_s = freeze_gap_s
        self.monitor_grace_s = monitor_grace_s
        self.alive: set[int] = set()  # peers whose liveliness token is present
        self.gone_since: dict[int, float] = {}  # peers without token or word -> since
        self.last_look: float | None = None  # the watchdog's last look; None: not watching
        self.monitor_gone_since: float | None = None  # the monitor's token vanished then

    # -- tokens and messages -------------------------------------------------------------------------
    def token(self, peer: int, alive: bool, now: float) -> None:
        """`peer`'s liveliness token appeared (`alive`) or vanished at `now`."""
        if alive:
            self.alive.add(peer)
            self.gone_since.pop(peer, None)
        else:
            self.alive.discard(peer)
            self.gone_since.setdefault(peer, now)

    def spoke(self, peer: int, now: float) -> None:
        """A message from `peer` arrived at `now`: not gone, or (its token missing) gone from now."""
        if peer in self.gone_since:
            if peer in self.alive:
                del self.gone_since[peer]
            else:
                self.gone_since[peer] = now

    def monitor_token(self, alive: bool, now: float) -> None:
        """The monitor's liveliness token appeared or vanished at `now`."""
        self.monitor_gone_since = None if alive else now

    def monitor_lost(self, now: float) -> bool:
        """The monitor's token has been gone for `monitor_grace_s`."""
        since = self.monitor_gone_since
        return since is not None and now - since >= self.monitor_grace_s

    # -- the watchdog -----------------------------------------------------------------------------------
    def watch(self, now: float) -> None:
        """Start watching at `now` (the mission's start): every peer not alive is gone from now."""
        self.last_look = now
        for k in self.peers:
            if k not in self.alive:
                self.gone_since.setdefault(k, now)  # never seen since this start

    def look(self, now: float) -> float | None:
        """The watchdog looks at `now`: the clock's jump since its last look when this process was
        frozen (longer than `freeze_gap_s`; every peer already gone, and the monitor, then get
        their full timeout again), else None (also before `watch`)."""
        if self.last_look is None:
            return None
        gap = now - self.last_look
        self.last_look = now
        if gap <= self.freeze_gap_s:
            return None
        # we were away, not they: a peer that was already gone gets its full timeout again; one
        # whose token is present stays alive (it may be silent only because a partition cuts it
        # off: declaring it dead would let this UAV take cells a live UAV owns)
        for k in self.gone_since:
            self.gone_since[k] = now
        if self.monitor_gone_since is not None:
            self.monitor_gone_since = now
        return gap

    def due(self, now: float) -> list[Due]:
        """Peers gone for at least `takeover_after_s` at `now`, in order (those already declared dead
        among them: the caller knows which)."""
        return [
            Due(peer, now - since)
            for peer, since in sorted(self.gone_since.items())
            if now - since >= self.takeover_after_s
        ]

    def next_due(self, skip: Collection[int] = ()) -> float | None:
        """When the next peer (not in `skip`: those already declared dead) becomes due, or None."""
        times = [since for peer, since in self.gone_since.items() if peer not in skip]
        return min(times) + self.takeover_after_s if times else None
