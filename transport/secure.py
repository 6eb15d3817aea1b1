"""Secure missions: a certificate authority and one certificate per identity (made at run time with
the `cryptography` package, never committed), mutual TLS on every link, and a Zenoh access-control
policy under which the holder of agent k's certificate may put only keys whose `src` is k.

Identities are certificate common names: `router`, `monitor`, `uav-0` .. `uav-{K-1}`. The router's
certificate names 127.0.0.1 and localhost (clients check the endpoint's host against it). Agents and
the monitor are Zenoh clients of the router, which enforces the policy on what they put: an ACL on
one node filters only the links through it, so peers that talk directly would bypass it (README,
"Secure missions"). The policy, for mission M (deny by default):
- everyone in the mission may subscribe to `uavsearch/M/**` and receive from the router;
- `uav-k` may put `uavsearch/M/<channel>/k` and `uavsearch/M/<channel>/k/*` for each agent channel
  (the team's hellos, `team`, among them) and telemetry, and declare the liveliness token
  `uavsearch/M/alive/k`;
- `monitor` may put `uavsearch/M/control/**` and declare its own token;
- a certificate of the CA with any other name may do nothing.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavsearch.transport import keys
from uavsearch.transport.session import SessionError, SessionSpec

MONITOR_CN = "monitor"
ROUTER_CN = "router"
_TELEMETRY_SOURCES = (keys.TELEMETRY,)


def uav_cn(k: int) -> str:
    return f"uav-{k}"


@dataclass(frozen=True)
class Identity:
    name: str
    cert: Path
    key: Path


@dataclass(frozen=True)
class Certs:
    """A mission's certificate directory: the CA and one identity per process."""

    directory: Path

    @property
    def ca(self) -> Path:
        return self.directory / "ca.pem"

    def identity(self, name: str) -> Identity:
        ident = Identity(name, self.directory / f"{name}.pem", self.directory / f"{name}-key.pem")
        for p in (self.ca, ident.cert, ident.key):
            if not p.is_file():
                raise FileNotFoundError(f"{p} is missing: make the certificates with `uavsearch certs`")
        return ident


def make_certs(
    directory: Path, agents: int, *, days: int = 7, router_hosts: tuple[str, ...] = ("127.0.0.1", "localhost")
) -> Certs:
    """A fresh CA, and certificates for the router, the monitor and agents 0..agents-1, in `directory`
    (keys are written owner-readable only). The router's certificate names `router_hosts` (addresses
    or DNS names): a client checks the host of the endpoint it connects to against them."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    if agents < 1:
        raise ValueError(f"--agents {agents}: must be at least 1")
    directory.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    ca, ca_key = _make_ca(now, days)
    (directory / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    sans = [_san(h) for h in router_hosts]
    for cn in [ROUTER_CN, MONITOR_CN, *(uav_cn(k) for k in range(agents))]:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = _valid(x509.CertificateBuilder(), now, days)
        builder = builder.subject_name(_name(cn)).issuer_name(ca.subject).public_key(key.public_key())
        if cn == ROUTER_CN:  # the name clients check against the endpoint's host
            builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
        _write_identity(directory, cn, builder.sign(ca_key, hashes.SHA256()), key)
    return Certs(directory)


def _name(cn: str) -> Any:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _valid(builder: Any, now: datetime.datetime, days: int) -> Any:
    """A certificate builder with a fresh serial number, valid from a few minutes ago for `days`."""
    from cryptography import x509

    return (
        builder.serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
    )


def _make_ca(now: datetime.datetime, days: int) -> tuple[Any, Any]:
    """The mission's self-signed certificate authority and its key (it may sign end certificates only)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        _valid(x509.CertificateBuilder(), now, days)
        .subject_name(_name("uavsearch mission CA"))
        .issuer_name(_name("uavsearch mission CA"))
        .public_key(ca_key.public_key())
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .sign(ca_key, hashes.SHA256())
    )
    return ca, ca_key


