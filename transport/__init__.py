"""uavsearch.transport: Zenoh sessions, key expressions, the codec boundary, the asyncio bridge and the
fault shim.

Modules (import them directly; this package imports nothing so that `uavsearch --help` stays fast):

| module       | what it gives                                                                         |
|--------------|---------------------------------------------------------------------------------------|
| `wire`       | the envelope and its pure codec (replay guard, counted rejections)                    |
| `wire_kinds` | runtime bodies that are not brain messages: pose beacons, telemetry, control, probes  |
| `session`    | `SessionSpec`, `build_config`, `open_session`, `close_session`, `free_port`           |
| `keys`       | the key-expression schema (table in its docstring), channel names, parse/build        |
| `bus`        | `Bus` (send / subscribe / counters / liveliness), `Subscription`, `Received`          |
| `faults`     | profiles (`load_profile`, `Profile`), the sans-IO shim (`FaultShim`, `LinkShim`)      |
| `process`    | `open_bus` (session + Bus, closed on every exit path), `run`, `die_with_parent`       |
| `logs`       | `configure_logging`: the one structlog set-up of every process                        |
| `memory`     | `MemoryNetwork`: in-memory stand-in for a Zenoh network (tests, experiments)          |
| `router`     | `serve_router`, `run_router` (`uavsearch router`)                                     |
| `selftest`   | `run_selftest`, `run_bench` (`uavsearch transport selftest|bench`)                    |

`process.run` turns SIGINT/SIGTERM into cancellation of the main task. The brain's own message bodies
(and the payload bytes the simulator counts) are in the core, `uavsearch.protocols.messages`; this
package adds the envelope around them.
"""
