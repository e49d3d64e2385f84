"""A minimal viser websocket client: stands in for a browser in tests and benchmarks.

It connects with viser's subprotocol, announces a camera (viser waits for one before it streams the
scene), decodes every frame it receives (zstd-compressed msgpack with numpy buffers appended) and keeps the
messages with their arrival time. It can send what a browser sends: a widget change or a gizmo drag.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np
import viser
import zstandard
from viser import _messages

#: Keep at most this many received messages (a long benchmark would otherwise grow without bound).
MAX_MESSAGES = 200_000


def decode_frame(data: bytes) -> list[dict]:
    """One websocket frame -> its messages as dicts (``"type"`` names the message class)."""
    n_compressed = int.from_bytes(data[8:16], "little")
    inner = msgspec.msgpack.decode(zstandard.ZstdDecompressor().decompress(data[16 : 16 + n_compressed]))
    offset = 16 + n_compressed
    offset += -offset % 8
    buffers = []
    for length in inner.get("binaryBufferLengths", ()):
        buffers.append(data[offset : offset + length])
        offset += length + (-length % 8)

    def resolve(v: Any) -> Any:
        if isinstance(v, dict):
            if "__binary_index" in v:
                return np.frombuffer(buffers[v["__binary_index"]], dtype=np.dtype(v["dtype"]))
            return {k: resolve(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [resolve(x) for x in v]
        return v

    return [resolve(m) for m in inner["messages"]]


class ViewerProbe:
    """``ViewerProbe(port).start()``; read :attr:`messages`; ``stop()``."""

    def __init__(self, port: int, host: str = "127.0.0.1", headers: dict[str, str] | None = None):
        self.url = f"ws://{host}:{port}"
        #: Handshake headers (a signed-in browser's session ``Cookie``).
        self.headers = dict(headers or {})
        self.messages: list[tuple[float, dict]] = []
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._ws = None
        self._connected = threading.Event()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="viewer-probe")

    def start(self, timeout_s: float = 10.0) -> ViewerProbe:
        self._thread.start()
        if not self._connected.wait(timeout_s):
            raise TimeoutError(f"could not connect to {self.url}")
        return self

    def stop(self) -> None:
        if self._ws is not None:
            asyncio.run_coroutine_threadsafe(self._ws.close(), self._loop)
        self._closed.wait(5.0)
        self._thread.join(5.0)

    def __enter__(self) -> ViewerProbe:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
        finally:
            self._closed.set()

    async def _main(self) -> None:
        import websockets

        async with websockets.connect(
            self.url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
            additional_headers=self.headers or None,
        ) as ws:  # fmt: skip
            self._ws = ws
            await ws.send(self._encode(_camera()))
            self._connected.set()
            try:
                async for data in ws:
                    now = time.perf_counter()
                    msgs = decode_frame(data)
                    with self._lock:
                        self.messages.extend((now, m) for m in msgs)
                        if len(self.messages) > MAX_MESSAGES:
                            del self.messages[: len(self.messages) - MAX_MESSAGES]
            except websockets.ConnectionClosed:
                pass

    # sending ----------------------------------------------------------------------------------------
    @staticmethod
    def _encode(message: _messages.Message) -> bytes:
        return msgspec.msgpack.encode(message.as_serializable_dict())

    def send(self, message: _messages.Message) -> None:
        asyncio.run_coroutine_threadsafe(self._ws.send(self._encode(message)), self._loop).result(5.0)

    def set_value(self, uuid: str, value: Any) -> None:
        """What a browser sends when its user moves a slider or picks from a dropdown."""
        self.send(_messages.GuiUpdateMessage(uuid, {"value": value}))

    def drag(self, name: str, positions, wxyz=(1.0, 0.0, 0.0, 0.0), pause_s: float = 0.02) -> None:
        """Drag the gizmo ``name`` through ``positions`` (its parent's frame), as a browser does."""
        self.send(_messages.TransformControlsDragStartMessage(name))
        for p in positions:
            self.send(_messages.TransformControlsUpdateMessage(name, tuple(wxyz), tuple(map(float, p))))
            time.sleep(pause_s)
        self.send(_messages.TransformControlsDragEndMessage(name))

    # reading ----------------------------------------------------------------------------------------
    def find(self, predicate: Callable[[dict], bool], since: float = 0.0) -> list[tuple[float, dict]]:
        with self._lock:
            return [(t, m) for t, m in self.messages if t >= since and predicate(m)]

    def wait_for(
        self, predicate: Callable[[dict], bool], timeout_s: float = 5.0, since: float = 0.0
    ) -> tuple[float, dict]:
        """The first message after ``since`` satisfying ``predicate``, waiting up to ``timeout_s``."""
        deadline = time.perf_counter() + timeout_s
        while True:
            hits = self.find(predicate, since)
            if hits:
                return hits[0]
            if time.perf_counter() > deadline:
                raise TimeoutError("no matching message arrived in time")
            time.sleep(0.001)

    def gui_uuid(self, label: str) -> str:
        """The uuid of the widget whose label is ``label`` (from its creation message)."""

        def labelled(m: dict) -> bool:
            return m.get("type", "").startswith("Gui") and m.get("props", {}).get("label") == label

        hits = self.find(labelled)
        if not hits:
            raise KeyError(f"no widget labelled {label!r}")
        return hits[-1][1]["uuid"]


def _camera() -> _messages.ViewerCameraMessage:
    return _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(0.0, -1.0, 1.3),
        fov=1.0,
        near=0.01,
        far=100.0,
        image_height=600,
        image_width=800,
        look_at=(0.0, 0.0, 1.0),
        up_direction=(0.0, 0.0, 1.0),
    )
