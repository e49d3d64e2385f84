"""A viser client without a browser: a websocket that the server counts as a browser, and what it was sent.

The server gives it a :class:`viser.ClientHandle` like any page, so per-client scene and GUI messages can be
checked in plain tests: :meth:`RawClient.messages` decodes every frame received (zstd-compressed msgpack,
binary arrays left out), and :meth:`RawClient.texts` collects the strings in them.
"""

from __future__ import annotations

import threading
import time

import msgspec
import viser
import zstandard
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect


def decode_frame(frame: bytes) -> list[dict]:
    """The messages of one websocket frame: ``[8 B size][8 B compressed size][zstd msgpack]...``."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


class RawClient:
    """``with RawClient(server) as c:`` a connected client; ``c.handle`` is the server's handle for it."""

    def __init__(self, server: viser.ViserServer, timeout_s: float = 10.0):
        before = set(server.get_clients())
        self._ws = connect(
            f"ws://127.0.0.1:{server.get_port()}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
        )
        self._lock = threading.Lock()
        self._messages: list[dict] = []
        self._thread = threading.Thread(target=self._receive, daemon=True, name="raw-viser-client")
        self._thread.start()
        # The server counts a connection as a client once it has reported its camera, as a page does.
        self.report_camera((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 2.0))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            new = set(server.get_clients()) - before
            if new:
                self.handle = server.get_clients()[min(new)]
                break
            time.sleep(0.01)
        else:
            self.close()
            raise TimeoutError("the server never counted the client")
        self.client_id = self.handle.client_id

    def report_camera(self, wxyz, position, fov: float = 1.0) -> None:
        """Tell the server this client's camera is at ``wxyz``, ``position`` (as a page does after a drag)."""
        camera = _messages.ViewerCameraMessage(
            wxyz=tuple(map(float, wxyz)), position=tuple(map(float, position)), fov=float(fov),
            near=0.01, far=100.0, image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0),
        )  # fmt: skip
        self._ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))

    def click(self, ray_origin, ray_direction, modifier: str | None = None) -> None:
        """A click in the scene along a ray (viser's world frame), as a page sends it (``modifier``:
        e.g. ``"shift"``)."""
        pointer = _messages.ScenePointerMessage(
            event_type="click", ray_origin=tuple(map(float, ray_origin)),
            ray_direction=tuple(map(float, ray_direction)), screen_pos=((0.5, 0.5),),
            modifier=modifier,
        )  # fmt: skip
        self._ws.send(msgspec.msgpack.encode(pointer.as_serializable_dict()))

    def _receive(self) -> None:
        try:
            for frame in self._ws:
                if isinstance(frame, bytes):
                    decoded = decode_frame(frame)
                    with self._lock:
                        self._messages += decoded
        except ConnectionClosed:
            pass

    def messages(self) -> list[dict]:
        with self._lock:
            return list(self._messages)

    def clear(self) -> None:
        with self._lock:
            self._messages.clear()

    def texts(self) -> str:
        """Every string value in the messages received, one per line (labels, markdown, names...)."""
        out: list[str] = []

        def walk(value) -> None:
            if isinstance(value, str):
                out.append(value)
            elif isinstance(value, dict):
                for v in value.values():
                    walk(v)
            elif isinstance(value, (list, tuple)):
                for v in value:
                    walk(v)

        walk(self.messages())
        return "\n".join(out)

    def wait_for(self, predicate, timeout_s: float = 5.0) -> bool:
        """Until ``predicate(self)`` holds (True), or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            time.sleep(0.02)
        return bool(predicate(self))

    def close(self) -> None:
        self._ws.close()
        self._thread.join(2.0)

    def __enter__(self) -> RawClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
