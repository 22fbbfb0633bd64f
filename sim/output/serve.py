"""Serve recordings to a web browser: Rerun's own web viewer and gRPC server.

The ``rerun`` binary of the ``rerun-sdk`` wheel (``rerun --serve-web``) hosts both: a gRPC
server that buffers every recording streamed to it (so a browser that connects late still gets
the whole run) and the web viewer over HTTP. :class:`WebViewer` runs that binary as a child
process bound to one address (127.0.0.1 by default) and two ports, and stops it again:

- ``run --serve``: the server starts empty, the run streams to its gRPC port exactly as
  ``--connect`` does, and the finished recording stays served;
- ``view FILE.rrd --serve``: the server loads the file.

The child is started directly (not through the ``rerun`` console script, a Python wrapper that
would leave the real binary running when it is killed), in a session of its own (a terminal's
Ctrl-C reaches only quadmpc, which then stops it), and on Linux with a parent-death signal, so
that it ends with quadmpc even if quadmpc is killed outright (SIGKILL).

Rerun's viewer has no authentication: anyone who can reach the two ports can see and stream
recordings. Keep the default bind address and use an SSH port-forward from a remote machine
(README, "Watch a run from anywhere").
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final
from urllib.parse import quote

from quadmpc.errors import ConfigError

DEFAULT_WEB_PORT: Final[int] = 9090
"""Port of the web viewer (HTTP); Rerun's default."""

DEFAULT_GRPC_PORT: Final[int] = 9876
"""Port of the gRPC server the viewer reads from (and a run streams to); Rerun's default."""

DEFAULT_BIND: Final[str] = "127.0.0.1"
"""Default address to listen on: this machine only."""

SERVE_FOR_MAX_S: Final[float] = 7 * 86400.0
"""Longest ``--serve-for`` [s] (a week)."""

START_TIMEOUT_S: Final[float] = 15.0
"""How long the server may take to listen on both ports [s]."""

STOP_TIMEOUT_S: Final[float] = 5.0
"""How long the server may take to end after SIGTERM before it is killed [s]."""

RRD_MAGIC: Final[tuple[bytes, ...]] = (b"RRF2", b"RRF0", b"RRIO")
"""First four bytes of a Rerun recording file (``RRF2`` since 0.23; older encodings)."""


