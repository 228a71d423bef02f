"""The preview's HTTP server (standard library only), bound to the loopback interface.

Routes (docs/preview.md):

- ``GET /`` -- the page; ``GET /static/NAME`` -- its scripts and style sheet (package data, so
  the page needs no network);
- ``GET /stream.mjpg`` -- the camera image with overlays, ``multipart/x-mixed-replace`` (MJPEG);
- ``GET /events`` -- the state (estimate, 3D joints, statistics) as Server-Sent Events, one
  ``data:`` line of JSON per update; ``GET /state.json`` -- the last state, for polling;
- ``POST /click`` -- ``{"x": px, "y": px, "finger": name?, "action": name?}``: a click on the image
  (image pixels), for the setup wizard's colour picking.

Only requests whose ``Host`` is the loopback address and port are answered (a web page elsewhere
cannot reach the server through a DNS name that points here), and ``POST /click`` must be
``application/json`` (a cross-site form cannot send that without the browser asking first).
"""

from __future__ import annotations

import json
import logging
import math
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from glovedrv.errors import GlovedrvError
from glovedrv.joints import FINGERS
from glovedrv.preview.hub import Click, PreviewHub

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
HOST = "127.0.0.1"
BOUNDARY = "glovedrvframe"
KEEPALIVE_S = 1.0  # an idle stream checks this often whether the server is closing
MAX_BODY_BYTES = 4096
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".png": "image/png"}


class PreviewError(GlovedrvError):
    """The preview server cannot start (port in use, bad port)."""


def static_files() -> dict[str, bytes]:
    """The page's assets shipped in the package: ``{file name: content}``."""
    root = resources.files("glovedrv.preview") / "static"
    return {p.name: p.read_bytes() for p in root.iterdir() if p.is_file() and not p.name.startswith(".")}


