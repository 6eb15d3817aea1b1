"""Certificates and the access policy of a secure mission (the mission itself: tests/agents)."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from uavsearch.cli import main
from uavsearch.transport.secure import Certs, acl, make_certs, secure_spec
from uavsearch.transport.session import SessionError, SessionSpec


def test_certs_are_made_fresh_with_private_keys(tmp_path: Path) -> None:
    certs = make_certs(tmp_path / "c", 2)
    for name in ("router", "monitor", "uav-0", "uav-1"):
        ident = certs.identity(name)
        assert ident.cert.read_text().startswith("-----BEGIN CERTIFICATE-----")
        assert stat.S_IMODE(ident.key.stat().st_mode) == 0o600
    with pytest.raises(FileNotFoundError, match="uav-2"):
        certs.identity("uav-2")
    again = make_certs(tmp_path / "d", 2)
    assert again.ca.read_bytes() != certs.ca.read_bytes()  # a new CA every time


def test_agent_k_may_put_only_as_k() -> None:
    policy = acl("m1", 3, 9999)
    rules = {r["id"]: r for r in policy["rules"]}
    own = rules["uav-1-put"]["key_exprs"]
    assert "uavsearch/m1/dsf/1/*" in own and "uavsearch/m1/pose/1" in own
    assert "uavsearch/m1/region/request/1/*" in own and "uavsearch/m1/telemetry/1" in own
    assert all("/1" in k.split("uavsearch/m1/")[1] for k in own)
    assert not any("control" in k or "/*/1" in k for k in own)
    assert rules["monitor-put"]["key_exprs"] == ["uavsearch/m1/control/**"]
    assert policy["default_permission"] == "deny"
    assert {p["id"] for p in policy["policies"]} == {
        "p-mission",
        "p-monitor",
        "p-uav-0",
        "p-uav-1",
        "p-uav-2",
    }


def test_a_secure_session_is_a_tls_client(tmp_path: Path) -> None:
    certs = Certs(make_certs(tmp_path, 1).directory)
    spec = secure_spec(
        SessionSpec(mode="peer", connect=("tls/127.0.0.1:7447",)), certs, "uav-0", mission="m1", agents=1
    )
    assert spec.mode == "client" and spec.listen == ()
    assert spec.extra["transport/link/protocols"] == ["tls"]
    assert spec.extra["transport/link/tls"]["enable_mtls"] is True
    with pytest.raises(SessionError, match="tls/"):
        secure_spec(SessionSpec(connect=("tcp/127.0.0.1:7447",)), certs, "uav-0", mission="m1", agents=1)


def test_certs_command(tmp_path: Path, capsys) -> None:
    assert main(["certs", "--agents", "2", "--out", str(tmp_path / "c")]) == 0
    assert "uav-1" in capsys.readouterr().out
    assert (tmp_path / "c" / "zenoh" / "router.json5").is_file()
    assert main(["certs", "--agents", "0", "--out", str(tmp_path / "e")]) == 2
    # the certificate library's own message named no option, and the folder was left behind
    assert main(["certs", "--agents", "2", "--out", str(tmp_path / "d"), "--days", "-1"]) == 2
    assert "--days -1: must be at least 1" in capsys.readouterr().err and not (tmp_path / "d").exists()
