"""The operator view: a local web page that follows an interaction loop live.

Standard library only (``http.server`` + Server-Sent Events). The page shows the camera image with
the segmented objects outlined, the pointing ray and the highlighted target (large, yellow on
black), what was heard, the state of the command sequence, the planned path with the cross-check's
verdict, and three big buttons (confirm, cancel, stop) that do what the words do.

Served on 127.0.0.1 by default; every URL needs the random token the view prints
(``http://127.0.0.1:PORT/?token=...``). Another ``host`` exposes the robot's buttons to the network
and is warned about.
"""

from __future__ import annotations

import hmac
import io
import json
import secrets
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlparse

from ...errors import ConfigError

#: The largest request body the view reads (a command is ``{"word": "confirm"}``).
MAX_BODY = 1024
#: Connections served at once, each by its own thread (an idle one holds its thread at most the
#: request timeout); beyond them a client gets 503 at once instead of a thread.
MAX_CONNECTIONS = 256
WORDS = ("confirm", "cancel", "stop")
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
STATE_TEXT = {
    "action": "Say what to do (\u201cpick this\u201d)",
    "target": "Point at the object",
    "approval": "Say \u201cconfirm\u201d",
    "finish": "Say \u201cdone\u201d",
    "executing": "Robot moving",
    "idle": "Waiting",
}


