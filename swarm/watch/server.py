"""The watch page's HTTP server: the page, its frames as server-sent events, replay controls.

One page (swarm/watch/page/index.html, package data, nothing fetched from outside:
these aircraft fly where there is no internet) served on 127.0.0.1 unless told
otherwise. The server is the standard library's ThreadingHTTPServer: the page needs
one stream of frames from the server (server-sent events: plain HTTP, the browser's
EventSource reconnects by itself) and a few control requests back (replay: play,
pause, speed, seek), for one or a few viewers; nothing there needs an event loop or
a dependency. Frames are JSON of swarm.watch.model.Picture, made FRAME_HZ times a
second by one thread however many viewers there are (swarm.watch.feeds makes them)."""
from __future__ import annotations

import json
import math
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Callable

import orjson

FRAME_HZ = 10.0           # frames a second to the page: the summaries' rate (messages.bus
                          # SUMMARY_RATE_HZ), each vehicle's newest dead-reckoned to the newest
KEEPALIVE_S = 5.0         # an SSE comment this often when nothing changes (proxies, and
                          # a viewer that left is noticed by the failed write)
PAGE = "index.html"
POLLED_S = 5.0            # /frame.json asked for this recently: someone is looking


def page_bytes() -> bytes:
    return resources.files("swarm.watch").joinpath("page", PAGE).read_bytes()


class _Board:
    """The newest frame, the run's info and its final result, for every viewer."""

    def __init__(self, info: dict):
        self.cond = threading.Condition()
        self.version = 0
        self.frame: bytes | None = None
        self.info = json.dumps(info, allow_nan=False).encode()
        self.final: bytes | None = None
        self.closed = False
        self.viewers = 0
        self.final_sent = 0
        self.polled_s = -math.inf      # when /frame.json was last asked for

    def put(self, frame: dict | None = None, final: dict | None = None) -> None:
        with self.cond:
            if frame is not None:
                # orjson: a 31-vehicle frame (15 kB) in 37 us against the standard
                # library's 305 us, ten times a second. A frame has no NaN or Inf to
                # refuse (its numbers go through _rows and _r, which make them null).
                self.frame = orjson.dumps(frame, option=orjson.OPT_SERIALIZE_NUMPY)
            if final is not None:
                self.final = json.dumps(final, allow_nan=False).encode()
            self.version += 1
            self.cond.notify_all()


class WatchServer:
    """The page on http://HOST:PORT/ (PORT 0: a free one): ``/`` the page, ``/events``
    the frames (SSE: events ``info``, ``frame``, ``final``), ``/frame.json`` the newest
    frame, ``POST /control`` a replay's commands (JSON: play, speed, seek_s)."""

    def __init__(self, info: dict, host: str = "127.0.0.1", port: int = 0,
                 control: Callable[[dict], None] | None = None):
        self.board = _Board(info)
        self.control = control
        self.page = page_bytes()
        board, server = self.board, self

        class Handler(_Handler):
            pass
        Handler.board, Handler.server_ref = board, server
        self.httpd = ThreadingHTTPServer((host, port), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="watch-http",
                                       kwargs={"poll_interval": 0.2}, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        name = host.decode() if isinstance(host, bytes) else str(host)
        return f"http://{name}:{port}/"

    def watched(self) -> bool:
        """Whether anyone looks (a viewer on /events, or /frame.json asked for in the
        last POLLED_S), or no frame was made yet (the first viewer gets one at once):
        frames are made only for someone."""
        b = self.board
        return b.viewers > 0 or b.frame is None or time.monotonic() - b.polled_s < POLLED_S

    def publish(self, frame: dict) -> None:
        self.board.put(frame=frame)

    def finish(self, final: dict, wait_s: float = 3.0) -> None:
        """Send the run's result, and give the viewers connected up to ``wait_s`` to
        have it written to them before the server goes."""
        self.board.put(final=final)
        deadline = time.monotonic() + wait_s
        with self.board.cond:
            while self.board.final_sent < self.board.viewers and time.monotonic() < deadline:
                self.board.cond.wait(0.05)

    def close(self) -> None:
        with self.board.cond:
            self.board.closed = True
            self.board.cond.notify_all()
        self.httpd.shutdown()
        self.httpd.server_close()


class _Handler(BaseHTTPRequestHandler):
    board: _Board
    server_ref: WatchServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):      # noqa: A002 - the base class's name
        pass                                     # a viewer's requests are not news

    def _send(self, body: bytes, ctype: str, status: int = 200) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):
        path = self.path.split("?")[0]
        if path in ("/", "/index.html"):
            self._send(self.server_ref.page, "text/html; charset=utf-8")
        elif path == "/frame.json":
            self.board.polled_s = time.monotonic()
            with self.board.cond:
                body = self.board.frame or b"null"
            self._send(body, "application/json")
        elif path == "/info.json":
            self._send(self.board.info, "application/json")
        elif path == "/events":
            self._events()
        else:
            self._send(b"not here\n", "text/plain", HTTPStatus.NOT_FOUND)

    def do_POST(self):
        if self.path != "/control" or self.server_ref.control is None:
            self._send(b"no such control\n", "text/plain", HTTPStatus.NOT_FOUND)
            return
        try:
            n = int(self.headers.get("Content-Length", "0"))
            if not 0 <= n <= 4096:
                raise ValueError("size")
            doc = json.loads(self.rfile.read(n) or b"{}")
            if not isinstance(doc, dict):
                raise ValueError("not an object")
            self.server_ref.control(doc)
        except (ValueError, TypeError) as e:
            self._send(f"bad control: {e}\n".encode(), "text/plain", HTTPStatus.BAD_REQUEST)
            return
        self._send(b"{}", "application/json")

    def _events(self) -> None:
        board = self.board
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        seen, sent_final = -1, False
        with board.cond:
            board.viewers += 1
        try:
            self.wfile.write(b"event: info\ndata: " + board.info + b"\n\n")
            while True:
                with board.cond:
                    if board.version == seen and not board.closed:
                        board.cond.wait(KEEPALIVE_S)
                    if board.closed:
                        return
                    changed = board.version != seen
                    seen, frame, final = board.version, board.frame, board.final
                out = b""
                if changed and frame is not None:
                    out += b"event: frame\ndata: " + frame + b"\n\n"
                if final is not None and not sent_final:
                    out += b"event: final\ndata: " + final + b"\n\n"
                self.wfile.write(out or b": still here\n\n")
                self.wfile.flush()
                if final is not None and not sent_final:
                    sent_final = True
                    with board.cond:
                        board.final_sent += 1
                        board.cond.notify_all()
        except (BrokenPipeError, ConnectionResetError, OSError):
            return
        finally:
            with board.cond:
                board.viewers -= 1
                if sent_final:
                    board.final_sent -= 1
                board.cond.notify_all()
