"""``--live``: the running trial served to the Foxglove app over its WebSocket protocol.

The server is Foxglove's own (``foxglove-sdk``, the optional extra ``live``), on localhost. It
advertises the log's channels with the log's schemas, so the app decodes them exactly as it
decodes the file, and it is fed from the log writer's thread (:class:`study.log.TrialLog`),
after each batch is written to the file: the loop's tasks never wait for it, and a slow or absent
viewer cannot delay a trial. One server lasts the whole session, so the app stays connected
from one attempt to the next. Open it in the app: *Open connection*, Foxglove WebSocket,
``ws://localhost:PORT``.
"""

from __future__ import annotations

from typing import Any

DEFAULT_PORT = 8765


class LiveError(RuntimeError):
    """The live view cannot start (the extra is missing, the port is taken)."""


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` (port 0: any free port)."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        try:
            import foxglove
        except ImportError:
            raise LiveError("--live needs foxglove-sdk: pip install 'teleop-study[live]'") from None
        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="teleop-study", host=host, port=port, context=self._context
            )
        except Exception as exc:  # the SDK raises its own error type for a taken port
            raise LiveError(f"--live: cannot serve on {host}:{port} ({exc})") from None
        self.host = host
        self._channels: dict[str, Any] = {}
        self.messages = 0

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def channel(self, topic: str, message_encoding: str, schema: tuple[str, str, bytes]) -> Any:
        """The live channel of ``topic`` (made once per session; ``schema`` = name, encoding,
        data, as in the log)."""
        live = self._channels.get(topic)
        if live is None:
            name, encoding, data = schema
            live = self._foxglove.Channel(
                topic,
                message_encoding=message_encoding,
                schema=self._foxglove.Schema(name=name, encoding=encoding, data=data),
                context=self._context,
            )
            self._channels[topic] = live
        return live

    def publish(self, channel: Any, log_time: int, data: bytes) -> None:
        """One message, as written to the log (called from the writer's thread)."""
        channel.log(data, log_time=log_time)
        self.messages += 1

    def close(self) -> None:
        for live in self._channels.values():
            live.close()
        self._channels.clear()
        self._server.stop()
