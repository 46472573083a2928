"""The dashboard as a lightweight websocket viewer sees it: viser's connection and message framing.

A viewer that is not a browser (the many-viewer benches and tests) connects with viser's
subprotocol, sends one camera message (viser counts a connection as a client, and runs the
dashboard's connect callbacks, only after it), and unpacks each websocket message, a zstd-compressed
msgpack window behind a 16-byte header. Kept in one place because it follows viser's internals
(``viser>=1.1,<1.2`` in pyproject.toml)::

    ws = connect_viewer("ws://127.0.0.1:8080")
    inner = window_payload(ws.recv(), zstandard.ZstdDecompressor())
    t = shown_time(inner)          # the cycle this message shows, or None
"""

from __future__ import annotations

import re
import socket
from typing import Any
from urllib.parse import urlparse

__all__ = ["connect_viewer", "window_payload", "shown_time"]

_HEADER_BYTES = 16
"""viser's window header: decompressed and compressed msgpack sizes, 8 bytes each (little endian)."""
_SHOWN_T = re.compile(rb"t = (-?\d+\.\d) s")
"""The simulated time of the cycle a message shows, in the dashboard's Rate line (``t = 12.3 s``)."""


def connect_viewer(url: str, *, rcvbuf: int | None = None, max_queue: int = 16, camera: bool = True) -> Any:
    """A websocket connection to the viser server at ``url`` (``ws://host:port``), as a viewer.

    Args:
        url: the server's websocket address.
        rcvbuf: receive buffer (bytes) of the socket, set before connecting (it sets the window), or
            None for the system's; a small one makes a viewer that stops reading felt at once.
        max_queue: frames the websocket library buffers before it stops reading the socket.
        camera: send one camera message, so that viser counts the connection as a client.

    Returns:
        A ``websockets.sync.client.ClientConnection``, with no keepalive pings from this side: a
        browser's viser client sends none, and a viewer that stops reading would otherwise time out its
        own pings and leave by itself.
    """
    import msgspec
    import viser
    from viser._messages import ViewerCameraMessage
    from websockets.sync.client import connect

    sock = None
    if rcvbuf is not None:
        u = urlparse(url)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        sock.connect((u.hostname, u.port))
    ws = connect(url, sock=sock, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, max_queue=max_queue,
                 ping_interval=None)
    if camera:
        msg = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 5.0), fov=1.0, near=0.01, far=100.0,
                                  image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
        ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))
    return ws


def window_payload(data: bytes, unzip: Any) -> bytes:
    """The msgpack window inside one websocket message (``unzip``: a ``zstandard.ZstdDecompressor``)."""
    inner_len = int.from_bytes(data[:8], "little")
    comp_len = int.from_bytes(data[8:_HEADER_BYTES], "little")
    return unzip.decompress(data[_HEADER_BYTES:_HEADER_BYTES + comp_len], max_output_size=inner_len)


def shown_time(payload: bytes) -> str | None:
    """The ``t`` of the newest cycle a window shows (its Rate line, e.g. ``"12.3"``), or None."""
    shown = _SHOWN_T.findall(payload)
    return shown[-1].decode() if shown else None
