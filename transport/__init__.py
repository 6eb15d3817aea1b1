"""uavsearch.transport: Zenoh sessions, key expressions, the codec boundary, the asyncio bridge and the fault shim.

Modules (import them directly; this package imports nothing so that `uavsearch --help` stays fast):

| module     | what it gives                                                                        |
|------------|--------------------------------------------------------------------------------------|
| `session`  | `SessionSpec`, `build_config`, `open_session`, `close_session`, `free_port`          |
| `keys`     | the key-expression schema (table in its docstring), channel names, parse/build       |
| `bus`      | `Bus` (send / subscribe / counters / liveliness), `Subscription`, `Received`         |
| `faults`   | profiles (`load_profile`, `Profile`), the sans-IO shim (`FaultShim`, `LinkShim`)     |
| `runtime`  | `open_bus` (session + Bus closed on every exit path), `run` (signals -> cancellation)|
| `memory`   | `MemoryNetwork`: in-memory stand-in for a Zenoh network (tests, experiments)         |
| `router`   | `serve_router`, `run_router` (`uavsearch router`)                                    |
| `selftest` | `run_selftest`, `run_bench` (`uavsearch transport selftest|bench`)                   |

The envelope codec itself is in the core, `uavsearch.wire` (bodies in `uavsearch.messages` and
`uavsearch.wire_kinds`), because the simulator counts payload bytes with it.
"""
