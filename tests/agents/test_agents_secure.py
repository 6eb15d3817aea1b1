"""A `--secure` mission: mutual TLS on every link and the router's access policy. A session without a
certificate cannot reach it; a session holding agent 1's certificate (and, as a compromised agent
would, the mission key) is connected and may put as agent 1, but nothing it puts as agents 0, 2 or 3
reaches anyone, and the mission is unchanged."""

from __future__ import annotations

import asyncio
import json
import secrets
import threading
import time
from pathlib import Path

import pytest
import zenoh

from tests.helpers import async_wait_until, launch_mission
from uavsearch.agents.config import KEY_ENV
from uavsearch.agents.tools.attack import FORGED_SEQ0, attack
from uavsearch.transport import wire
from uavsearch.transport.secure import Certs, make_certs, secure_spec, uav_cn
from uavsearch.transport.session import SessionSpec, close_session, open_session

pytestmark = [pytest.mark.timeout(150), pytest.mark.processes]
MISSION = "sec"
SEED = 56  # every first look at a target detects it (tests/agents/test_agents_mission.py)


def _client(certs: Certs, who: str, endpoint: str) -> SessionSpec:
    return secure_spec(SessionSpec(mode="client", connect=(endpoint,)), certs, who, mission=MISSION, agents=4)


class _Observer:
    """A legitimate session (agent 3's certificate) that decodes everything on the mission."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.lock = threading.Lock()
        self.proof = 0  # the attacker's raw put under its own identity
        self.forged_from_others = 0  # forged messages under other identities that got through
        self.forged_as_itself = 0  # far-future epochs under its own identity (allowed, then refused)

    def on_sample(self, sample: zenoh.Sample) -> None:
        data = bytes(sample.payload.to_bytes())
        if data == b"proof-of-connection":
            with self.lock:
                self.proof += 1
            return
        res = wire.decode(data, key=self.key)
        if not isinstance(res, wire.Decoded):
            return
        env, body = res.envelope, res.body
        records = getattr(body, "records", ())
        forged = env.epoch > time.time_ns() + 10**12 or any(r.seq >= FORGED_SEQ0 for r in records)
        forged |= env.kind == "region_grant" and env.seq >= 10**9
        if forged:
            with self.lock:
                if env.src == 1:
                    self.forged_as_itself += 1
                else:
                    self.forged_from_others += 1


async def test_secure_mission_refuses_strangers_and_wrong_identities(
    tmp_path: Path, cleanup_launched, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    certs = make_certs(tmp_path / "certs", 4)
    key = secrets.token_hex(32)
    monkeypatch.setenv(KEY_ENV, key)  # the launcher hands this key to its processes
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", str(SEED), "--profile", "ideal", "--speed", "50",
        "--secure", "--certs", str(certs.directory), "--mission-id", MISSION, "--no-figures", scheme="tls",
    )  # fmt: skip
    cleanup_launched.append(lm)
    await async_wait_until(lambda: lm.saw(r"router listening"), 30, step=0.05, what="the router")
    # no certificate, or plain TCP on the TLS port: the session cannot even open
    tls_no_cert = {
        "transport/link/protocols": ["tls"],
        "transport/link/tls/root_ca_certificate": str(certs.ca),
    }
    for extra in (tls_no_cert, {}):
        spec = SessionSpec(
            mode="client", listen=(), connect=(lm.endpoint,), extra={"connect/timeout_ms": 1000, **extra}
        )
        with pytest.raises(zenoh.ZError):
            open_session(spec)
    obs = _Observer(bytes.fromhex(key))
    watcher = open_session(_client(certs, uav_cn(3), lm.endpoint))
    watcher.declare_subscriber(f"uavsearch/{MISSION}/**", obs.on_sample)
    intruder = open_session(_client(certs, uav_cn(1), lm.endpoint))
    stop = threading.Event()
    spec1 = _client(certs, uav_cn(1), lm.endpoint)
    kw = {"seconds": 90.0, "rate": 20.0, "as_uav": 2, "stop": stop, "key": bytes.fromhex(key), "spec": spec1}
    forged = asyncio.create_task(asyncio.to_thread(attack, [lm.endpoint], MISSION, **kw))
    try:
        await async_wait_until(
            lambda: intruder.put(f"uavsearch/{MISSION}/pose/1", b"proof-of-connection") or obs.proof > 0,
            20, step=0.2, what="the intruder's own put to arrive",
        )  # fmt: skip
        rc = await lm.wait(120)
    finally:
        stop.set()
        report = await forged
        close_session(intruder)
        close_session(watcher)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    assert report["rounds"] > 20 and obs.proof > 0
    assert obs.forged_as_itself > 0  # connected and allowed to put as agent 1 ...
    assert obs.forged_from_others == 0  # ... but nothing it put as agents 0, 2 or 3 got through
    doc = lm.metrics()
    # the end, not the success: finding the third target before T_end depends on a loaded host's
    # schedule too (tests/agents/test_agents_attack.py); what the intruder could change is checked
    assert doc["end_reason"].startswith("T_end") and not doc["failure"] and doc["targets_found"] >= 2
    assert doc["dsf_consistency"] == 1.0 and not doc["protocol_errors"]
    assert doc["double_owned_max"] == 0 and doc["orphan_cells_end"] == 0
    # its far-future epochs as agent 1 got through the router and were refused by the agents
    assert doc["messages"]["pose"]["rejected_by"].get("future_epoch", 0) > 0
    finals = [json.loads(line) for line in (lm.out / "telemetry.jsonl").read_text().splitlines()]
    held = [tuple(r) for f in finals if f["event"] == "final" for r in f["data"].get("dsf_records", [])]
    assert held and not [r for r in held if r[1] >= FORGED_SEQ0]


def test_the_policy_lets_each_agent_put_on_every_channel_it_uses_and_only_as_itself() -> None:
    from uavsearch.transport import keys
    from uavsearch.transport.secure import acl

    rules = {r["id"]: r for r in acl(MISSION, 4, keys.MONITOR_ID)["rules"]}
    for k in range(4):
        own = set(rules[f"uav-{k}-put"]["key_exprs"])
        for ch in keys.AGENT_PUT_CHANNELS:  # the team's hellos too (a self-starting team needs them)
            assert {f"uavsearch/{MISSION}/{ch}/{k}", f"uavsearch/{MISSION}/{ch}/{k}/*"} <= own
        assert not [e for e in own if f"/{(k + 1) % 4}" in e.split(f"/{MISSION}", 1)[1]]


@pytest.mark.timeout(150)
async def test_a_secure_team_starts_and_ends_by_itself(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    """`--secure` under the local rule: the agents' hellos pass the router's access policy (they did
    not: every agent waited 120 s for a team and gave up), and the team stops by itself."""
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--speed", "50", "--no-figures",
        "--secure", "--termination", "local", scheme="tls",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["end_reason"].startswith("the team stopped by itself"), doc["end_reason"]
    assert doc["termination"]["early_stops"] == 0 and len(doc["termination"]["stops"]) == 4
    assert "unseen_senses" not in doc["termination"]  # it listened before the team started
