"""`uavsearch router` and `uavsearch transport {selftest,bench,profiles}`: thin shells over Python functions."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ROUTER_HELP = """Run a Zenoh router inside this Python process (mode router), so that agents on one host or
many need nothing but this package. Listens on --listen (default tcp/127.0.0.1:7447); multicast
scouting stays off unless --multicast. --config loads a json5 zenoh config first (TLS/mTLS and
access control live there; see deploy/zenoh/). Stops on SIGINT/SIGTERM, closing the session."""

SELFTEST_HELP = """Start a sender and a receiver as two processes over real Zenoh on loopback and
send probes through the Bus and the fault shim with --profile, interleaved with raw zenoh-python puts
(no codec, no shim, no asyncio; with --rate 0 the raw probes go first), and report what the receiver
measured: sent, received, delivered_fraction (distinct sequence numbers / sent), loss_runs
{count, mean_length} (maximal runs of consecutive missing numbers), duplicates, reordered,
latency_ms {p50, p99}, raw_zenoh_latency_ms {p50, p99} and the p50 overhead ratio."""

BENCH_HELP = """Latency p50/p99 (paced) and messages per second (unpaced) through the shim with the
`ideal` profile against raw zenoh-python, measured in the same run; prints the ratios."""


def register(sub: Any) -> None:
    router = sub.add_parser("router", help="run a Zenoh router in this process", description=ROUTER_HELP)
    router.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447)")
    router.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="other router to connect to (repeatable)")
    router.add_argument("--config", type=Path, default=None, help="json5 zenoh config file loaded first")
    router.add_argument("--multicast", action="store_true", help="enable multicast scouting (off by default)")
    router.add_argument("--allow-any-interface", action="store_true",
                        help="allow listening on [::] / 0.0.0.0 (refused by default)")
    router.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds (default: run until a signal)")
    router.set_defaults(func=_cmd_router)

    transport = sub.add_parser("transport", help="transport self-test, benchmark and fault profiles",
                               description="Zenoh transport tools.")
    tsub = transport.add_subparsers(dest="transport_command", metavar="SUBCOMMAND", required=True)

    st = tsub.add_parser("selftest", help="two-process delivery test through the fault shim",
                         description=SELFTEST_HELP)
    st.add_argument("--profile", default="ideal", help="shipped profile name or path to a TOML file")
    st.add_argument("--messages", type=int, default=2000, help="probes through the shim (default 2000)")
    st.add_argument("--rate", type=float, default=2000.0,
                    help="messages per second, both phases (default 2000; 0 = unpaced)")
    st.add_argument("--raw-messages", type=int, default=None,
                    help="probes in the raw phase (default min(messages, 5000))")
    st.add_argument("--channel", default="dsf", help="faulted channel the probes use (default dsf)")
    st.add_argument("--distance", type=float, default=0.0,
                    help="cells between the sender's stamped position and the receiver's (radio profiles)")
    st.add_argument("--timeout", type=float, default=60.0, help="seconds before giving up (default 60)")
    st.add_argument("--json", dest="json_path", default=None, metavar="PATH|-",
                    help="write the report as JSON to PATH, or to stdout with -")
    st.set_defaults(func=_cmd_selftest)

    bench = tsub.add_parser("bench", help="shim (ideal) vs raw zenoh latency and throughput",
                            description=BENCH_HELP)
    bench.add_argument("--messages", type=int, default=5000)
    bench.add_argument("--rate", type=float, default=2000.0, help="paced rate for the latency run")
    bench.add_argument("--json", dest="json_path", default=None, metavar="PATH|-")
    bench.set_defaults(func=_cmd_bench)

    prof = tsub.add_parser("profiles", help="list shipped fault profiles or validate one",
                           description="List the shipped profiles, or validate --check NAME|PATH.")
    prof.add_argument("--check", default=None, metavar="NAME|PATH")
    prof.set_defaults(func=_cmd_profiles)


def _emit(report: dict[str, Any], json_path: str | None, table: list[tuple[str, Any]]) -> None:
    if json_path == "-":
        json.dump(report, sys.stdout, indent=2, default=_nan)
        sys.stdout.write("\n")
        return
    if json_path:
        Path(json_path).write_text(json.dumps(report, indent=2, default=_nan) + "\n", encoding="utf-8")
    width = max(len(k) for k, _ in table)
    for k, v in table:
        print(f"{k:<{width}}  {v}")


def _nan(v: Any) -> Any:
    return None if isinstance(v, float) and math.isnan(v) else str(v)


def _cmd_selftest(args: argparse.Namespace) -> int:
    from uavsearch.transport.faults import ProfileError
    from uavsearch.transport.logs import configure_logging
    from uavsearch.transport.selftest import run_selftest

    configure_logging()
    if args.rate:
        eta = max(args.messages, args.raw_messages or min(args.messages, 5000)) / args.rate
        print(f"selftest: {args.messages} probes through profile {args.profile} at {args.rate:g}/s, "
              f"about {eta + 2:.0f} s", file=sys.stderr, flush=True)
    try:
        r = run_selftest(args.profile, args.messages, rate=args.rate or None,
                         raw_messages=args.raw_messages, channel=args.channel, timeout=args.timeout,
                         receiver_pos=(args.distance, 0.0))
    except (ProfileError, ValueError, RuntimeError) as exc:
        print(f"uavsearch transport selftest: {exc}", file=sys.stderr)
        return 2
    lat, raw = r["latency_ms"], r["raw_zenoh_latency_ms"]
    _emit(r, args.json_path, [
        ("profile", r["profile"]),
        ("sent", r["sent"]),
        ("received", r["received"]),
        ("delivered_fraction", f"{r['delivered_fraction']:.4f}"),
        ("loss_runs", f"{r['loss_runs']['count']} runs, mean length {r['loss_runs']['mean_length']:.3f}"),
        ("duplicates", r["duplicates"]),
        ("reordered", r["reordered"]),
        ("latency_ms p50 / p99", f"{lat['p50']:.3f} / {lat['p99']:.3f}"),
        ("raw zenoh p50 / p99", f"{raw['p50']:.3f} / {raw['p99']:.3f}"),
        ("overhead ratio p50", r["overhead_ratio_p50"]),
        ("elapsed_s", r["elapsed_s"]),
    ])
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from uavsearch.transport.logs import configure_logging
    from uavsearch.transport.selftest import run_bench

    configure_logging()
    try:
        r = run_bench(args.messages, rate=args.rate)
    except (ValueError, RuntimeError) as exc:
        print(f"uavsearch transport bench: {exc}", file=sys.stderr)
        return 2
    lat, thr = r["latency_ms"], r["throughput_msgs_per_s"]
    _emit(r, args.json_path, [
        ("messages", r["messages"]),
        ("latency p50/p99 ms, shim ideal", f"{lat['shim_ideal']['p50']:.3f} / {lat['shim_ideal']['p99']:.3f}"),
        ("latency p50/p99 ms, raw zenoh", f"{lat['raw_zenoh']['p50']:.3f} / {lat['raw_zenoh']['p99']:.3f}"),
        ("latency p50/p99 ms, raw+asyncio", f"{lat['raw_zenoh_asyncio']['p50']:.3f} / {lat['raw_zenoh_asyncio']['p99']:.3f}"),
        ("latency p50/p99 ms, bridge no shim", f"{lat['bridge_no_shim']['p50']:.3f} / {lat['bridge_no_shim']['p99']:.3f}"),
        ("latency ratio p50 (shim/raw)", r["latency_ratio_p50"]),
        ("latency ratio p50 (shim/raw+asyncio)", r["latency_ratio_p50_vs_raw_asyncio"]),
        ("latency ratio p50 (shim/bridge)", r["latency_ratio_p50_shim_vs_bridge"]),
        ("msgs/s, shim ideal", thr["shim_ideal"]),
        ("msgs/s, raw zenoh", thr["raw_zenoh"]),
        ("throughput ratio (shim/raw)", r["throughput_ratio"]),
        ("elapsed_s", r["elapsed_s"]),
    ])
    return 0


def _cmd_profiles(args: argparse.Namespace) -> int:
    from uavsearch.transport.faults import ProfileError, builtin_profiles, load_profile

    if args.check:
        try:
            p = load_profile(args.check)
        except ProfileError as exc:
            print(exc, file=sys.stderr)
            return 2
        print(f"{p.name}: ok ({len(p.rule)} rules, {len(p.partition)} partitions, "
              f"radio {'d_com=' + str(p.radio.d_com) if p.radio else 'off'})")
        return 0
    for name in builtin_profiles():
        print(f"{name:<14} {load_profile(name).description}")
    return 0


def _cmd_router(args: argparse.Namespace) -> int:
    from uavsearch.transport.logs import configure_logging
    from uavsearch.transport.router import run_router
    from uavsearch.transport.session import SessionError, SessionSpec

    configure_logging()
    listen = tuple(args.listen) if args.listen else (None if args.config else ("tcp/127.0.0.1:7447",))
    try:
        spec = SessionSpec(mode="router", listen=listen,
                           connect=tuple(args.connect) if args.connect else None,
                           config_file=args.config, multicast_scouting=args.multicast,
                           allow_any_interface=args.allow_any_interface)
        return run_router(spec, duration=args.duration)
    except SessionError as exc:
        print(f"uavsearch router: {exc}", file=sys.stderr)
        return 2
