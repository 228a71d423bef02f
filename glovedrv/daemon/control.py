"""The local control channel: a Unix socket speaking JSON lines (docs/daemon.md).

The socket lives in ``$GLOVEDRV_RUNTIME_DIR`` or ``$XDG_RUNTIME_DIR/glovedrv``
(fallback ``/tmp/glovedrv-<uid>``), a directory of mode 0700; the socket itself
is mode 0600 and a peer with another uid is refused (SO_PEERCRED). One request
per line, one JSON answer per line::

    {"cmd": "status"}                       -> {"ok": true, "status": {...}}
    {"cmd": "reload"}                       -> {"ok": true} | {"ok": false, "error": "..."}
    {"cmd": "switch", "profile": "P", "camera": "C"}   (either key may be left out)
    {"cmd": "stop"}                         -> {"ok": true}
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import stat
import struct
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from glovedrv.errors import GlovedrvError, UsageError

log = logging.getLogger(__name__)

MAX_LINE = 64 * 1024
MAX_THREADS = 64  # process-wide thread count above which new control clients are refused
DEFAULT_INSTANCE = "glovedrv"
Handler = Callable[[Mapping[str, Any]], dict[str, Any]]


class ControlUnavailable(GlovedrvError):
    """No daemon answers on the control socket."""


def runtime_dir(environ: Mapping[str, str] | None = None) -> Path:
    env = os.environ if environ is None else environ
    if env.get("GLOVEDRV_RUNTIME_DIR"):
        return Path(env["GLOVEDRV_RUNTIME_DIR"])
    if env.get("XDG_RUNTIME_DIR"):
        return Path(env["XDG_RUNTIME_DIR"]) / "glovedrv"
    return Path(f"/tmp/glovedrv-{os.getuid()}")


def socket_path(instance: str = DEFAULT_INSTANCE, environ: Mapping[str, str] | None = None) -> Path:
    if not instance.replace("-", "").replace("_", "").isalnum() or len(instance) > 40:
        raise UsageError(f"--instance {instance!r}: use letters, digits, '-' or '_' (at most 40)")
    return runtime_dir(environ) / f"{instance}.sock"


def _secure_dir(d: Path) -> None:
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    if d.is_symlink():  # e.g. a planted /tmp/glovedrv-<uid> -> one of your directories, which we would chmod
        raise UsageError(f"{d}: runtime directory is a symbolic link; remove it or set GLOVEDRV_RUNTIME_DIR")
    st = d.stat()
    if st.st_uid != os.getuid():
        raise UsageError(f"{d}: runtime directory belongs to uid {st.st_uid}, not you; set GLOVEDRV_RUNTIME_DIR")
    if stat.S_IMODE(st.st_mode) & 0o077:
        os.chmod(d, 0o700)


def _peer_uid(conn: socket.socket) -> int | None:
    try:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return None
    return struct.unpack("3i", creds)[1]


def ensure_not_running(path: Path) -> None:
    """UsageError when a daemon answers on ``path``; a stale socket (its daemon died) is removed."""
    if path.exists() or path.is_symlink():
        try:
            request({"cmd": "status"}, path=path, timeout_s=1.0)
        except ControlUnavailable:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()  # stale socket from a daemon that died
        else:
            raise UsageError(f"{path}: another glovedrv daemon is running (stop it with "
                             "`glovedrv status --stop`, or start this one with --instance NAME)")


class ControlServer:
    """Serves control requests on its own thread; ``handler(request) -> answer`` does the work."""

    def __init__(self, path: Path, handler: Handler) -> None:
        self.path = Path(path)
        self.handler = handler
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self) -> None:
        _secure_dir(self.path.parent)
        ensure_not_running(self.path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            sock.bind(str(self.path))
        finally:
            os.umask(old)
        os.chmod(self.path, 0o600)
        sock.listen(4)
        sock.settimeout(0.1)  # accept() wakes this often to notice stop()
        self._sock = sock
        self._thread = threading.Thread(target=self._serve, name="glovedrv-control", daemon=True)
        self._thread.start()
        log.info("control socket %s", self.path)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass

    def __enter__(self) -> ControlServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _serve(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if threading.active_count() > MAX_THREADS:
                conn.close()  # refuse a flood of idle clients
                continue
            threading.Thread(target=self._serve_conn, args=(conn,), name="glovedrv-control-conn",
                             daemon=True).start()

    def _serve_conn(self, conn: socket.socket) -> None:
        """One client, on its own thread, so a slow or idle client delays nobody (nor shutdown)."""
        with conn:
            try:
                self._handle(conn)
            except Exception as e:  # noqa: BLE001 - a bad client must not kill the channel
                log.warning("control: request failed: %s", e)

    def _handle(self, conn: socket.socket) -> None:
        uid = _peer_uid(conn)
        if uid is not None and uid not in (os.getuid(), 0):
            log.warning("control: refused a connection from uid %d", uid)
            return
        conn.settimeout(30.0)  # an idle client is dropped after this
        buf = b""
        while True:
            chunk = conn.recv(4096)
            if not chunk:
                return
            buf += chunk
            if len(buf) > MAX_LINE and b"\n" not in buf:
                conn.sendall(b'{"ok": false, "error": "request line too long"}\n')
                _drain(conn)  # closing with unread input would reset the connection and lose the answer
                return
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if line.strip():
                    conn.sendall((json.dumps(self._answer(line)) + "\n").encode())

    def _answer(self, line: bytes) -> dict[str, Any]:
        try:
            req = json.loads(line)
        except ValueError as e:
            return {"ok": False, "error": f"not JSON: {e}"}
        except RecursionError:
            return {"ok": False, "error": "not JSON: nested too deeply"}
        if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
            return {"ok": False, "error": 'expected an object with "cmd"'}
        try:
            return self.handler(req)
        except GlovedrvError as e:
            return {"ok": False, "error": str(e)}


def _drain(conn: socket.socket, limit: int = 1 << 20) -> None:
    """Stop writing, then read (and drop) what the client still sends, up to ``limit`` bytes or 1 s."""
    try:
        conn.shutdown(socket.SHUT_WR)
        conn.settimeout(1.0)
        n = 0
        while n < limit:
            chunk = conn.recv(65536)
            if not chunk:
                return
            n += len(chunk)
    except OSError:
        pass


def request(req: Mapping[str, Any], *, path: Path, timeout_s: float = 15.0) -> dict[str, Any]:
    """Send one request and return the answer; :class:`ControlUnavailable` when nobody listens."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout_s)
    with sock:
        try:
            sock.connect(str(path))
        except (FileNotFoundError, ConnectionRefusedError) as e:
            raise ControlUnavailable(f"no daemon running ({path}: {e.strerror}); start one with `glovedrv run`"
                                     ) from None
        sock.sendall((json.dumps(dict(req)) + "\n").encode())
        buf = b""
        while b"\n" not in buf:
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                raise ControlUnavailable(f"{path}: the daemon did not answer within {timeout_s:.0f} s") from None
            if not chunk:
                raise ControlUnavailable(f"{path}: the daemon closed the connection without an answer")
            buf += chunk
    return json.loads(buf.split(b"\n", 1)[0])
