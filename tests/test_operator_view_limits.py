"""The operator view under hostile and crowded clients, over real sockets: every read bounded by size
and time, idle connections never in the way of the operator's page."""

import json
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from nvp_hri.feedback.web.server import OperatorView


def _request(port, raw: bytes, timeout=5.0) -> bytes:
    """Send ``raw`` on a fresh connection and read the whole answer (the server closes after it)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(raw)
        chunks = []
        while True:
            data = s.recv(65536)
            if not data:
                return b"".join(chunks)
            chunks.append(data)


def _status(answer: bytes) -> int:
    return int(answer.split(b" ", 2)[1])


def _get_state(view, timeout=5.0) -> bytes:
    return _request(view.port, f"GET /state?token={view.token} HTTP/1.0\r\n\r\n".encode(), timeout)


def _post(view, length: str, body: bytes = b"") -> bytes:
    head = f"POST /command?token={view.token} HTTP/1.1\r\nHost: x\r\nContent-Length: {length}\r\n\r\n"
    return _request(view.port, head.encode() + body)


@pytest.mark.parametrize("length", ["-1", "99999999999999999999", "9" * 5000, "abc", "1e3", "", "\u0661"])
def test_a_bad_content_length_is_a_400_at_once_and_the_view_keeps_serving(length):
    pressed = []
    with OperatorView(on_command=pressed.append, request_timeout_s=30.0) as view:
        t = time.monotonic()
        answer = _post(view, length)
        assert time.monotonic() - t < 2.0  # answered, not waiting for a body (or for the client to leave)
        assert _status(answer) == 400 and b"Content-Length" in answer.split(b"\r\n\r\n", 1)[1]
        assert _status(_get_state(view)) == 200
        body = json.dumps({"word": "confirm"}).encode()
        assert _status(_post(view, str(len(body)), body)) == 200
    assert pressed == ["confirm"]


def test_a_body_shorter_than_its_length_costs_a_thread_only_until_the_timeout():
    with OperatorView(request_timeout_s=0.5) as view:
        with socket.create_connection(("127.0.0.1", view.port), timeout=5) as s:
            s.sendall(f"POST /command?token={view.token} HTTP/1.0\r\nContent-Length: 100\r\n\r\n{{\"wo".encode())
            t = time.monotonic()
            assert s.recv(100) == b""  # the server gives up on the rest and closes
            assert time.monotonic() - t < 3.0
        assert _status(_get_state(view)) == 200


def test_a_crowd_of_idle_connections_does_not_block_the_operator():
    with OperatorView(request_timeout_s=1.0) as view:
        idle = [socket.create_connection(("127.0.0.1", view.port), timeout=5) for _ in range(150)]
        try:
            for s in idle[:50]:
                s.sendall(b"GET /state HTTP/1.1\r\nHost: x\r\n")  # half a request, then nothing
            t = time.monotonic()
            answer = _get_state(view)
            assert _status(answer) == 200 and time.monotonic() - t < 1.0
            # The server drops each idle one after the timeout: it reads an end of stream, not a hang.
            time.sleep(1.5)
            closed = 0
            for s in idle:
                s.settimeout(2.0)
                try:
                    closed += s.recv(1) == b""
                except ConnectionResetError:
                    closed += 1
            assert closed == len(idle)
        finally:
            for s in idle:
                s.close()


def test_beyond_the_connection_limit_a_client_is_told_busy_at_once_not_queued():
    with OperatorView(request_timeout_s=1.0, max_connections=4) as view:
        idle = [socket.create_connection(("127.0.0.1", view.port), timeout=5) for _ in range(4)]
        try:
            time.sleep(0.2)  # the four are accepted and hold their threads
            t = time.monotonic()
            answer = _get_state(view)
            assert _status(answer) == 503 and time.monotonic() - t < 1.0
            time.sleep(1.5)  # the idle ones time out and give their slots back
            assert _status(_get_state(view)) == 200
        finally:
            for s in idle:
                s.close()


def test_two_hundred_clients_at_once_are_all_served():
    with OperatorView() as view:
        start = threading.Barrier(200)

        def client(_):
            start.wait()
            return _status(_get_state(view, timeout=10.0))

        with ThreadPoolExecutor(200) as pool:
            codes = list(pool.map(client, range(200)))
    assert codes == [200] * 200
