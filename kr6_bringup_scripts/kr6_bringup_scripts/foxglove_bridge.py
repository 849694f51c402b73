"""``foxglove_bridge``: the live ROS graph in Foxglove or Lichtblick.

A Foxglove WebSocket server (``foxglove-sdk``, subprotocol ``foxglove.sdk.v1``) on
``address:port`` (default ``127.0.0.1:8765``), shaped after foxglove-sdk's C++
``ros/src/foxglove_bridge``:

- every topic of the graph, as it appears (polled every ``DISCOVERY_PERIOD_S``), is a
  channel with schema encoding ``ros2msg`` (the full definition text, as the recorder
  writes it: :mod:`kr6_bringup_scripts.bag.definitions`) and message encoding ``cdr``; a
  type without a findable definition gets an empty schema and a warning. Hidden topics
  only with ``include_hidden``.
- A topic is subscribed while at least one client subscribes to its channel, ``raw=True``
  with the QoS adapted to its publishers (as the recorder: reliable / transient local
  only if every publisher is), and the CDR bytes go to the SDK unchanged. The
  subscriptions are not run by the executor: a forwarding thread waits on them alone and
  takes every waiting message (no executor round per message).
- Latched topics (every publisher transient local: ``/robot_description``,
  ``/tf_static``): the last messages (the publishers' summed history depth) are kept and
  logged again when another client subscribes. The SDK's Python API (0.30.3) has no
  per-client sink, so clients already subscribed receive the latched value again.
- Client publishing (``ClientPublish``): a client-advertised channel becomes a ROS
  publisher of its schema's type (the QoS of the topic's other publishers, else
  ``qos.COMMAND``); ``cdr`` payloads are published as they come, ``json`` ones are filled
  into the message (:func:`fill_message`).
- Services (``Services``): every visible service is offered with its request/response
  ``ros2msg`` schemas; a call is decoded, forwarded with a bounded wait and answered with
  the CDR response or an error text.
- Parameters (``Parameters``): ``/node.name`` for every parameter of every other node,
  read and set through the nodes' parameter services (bounded waits).
- Back-pressure is the SDK's, per client: each client has its own queue of
  ``client_queue_size`` messages; when a client does not read, its oldest messages are
  dropped and nobody else (not the bridge, not the robot) waits. The SDK does not count
  the messages it drops and the bridge cannot see them (see :class:`SdkQueueMonitor`):
  its status carries ``lost_messages_at_least``, a proven lower bound (one per
  "outbox for client ADDR full" report of the SDK, each of which follows at least one
  dropped message), and the addresses of the slow clients; the clients are told too.

Status: ``/kr6/bridge/status`` (diagnostic_msgs/DiagnosticArray, 1 Hz): clients,
channels, subscriptions, messages forwarded, client messages published, service calls,
errors, ``lost_messages_at_least`` and ``slow_clients``.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from concurrent.futures import Future as ThreadFuture
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any, Callable

import foxglove
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from foxglove import Capability, Channel, Context, Parameter, ParameterType, Schema
from foxglove.websocket import (ChannelView, Client, ClientChannel, MessageSchema, Service,
                                ServiceRequest, ServiceSchema, StatusLevel)
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.publisher import Publisher
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from kr6_bringup_scripts.bag.cdr import serialize
from kr6_bringup_scripts.bag.definitions import (MessageDefinitionError, MessageDefinitions,
                                                 canonical_type_name, message_class)
from kr6_bringup_scripts.bag.recorder import subscription_qos
from kr6_description.ros import names, qos
from kr6_description.ros.node_main import run_node, steady_clock
from kr6_description.ros.service_thread import NotForTheExecutor

DEFAULT_ADDRESS = "127.0.0.1"
DEFAULT_PORT = 8765
#: Messages queued per client before its oldest are dropped (the SDK's default, 1024).
DEFAULT_CLIENT_QUEUE = 1024
DISCOVERY_PERIOD_S = 0.5
STATUS_PERIOD_S = 1.0
SERVICE_CALL_TIMEOUT_S = 5.0
PARAMETER_TIMEOUT_S = 1.0
#: Longest single wait of the forwarding thread (how late it notices a shutdown).
WAIT_SLICE_S = 0.5
JOIN_TIMEOUT_S = 2.0
#: Bound of one take round of one subscription (a second of 1 kHz data).
MAX_TAKE_PER_WAKE = 1000
SUBPROTOCOL = "foxglove.sdk.v1"
#: What the SDK logs (target foxglove::websocket::connected_client::send_lossy) after it
#: dropped one or more of a client's oldest queued messages -- at most once per 30 s for
#: the whole process, and without the number dropped.
SDK_QUEUE_FULL_TEXT = "outbox for client"


class BridgeError(RuntimeError):
    """A client request the bridge cannot serve; the text goes back to the client."""


# --------------------------------------------------------------------------- pure parts


def fill_message(msg: Any, data: Any, path: str = "") -> Any:
    """Set the fields of ROS message ``msg`` from JSON data (``dict``), recursively.

    Nested messages take dicts, sequences of messages lists of dicts; ``builtin_interfaces
    /Time`` also takes ``nsec`` for ``nanosec``. Raises ValueError naming the field on an
    unknown field or a wrong shape (a message from a client must not be half-applied
    silently).
    """
    if not isinstance(data, dict):
        raise ValueError(f"{path or 'message'}: expected an object, got {type(data).__name__}")
    fields = msg.get_fields_and_field_types()
    for key, value in data.items():
        name = "nanosec" if key == "nsec" and "nanosec" in fields else key
        if name not in fields:
            raise ValueError(f"{path}{key}: no such field in {type(msg).__name__}")
        current = getattr(msg, name)
        where = f"{path}{name}"
        if hasattr(current, "get_fields_and_field_types"):
            fill_message(current, value, where + ".")
            continue
        element = _sequence_element_class(msg, name)
        if element is not None:
            if not isinstance(value, list):
                raise ValueError(f"{where}: expected a list")
            value = [fill_message(element(), item, f"{where}[{i}].")
                     for i, item in enumerate(value)]
        try:
            setattr(msg, name, value)
        except (TypeError, ValueError, AssertionError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    return msg


def _sequence_element_class(msg: Any, name: str) -> type | None:
    """The message class of the elements of field ``name`` if it is a sequence of messages."""
    from rosidl_parser.definition import AbstractNestedType, NamespacedType
    slot = dict(zip(msg.get_fields_and_field_types(), type(msg).SLOT_TYPES))[name]
    if isinstance(slot, AbstractNestedType) and isinstance(slot.value_type, NamespacedType):
        return message_class("/".join([*slot.value_type.namespaces, slot.value_type.name]))
    return None


def split_parameter_name(full_name: str) -> tuple[str, str]:
    """``/node.param.sub`` -> (``/node``, ``param.sub``): node names have no dots."""
    node, sep, param = full_name.partition(".")
    if not sep or not node.startswith("/") or not param:
        raise BridgeError(f"parameter '{full_name}' is not /node_name.parameter_name")
    return node, param


def foxglove_parameter(full_name: str, value: Any) -> Parameter:
    """A ROS parameter value as a foxglove Parameter (floats keep their type)."""
    if isinstance(value, float):
        return Parameter(full_name, value=value, type=ParameterType.Float64)
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, float) for v in value):
        return Parameter(full_name, value=list(value), type=ParameterType.Float64Array)
    if isinstance(value, tuple) or type(value).__name__ == "ndarray":
        value = list(value)
    return Parameter(full_name, value=value)


class SdkQueueMonitor(logging.Handler):
    """Counts the SDK's "outbox for client ADDR full" reports, per client address.

    Each report follows at least one dropped message of that client, so the count is a
    proven lower bound of its loss, never the loss: foxglove-sdk 0.30.3 throws the number
    dropped away (``connected_client.rs`` ``Sink::log`` ignores ``send_lossy``'s
    ``SentLossy(n)``), logs this line at most once per 30 s for the whole process
    (``send_lossy.rs``'s static ``THROTTLER``) and shows Python neither the queue nor a
    per-client hook. The README ("Back-pressure") has the SDK's lines.
    """

    def __init__(self, on_report: Callable[[str], None] | None = None) -> None:
        super().__init__(level=logging.INFO)
        self.reports: dict[str, int] = {}
        self._on_report = on_report

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if SDK_QUEUE_FULL_TEXT not in text:
            return
        address = text.split(SDK_QUEUE_FULL_TEXT, 1)[1].strip().split(" ")[0]
        self.reports[address] = self.reports.get(address, 0) + 1
        if self._on_report is not None:
            self._on_report(address)


# --------------------------------------------------------------------------- node


@dataclass
class _Topic:
    """One advertised ROS topic."""

    name: str
    type: str
    channel: Channel
    msg_type: type
    clients: set[int] = field(default_factory=set)
    subscription: Subscription | None = None
    latched: bool = False
    cache: deque | None = None
    forwarded: int = 0
    publishers_seen: int = 0      # publishers the subscription's QoS was adapted to


@dataclass
class _ClientPublisher:
    topic: str
    encoding: str
    msg_type: type
    publisher: Publisher
    published: int = 0


class _Listener:
    """The SDK's ServerListener: every callback delegates to the bridge and never raises
    (the SDK calls these on its own threads)."""

    def __init__(self, bridge: "FoxgloveBridge") -> None:
        self._bridge = bridge

    def _guard(self, what: str, call: Callable[[], Any], default: Any = None) -> Any:
        try:
            return call()
        except Exception as exc:      # noqa: BLE001 -- a client request never kills us
            self._bridge.report_error(f"{what}: {exc}")
            return default

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._guard(f"subscribe {channel.topic}",
                    lambda: self._bridge.client_subscribed(client.id, channel.id))

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._guard(f"unsubscribe {channel.topic}",
                    lambda: self._bridge.client_unsubscribed(client.id, channel.id))

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        self._guard(f"client advertise {channel.topic}",
                    lambda: self._bridge.client_advertised(client.id, channel))

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        self._guard("client unadvertise",
                    lambda: self._bridge.client_unadvertised(client.id, client_channel_id))

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        self._guard("client message",
                    lambda: self._bridge.client_message(client.id, client_channel_id, data))

    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[Parameter]:
        return self._guard("get parameters",
                           lambda: self._bridge.get_parameters(param_names), [])

    def on_set_parameters(self, client: Client, parameters: list[Parameter],
                          request_id: str | None = None) -> list[Parameter]:
        return self._guard("set parameters",
                           lambda: self._bridge.set_parameters(parameters), [])


class FoxgloveBridge(Node):
    """The ``foxglove_bridge`` node; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("foxglove_bridge")
        address = self.declare_parameter("address", DEFAULT_ADDRESS, ParameterDescriptor(
            description="interface to listen on (0.0.0.0: every interface)",
            read_only=True)).value
        port = self.declare_parameter("port", DEFAULT_PORT, ParameterDescriptor(
            description="TCP port (0: any free port, printed at start)",
            read_only=True)).value
        queue_size = self.declare_parameter(
            "client_queue_size", DEFAULT_CLIENT_QUEUE, ParameterDescriptor(
                description="messages queued per client; a slow client loses its oldest",
                read_only=True)).value
        self._include_hidden = self.declare_parameter(
            "include_hidden", False, ParameterDescriptor(
                description="also advertise hidden topics and services (a part starts "
                            "with '_', e.g. .../_action/feedback)", read_only=True)).value
        if not 0 <= port <= 65535 or queue_size < 1:
            raise ValueError(f"port {port} must be 0..65535 and client_queue_size "
                             f"{queue_size} >= 1")
        self._definitions = MessageDefinitions()
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._by_channel: dict[int, _Topic] = {}
        self._ignored: set[str] = set()
        self._client_publishers: dict[tuple[int, int], _ClientPublisher] = {}
        self._offered: dict[str, str] = {}
        self._service_clients: dict[str, Any] = {}
        self._parameter_clients: dict[str, AsyncParameterClient] = {}
        self._counts = {"forwarded": 0, "client_messages": 0, "service_calls": 0,
                        "errors": 0, "take_errors": 0}
        self._generation = 0
        self._polled = NotForTheExecutor()
        self._wake = self.create_guard_condition(lambda: None, callback_group=self._polled)
        self._status_pub = self.create_publisher(DiagnosticArray, names.BRIDGE_STATUS,
                                                 qos.STATE)
        self._queue_monitor = SdkQueueMonitor(self._on_queue_full)
        foxglove.set_log_level("INFO")
        logging.getLogger("foxglove").addHandler(self._queue_monitor)
        self._sdk_context = Context()
        self._server = foxglove.start_server(
            name="kr6 foxglove_bridge", host=address, port=port,
            capabilities=[Capability.ClientPublish, Capability.Services,
                          Capability.Parameters],
            server_listener=_Listener(self), supported_encodings=["cdr", "json"],
            context=self._sdk_context, message_backlog_size=queue_size)
        self.url = f"ws://{address}:{self._server.port}"
        self._queue_size = queue_size
        self._running = True
        self._forwarder = threading.Thread(target=self._forward_loop, name="bridge-forward",
                                           daemon=True)
        self._forwarder.start()
        self._discover()
        # Wall clock: discovery and the forwarding figures go on while simulated time
        # (use_sim_time) stands still.
        self.create_timer(DISCOVERY_PERIOD_S, self._on_discover, clock=steady_clock())
        self.create_timer(STATUS_PERIOD_S, self._publish_status, clock=steady_clock())
        self.get_logger().info(f"listening on {self.url} (subprotocol {SUBPROTOCOL}, "
                               f"{queue_size} messages queued per client)")

    # ----------------------------------------------------------------- errors

    def report_error(self, text: str) -> None:
        self._counts["errors"] += 1
        if self._counts["errors"] <= 50 or self._counts["errors"] % 1000 == 0:
            self.get_logger().error(text)

    def _on_queue_full(self, address: str) -> None:
        self.get_logger().warning(f"client {address} reads too slowly: the SDK drops its "
                                  "oldest queued messages (other clients are not affected)")
        self._server.publish_status(f"client {address} reads too slowly: its oldest "
                                    "messages are dropped", StatusLevel.Warning,
                                    id="kr6-bridge-backpressure")

    # ----------------------------------------------------------------- graph

    def _on_discover(self) -> None:
        try:
            self._discover()
        except Exception as exc:      # noqa: BLE001 -- never let a callback raise
            self.report_error(f"graph discovery failed: {exc!r}")

    def _visible(self, name: str) -> bool:
        return self._include_hidden or not topic_or_service_is_hidden(name)

    def _discover(self) -> None:
        graph = {n: t for n, t in self.get_topic_names_and_types() if self._visible(n)}
        closing: list[_Topic] = []
        with self._lock:
            for name in list(self._topics):
                if name not in graph:
                    closing.append(self._drop_topic(name))
            for name, types in graph.items():
                if name in self._topics or name in self._ignored:
                    continue
                if len(types) != 1:
                    self.get_logger().warning(f"not advertising {name}: several types {types}")
                    self._ignored.add(name)
                    continue
                self._advertise(name, canonical_type_name(types[0]))
            for topic in self._topics.values():
                if topic.subscription is not None and not topic.publishers_seen:
                    self._readapt(topic)
        for topic in closing:
            topic.channel.close()
        self._discover_services()

    def _advertise(self, name: str, type_name: str) -> None:
        try:
            msg_type = message_class(type_name)
        except MessageDefinitionError as exc:
            self.get_logger().warning(f"not advertising {name}: {exc}")
            self._ignored.add(name)
            return
        try:
            definition = self._definitions.get(type_name)
            schema = Schema(name=type_name, encoding=definition.encoding,
                            data=definition.text.encode("utf-8"))
        except MessageDefinitionError as exc:
            self.get_logger().warning(f"advertising {name} [{type_name}] without a message "
                                      f"definition (clients cannot decode it): {exc}")
            schema = Schema(name=type_name, encoding="", data=b"")
        channel = Channel(name, schema=schema, message_encoding="cdr", context=self._sdk_context)
        topic = _Topic(name, type_name, channel, msg_type)
        self._topics[name] = topic
        self._by_channel[channel.id()] = topic
        self.get_logger().info(f"channel {channel.id()}: {name} [{type_name}]")

    def _drop_topic(self, name: str) -> _Topic:
        topic = self._topics.pop(name)
        self.get_logger().info(f"channel {topic.channel.id()}: {name} is gone")
        self._by_channel.pop(topic.channel.id(), None)
        self._unsubscribe_ros(topic)
        return topic

    def _discover_services(self) -> None:
        graph = {n: t[0] for n, t in self.get_service_names_and_types()
                 if t and self._visible(n)}
        with self._lock:
            gone = [n for n in self._offered if n not in graph]
            new = {n: t for n, t in graph.items() if n not in self._offered}
            for name in gone:
                del self._offered[name]
                client = self._service_clients.pop(name, None)
                if client is not None:
                    self.destroy_client(client)
        if gone:
            self._server.remove_services(gone)
        services = [s for s in (self._service(n, t) for n, t in new.items()) if s is not None]
        if services:
            self._server.add_services(services)
            with self._lock:
                self._offered.update({s.name: new[s.name] for s in services})

    def _service(self, name: str, srv_type: str) -> Service | None:
        try:
            srv_type = canonical_type_name(srv_type)
            schemas = {}
            for part in ("Request", "Response"):
                definition = self._definitions.get(f"{srv_type}_{part}")
                schemas[part] = MessageSchema(encoding="cdr", schema=Schema(
                    name=f"{srv_type}_{part}", encoding=definition.encoding,
                    data=definition.text.encode("utf-8")))
            message_class(srv_type)
        except MessageDefinitionError as exc:
            self.get_logger().warning(f"not offering service {name}: {exc}")
            return None
        schema = ServiceSchema(srv_type, request=schemas["Request"],
                               response=schemas["Response"])
        return Service(name, schema=schema,
                       handler=lambda request: self.call_service(name, request))

    # ----------------------------------------------------------------- subscriptions

    def client_subscribed(self, client_id: int, channel_id: int) -> None:
        """A client subscribed: subscribe the topic (first client) or replay latched."""
        with self._lock:
            topic = self._by_channel.get(channel_id)
            if topic is None:
                raise BridgeError(f"unknown channel {channel_id}")
            topic.clients.add(client_id)
            if topic.subscription is None:
                self._subscribe_ros(topic)
                return
            cached = list(topic.cache) if topic.cache is not None else []
        for data, log_time in cached:
            topic.channel.log(data, log_time=log_time)

    def client_unsubscribed(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            topic = self._by_channel.get(channel_id)
            if topic is None:
                return
            topic.clients.discard(client_id)
            if not topic.clients:
                self._unsubscribe_ros(topic)

    def _publisher_profiles(self, topic: str) -> list[QoSProfile]:
        return [p.qos_profile for p in self.get_publishers_info_by_topic(topic)
                if p.node_name != self.get_name()]

    def _readapt(self, topic: _Topic) -> None:
        """Subscribed before any publisher was known: once one is, subscribe again if its
        QoS asks for another reliability or durability (a latched topic)."""
        profiles = self._publisher_profiles(topic.name)
        if not profiles:
            return
        wanted = subscription_qos(profiles)
        current = topic.subscription.qos_profile
        if (wanted.reliability, wanted.durability) == (current.reliability,
                                                       current.durability):
            topic.publishers_seen = len(profiles)
            return
        self._unsubscribe_ros(topic)
        self._subscribe_ros(topic)

    def _subscribe_ros(self, topic: _Topic) -> None:
        profiles = self._publisher_profiles(topic.name)
        topic.publishers_seen = len(profiles)
        sub_qos = subscription_qos(profiles)
        topic.latched = sub_qos.durability == qos.LATCHED.durability
        topic.cache = deque(maxlen=max(1, sum(max(1, p.depth) for p in profiles))) \
            if topic.latched else None
        topic.subscription = self.create_subscription(
            topic.msg_type, topic.name, _never_called, sub_qos, raw=True,
            callback_group=self._polled)
        self._changed()
        self.get_logger().info(f"subscribed {topic.name} [{topic.type}]"
                               f"{' (latched)' if topic.latched else ''}")

    def _unsubscribe_ros(self, topic: _Topic) -> None:
        if topic.subscription is not None:
            subscription, topic.subscription = topic.subscription, None
            self._changed()
            self.destroy_subscription(subscription)
            if self.context.ok():
                self.get_logger().info(f"unsubscribed {topic.name}")

    def _changed(self) -> None:
        self._generation += 1
        try:
            self._wake.trigger()
        except InvalidHandle:
            pass

    # ----------------------------------------------------------------- forwarding

    def _forward_loop(self) -> None:
        """Wait on the subscribed topics alone; forward every waiting message."""
        context = self.context
        timeout_ns = int(WAIT_SLICE_S * 1e9)
        generation, topics, wait_set = -1, [], None
        while self._running and context.ok():
            if generation != self._generation:
                with self._lock:
                    generation = self._generation
                    topics = [t for t in self._topics.values() if t.subscription is not None]
                wait_set = _rclpy.WaitSet(len(topics), 1, 0, 0, 0, 0, context.handle)
            try:
                with ExitStack() as held:
                    subscriptions = [(t, t.subscription) for t in topics
                                     if t.subscription is not None]
                    for _t, sub in subscriptions:
                        held.enter_context(sub.handle)
                    held.enter_context(self._wake.handle)
                    held.enter_context(context.handle)
                    wait_set.clear_entities()
                    for _t, sub in subscriptions:
                        wait_set.add_subscription(sub.handle)
                    wait_set.add_guard_condition(self._wake.handle)
                    wait_set.wait(timeout_ns)
                    ready = wait_set.get_ready_entities("subscription")
                    for topic, sub in subscriptions:
                        if sub.handle.pointer in ready:
                            self._forward(topic, sub)
            except InvalidHandle:       # a subscription or the node is being destroyed
                generation = -1
                if not self._running:
                    return
            except Exception as exc:    # noqa: BLE001 -- e.g. the context shut down mid-wait
                if self._running and context.ok():
                    self.report_error(f"forwarding thread: {exc!r}")
                    time.sleep(WAIT_SLICE_S)
                else:
                    return

    def _forward(self, topic: _Topic, sub: Subscription) -> None:
        handle, msg_type, channel, cache = sub.handle, sub.msg_type, topic.channel, topic.cache
        count = 0
        while count < MAX_TAKE_PER_WAKE:
            try:
                taken = handle.take_message(msg_type, True)
            except InvalidHandle:
                raise
            except Exception as exc:  # noqa: BLE001 -- a bad sample must not stop us
                self._counts["take_errors"] += 1
                self.report_error(f"taking a message on {topic.name} failed: {exc!r}")
                break
            if taken is None:
                break
            data, info = taken
            log_time = info.get("received_timestamp") or time.time_ns()
            channel.log(data, log_time=log_time)
            if cache is not None:
                cache.append((data, log_time))
            count += 1
        topic.forwarded += count
        self._counts["forwarded"] += count

    # ----------------------------------------------------------------- client publishing

    def client_advertised(self, client_id: int, channel: ClientChannel) -> None:
        if channel.encoding not in ("cdr", "json"):
            raise BridgeError(f"{channel.topic}: encoding '{channel.encoding}' is not cdr "
                              "or json")
        if not channel.schema_name:
            raise BridgeError(f"{channel.topic}: advertised without a schema name")
        type_name = canonical_type_name(channel.schema_name)
        msg_type = message_class(type_name)
        others = [p.qos_profile for p in self.get_publishers_info_by_topic(channel.topic)
                  if p.node_name != self.get_name()]
        pub_qos = QoSProfile(**{k: getattr(others[0], k) for k in (
            "history", "depth", "reliability", "durability")}) if others else qos.COMMAND
        if pub_qos.history == HistoryPolicy.UNKNOWN or pub_qos.depth == 0:
            pub_qos.history, pub_qos.depth = HistoryPolicy.KEEP_LAST, qos.COMMAND.depth
        with self._lock:
            publisher = self.create_publisher(msg_type, channel.topic, pub_qos)
            self._client_publishers[(client_id, channel.id)] = _ClientPublisher(
                channel.topic, channel.encoding, msg_type, publisher)
        self.get_logger().info(f"client {client_id} publishes {channel.topic} [{type_name}] "
                               f"as {channel.encoding}")

    def client_unadvertised(self, client_id: int, client_channel_id: int) -> None:
        with self._lock:
            entry = self._client_publishers.pop((client_id, client_channel_id), None)
            if entry is not None:
                self.destroy_publisher(entry.publisher)

    def client_message(self, client_id: int, client_channel_id: int, data: bytes) -> None:
        entry = self._client_publishers.get((client_id, client_channel_id))
        if entry is None:
            raise BridgeError(f"client {client_id}: message on unadvertised channel "
                              f"{client_channel_id}")
        if entry.encoding == "cdr":
            entry.publisher.publish(bytes(data))
        else:
            entry.publisher.publish(fill_message(entry.msg_type(), json.loads(data)))
        entry.published += 1
        self._counts["client_messages"] += 1

    # ----------------------------------------------------------------- services

    def call_service(self, name: str, request: ServiceRequest) -> bytes:
        """Forward one call (an SDK worker thread); the CDR response, or raises (the text
        goes back to the client as the call's failure)."""
        if request.encoding != "cdr":
            raise BridgeError(f"{name}: request encoding '{request.encoding}' is not cdr")
        with self._lock:
            srv_name = self._offered.get(name)
            if srv_name is None:
                raise BridgeError(f"service {name} is gone")
            srv_type = message_class(srv_name)
            client = self._service_clients.get(name)
            if client is None:
                client = self._service_clients[name] = self.create_client(srv_type, name)
                if self.executor is not None:
                    self.executor.wake()
        if not client.wait_for_service(timeout_sec=SERVICE_CALL_TIMEOUT_S):
            raise BridgeError(f"service {name} is not available")
        ros_request = deserialize_message(bytes(request.payload), srv_type.Request)
        response = self._wait(client.call_async(ros_request), SERVICE_CALL_TIMEOUT_S, name)
        self._counts["service_calls"] += 1
        return serialize(response)

    @staticmethod
    def _wait(future: Any, timeout_s: float, what: str) -> Any:
        done = ThreadFuture()
        future.add_done_callback(lambda f: done.set_result(None))
        try:
            done.result(timeout=timeout_s)
        except TimeoutError:
            future.cancel()
            raise BridgeError(f"{what}: no answer within {timeout_s:.1f} s") from None
        if future.exception() is not None:
            raise BridgeError(f"{what}: {future.exception()}")
        return future.result()

    # ----------------------------------------------------------------- parameters

    def _parameter_client(self, node_name: str) -> AsyncParameterClient:
        with self._lock:
            client = self._parameter_clients.get(node_name)
            if client is None:
                client = self._parameter_clients[node_name] = \
                    AsyncParameterClient(self, node_name)
                if self.executor is not None:
                    self.executor.wake()
        return client

    def _other_nodes(self) -> list[str]:
        own = self.get_fully_qualified_name()
        return [f"{ns.rstrip('/')}/{n}" for n, ns in self.get_node_names_and_namespaces()
                if f"{ns.rstrip('/')}/{n}" != own]

    def get_parameters(self, full_names: list[str]) -> list[Parameter]:
        """``/node.param`` values (every parameter of every other node if none named)."""
        wanted: dict[str, list[str] | None] = {}
        if full_names:
            for full in full_names:
                node, param = split_parameter_name(full)
                wanted.setdefault(node, []).append(param)
        else:
            wanted = {node: None for node in self._other_nodes()}
        deadline = time.monotonic() + PARAMETER_TIMEOUT_S
        listed = {}
        for node, params in wanted.items():
            if params is None:
                listed[node] = self._parameter_client(node).list_parameters()
        for node, future in listed.items():
            try:
                result = self._wait(future, max(0.0, deadline - time.monotonic()), node)
                wanted[node] = list(result.result.names)
            except BridgeError:
                wanted.pop(node)
        values = {node: self._parameter_client(node).get_parameters(params)
                  for node, params in wanted.items() if params}
        out = []
        for node, future in values.items():
            try:
                result = self._wait(future, max(0.0, deadline - time.monotonic()), node)
            except BridgeError as exc:
                self.get_logger().warning(f"parameters of {node}: {exc}")
                continue
            for param, value in zip(wanted[node], result.values):
                out.append(foxglove_parameter(
                    f"{node}.{param}", RosParameter.from_parameter_msg(
                        _named(param, value)).value))
        return out

    def set_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Set ``/node.param`` values; returns the values now held."""
        by_node: dict[str, list[RosParameter]] = {}
        for parameter in parameters:
            node, param = split_parameter_name(parameter.name)
            by_node.setdefault(node, []).append(RosParameter(param, value=parameter.get_value()))
        deadline = time.monotonic() + PARAMETER_TIMEOUT_S
        futures = {node: self._parameter_client(node).set_parameters(params)
                   for node, params in by_node.items()}
        for node, future in futures.items():
            result = self._wait(future, max(0.0, deadline - time.monotonic()), node)
            for param, outcome in zip(by_node[node], result.results):
                if not outcome.successful:
                    self.get_logger().warning(f"{node}.{param.name}: {outcome.reason}")
        return self.get_parameters([p.name for p in parameters])

    # ----------------------------------------------------------------- status

    def status(self) -> dict[str, Any]:
        """Counters of the bridge (what ``/kr6/bridge/status`` carries)."""
        with self._lock:
            clients = {c for t in self._topics.values() for c in t.clients}
            clients |= {c for c, _ch in self._client_publishers}
            return {"url": self.url, "clients": len(clients), "channels": len(self._topics),
                    "subscriptions": sum(t.subscription is not None
                                         for t in self._topics.values()),
                    "services": len(self._offered), **self._counts,
                    "client_queue_size": self._queue_size,
                    "lost_messages_at_least": sum(self._queue_monitor.reports.values()),
                    "slow_clients": ",".join(sorted(self._queue_monitor.reports))}

    def _publish_status(self) -> None:
        status = self.status()
        lost = status["lost_messages_at_least"]
        entry = DiagnosticStatus(
            name="foxglove_bridge", hardware_id="kr6_2",
            level=DiagnosticStatus.WARN if lost else DiagnosticStatus.OK,
            message=f"slow clients lost at least {lost} of their oldest messages (a lower "
                    "bound: the SDK does not count them)" if lost else "ok",
            values=[KeyValue(key=k, value=str(v)) for k, v in status.items()])
        array = DiagnosticArray(status=[entry])
        array.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(array)

    # ----------------------------------------------------------------- shutdown

    def destroy_node(self) -> None:
        self._running = False
        try:
            self._wake.trigger()
        except InvalidHandle:
            pass
        if self._forwarder.is_alive():
            self._forwarder.join(timeout=JOIN_TIMEOUT_S)
        self._server.stop()
        logging.getLogger("foxglove").removeHandler(self._queue_monitor)
        super().destroy_node()


def _named(name: str, value: Any) -> Any:
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value)


def _never_called(msg: Any) -> None:
    """Callback of the forwarded subscriptions (the executor never runs them)."""


def main(args: list[str] | None = None) -> None:
    run_node(FoxgloveBridge, args)


if __name__ == "__main__":
    main()
