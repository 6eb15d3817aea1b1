"""Real Zenoh on loopback: sessions and config files, ACL pass-through, the Bus in-process, the router
command, clean interpreter exit, and the two-process self-test against the issue's Done-when figures."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.helpers import next_item, recv_n, wait_until
from uavsearch.protocols.messages import DsfMessage
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus
from uavsearch.transport.selftest import run_selftest
from uavsearch.transport.session import (
    SessionError,
    SessionSpec,
    build_config,
    close_session,
    free_port,
    open_session,
)
from uavsearch.transport.wire_kinds import PoseBeacon

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy" / "zenoh"


# ----------------------------------------------------------------------------- sessions


def test_config_defaults_are_explicit_loopback_without_multicast():
    cfg = build_config(SessionSpec())
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("mode")) == "peer"
    for bad in ("tcp/[::]:0", "tcp/0.0.0.0:7447"):
        with pytest.raises(SessionError, match="every interface"):
            build_config(SessionSpec(listen=(bad,)))
    build_config(SessionSpec(listen=("tcp/[::]:0",), allow_any_interface=True))
    with pytest.raises(ValueError):
        SessionSpec(listen=("127.0.0.1:7447",))


@pytest.mark.parametrize("path", sorted(DEPLOY.glob("*.json5")), ids=lambda p: p.name)
def test_deploy_config_files_load_through_the_builder(path):
    cfg = build_config(SessionSpec(config_file=path))
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    text = path.read_text()
    if "tls:" in text:
        assert json.loads(cfg.get_json("transport/link/tls/root_ca_certificate")) or json.loads(
            cfg.get_json("transport/link/tls/listen_certificate")
        )
    if "access_control" in text:
        assert json.loads(cfg.get_json("access_control/enabled")) is True


def test_bad_config_file_is_refused_with_its_name(tmp_path):
    f = tmp_path / "bad.json5"
    f.write_text("{ mode: 'peer', listen: { endpoints: 7 } }")
    with pytest.raises(SessionError, match="bad.json5"):
        build_config(SessionSpec(config_file=f))


def test_acl_from_config_file_is_enforced(tmp_path):
    acl = tmp_path / "acl.json5"
    acl.write_text(
        textwrap.dedent("""
        { mode: "router",
          access_control: { enabled: true, default_permission: "allow",
            rules: [ { id: "no-dsf", messages: ["put"], flows: ["ingress", "egress"],
                       permission: "deny", key_exprs: ["uavsearch/*/dsf/**"] } ],
            subjects: [ { id: "lo", interfaces: ["lo"] } ],
            policies: [ { rules: ["no-dsf"], subjects: ["lo"] } ] } }
        """)
    )
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = open_session(SessionSpec(mode="router", listen=(ep,), config_file=acl))
    a = open_session(SessionSpec(mode="client", listen=(), connect=(ep,)))
    b = open_session(SessionSpec(mode="client", listen=(), connect=(ep,)))
    got: list[str] = []
    try:
        sub = b.declare_subscriber("uavsearch/**", lambda s: got.append(str(s.key_expr)))

        def put_both() -> None:
            a.put("uavsearch/m/dsf/0/1", b"x")
            a.put("uavsearch/m/pose/0", b"y")

        # repeat the allowed put until the subscription has propagated; the denied put goes first
        # each time, on the same ordered session, so its absence is decided by the time "pose" arrives
        wait_until(lambda: got, 10, step=0.02, what="the allowed put", poke=put_both)
        assert "uavsearch/m/pose/0" in got and "uavsearch/m/dsf/0/1" not in got
        sub.undeclare()
    finally:
        for s in (a, b, router):
            close_session(s)


# ----------------------------------------------------------------------------- Bus over Zenoh


async def test_bus_over_real_zenoh_with_liveliness():
    port = free_port()
    sa = open_session(SessionSpec(listen=(f"tcp/127.0.0.1:{port}",)))
    sb = open_session(SessionSpec(connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        async with Bus(sa, mission="it", me=0, position=lambda: (1.0, 1.0)) as a:
            alive = a.watch_alive()
            b = Bus(sb, mission="it", me=1)
            async with b:
                sub = b.subscribe([keys.DSF, keys.POSE])
                b.declare_alive()
                await next_item(alive, (1, True), 10)
                a.send(keys.DSF, DsfMessage(src=0, dst=1, hop=1, records=()), dst=1)
                a.send(keys.POSE, PoseBeacon(src=0, position=(1.0, 1.0), heading=0.0))
                got = await recv_n(sub, 2, 10)
                assert {m.channel for m in got} == {keys.DSF, keys.POSE}
                assert all(m.src == 0 and m.pos == (1.0, 1.0) for m in got)
            close_session(sb)  # crash detection: the token disappears with the session
            await next_item(alive, (1, False), 15)
    finally:
        close_session(sb)
        close_session(sa)


# ----------------------------------------------------------------------------- processes


def _env():
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    return env


@pytest.mark.processes
def test_interpreter_exit_does_not_hang_with_open_session():
    code = textwrap.dedent("""
        from uavsearch.transport.session import SessionSpec, open_session
        s = open_session(SessionSpec())
        sub = s.declare_subscriber("uavsearch/x/**", lambda sample: None)
        print("opened", flush=True)
    """)
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30, env=_env())
    assert out.returncode == 0, out.stderr
    assert "opened" in out.stdout
    assert time.monotonic() - t0 < 20


@pytest.mark.processes
def test_router_command_routes_clients_and_stops_on_sigterm():
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavsearch.cli", "router", "--listen", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    a = b = None
    try:
        line = proc.stdout.readline()
        assert "listening on" in line, (line, proc.poll())
        a = open_session(SessionSpec(mode="client", listen=(), connect=(ep,)))
        b = open_session(SessionSpec(mode="client", listen=(), connect=(ep,)))
        got: list[bytes] = []
        sub = b.declare_subscriber("uavsearch/r/**", lambda s: got.append(s.payload.to_bytes()))
        wait_until(
            lambda: got,
            10,
            step=0.02,
            what="a put through the router",
            poke=lambda: a.put("uavsearch/r/pose/0", b"hello"),
        )
        assert got and got[0] == b"hello"
        sub.undeclare()
    finally:
        for s in (a, b):
            if s is not None:
                close_session(s)
        proc.send_signal(signal.SIGTERM)  # our own child, by its pid
        try:
            rc = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert rc == 0


@pytest.mark.timing
def test_selftest_ideal_delivers_everything_once_in_order():
    r = run_selftest("ideal", 1500, rate=2000, timeout=60)
    assert r["sent"] == r["received"] == 1500
    assert r["delivered_fraction"] == 1.0
    assert r["duplicates"] == 0 and r["reordered"] == 0
    assert r["loss_runs"] == {"count": 0, "mean_length": 0.0}
    assert r["raw_messages"] == r["no_shim_messages"] == 1500
    # ideal adds nothing measurable: the paired median against the same path without the shim
    assert r["shim_added_ms"]["pairs"] == 1500 and r["shim_added_ms"]["p50"] < 1.0, r["shim_added_ms"]
    c = r["counters"]["dsf"]
    assert c["delivered"] == 1500 and not c["dropped"] and not c["rejected"] and not c["overflow"]
    assert r["elapsed_s"] < 60


def test_selftest_gilbert_elliott_done_when(tmp_path):
    # written as someone else would, from the schema, channels as in its example
    f = tmp_path / "ge.toml"
    f.write_text(
        'name = "ge-issue"\nseed = 7\n[[rule]]\nchannels = ["dsf", "region"]\n'
        'loss = { model = "gilbert-elliott", p = 0.05, r = 0.25, h = 0.0, k = 1.0 }\n'
    )
    r = run_selftest(str(f), 20_000, rate=2500, raw_messages=2000, timeout=60)
    assert abs(r["delivered_fraction"] - 5 / 6) <= 0.025, r
    assert abs(r["loss_runs"]["mean_length"] - 4.0) <= 0.5, r
    assert r["sent"] == 20_000 and r["duplicates"] == 0
    assert r["elapsed_s"] < 60


@pytest.mark.timing
def test_selftest_constant_delay_done_when(tmp_path):
    f = tmp_path / "d30.toml"
    f.write_text('name = "d30"\n[[rule]]\nchannels = ["*"]\ndelay = { base_ms = 30, jitter_ms = 0 }\n')
    r = run_selftest(str(f), 2000, rate=2000, timeout=60)
    assert 30.0 <= r["latency_ms"]["p50"] <= 45.0, r["latency_ms"]
    # the A/B measurement sees what the shim adds: the 30 ms, not the transport's own latency
    assert 29.5 <= r["shim_added_ms"]["p50"] <= 40.0, r["shim_added_ms"]
    assert r["no_shim_latency_ms"]["p50"] < 15.0, r["no_shim_latency_ms"]
    assert r["delivered_fraction"] == 1.0
    assert r["elapsed_s"] < 60


@pytest.mark.processes
def test_selftest_cli_json_schema(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "uavsearch.cli",
            "transport",
            "selftest",
            "--profile",
            "lossy-10",
            "--messages",
            "500",
            "--json",
            "-",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=_env(),
    )
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    for k in (
        "profile",
        "sent",
        "received",
        "delivered_fraction",
        "loss_runs",
        "duplicates",
        "reordered",
        "latency_ms",
        "raw_zenoh_latency_ms",
    ):
        assert k in r
    assert set(r["loss_runs"]) == {"count", "mean_length"}
    assert {"p50", "p99"} <= set(r["latency_ms"]) and {"p50", "p99"} <= set(r["raw_zenoh_latency_ms"])
    assert r["profile"] == "lossy-10" and r["sent"] == 500
    bad = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "transport", "selftest", "--profile", "nope"],
        capture_output=True,
        text=True,
        timeout=30,
        env=_env(),
    )
    assert bad.returncode == 2 and "no profile named" in bad.stderr


@pytest.mark.processes
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_cancels_and_closes_the_session(sig):
    code = textwrap.dedent("""
        import asyncio
        from uavsearch.transport import keys
        from uavsearch.transport.process import open_bus, run
        from uavsearch.transport.session import SessionSpec

        async def main():
            try:
                async with open_bus(SessionSpec(), mission="sig", me=0) as bus:
                    bus.subscribe([keys.DSF])
                    print("ready", flush=True)
                    await asyncio.Event().wait()
            finally:
                print("closed", bus.closed, bus.session.is_closed(), flush=True)

        try:
            run(main)
        except asyncio.CancelledError:
            print("cancelled", flush=True)
    """)
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(sig)  # our own child, by its pid
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "closed True True" in out and "cancelled" in out, (out, err)