class OperatorView:
    """An event observer (see :mod:`nvp_hri.app.events`) serving the live page.

    ``on_command(word)`` is called (from a server thread) for each button pressed: "confirm",
    "cancel" or "stop". Use as a context manager, or call :meth:`start` and :meth:`close`.
    ``min_image_interval_s`` bounds how often the camera image is redrawn for pointing alone.
    """

    def __init__(self, on_command=None, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 min_image_interval_s: float = 0.2, request_timeout_s: float = 10.0,
                 max_connections: int = MAX_CONNECTIONS):
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError("OperatorView.port: an integer in [0, 65535] (0 = any free port)")
        self.on_command = on_command
        self.host = host
        self.port = port
        self.token = token or secrets.token_urlsafe(18)
        self.min_image_interval_s = min_image_interval_s
        if not request_timeout_s > 0 or not (isinstance(max_connections, int) and max_connections >= 1):
            raise ConfigError("OperatorView: request_timeout_s > 0 and max_connections >= 1")
        self.request_timeout_s = float(request_timeout_s)
        self.max_connections = max_connections
        self._cond = threading.Condition()
        self._version = 0
        self._closing = False
        self._state = {"state": "idle", "state_text": STATE_TEXT["idle"], "heard": [], "target": None,
                       "target_name": None, "action": None, "verdict": None, "plan_steps": [], "execution": None,
                       "prompt": None, "scenario": None, "locked": [], "image": 0, "commands": [], "aim": None,
                       "moving": []}
        self._png = b""
        self._frame = self._scene = self._skeleton = self._verdict = self._intent = self._ray = None
        self._last_render = 0.0
        self._dirty = False
        self._names: dict[int, str] = {}
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- life ---------------------------------------------------------------------------------
    def start(self) -> OperatorView:
        if self.host not in LOCAL_HOSTS:
            print(f"nvp-hri: WARNING: the operator view listens on {self.host}: anyone who can reach it and "
                  "has the link can press the robot's buttons. Use only on a network you trust.", file=sys.stderr)
        view = self

        class Handler(_Handler):
            # Every read and write on a connection: a client that sends nothing (or half a request)
            # for this long is dropped, and its thread is free again.
            timeout = self.request_timeout_s

        Handler.view = view
        try:
            self._server = _Server((self.host, self.port), Handler, self.max_connections)
        except OSError as exc:
            raise ConfigError(f"operator view: cannot listen on {self.host}:{self.port}: {exc.strerror}") from None
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, name="operator-view", daemon=True)
        self._thread.start()
        threading.Thread(target=self._draw_loop, name="operator-view-draw", daemon=True).start()
        return self

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.token}"

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    def __enter__(self) -> OperatorView:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ----------------------------------------------------------------------------------
    def snapshot(self) -> tuple[int, dict]:
        with self._cond:
            return self._version, json.loads(json.dumps(self._state))

    def _changed(self) -> None:
        self._version += 1
        self._cond.notify_all()

    def _render(self) -> None:
        """Ask the drawing thread for a new image (drawing never delays the interaction loop)."""
        self._dirty = True
        self._cond.notify_all()

    def _draw_loop(self) -> None:
        from ..draw import draw_interaction

        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._dirty or self._closing)
                if self._closing:
                    return
                self._dirty = False
                ray = self._ray
                frame, scene, skeleton, verdict, intent = (self._frame, self._scene, self._skeleton, self._verdict,
                                                           self._intent)
                s = self._state
                highlight = s["target"] if s["state"] in ("target", "approval") else None
            if frame is None or scene is None:
                continue
            img = draw_interaction(frame, scene, skeleton, intent, verdict, highlight=highlight, ray=ray)
            buf = io.BytesIO()
            img.save(buf, format="PNG", compress_level=1)
            with self._cond:
                self._png = buf.getvalue()
                self._state["image"] += 1
                self._last_render = time.monotonic()
                self._changed()

    def __call__(self, event) -> None:
        k, d = event.kind, event.data
        with self._cond:
            s = self._state
            render = False
            if k == "run_start":
                s.update(heard=[], locked=[], moving=[], verdict=None, plan_steps=[], execution=None, prompt=None,
                         scenario=d.get("scenario"), target=None, target_name=None)
                self._verdict = self._intent = None
            elif k == "scene" and "frame" in event.objects:
                self._frame, self._scene = event.objects["frame"], event.objects["scene"]
                self._verdict = self._intent = None
                from ..tts import describe_objects

                self._names = describe_objects(self._scene, self._frame)
                s["objects"] = [{"index": o.index, "graspable": o.graspable, "name": self._names.get(o.index)}
                                for o in self._scene.objects]
                render = True
            elif k == "frame":
                self._skeleton = event.objects.get("skeleton")
                self._ray = event.objects.get("ray")
                new_state = d.get("state") or s["state"]
                render = new_state != s["state"] or d.get("target") != s["target"]
                s["state"], s["target"], s["action"] = new_state, d.get("target"), d.get("action")
                s["target_name"] = self._names.get(d["target"]) if d.get("target") is not None else None
                if not render and time.monotonic() - self._last_render < self.min_image_interval_s:
                    s["state_text"] = STATE_TEXT.get(s["state"], s["state"])
                    return  # pointing alone: redraw at most every min_image_interval_s
                render = True
            elif k == "utterance":
                s["heard"] = (s["heard"] + [{"text": d.get("text"), "t": round(event.t, 2),
                                             "source": d.get("source")}])[-8:]
                s["prompt"] = d.get("prompt")
            elif k == "aim":
                s["aim"] = d.get("text")
            elif k == "approval":
                s["locked"] = s["locked"] + [{"action": d.get("action"), "target": d.get("target"),
                                              "name": self._names.get(d.get("target"))}]
            elif k == "stop":
                s["prompt"] = "Stopped."
            elif k == "waiting":  # a stage in another process is gone: nothing moves until it is back
                s["prompt"] = f"Waiting: {d.get('reason')}"
            elif k == "intent":
                self._intent = event.objects.get("intent_obj")
                # While the arm moves, the page names the targets it acts on, not where the hand points.
                s["moving"] = [{"action": st.get("action"), "target": st.get("target"),
                                "name": self._names.get(st.get("target"))}
                               for st in (d.get("intent") or {}).get("steps", []) if st.get("target") is not None]
                render = True
            elif k == "plan":
                self._verdict = event.objects.get("verdict")
                attempts = d.get("attempts") or []
                s["verdict"] = {"ok": d.get("ok"), "attempts": len(attempts),
                                "reasons": [p for a in attempts for p in a.get("problems", [])]
                                + [f"step {c['step']} hits object {c['obstacle']}" for a in attempts
                                   for c in a.get("collisions", [])]}
                s["plan_steps"] = [st.get("action") for st in (d.get("plan") or {}).get("steps", [])]
                render = True
            elif k == "execution_start":
                s["state"], s["execution"] = "executing", {"running": True}
            elif k == "execution":
                r = d.get("result") or {}
                s["execution"] = {"running": False, "ok": r.get("ok"), "failure": r.get("failure"),
                                  "steps_done": r.get("steps_done")}
                s["state"] = "idle"
            elif k == "run_end":
                s["state"] = "idle"
                s["outcome"] = {"success": d.get("success"), "failure": d.get("failure")}
            else:
                return
            s["state_text"] = STATE_TEXT.get(s["state"], s["state"])
            if render:
                self._render()
            self._changed()

    def command(self, word: str) -> None:
        if word not in WORDS:
            raise ConfigError(f"operator view: unknown command {word!r}; known: {', '.join(WORDS)}")
        with self._cond:
            self._state["commands"] = (self._state["commands"] + [word])[-8:]
            self._changed()
        if self.on_command is not None:
            self.on_command(word)


