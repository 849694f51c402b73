"""A Foxglove WebSocket protocol client for tests and benchmarks (``websockets``, sync API).

Speaks what the Foxglove app and Lichtblick speak (subprotocol ``foxglove.sdk.v1``;
spec: foxglove/ws-protocol ``docs/spec.md``): JSON ``serverInfo`` / ``advertise`` /
``advertiseServices`` / ``status`` / ``parameterValues`` from the server, binary message
data (opcode 1: subscription id u32, log time u64, payload) and service responses
(opcode 3); ``subscribe``, client ``advertise`` + binary client message data (opcode 1:
channel id u32, payload), service call requests (opcode 2) and ``getParameters`` from
the client. All integers little endian. Every wait is bounded.

A client that stops calling :meth:`poll` stops reading: websockets' receive queue fills
(``max_queue`` frames), then the TCP window, then the server's queue for this client —
what a slow viewer does. The client sends no keepalive pings: websockets' own ping
timeout (20 s) would close a client that does not read (it cannot see the pong behind
its full queue; a stress run saw that), which is the client's doing, not the bridge's.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
#: Start of the status text foxglove-sdk answers a subscription of an unknown channel with.
UNKNOWN_CHANNEL = "Unknown channel ID: "
OP_MESSAGE_DATA = 1
OP_SERVICE_CALL_REQUEST = 2
OP_SERVICE_CALL_RESPONSE = 3


class FoxgloveClientError(RuntimeError):
    """The server refused, failed a call, or did not answer in time."""


@dataclass
class Received:
    """One message data frame: when it arrived (``time.time_ns()``) and what it held."""

    topic: str
    log_time: int
    payload: bytes
    receive_ns: int


@dataclass
class FoxgloveClient:
    """One connection; ``poll`` handles frames, the rest sends requests."""

    url: str
    ws: ClientConnection
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)   # by topic
    services: dict[str, dict[str, Any]] = field(default_factory=dict)   # by name
    statuses: list[dict[str, Any]] = field(default_factory=list)
    received: dict[str, list[Received]] = field(default_factory=dict)
    parameters: dict[str, Any] = field(default_factory=dict)
    on_message: Callable[[Received], None] | None = None
    _subscriptions: dict[int, str] = field(default_factory=dict)
    _responses: dict[int, bytes | str] = field(default_factory=dict)
    _next_id: int = 1

    @classmethod
    def open(cls, url: str, timeout_s: float = 10.0, max_queue: int = 16) -> "FoxgloveClient":
        """Connect (retrying until ``timeout_s``: the server may still be starting) and
        wait for ``serverInfo``."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout_s, legacy=True,
                             max_size=None, max_queue=max_queue, ping_interval=None)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        client = cls(url, ws)
        if not client.poll_until(lambda: bool(client.server_info), deadline - time.monotonic()):
            raise FoxgloveClientError(f"{url}: no serverInfo within {timeout_s} s")
        return client

    def close(self) -> None:
        self.ws.close()

    # ----------------------------------------------------------------- receiving

    def poll(self, timeout_s: float) -> bool:
        """Handle one frame if one comes within ``timeout_s``; False on timeout."""
        try:
            frame = self.ws.recv(timeout=max(0.0, timeout_s))
        except TimeoutError:
            return False
        except ConnectionClosed as exc:
            raise FoxgloveClientError(f"{self.url}: connection closed: {exc}") from None
        if isinstance(frame, str):
            self._on_json(json.loads(frame))
        else:
            self._on_binary(frame)
        return True

    def poll_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.poll(min(remaining, 0.1))
        return True

    def poll_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            self.poll(remaining)

    def _on_json(self, message: dict[str, Any]) -> None:
        op = message.get("op")
        if op == "serverInfo":
            self.server_info = message
        elif op == "advertise":
            for channel in message["channels"]:
                self.channels[channel["topic"]] = channel
        elif op == "unadvertise":
            gone = set(message["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
        elif op == "advertiseServices":
            for service in message["services"]:
                self.services[service["name"]] = service
        elif op == "unadvertiseServices":
            gone = set(message["serviceIds"])
            self.services = {n: s for n, s in self.services.items() if s["id"] not in gone}
        elif op == "status":
            self.statuses.append(message)
            self._subscribe_again_if_refused(message.get("message", ""))
        elif op == "parameterValues":
            for parameter in message["parameters"]:
                self.parameters[parameter["name"]] = parameter.get("value")
        elif op == "serviceCallFailure":
            self._responses[message["callId"]] = message.get("message", "failed")

    def _on_binary(self, frame: bytes) -> None:
        now = time.time_ns()
        op = frame[0]
        if op == OP_MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = self._subscriptions.get(sub_id)
            if topic is not None:
                item = Received(topic, log_time, bytes(frame[13:]), now)
                self.received.setdefault(topic, []).append(item)
                if self.on_message is not None:
                    self.on_message(item)
        elif op == OP_SERVICE_CALL_RESPONSE:
            _service_id, call_id, length = struct.unpack_from("<III", frame, 1)
            self._responses[call_id] = bytes(frame[13 + length:])

    # ----------------------------------------------------------------- requests

    def _id(self) -> int:
        self._next_id += 1
        return self._next_id

    def wait_for_channels(self, topics: list[str], timeout_s: float) -> None:
        if not self.poll_until(lambda: all(t in self.channels for t in topics), timeout_s):
            missing = [t for t in topics if t not in self.channels]
            raise FoxgloveClientError(f"not advertised within {timeout_s} s: {missing} "
                                      f"(advertised: {sorted(self.channels)})")

    def subscribe(self, topic: str) -> int:
        sub_id = self._id()
        self._subscriptions[sub_id] = topic
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sub_id, "channelId": self.channels[topic]["id"]}]}))
        return sub_id

    def _subscribe_again_if_refused(self, text: str) -> None:
        """Send a refused subscription again. foxglove-sdk sends a channel's
        advertisement before it enters the client's channel map (``connected_client.rs``
        ``advertise_channels``: ``send_control_msg``, then ``channels.insert``), so a
        subscription answering the advertisement at once can come back as
        ``Unknown channel ID: N`` although the channel exists (seen under a CPU hog)."""
        if not text.startswith(UNKNOWN_CHANNEL):
            return
        try:
            channel_id = int(text[len(UNKNOWN_CHANNEL):])
        except ValueError:
            return
        for sub_id, topic in self._subscriptions.items():
            if self.channels.get(topic, {}).get("id") == channel_id:
                self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": sub_id, "channelId": channel_id}]}))

    def unsubscribe(self, sub_id: int) -> None:
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [sub_id]}))
        self._subscriptions.pop(sub_id, None)

    def advertise(self, topic: str, schema_name: str, encoding: str = "cdr") -> int:
        """Advertise a client channel (as the Publish panel does); returns its id."""
        channel_id = self._id()
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": channel_id, "topic": topic, "encoding": encoding,
             "schemaName": schema_name}]}))
        return channel_id

    def publish(self, channel_id: int, payload: bytes) -> None:
        self.ws.send(struct.pack("<BI", OP_MESSAGE_DATA, channel_id) + payload)

    def call_service(self, name: str, payload: bytes, timeout_s: float = 10.0,
                     encoding: str = "cdr") -> bytes:
        """Call a server-advertised service; the response payload (raises on failure)."""
        if not self.poll_until(lambda: name in self.services, timeout_s):
            raise FoxgloveClientError(f"service {name} not advertised within {timeout_s} s")
        call_id = self._id()
        enc = encoding.encode()
        self.ws.send(struct.pack("<BIII", OP_SERVICE_CALL_REQUEST, self.services[name]["id"],
                                 call_id, len(enc)) + enc + payload)
        if not self.poll_until(lambda: call_id in self._responses, timeout_s):
            raise FoxgloveClientError(f"{name}: no response within {timeout_s} s")
        response = self._responses.pop(call_id)
        if isinstance(response, str):
            raise FoxgloveClientError(f"{name}: {response}")
        return response

    def get_parameters(self, names: list[str], timeout_s: float = 10.0) -> dict[str, Any]:
        request_id = f"get-{self._id()}"
        self.parameters.clear()
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names,
                                 "id": request_id}))
        want = set(names)
        self.poll_until(lambda: want <= set(self.parameters) if want else
                        bool(self.parameters), timeout_s)
        return dict(self.parameters)

    def set_parameters(self, values: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
        request_id = f"set-{self._id()}"
        self.parameters.clear()
        self.ws.send(json.dumps({"op": "setParameters", "id": request_id, "parameters": [
            {"name": n, "value": v} for n, v in values.items()]}))
        self.poll_until(lambda: set(values) <= set(self.parameters), timeout_s)
        return dict(self.parameters)


def bridge_url(log_path: Path, timeout_s: float, alive: Callable[[], bool]) -> str:
    """The ``ws://`` URL a ``foxglove_bridge`` started with ``port:=0`` logged (bounded
    wait; the last one in the log)."""
    from kr6_bringup_scripts.viewer import logged_url
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        url = logged_url(log_path)
        if url is not None:
            return url
        if not alive():
            break
        time.sleep(0.05)
    raise FoxgloveClientError(f"foxglove_bridge did not log its URL within {timeout_s} s")
