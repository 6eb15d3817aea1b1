"""The one module that talks to Rerun (`pip install 'uavsearch[view]'`, pinned to rerun-sdk 0.41:
its Python API changes between minor versions, so every call to it is here).

- `require()`: the SDK, or `ViewUnavailable` with the one line that says what to install.
- `quiet_env()`: the environment that keeps Rerun's usage analytics off, for this process and for
  the `rerun` server it starts. `CI=1` turns them off in the CLI and the SDK (both read it), and a
  private config directory holds `analytics.json` with `analytics_enabled: false`, so nothing is
  written to the user's own Rerun config. (The web viewer that runs in the browser has no switch of
  its own in 0.41; `ViewServer` serves it through `LoopbackGate`, whose Content-Security-Policy
  lets the page connect to loopback only.)
- `Canvas`: a recording, to an `.rrd` file and, live, to a server: mission time, points, line
  strips, images, scalars and text, and the blueprint of the mission view.
- `ViewServer`: `rerun --serve-web` bound to 127.0.0.1 (never Rerun's in-process `serve_grpc`,
  which listens on every interface), on ports it picks, and the URL a person opens.
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import urllib.parse
from collections.abc import Sequence
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np

from uavsearch.transport.clock import Clock

RERUN_MINOR = "0.41"
_CLOCK = Clock()  # real time: the server is a real process
INSTALL_HINT = "the view needs Rerun: pip install 'uavsearch[view]' (rerun-sdk 0.41)"


class ViewUnavailable(RuntimeError):
    """Rerun is not installed (or not the pinned minor version); the message says what to install."""


def require() -> Any:
    """The `rerun` module of the pinned minor version, with analytics off, or `ViewUnavailable`."""
    os.environ.update(quiet_env())
    os.environ.pop("FORCE_RERUN_ANALYTICS", None)
    try:
        import rerun as rr
    except ImportError:
        raise ViewUnavailable(INSTALL_HINT) from None
    version = getattr(rr, "__version__", "")
    if not version.startswith(RERUN_MINOR + "."):
        raise ViewUnavailable(f"{INSTALL_HINT}; found rerun-sdk {version}")
    return rr


def available() -> bool:
    try:
        require()
    except ViewUnavailable:
        return False
    return True


_CONFIG: Path | None = None


def quiet_env() -> dict[str, str]:
    """Environment variables under which neither the SDK nor the CLI sends usage analytics."""
    global _CONFIG
    if _CONFIG is None:
        _CONFIG = Path(tempfile.mkdtemp(prefix="uavsearch-rerun-"))
        atexit.register(shutil.rmtree, _CONFIG, True)
        conf = _CONFIG / "config" / "rerun"
        conf.mkdir(parents=True)
        (conf / "analytics.json").write_text(
            json.dumps(
                {
                    "analytics_enabled": False,
                    "analytics_id": "0" * 32,
                    "metadata": {},
                    "config_file_path": str(conf / "analytics.json"),
                    "data_dir_path": str(_CONFIG / "data" / "rerun" / "analytics"),
                }
            )
        )
    return {
        "CI": "1",
        "XDG_CONFIG_HOME": str(_CONFIG / "config"),
        "XDG_DATA_HOME": str(_CONFIG / "data"),
    }


Color = tuple[int, int, int]


class Canvas:
    """One recording of a mission: to `path` (an `.rrd`), and to the server at `url` too when given."""

    def __init__(self, name: str, path: Path | None, url: str | None = None) -> None:
        rr = require()
        self.rr = rr
        self.rec = rr.RecordingStream("uavsearch", recording_id=name)
        sinks = []
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path)))
        if url is not None:
            sinks.append(rr.GrpcSink(url))
        self.rec.set_sinks(*sinks)

    def at(self, t: float) -> None:
        self.rec.set_time("mission", duration=float(t))

    def points(
        self,
        path: str,
        xy: Sequence[Sequence[float]],
        colors: Sequence[Color] | Color,
        radii: float = 0.5,
        labels: Sequence[str] | None = None,
        static: bool = False,
    ) -> None:
        self.rec.log(
            path,
            self.rr.Points2D(
                np.asarray(xy, dtype=float).reshape(-1, 2), colors=colors, radii=radii, labels=labels
            ),
            static=static,
        )

    def strips(
        self, path: str, strips: Sequence[Sequence[Sequence[float]]], color: Color, width: float = 0.15
    ) -> None:
        self.rec.log(
            path,
            self.rr.LineStrips2D([np.asarray(s, dtype=float) for s in strips], colors=color, radii=width),
        )

    def image(self, path: str, rgb: np.ndarray, layer: float = -10.0, static: bool = False) -> None:
        """An RGB or RGBA image, one pixel per cell; a higher `layer` is drawn over a lower one."""
        img = self.rr.Image(np.ascontiguousarray(rgb, dtype=np.uint8), draw_order=layer)
        self.rec.log(path, img, static=static)

    def scalar(self, path: str, value: float) -> None:
        self.rec.log(path, self.rr.Scalars(float(value)))

    def text(self, path: str, line: str, level: str = "INFO") -> None:
        self.rec.log(path, self.rr.TextLog(line, level=level))

    def clear(self, path: str) -> None:
        self.rec.log(path, self.rr.Clear(recursive=True))

    def blueprint(self, k: int) -> None:
        """The mission view: the map (regions, inspection status, UAVs, records), each UAV's
        belief and the team's, the time series and the logs, readable without clicking."""
        import rerun.blueprint as rrb

        inf = rrb.TimeRangeBoundary.infinite()

        def plot(name: str, origin: str) -> Any:  # the whole mission, not only its last minute
            return rrb.TimeSeriesView(
                name=name, origin=origin, axis_x=rrb.TimeAxis(view_range=rrb.TimeRange(start=inf, end=inf))
            )

        beliefs = [rrb.Spatial2DView(name="team belief (max)", origin="/belief/team")] + [
            rrb.Spatial2DView(name=f"UAV {u} belief", origin=f"/belief/uav{u}") for u in range(k)
        ]
        bp = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial2DView(
                        name="map (targets hidden; add /map/truth to the view to show them)",
                        origin="/map",
                        contents=["+ /map/**", "- /map/truth/**"],
                    ),
                    rrb.Grid(*beliefs, grid_columns=3),
                    row_shares=[3, 2],
                ),
                rrb.Vertical(
                    plot("team coverage", "/plots/coverage"),
                    plot("targets found", "/plots/targets"),
                    plot("messages sent per channel", "/plots/messages"),
                    rrb.Tabs(
                        rrb.TextLogView(name="protocol", origin="/log/protocol"),
                        rrb.TextLogView(name="faults", origin="/log/faults"),
                        rrb.TextLogView(name="records", origin="/log/records"),
                    ),
                    row_shares=[1, 1, 1, 2],
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )
        self.rec.send_blueprint(bp)

    def close(self) -> None:
        self.rec.flush(timeout_sec=10)
        self.rec.disconnect()


