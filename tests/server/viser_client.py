"""A viewer's client without a browser: a real websocket (the `websockets`
package viser uses) speaking viser's wire format, for the viewer's tests.

    ws = connect(port, origin="http://127.0.0.1:8000")   # names the viewer 127.0.0.1
    messages(ws)                                         # what it is sent, decoded
    send(ws, ViewerCameraMessage(...))                   # as the browser's client would"""

from __future__ import annotations

import socket

import msgspec
import viser
import websockets.sync.client
import zstandard
from websockets.exceptions import ConnectionClosed

SUBPROTOCOL = f"viser-v{viser.__version__}"


def connect(port: int, origin: str | None = None, host: str = "127.0.0.1"):
    """A websocket to the viewer on 127.0.0.1:port that names it `host` (what a page
    does whose name was rebound to 127.0.0.1) and comes from a page of `origin`."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    return websockets.sync.client.connect(f"ws://{host}:{port}/", sock=sock, origin=origin,
                                          subprotocols=[SUBPROTOCOL], open_timeout=5)


def decode(raw: bytes) -> list[dict]:
    """One frame of viser's wire format (sizes, zstd-compressed msgpack, binary buffers) -> its messages."""
    size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + packed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def messages(ws, until=lambda got: False, timeout: float = 5.0) -> list[dict]:
    """What the viewer sends, frame by frame, until `until(all so far)` or a quiet `timeout` s."""
    got: list[dict] = []
    while not until(got):
        try:
            got += decode(ws.recv(timeout=timeout))
        except (TimeoutError, ConnectionClosed):
            break
    return got


def send(ws, message) -> None:
    """A viser message (viser._messages), as the browser's client sends it."""
    ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))
