"""Building and opening Zenoh sessions: peer (default), client or router; loopback and explicit by default.

Precedence: an optional json5 config file (`config_file`, where TLS/mTLS `transport/link/tls` and
`access_control` blocks live — see deploy/zenoh/) is loaded first; then the fields of `SessionSpec`
that were given override it; then the safety rules apply:
- multicast scouting is switched off unless `multicast_scouting=True` (this project runs on loopback);
- the session always listens on explicit endpoints (default `tcp/127.0.0.1:0`), never on zenoh's
  default `tcp/[::]:0`, which advertises every interface; an unspecified address (`[::]`, `0.0.0.0`)
  is refused unless `allow_any_interface=True`.

`open_session` registers a pre-thread-join exit hook that closes the session: zenoh serves Python
callbacks from non-daemon threads that end only when the session closes, so a session left open
would make the interpreter hang at exit (plain `atexit` runs too late, after the thread join).
"""

from __future__ import annotations

import json
import re
import socket
import threading
from pathlib import Path
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator

DEFAULT_LISTEN = "tcp/127.0.0.1:0"
_ZENOH_DEFAULT_LISTEN = (["tcp/[::]:0"], ["tcp/[::]:7447"])
_ANY_ADDR = re.compile(r"^[a-z]+/(\[::\]|0\.0\.0\.0|\[0:0:0:0:0:0:0:0\])(:|$)")


class SessionError(ValueError):
    """A session configuration that was refused; the message says which setting and why."""


class SessionSpec(BaseModel):
    """What a process needs to join the mission's Zenoh network."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] | None = Field(
        None, description="endpoints to listen on; None = the config file's, else tcp/127.0.0.1:0"
    )
    connect: tuple[str, ...] | None = Field(
        None, description="endpoints to connect to; None = the config file's, else none"
    )
    config_file: Path | None = Field(None, description="json5 zenoh config loaded first")
    multicast_scouting: bool = False
    allow_any_interface: bool = False
    extra: dict[str, Any] = Field(
        default_factory=dict, description="json5 path -> value inserted last (e.g. timeouts)"
    )

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if v is None:
            return v
        for e in v:
            if "/" not in e:
                raise ValueError(f"endpoint {e!r} must look like tcp/127.0.0.1:7447")
        return v


def build_config(spec: SessionSpec) -> zenoh.Config:
    """The zenoh.Config for a spec (see module docstring for precedence and safety rules)."""
    if spec.config_file is not None:
        try:
            cfg = zenoh.Config.from_file(str(spec.config_file))
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise SessionError(f"config file {spec.config_file}: {exc}") from None
    else:
        cfg = zenoh.Config()
    _insert(cfg, "mode", spec.mode)
    _insert(cfg, "scouting/multicast/enabled", spec.multicast_scouting)
    if spec.listen is not None:
        _insert(cfg, "listen/endpoints", list(spec.listen))
    else:
        # a file without listen endpoints leaves zenoh's per-mode defaults ([::]): replace them
        current = _get(cfg, "listen/endpoints") if spec.config_file is not None else None
        if isinstance(current, dict):
            current = current.get(spec.mode)
        if not current or current in _ZENOH_DEFAULT_LISTEN:
            current = [DEFAULT_LISTEN]
        _insert(cfg, "listen/endpoints", list(current))
    if spec.connect is not None:
        _insert(cfg, "connect/endpoints", list(spec.connect))
    for path, value in spec.extra.items():
        _insert(cfg, path, value)
    if not spec.allow_any_interface:
        for e in _endpoint_list(_get(cfg, "listen/endpoints")):
            if _ANY_ADDR.match(e):
                raise SessionError(
                    f"listen endpoint {e!r} binds every interface; give an explicit address "
                    "(e.g. tcp/127.0.0.1:0) or set allow_any_interface"
                )
    return cfg


def _insert(cfg: zenoh.Config, path: str, value: Any) -> None:
    try:
        cfg.insert_json5(path, json.dumps(value))
    except Exception as exc:
        raise SessionError(f"zenoh config {path} = {value!r}: {exc}") from None


def _get(cfg: zenoh.Config, path: str) -> Any:
    try:
        return json.loads(cfg.get_json(path))
    except Exception:  # unset paths
        return None


def _endpoint_list(v: Any) -> list[str]:
    # listen/endpoints may be a list or a per-mode map {router: [...], peer: [...]}
    if isinstance(v, list):
        return [str(e) for e in v]
    if isinstance(v, dict):
        return [str(e) for lst in v.values() if isinstance(lst, list) for e in lst]
    return []


# zenoh sessions cannot be weakly referenced: keep them until closed (close_session forgets them)
_OPEN: dict[int, Any] = {}
_HOOK_LOCK = threading.Lock()
_HOOK_INSTALLED = False


def _close_all_at_exit() -> None:
    for s in list(_OPEN.values()):
        close_session(s)


def _install_exit_hook() -> None:
    global _HOOK_INSTALLED
    with _HOOK_LOCK:
        if _HOOK_INSTALLED:
            return
        # CPython-private pre-join hook (the one concurrent.futures uses); plain atexit as fallback.
        register = getattr(threading, "_register_atexit", None)
        if register is not None:
            register(_close_all_at_exit)
        else:  # pragma: no cover
            import atexit

            atexit.register(_close_all_at_exit)
        _HOOK_INSTALLED = True


def open_session(spec: SessionSpec | None = None) -> zenoh.Session:
    """Open a Zenoh session for `spec` (default: peer, loopback, port chosen by the OS)."""
    cfg = build_config(spec or SessionSpec())
    _install_exit_hook()
    session = zenoh.open(cfg)
    _OPEN[id(session)] = session
    return session


def close_session(session: zenoh.Session) -> None:
    """Close a session; idempotent and never raises (it runs on exit paths)."""
    try:
        if not session.is_closed():
            session.close()
    except Exception:
        pass
    _OPEN.pop(id(session), None)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bind to port 0 and release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int | None = None) -> str:
    return f"tcp/127.0.0.1:{free_port() if port is None else port}"


def locators(session: zenoh.Session) -> list[str]:
    """The endpoints the session listens on, where zenoh-python exposes them (`SessionInfo.locators`
    is absent from some 1.x releases, e.g. 1.10): an empty list otherwise, so callers fall back to
    the endpoints they configured. Prefer explicit ports over port 0 when others must connect."""
    fn = getattr(session.info, "locators", None)
    if fn is None:
        return []
    try:
        return [str(x) for x in fn()]
    except Exception:
        return []