class _Server(ThreadingHTTPServer):
    """A thread per connection, at most ``max_connections`` at once (the rest are answered 503 and
    closed at once, never queued behind idle ones); a listen backlog for a burst of clients."""

    daemon_threads = True
    block_on_close = False  # close() does not wait for clients (an event stream ends on its own)
    request_queue_size = 256

    def __init__(self, address, handler, max_connections: int):
        self._slots = threading.BoundedSemaphore(max_connections)
        super().__init__(address, handler)

    def process_request(self, request, client_address) -> None:
        if not self._slots.acquire(blocking=False):
            try:
                request.settimeout(1.0)
                request.sendall(BUSY)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:  # the thread did not start: its slot is free again
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    def handle_error(self, request, client_address) -> None:
        if isinstance(sys.exc_info()[1], OSError):
            return  # a client that went away or stalled: nothing for the operator's terminal
        super().handle_error(request, client_address)


BUSY = (b"HTTP/1.0 503 Service Unavailable\r\nContent-Type: text/plain\r\nContent-Length: 27\r\n"
        b"Retry-After: 1\r\nConnection: close\r\n\r\nbusy: too many connections\n")


class _Handler(BaseHTTPRequestHandler):
    view: OperatorView
    server_version = "nvp-hri-view"

    def log_message(self, *args) -> None:  # quiet: the terminal belongs to the interaction loop
        pass

    def _authorised(self, query: dict) -> bool:
        given = (query.get("token") or [""])[0] or self.headers.get("X-Token", "")
        return hmac.compare_digest(given.encode(), self.view.token.encode())

    def _send(self, status: int, body: bytes, ctype: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:
        url = urlparse(self.path)
        query = parse_qs(url.query)
        if not self._authorised(query):
            return self._send(HTTPStatus.FORBIDDEN, b"forbidden: open the link with its ?token=...\n", "text/plain")
        if url.path == "/":
            page = resources.files(__package__).joinpath("index.html").read_bytes()
            return self._send(HTTPStatus.OK, page, "text/html; charset=utf-8")
        if url.path == "/frame.png":
            with self.view._cond:
                png = self.view._png
            if not png:
                return self._send(HTTPStatus.NOT_FOUND, b"no image yet\n", "text/plain")
            return self._send(HTTPStatus.OK, png, "image/png")
        if url.path == "/state":
            _, state = self.view.snapshot()
            return self._send(HTTPStatus.OK, json.dumps(state).encode(), "application/json")
        if url.path == "/events":
            return self._stream()
        return self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")

    def _stream(self) -> None:
        view = self.view
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        seen = -1
        try:
            while True:
                with view._cond:
                    view._cond.wait_for(lambda seen=seen: view._version != seen or view._closing, timeout=15.0)
                    if view._closing:
                        return
                    version, state = view._version, json.dumps(view._state)
                if version == seen:
                    self.wfile.write(b": keep-alive\n\n")
                else:
                    self.wfile.write(f"id: {version}\ndata: {state}\n\n".encode())
                    seen = version
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):  # gone, or not reading for the timeout
            return

    def do_POST(self) -> None:
        url = urlparse(self.path)
        if not self._authorised(parse_qs(url.query)):
            return self._send(HTTPStatus.FORBIDDEN, b"forbidden\n", "text/plain")
        if url.path != "/command":
            return self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")
        length = self.headers.get("Content-Length", "0").strip()
        if not (length.isascii() and length.isdigit()) or len(length) > 9 or int(length) > MAX_BODY:
            # The body is not read (there may be none, or too much): the connection ends with the answer.
            self.close_connection = True
            body = json.dumps({"error": f"Content-Length: expected 0 to {MAX_BODY} bytes, got {length[:40]!r}"})
            return self._send(HTTPStatus.BAD_REQUEST, body.encode(), "application/json")
        try:
            word = json.loads(self.rfile.read(int(length)) or b"{}").get("word")
        except (ValueError, AttributeError, RecursionError):
            return self._send(HTTPStatus.BAD_REQUEST, b'{"error": "expected {\\"word\\": ...}"}', "application/json")
        if word not in WORDS:
            body = json.dumps({"error": f"unknown command {word!r}", "known": list(WORDS)}).encode()
            return self._send(HTTPStatus.BAD_REQUEST, body, "application/json")
        self.view.command(word)
        return self._send(HTTPStatus.OK, json.dumps({"ok": True, "word": word}).encode(), "application/json")
