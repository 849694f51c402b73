"""An empty std_srvs/Trigger service: the DDS round-trip floor the benchmarks compare to."""

import rclpy
from rclpy.executors import ExternalShutdownException
from std_srvs.srv import Trigger

SERVICE = "/kr6_bench/trigger"


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("kr6_bench_trigger_server")

    def answer(_req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        res.success = True
        return res
    node.create_service(Trigger, SERVICE, answer)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