def _port(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 65535:
        raise ConfigError(f"{name} must be a port number in [1, 65535], got {value!r}")
    return value


@dataclass(frozen=True)
class ServeOptions:
    """Where and how long to serve.

    Parameters
    ----------
    web_port
        HTTP port of the web viewer, [1, 65535].
    grpc_port
        gRPC port of the recording server, [1, 65535], not ``web_port``.
    bind
        IPv4 or IPv6 address to listen on (``0.0.0.0`` / ``::``: every interface).
    serve_for_s
        Serve the finished recording this long [s], (0, :data:`SERVE_FOR_MAX_S`]; None: until
        Ctrl-C or SIGTERM.
    """

    web_port: int = DEFAULT_WEB_PORT
    grpc_port: int = DEFAULT_GRPC_PORT
    bind: str = DEFAULT_BIND
    serve_for_s: float | None = None

    def __post_init__(self) -> None:
        _port("--serve", self.web_port)
        _port("--grpc-port", self.grpc_port)
        if self.web_port == self.grpc_port:
            raise ConfigError(f"--serve and --grpc-port must differ, both are {self.web_port}")
        try:
            ipaddress.ip_address(self.bind)
        except ValueError:
            raise ConfigError(
                f"--bind must be an IP address of this machine (e.g. 127.0.0.1, 0.0.0.0, ::), "
                f"got {self.bind!r}"
            ) from None
        s = self.serve_for_s
        if s is not None and not (
            isinstance(s, int | float) and math.isfinite(s) and 0 < s <= SERVE_FOR_MAX_S
        ):
            raise ConfigError(f"--serve-for must be in (0, {SERVE_FOR_MAX_S:.0f}] s, got {s!r}")

    @property
    def public(self) -> bool:
        """Whether the address reaches beyond this machine (not a loopback address)."""
        return not ipaddress.ip_address(self.bind).is_loopback

    @property
    def host(self) -> str:
        """The host a browser uses: the bound address, or this machine's name for a wildcard."""
        ip = ipaddress.ip_address(self.bind)
        if ip.is_unspecified:
            return socket.gethostname()
        return f"[{ip}]" if ip.version == 6 else str(ip)

    @property
    def grpc_url(self) -> str:
        """The gRPC URL a run streams to (``rerun+http://HOST:PORT/proxy``)."""
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def local_grpc_url(self) -> str:
        """The gRPC URL seen from this machine (where the run streams to)."""
        ip = ipaddress.ip_address(self.bind)
        if ip.is_unspecified:
            host = "127.0.0.1" if ip.version == 4 else "[::1]"
        else:
            host = self.host
        return f"rerun+http://{host}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The page to open in a browser: the web viewer, connected to the gRPC server."""
        return f"http://{self.host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def warning(self) -> str | None:
        """The one-line warning for an address beyond this machine, else None."""
        if not self.public:
            return None
        return (
            f"--bind {self.bind}: the viewer has no authentication; anyone who can reach "
            f"ports {self.web_port} and {self.grpc_port} of this machine can see the recording"
        )


def rerun_executable() -> Path:
    """The ``rerun`` binary shipped in the ``rerun-sdk`` wheel (package ``rerun_cli``).

    Raises
    ------
    ConfigError
        If it is missing.
    """
    # imported on use, for import cost: rerun_cli
    import rerun_cli

    name = "rerun.exe" if sys.platform.startswith("win") else "rerun"
    exe = Path(rerun_cli.__file__).parent / name
    if not exe.exists():
        raise ConfigError(f"the Rerun viewer binary is missing ({exe}); reinstall rerun-sdk")
    return exe


def check_recording(path: Path) -> Path:
    """``path`` if it is a readable Rerun recording; else one-line :class:`ConfigError` (exit 2).

    The first bytes must be Rerun's header (:data:`RRD_MAGIC`), and then Rerun's own reader
    (``rerun.chunk.RrdReader``) must read the whole file: a truncated file, or one that is only
    the header, is refused here rather than served as an empty viewer."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except IsADirectoryError:
        raise ConfigError(f"{path} is a folder, not a Rerun recording (.rrd)") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}") from None
    if head not in RRD_MAGIC:
        raise ConfigError(
            f"{path} is not a Rerun recording (.rrd): it does not start with Rerun's header"
        )
    why = _unreadable(path)
    if why is not None:
        raise ConfigError(f"{path} is not a readable Rerun recording (.rrd): {why}")
    return path


def _unreadable(path: Path) -> str | None:
    """Why Rerun's reader cannot read every chunk of ``path`` (its first line), else None."""
    import warnings

    # imported on use, for import cost: rerun
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer/manifest": an older file, still read
            for _ in RrdReader(path).stream():
                pass
    except Exception as exc:  # Rerun raises RuntimeError; any failure means unreadable
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return text.split(f"{path}: ", 1)[-1]  # without "Failed to read RRD file at PATH: "
    return None


def check_ports(options: ServeOptions) -> None:
    """Both ports of ``options`` can be listened on now (before a long run starts)."""
    check_bindable(options.bind, options.web_port, "--serve")
    check_bindable(options.bind, options.grpc_port, "--grpc-port")


def check_bindable(bind: str, port: int, option: str) -> None:
    """Whether ``bind:port`` can be listened on now; one-line :class:`ConfigError`
    naming ``option`` otherwise (a port in use, an address not of this machine)."""
    family = socket.AF_INET6 if ipaddress.ip_address(bind).version == 6 else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does
        try:
            s.bind((bind, port))
            s.listen(1)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError(
                    f"{option}: port {port} on {bind} is in use (another viewer or server?); "
                    f"choose another with {option} PORT"
                ) from None
            raise ConfigError(
                f"--bind: cannot listen on {bind} port {port}: {exc.strerror or exc}"
            ) from None


def _listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


def _death_signal() -> Any:
    """Linux: a ``preexec_fn`` that makes the child get SIGTERM when quadmpc ends, however it
    ends (``prctl(PR_SET_PDEATHSIG)``); None elsewhere. The C function is looked up here, in
    the parent: the child, forked while other threads may hold locks, only calls it."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    term = int(signal.SIGTERM)

    def set_death_signal() -> None:  # pragma: no cover - runs in the child before exec
        prctl(1, term, 0, 0, 0)  # PR_SET_PDEATHSIG = 1

    return set_death_signal


class WebViewer:
    """Rerun's web viewer and gRPC server as a child process (a context manager).

    Parameters
    ----------
    options
        Address, ports and serving time.
    recording
        An ``.rrd`` file (or several) to serve; None: start empty and take streams on the gRPC
        port.

    Raises
    ------
    ConfigError
        On :meth:`start`: a port in use, an address that cannot be bound, a file that is not a
        recording, or a server that does not come up (its last error line).
    """

    def __init__(self, options: ServeOptions, recording: Path | list[Path] | None = None) -> None:
        self.options = options
        if recording is None:
            files: list[Path] = []
        else:
            files = [recording] if isinstance(recording, Path) else list(recording)
        self.recordings = [check_recording(Path(f)) for f in files]
        self.process: subprocess.Popen[bytes] | None = None
        self._log = None

    def start(self, timeout_s: float = START_TIMEOUT_S) -> WebViewer:
        """Start the server and wait until both ports listen."""
        o = self.options
        check_ports(o)
        cmd = [str(rerun_executable()), "--serve-web", "--bind", o.bind]
        cmd += ["--port", str(o.grpc_port), "--web-viewer-port", str(o.web_port)]
        cmd += [str(f) for f in self.recordings]
        env = dict(os.environ)
        env["RUST_LOG"] = "warn"  # only its errors, kept to explain a failure
        self._log = tempfile.TemporaryFile()
        self.process = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._log,
            env=env,
            start_new_session=True,
            preexec_fn=_death_signal(),
        )
        host = o.local_grpc_url.split("//", 1)[1].rsplit(":", 1)[0].strip("[]")
        deadline = time.monotonic() + timeout_s
        while True:
            if self.process.poll() is not None:
                why = self.last_error() or f"exit code {self.process.returncode}"
                self.stop()
                raise ConfigError(f"--serve: the Rerun server did not start: {why}")
            if _listening(host, o.grpc_port) and _listening(host, o.web_port):
                return self
            if time.monotonic() > deadline:
                self.stop()
                raise ConfigError(
                    f"--serve: the Rerun server did not listen on ports {o.web_port} and "
                    f"{o.grpc_port} within {timeout_s:.0f} s"
                )
            time.sleep(0.05)

    def last_error(self) -> str:
        """The last line the server wrote to its error output ("" if none)."""
        if self._log is None:
            return ""
        self._log.seek(0)
        text = self._log.read().decode(errors="replace")
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        return lines[-1] if lines else ""

    def alive(self) -> bool:
        """Whether the server still runs."""
        return self.process is not None and self.process.poll() is None

    def wait(self, seconds: float | None, until: Callable[[], bool] | None = None) -> bool:
        """Serve for ``seconds`` (None: until a signal), or until ``until()`` is true (checked
        every 0.2 s at most); False if the server ended by itself."""
        end = math.inf if seconds is None else time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            if not self.alive():
                return False
            time.sleep(min(0.2, max(0.0, end - time.monotonic())))
        return True

    def stop(self) -> None:
        """End the server: SIGTERM, then SIGKILL after :data:`STOP_TIMEOUT_S`; reaped either way."""
        p, self.process = self.process, None
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self._log is not None:
            with contextlib.suppress(OSError):
                self._log.close()
            self._log = None

    def __enter__(self) -> WebViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