def _write_identity(directory: Path, stem: str, cert: Any, key: Any) -> None:
    """`stem.pem` and `stem-key.pem` (PKCS#8, unencrypted, readable by its owner only)."""
    from cryptography.hazmat.primitives import serialization

    (directory / f"{stem}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    kp = directory / f"{stem}-key.pem"
    kp.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    kp.chmod(0o600)


def _san(host: str) -> Any:
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


# ----------------------------------------------------------------------------------------- policy


def _rule(rid: str, messages: list[str], key_exprs: list[str], flows: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def acl(mission: str, agents: int, monitor_id: int) -> dict[str, Any]:
    """The access-control block of the router's config (see the module docstring)."""
    root = f"{keys.ROOT}/{keys.check_mission(mission)}"
    rules = [
        _rule(
            "subscribe",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            [f"{root}/**"],
            ["ingress", "egress"],
        ),  # fmt: skip
        _rule("deliver", ["put", "delete", "liveliness_token"], [f"{root}/**"], ["egress"]),
        _rule("monitor-put", ["put", "delete"], [f"{root}/{keys.CONTROL}/**"], ["ingress"]),
        _rule("monitor-token", ["liveliness_token"], [keys.alive_key(mission, monitor_id)], ["ingress"]),
    ]
    subjects = [
        {"id": "mission", "cert_common_names": [MONITOR_CN, *(uav_cn(k) for k in range(agents))]},
        {"id": MONITOR_CN, "cert_common_names": [MONITOR_CN]},
    ]
    policies = [
        {"id": "p-mission", "rules": ["subscribe", "deliver"], "subjects": ["mission"]},
        {"id": "p-monitor", "rules": ["monitor-put", "monitor-token"], "subjects": [MONITOR_CN]},
    ]
    for k in range(agents):
        cn = uav_cn(k)
        own = [
            f"{root}/{ch}/{k}{tail}"
            for ch in (*keys.AGENT_PUT_CHANNELS, *_TELEMETRY_SOURCES)
            for tail in ("", "/*")
        ]
        rules += [
            _rule(f"{cn}-put", ["put", "delete"], own, ["ingress"]),
            _rule(f"{cn}-token", ["liveliness_token"], [keys.alive_key(mission, k)], ["ingress"]),
        ]
        subjects.append({"id": cn, "cert_common_names": [cn]})
        policies.append({"id": f"p-{cn}", "rules": [f"{cn}-put", f"{cn}-token"], "subjects": [cn]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _tls(certs: Certs, ident: Identity, side: str) -> dict[str, Any]:
    return {
        "root_ca_certificate": str(certs.ca),
        f"{side}_certificate": str(ident.cert),
        f"{side}_private_key": str(ident.key),
        "enable_mtls": True,
        **({"verify_name_on_connect": True} if side == "connect" else {"close_link_on_expiration": True}),
    }


def router_extra(certs: Certs, mission: str, agents: int) -> dict[str, Any]:
    """Config paths -> values that make a router secure: TLS only, mutual authentication, the policy."""
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": _tls(certs, certs.identity(ROUTER_CN), "listen"),
        "adminspace/enabled": False,
        "access_control": acl(mission, agents, keys.MONITOR_ID),
    }


def client_extra(certs: Certs, identity: str) -> dict[str, Any]:
    """Config paths -> values for an agent or the monitor: a TLS client of the router, its certificate."""
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": _tls(certs, certs.identity(identity), "connect"),
    }


def secure_spec(spec: SessionSpec, certs: Certs, identity: str, *, mission: str, agents: int) -> SessionSpec:
    """`spec` made secure for `identity`: the router enforces the policy; everyone else is its client
    (listening nowhere)."""
    ends = spec.listen if identity == ROUTER_CN else spec.connect  # a client's listeners are dropped
    for e in ends or ():
        if not e.startswith("tls/"):
            raise SessionError(f"endpoint {e!r}: a secure session uses tls/ endpoints (tls/127.0.0.1:7447)")
    if identity == ROUTER_CN:
        return spec.model_copy(update={"extra": {**spec.extra, **router_extra(certs, mission, agents)}})
    extra = {**spec.extra, **client_extra(certs, identity)}
    return spec.model_copy(update={"mode": "client", "listen": (), "extra": extra})


def write_configs(certs: Certs, out: Path, mission: str, agents: int, endpoint: str) -> dict[str, Path]:
    """JSON5 templates for a secure mission across hosts (`deploy/zenoh/README.md`): `router.json5`,
    `monitor.json5` and `uav-k.json5` in `out`, for `--config`; name -> path."""
    out.mkdir(parents=True, exist_ok=True)
    base = SessionSpec(mode="router", listen=(endpoint,))
    specs = {ROUTER_CN: secure_spec(base, certs, ROUTER_CN, mission=mission, agents=agents)}
    client = SessionSpec(mode="client", listen=(), connect=(endpoint,))
    for name in (MONITOR_CN, *(uav_cn(k) for k in range(agents))):
        specs[name] = secure_spec(client, certs, name, mission=mission, agents=agents)
    paths = {}
    for name, spec in specs.items():
        doc: dict[str, Any] = {"mode": spec.mode, "scouting": {"multicast": {"enabled": False}}}
        doc["listen" if spec.mode == "router" else "connect"] = {"endpoints": [endpoint]}
        for path, value in spec.extra.items():
            node = doc
            *parents, leaf = path.split("/")
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
        paths[name] = out / f"{name}.json5"
        paths[name].write_text(json.dumps(doc, indent=1) + "\n")
    return paths


# ------------------------------------------------------------------------------------ command line


def add_secure_arguments(p: argparse.ArgumentParser, *, router: bool = False) -> None:
    """`--secure` and `--certs DIR` (a router also needs the mission and the team size for its policy)."""
    g = p.add_argument_group("secure mission (mutual TLS and access control; README: threat model)")
    g.add_argument(
        "--secure", action="store_true", help="TLS with mutual authentication, tls/ endpoints only"
    )
    g.add_argument("--certs", type=Path, metavar="DIR", help="the mission's certificates (`uavsearch certs`)")
    if router:
        g.add_argument("--agents", type=int, default=4, help="team size the access policy names (default 4)")
        g.add_argument("--mission-id", default="m1", help="the mission the policy is for (default m1)")


def apply_secure(
    spec: SessionSpec, args: argparse.Namespace, identity: str, agents: int, mission: str
) -> SessionSpec:
    """The session of a command run with `--secure` (unchanged without); SessionError names what is wrong."""
    if not getattr(args, "secure", False):
        return spec
    if args.certs is None:
        raise SessionError(
            "--secure needs --certs DIR (make them with `uavsearch certs --agents K --out DIR`)"
        )
    try:
        certs = Certs(args.certs)
        certs.identity(identity)
    except FileNotFoundError as exc:
        raise SessionError(f"--certs {args.certs}: {exc}") from None
    return secure_spec(spec, certs, identity, mission=mission, agents=agents)


def cmd_certs(args: argparse.Namespace) -> int:
    """`uavsearch certs`: a CA and the certificates of a mission, and JSON5 templates for its hosts."""
    if args.agents < 1:
        print(f"uavsearch certs: --agents {args.agents}: must be at least 1", file=sys.stderr)
        return 2
    if args.days < 1:
        print(f"uavsearch certs: --days {args.days}: must be at least 1", file=sys.stderr)
        return 2
    try:
        hosts = ("127.0.0.1", "localhost", *args.router_host)
        certs = make_certs(args.out, args.agents, days=args.days, router_hosts=tuple(dict.fromkeys(hosts)))
        paths = write_configs(certs, args.out / "zenoh", args.mission_id, args.agents, args.endpoint)
    except (OSError, SessionError, ValueError) as exc:
        print(f"uavsearch certs: {exc}", file=sys.stderr)
        return 2
    names = ", ".join(sorted(p.stem for p in args.out.glob("*.pem") if not p.stem.endswith("-key")))
    print(f"certificates in {args.out}: {names} (keys *-key.pem, owner-readable only)")
    print(f"Zenoh configs for --config in {args.out / 'zenoh'}: {', '.join(p.name for p in paths.values())}")
    return 0


def register_certs(sub: Any) -> None:
    p = sub.add_parser(
        "certs",
        help="make a mission CA and certificates for the router, the monitor and every agent",
        description="A fresh CA and one certificate per identity (router, monitor, uav-0..uav-K-1), with "
        "the cryptography package; keys are written owner-readable and never leave DIR. Also writes "
        "JSON5 Zenoh configs for running a secure mission across hosts (DIR/zenoh/). Never commit DIR.",
    )
    p.add_argument("--agents", type=int, required=True, help="number of agents K")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="where to write them")
    p.add_argument("--mission-id", default="m1", help="mission the templates' access policy is for")
    p.add_argument("--endpoint", default="tls/127.0.0.1:7447", help="the router's endpoint in the templates")
    p.add_argument("--days", type=int, default=7, help="validity in days (default 7)")
    p.add_argument(
        "--router-host",
        action="append",
        default=[],
        metavar="HOST",
        help="an address or name of the router's host that agents connect to (repeatable; 127.0.0.1 and "
        "localhost are always in)",
    )
    p.set_defaults(func=cmd_certs)