def parse_port(text: str) -> int:
    """A TCP port 0..65535 (0 = any free one), else :class:`PreviewError` naming the value."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise PreviewError(f"live view port {text!r}: give a number 0..65535 (default {DEFAULT_PORT})")
    return port


def parse_click(body: bytes) -> Click:
    """A click from the page's JSON; ``ValueError`` says which key is wrong."""
    try:
        obj = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"not JSON: {e}") from None
    if not isinstance(obj, dict):
        raise ValueError("expected a JSON object")
    action = obj.get("action", "click")
    if not isinstance(action, str) or not action.isidentifier() or len(action) > 32:
        raise ValueError("action: a short name")
    xy = []
    for key in ("x", "y"):
        v = obj.get(key, 0.0 if action != "click" else None)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not 0 <= v < 1e5:
            raise ValueError(f"{key}: a finite number of image pixels >= 0")
        xy.append(float(v))
    finger = obj.get("finger")
    if finger is not None and finger not in FINGERS:
        raise ValueError(f"finger: one of {', '.join(FINGERS)}")
    return Click(xy[0], xy[1], finger, action)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"
    timeout = 10.0  # a page that stops reading cannot hold a handler thread for ever

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        log.debug("preview %s: " + format, self.address_string(), *args)

    def _host_ok(self) -> bool:
        port = self.server.server_address[1]
        ok = {f"127.0.0.1:{port}", f"localhost:{port}"}
        if self.headers.get("Host", "") in ok:
            return True
        self._send(HTTPStatus.FORBIDDEN, b"preview: open it as http://127.0.0.1:%d/\n" % port, "text/plain")
        return False

    def _send(self, status: HTTPStatus, body: bytes, ctype: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        if not self._host_ok():
            return
        path = self.path.split("?", 1)[0]
        hub = self.server.hub
        if path in ("/", "/index.html"):
            self._asset("index.html")
        elif path.startswith("/static/"):
            self._asset(path[len("/static/"):])
        elif path == "/stream.mjpg":
            self._mjpeg(hub)
        elif path == "/events":
            self._events(hub)
        elif path == "/favicon.ico":
            self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
        elif path == "/state.json":
            self._send(HTTPStatus.OK, hub.latest_state(), "application/json")
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")

    def do_POST(self) -> None:  # noqa: N802
        if not self._host_ok():
            return
        if self.path != "/click":
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")
            return
        if self.headers.get("Content-Type", "").split(";")[0].strip() != "application/json":
            self._send(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, b'{"ok":false,"error":"send application/json"}',
                       "application/json")
            return
        try:
            n = int(self.headers.get("Content-Length", "-1"))
        except ValueError:
            n = -1
        if not 0 <= n <= MAX_BODY_BYTES:
            self.close_connection = True
            self._send(HTTPStatus.BAD_REQUEST, b'{"ok":false,"error":"Content-Length 0..4096"}', "application/json")
            return
        try:
            click = parse_click(self.rfile.read(n))
        except ValueError as e:
            self._send(HTTPStatus.BAD_REQUEST, json.dumps({"ok": False, "error": str(e)}).encode(),
                       "application/json")
            return
        self.server.hub.post_click(click)
        self._send(HTTPStatus.OK, b'{"ok":true}', "application/json")

    def _asset(self, name: str) -> None:
        data = self.server.assets.get(name)
        if data is None:
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")
            return
        ext = name[name.rfind("."):]
        self._send(HTTPStatus.OK, data, CONTENT_TYPES.get(ext, "application/octet-stream"))

    def _stream_headers(self, ctype: str) -> None:
        self.close_connection = True
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", ctype)
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()

    def _mjpeg(self, hub: PreviewHub) -> None:
        self._stream_headers(f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        last = 0
        with hub.watching("image"):
            try:
                while not hub.closed:
                    got = hub.wait_newer("image", last, KEEPALIVE_S)
                    if got is None:
                        continue
                    last, jpeg = got
                    self.wfile.write(b"--%s\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                     % (BOUNDARY.encode(), len(jpeg)) + jpeg + b"\r\n")
                    self.wfile.flush()
            except OSError:  # the page went away (BrokenPipe, ConnectionReset, timeout)
                pass

    def _events(self, hub: PreviewHub) -> None:
        self._stream_headers("text/event-stream")
        last = 0
        with hub.watching("state"):
            try:
                self.wfile.write(b"retry: 1000\n\n")
                self.wfile.flush()
                while not hub.closed:
                    got = hub.wait_newer("state", last, KEEPALIVE_S)
                    if got is None:
                        self.wfile.write(b": idle\n\n")  # also notices a page that went away
                    else:
                        last, data = got
                        self.wfile.write(b"data: " + data + b"\n\n")
                    self.wfile.flush()
            except OSError:
                pass


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, addr: tuple[str, int], hub: PreviewHub, assets: dict[str, bytes]) -> None:
        self.hub = hub
        self.assets = assets
        super().__init__(addr, _Handler)


class PreviewServer:
    """The page's server on ``127.0.0.1:port`` (0 = a free port), serving ``hub``; a context manager.

    ``with PreviewServer(8765) as srv: ... srv.hub.publish_image(img) ...``; leaving the block
    ends every page connection and stops the server thread.
    """

    def __init__(self, port: int = DEFAULT_PORT, hub: PreviewHub | None = None, *, host: str = HOST) -> None:
        self.hub = hub or PreviewHub()
        self.host = host
        self.port = port
        self._httpd: _Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def __enter__(self) -> PreviewServer:
        try:
            self._httpd = _Server((self.host, self.port), self.hub, static_files())
        except OSError as e:
            raise PreviewError(f"live view: cannot listen on {self.host}:{self.port} ({e.strerror or e}); "
                               f"is another preview running? choose another port (--preview PORT)") from None
        self.port = self._httpd.server_address[1]
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="glovedrv-preview-http", daemon=True)
        self._thread.start()
        log.info("preview: open %s in a browser", self.url)
        return self

    def __exit__(self, *exc: object) -> None:
        self.hub.close()
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
