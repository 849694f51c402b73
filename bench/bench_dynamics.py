"""``./kr6 bench dynamics``: the dynamics core, sim_robot (fast and real time), the service.

Prints, in one run: the core figures of :mod:`bench_dynamics_core`; sim_robot in fast
mode (simulated seconds per wall second, target >= 50x at 1 kHz physics publishing at
250 Hz; /joint_states taken by a batched raw consumer like the recorder -- the target --
and by a per-message Python callback, with how many messages arrived); sim_robot in real
time for ``--realtime-seconds`` (real-time factor target 1.000 +- 0.005, overruns,
stalls, p99 step lag, publish period p50 within 1 % of 4 ms); and the
/kr6/compute_inverse_dynamics round trip next to an empty std_srvs/Trigger.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from bench_dynamics_core import run_core
from kr6_bringup_scripts.bag.cdr import header_stamp_ns
from kr6_description.ros import names, qos
from kr6_description.ros.conversions import status_values, time_to_seconds
from kr6_description.ros.service_thread import NotForTheExecutor
from kr6_interfaces.srv import GetInverseDynamics
from ros_bench import bench_session, verdict

SERVICE_CALLS = 2000
PUBLISH_HZ = 250.0
#: sim_robot's default integrator (the fast-mode target is judged with it).
DEFAULT_INTEGRATOR = "semi_implicit_euler"


def _sim_run(session, clock: str, seconds: float, integrator: str | None = None,
             batched: bool = False) -> dict:
    """Run sim_robot and take its /joint_states: one Python callback per message (what a
    plain rclpy node does), or ``batched``: raw CDR taken every 20 ms like the recorder's
    drain thread (what a bag recorder or a C++ consumer costs)."""
    status: dict[str, str] = {}
    arrivals: list[tuple[float, float]] = []          # (wall s, stamp s)

    def on_status(msg: DiagnosticArray) -> None:
        status.update(status_values(msg))
    node = session.node
    subs = [node.create_subscription(DiagnosticArray, names.SIM_STATUS, on_status, qos.STATE)]
    if batched:
        raw = node.create_subscription(JointState, names.JOINT_STATES, lambda _m: None,
                                       qos.RECORDER, raw=True,
                                       callback_group=NotForTheExecutor())
        subs.append(raw)
    else:
        subs.append(node.create_subscription(JointState, names.JOINT_STATES,
                                             lambda m: arrivals.append(
                                                 (time.perf_counter(),
                                                  time_to_seconds(m.header.stamp))),
                                             qos.STATE))

    def spin(timeout_s: float) -> None:
        session.executor.spin_once(timeout_sec=timeout_s)
        if batched:
            with raw.handle:
                while (taken := raw.handle.take_message(JointState, True)) is not None:
                    arrivals.append((time.perf_counter(), header_stamp_ns(taken[0]) * 1e-9))
    ros_args = ["-p", f"clock:={clock}"]
    if integrator:
        ros_args += ["-p", f"integrator:={integrator}"]
    proc = session.start("sim_robot", ros_args)
    step_s = 0.02 if batched else 0.05
    deadline = time.monotonic() + 30.0
    while not arrivals and time.monotonic() < deadline:
        spin(step_s)
    arrivals.clear()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        spin(step_s)
    window = np.array(arrivals) if len(arrivals) > 2 else np.full((3, 2), np.nan)
    status.clear()
    # The status timer runs on sim_robot's executor, which a fast clock leaves little of
    # the GIL: give it some seconds.
    deadline = time.monotonic() + 10.0
    while not status and time.monotonic() < deadline:
        spin(step_s)
    proc.stop()
    session.processes.remove(proc)
    for sub in subs:
        node.destroy_subscription(sub)
    wall, stamps = window[:, 0], window[:, 1]
    sim_span = stamps[-1] - stamps[0]
    return {"status": status, "periods": np.diff(wall), "log": proc.tail(),
            "received": len(window), "sim_span": sim_span,
            "delivered_rtf": sim_span / (wall[-1] - wall[0])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realtime-seconds", type=float, default=60.0)
    parser.add_argument("--fast-seconds", type=float, default=10.0)
    args = parser.parse_args()
    print("== dynamics core ==")
    run_core()
    with bench_session() as session:
        print("\n== sim_robot ==")
        for integrator in (DEFAULT_INTEGRATOR, "rk4"):
            for batched, consumer in ((True, "taken in batches, raw"),
                                      (False, "one Python callback each")):
                fast = _sim_run(session, "fast", args.fast_seconds, integrator, batched)
                rtf = float(fast["status"].get("real_time_factor", "nan"))
                sent = fast["sim_span"] * PUBLISH_HZ + 1
                line = (f"fast mode ({integrator:<19}) {rtf:6.1f} simulated s per wall s; "
                        f"/joint_states {consumer}: {fast['received']} of {sent:.0f} "
                        f"received ({fast['received'] / sent:.1%}), "
                        f"{fast['delivered_rtf']:.1f}x as delivered")
                judged = batched and integrator == DEFAULT_INTEGRATOR
                print(line + (f" (target >= 50) {verdict(rtf >= 50)}" if judged else ""))
        rt = _sim_run(session, "realtime", args.realtime_seconds)
        st = rt["status"]
        rtf = float(st.get("real_time_factor", "nan"))
        p50 = float(np.nanpercentile(rt["periods"], 50))
        p99 = float(np.nanpercentile(rt["periods"], 99))
        print(f"real time over {args.realtime_seconds:.0f} s: real-time factor {rtf:.4f} "
              f"(target 1.000 +- 0.005) {verdict(abs(rtf - 1) <= 0.005)}")
        print(f"  steps {st.get('steps')} for sim time {st.get('sim_time')} s: none skipped "
              f"{verdict(int(st.get('steps', 0)) == round(float(st.get('sim_time', -1)) * 1000))}")
        print(f"  overruns (step > 1 ms late) {st.get('overruns')}, host stalls (> 10 ms) "
              f"{st.get('stalls')}, worst lag {st.get('worst_lag_ms')} ms, "
              f"p99 step lag {st.get('p99_lag_ms')} ms")
        print(f"  /joint_states period at the subscriber: p50 {p50 * 1e3:.3f} ms, "
              f"p99 {p99 * 1e3:.3f} ms (target p50 within 1 % of 4 ms) "
              f"{verdict(abs(p50 - 0.004) <= 0.00004)}")

        print("\n== service round trip ==")
        session.start_script("trigger_server")
        session.start("dynamics_server")
        trigger = session.latency(Trigger, "/kr6_bench/trigger", Trigger.Request(),
                                  SERVICE_CALLS)
        req = GetInverseDynamics.Request(position=[0.1] * 6, velocity=[0.2] * 6,
                                         acceleration=[0.3] * 6)
        dyn = session.latency(GetInverseDynamics, names.COMPUTE_INVERSE_DYNAMICS, req,
                              SERVICE_CALLS)
        print(trigger.line("std_srvs/Trigger (empty, floor)"))
        print(dyn.line(names.COMPUTE_INVERSE_DYNAMICS))
        print(f"  ratio p50 {dyn.p50 / trigger.p50:.2f}x, p99 {dyn.p99 / trigger.p99:.2f}x "
              f"of the empty service")


if __name__ == "__main__":
    main()