def stream_file(path: Path, url: str, name: str = "replay") -> None:
    """Send a recorded `.rrd` to the server at `url` (its own recording and blueprint kept)."""
    rr = require()
    rec = rr.RecordingStream("uavsearch", recording_id=name)
    rec.connect_grpc(url)
    rec.log_file_from_path(str(path))
    rec.flush(timeout_sec=30)
    rec.disconnect()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_port(port: int, timeout_s: float) -> bool:
    deadline = _CLOCK.monotonic() + timeout_s
    while _CLOCK.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        _CLOCK.sleep(0.05)
    return False


#: What the viewer page may load and connect to: itself and loopback, nothing else (no analytics,
#: no release check, no web fonts).
CSP = (
    "default-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob: data:; "
    "connect-src 'self' http://127.0.0.1:* ws://127.0.0.1:* blob: data:"
)


class LoopbackGate:
    """A small HTTP proxy on 127.0.0.1 in front of Rerun's web-viewer server: the same pages, with a
    Content-Security-Policy that keeps the viewer's own requests on loopback."""

    def __init__(self, upstream: int, port: int = 0) -> None:
        up = upstream

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (the stdlib's name)
                import urllib.request

                host = (self.headers.get("Host") or "").rsplit(":", 1)[0]
                if host not in ("127.0.0.1", "localhost"):  # a page of another site (DNS rebinding)
                    self.send_error(403, "loopback only")
                    return

                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{up}{self.path}", timeout=30) as r:
                        body = r.read()
                        status, headers = r.status, r.headers
                except Exception as exc:  # the viewer server is gone, or refused the path
                    self.send_error(502, f"viewer server: {exc}"[:200])
                    return
                self.send_response(status)
                for key, value in headers.items():
                    if key.lower() not in ("content-length", "connection", "content-security-policy"):
                        self.send_header(key, value)
                self.send_header("Content-Security-Policy", CSP)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.port = int(self.httpd.server_address[1])
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True, name="view-gate")
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


class ViewServer:
    """`rerun --serve-web` on loopback: a gRPC proxy that recordings stream to (`grpc_url`) and the
    web viewer a person opens (`url`), behind a `LoopbackGate`."""

    def __init__(self, grpc_port: int = 0, web_port: int = 0, log: Path | None = None) -> None:
        require()
        self.grpc_port = grpc_port or _free_port()
        self.viewer_port = _free_port()
        binary = Path(sys.executable).with_name("rerun")
        if not binary.exists():
            raise ViewUnavailable(f"{INSTALL_HINT}: no `rerun` executable beside {sys.executable}")
        cmd = [
            str(binary),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--port",
            str(self.grpc_port),
            "--web-viewer-port",
            str(self.viewer_port),
        ]
        out = open(log, "w") if log is not None else subprocess.DEVNULL  # noqa: SIM115 (closed in stop)
        self._log = out
        self.proc = subprocess.Popen(
            cmd,
            env={**os.environ, **quiet_env()},
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=out,
            start_new_session=True,  # the wrapper starts the real binary: stop the whole group
        )
        if not (_wait_port(self.grpc_port, 30) and _wait_port(self.viewer_port, 30)):
            self.stop()
            raise ViewUnavailable(
                f"the Rerun server did not listen on 127.0.0.1:{self.grpc_port} within 30 s"
            )
        self.gate: LoopbackGate | None = LoopbackGate(self.viewer_port, web_port)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        assert self.gate is not None, "the view server was stopped"
        return f"http://127.0.0.1:{self.gate.port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"

    def stop(self) -> None:
        """End the server's process group (the `rerun` wrapper and the binary it runs); again is a
        no-op."""
        gate = getattr(self, "gate", None)
        if gate is not None:
            gate.close()
            self.gate = None
        for sig in (signal.SIGTERM, signal.SIGKILL):  # the group may outlive the wrapper: always
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                continue
            _CLOCK.sleep(0.2)
        if self._log is not subprocess.DEVNULL and not self._log.closed:  # type: ignore[union-attr]
            self._log.close()  # type: ignore[union-attr]
