"""ServiceThread over DDS: its services answer from their own thread, a raising
callback gets a default answer without stopping the thread, the node's parameter
services keep being served by the executor, and stop() ends the thread (bounded)."""

from __future__ import annotations

import threading
import time

import rclpy
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from kr6_description.ros.client import call_service
from kr6_description.ros.service_thread import WAIT_SLICE_S, ServiceThread

THREAD_NAME = "test_services"
CALL_TIMEOUT_S = 5.0
#: The flooded caller: its subscription's callback takes this long (s) per message, the
#: flood comes faster, so data always waits; calls made under it, and their bound (s).
FLOOD_CALLBACK_S = 0.002
FLOOD_CALLS = 5
FLOOD_CALL_TIMEOUT_S = 20.0
FLOOD_START_TIMEOUT_S = 10.0


def test_services_answer_from_their_thread_and_survive_a_raising_callback(ros):
    server = rclpy.create_node("service_thread_server", context=ros.context)
    server.declare_parameter("answer", 42)
    served_by: list[str] = []

    def on_trigger(_req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        served_by.append(threading.current_thread().name)
        res.success, res.message = True, "ok"
        return res

    def on_set_bool(req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        if req.data:
            raise RuntimeError("refused on purpose")
        res.success = True
        return res

    services = ServiceThread(server, THREAD_NAME)
    services.create_service(Trigger, "/kr6_test/trigger", on_trigger)
    services.create_service(SetBool, "/kr6_test/set_bool", on_set_bool)
    services.start()
    assert services.alive
    ros.executor.add_node(server)       # parameter services: the executor's job
    try:
        trigger = ros.node.create_client(Trigger, "/kr6_test/trigger")
        set_bool = ros.node.create_client(SetBool, "/kr6_test/set_bool")
        for _ in range(3):
            res = call_service(ros.executor, trigger, Trigger.Request(), CALL_TIMEOUT_S)
            assert res.success and res.message == "ok"
        assert served_by == [THREAD_NAME] * 3

        raised = call_service(ros.executor, set_bool, SetBool.Request(data=True),
                              CALL_TIMEOUT_S)
        assert not raised.success and raised.message == ""     # the default response
        fine = call_service(ros.executor, set_bool, SetBool.Request(data=False),
                            CALL_TIMEOUT_S)
        assert fine.success

        params = ros.node.create_client(GetParameters,
                                        "/service_thread_server/get_parameters")
        took = []
        for _ in range(3):
            started = time.monotonic()
            got = call_service(ros.executor, params, GetParameters.Request(names=["answer"]),
                               CALL_TIMEOUT_S)
            took.append(time.monotonic() - started)
            assert got.values[0].integer_value == 42
        # The thread waits in WAIT_SLICE_S slices with the GIL released: the executor
        # answers at once, not when a slice ends.
        assert min(took) < WAIT_SLICE_S / 2, took

        services.stop()
        assert not services.alive
        services.stop()                 # idempotent
    finally:
        services.stop()
        ros.executor.remove_node(server)
        server.destroy_node()


def test_a_call_is_answered_while_the_callers_subscription_always_has_data(ros):
    """call_service takes its answer although a subscription of the caller's node has
    data waiting at every wait (rclpy runs the first ready entity when spin_once's
    arguments change, subscriptions before clients: before the fix the answer was never
    taken, and a namespaced cell under a CPU hog got no answer in 60 s)."""
    server = rclpy.create_node("flood_server", context=ros.context)
    services = ServiceThread(server, THREAD_NAME)
    services.create_service(Trigger, "/kr6_test/flood_trigger",
                            lambda _q, res: Trigger.Response(success=True))
    services.start()
    publisher = server.create_publisher(String, "/kr6_test/flood", 10)
    received: list[int] = []

    def slow_callback(_msg: String) -> None:
        received.append(1)
        time.sleep(FLOOD_CALLBACK_S)
    ros.node.create_subscription(String, "/kr6_test/flood", slow_callback, 10)
    stop = threading.Event()

    def flood() -> None:
        while not stop.is_set():
            publisher.publish(String(data="x"))
            time.sleep(FLOOD_CALLBACK_S / 10)
    flooder = threading.Thread(target=flood, daemon=True)
    flooder.start()
    try:
        assert ros.spin_until(lambda: len(received) > 10, FLOOD_START_TIMEOUT_S), \
            "the flood did not arrive"
        trigger = ros.node.create_client(Trigger, "/kr6_test/flood_trigger")
        for _ in range(FLOOD_CALLS):
            assert call_service(ros.executor, trigger, Trigger.Request(),
                                FLOOD_CALL_TIMEOUT_S).success
    finally:
        stop.set()
        flooder.join(timeout=CALL_TIMEOUT_S)
        services.stop()
        server.destroy_node()
