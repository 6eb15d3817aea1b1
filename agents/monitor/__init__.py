"""The monitor: the mission's measuring instrument, a separate process on the telemetry plane
(`uavsearch.agents.telemetry`).

It reads only the unfaulted telemetry plane (and liveliness), never a faulted channel, so the fault
shim cannot bias what it measures. It starts the mission once every agent is ready, replays the
agents' sensing actions, flights and messages into the simulator's own `Evaluator` (so C_first,
C_all, success, rho_rev, L_team, N_msg and payload are computed exactly as in the lockstep run),
announces T_end (coverage > coverage_stop) and stops the agents, and measures what the paper could
not see:

- `double_owned_max`: the most cells owned by two or more acting UAVs at once, checked on every
  region change (acting: its token present, not lost, not resynchronising after a restart or a
  freeze: an agent that may have been declared dead does not act on its cells until its peers told
  it what changed, and its last reported region may be the team's by then). Region telemetry is
  applied in causal order: an adoption waits for the owner's matching yield (same peer and nonce),
  so a reordering of telemetry between two agents cannot fake a double ownership (a yield always
  precedes its grant). A mission with a double ownership fails (exit 1, `failure` says so);
- `orphan_cells_end`: cells owned by no surviving UAV in the final regions (the part that belonged
  to a failed agent is also given as `orphan_cells_of_failed_agents`);
- `dsf_consistency`: of all (UAV, positive record) pairs that could be held at the end, the share
  actually held (the agents report their DSF record sets after a drain in which floods may
  complete). A pair "could be held" when the UAV sensed the record itself or some DSF message
  carrying it was sent to that UAV (seen in the senders' unfaulted `msg_sent` telemetry): 1.0 means
  every offer of the flood arrived and was merged; lost offers lower it. Algorithm 2 itself does
  not bring every record to every UAV — a record received before the last hop is forwarded only to
  the neighbours of that moment — so the absolute share, `dsf_coverage` (pairs held over surviving
  UAVs x positive records), is below 1 in the lockstep simulator too and is reported beside it;
- per-channel message counters (sent, arrived, delivered, dropped, duplicated, rejected) summed
  from the agents' transport counters.

It writes `metrics.json`, `telemetry.jsonl` and the figures (see `uavsearch.agents.tools.figures`).

The parts, composed rather than inherited: `base` (start-up arguments, the mission's scene and
parameters), `ledger` (the measurements: a sans-IO `Ledger`, one handler per telemetry model),
`intake` (the `Intake` that owns the ledger and feeds it: telemetry decoding, queueing and the
causal pump, liveliness), `results` (functions of the ledger: the metrics document and its table),
`control` (the `Monitor`: the start, stop, report and exit of the mission it runs) and `replay`
(the metrics rebuilt from a telemetry log).
"""

from .base import MonitorConfig
from .control import Monitor, run_monitor
from .results import format_table

__all__ = ["Monitor", "MonitorConfig", "format_table", "run_monitor"]
