"""``./kr6 plot FILE``: PNG figures of a bag, like the thesis's (chapter 5).

Joint positions, velocities and efforts versus time (from ``/joint_states``), the TCP
path in 3D (FK of the recorded joint states, tool0 in base_link) and the tracking
error: each ``/joint_states`` message against the plan on ``/kr6/planned_trajectory``
at the message's own stamp (the controller follows the plan at its stamps, so this is
the servo's error, not a transport delay). Files are written next to the bag as
``<bag stem>_<figure>.png``. A bag of several robots: ``--namespace robot1`` plots that
robot's topics (``/robot1/joint_states`` ...) into ``<bag stem>_robot1_<figure>.png``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kr6_description import default_model
from kr6_description.dh import dh_chain
from kr6_description.ros import names


class PlotError(RuntimeError):
    """The bag cannot be plotted (missing, unreadable or without joint states)."""


@dataclass(frozen=True)
class JointSeries:
    """A JointState topic as arrays: t (s from the bag start), q, v, tau (N, 6), and
    ``stamp`` (N,) the messages' header stamps (s)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    stamp: np.ndarray


@dataclass(frozen=True)
class PlannedTrajectory:
    """One /kr6/planned_trajectory message: ``t`` (N,) absolute stamps (s), ``q`` (N, 6)."""

    t: np.ndarray
    q: np.ndarray


def _series(rows: list[tuple[float, list, list, list, float]], t0: float) -> JointSeries:
    def column(k: int) -> np.ndarray:
        return np.array([r[k] if len(r[k]) == 6 else [np.nan] * 6 for r in rows], dtype=float)
    t = np.array([r[0] for r in rows]) - t0
    return JointSeries(t, column(1), column(2), column(3), np.array([r[4] for r in rows]))


def tracking_error(js: JointSeries, plans: list[PlannedTrajectory]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(mask (N,), error (M, 6) rad): joint states minus the plan running at their stamps.

    A state counts when its stamp lies within a plan; a later plan supersedes an earlier
    one from its first stamp on (a preemption). The plan is interpolated linearly
    between its samples (4 ms apart).
    """
    ref = np.full_like(js.q, np.nan)
    ordered = sorted(plans, key=lambda p: p.t[0])
    for k, plan in enumerate(ordered):
        end = plan.t[-1] if k + 1 == len(ordered) else min(plan.t[-1], ordered[k + 1].t[0])
        inside = (js.stamp >= plan.t[0]) & (js.stamp <= end)
        for j in range(6):
            ref[inside, j] = np.interp(js.stamp[inside], plan.t, plan.q[:, j])
    mask = ~np.isnan(ref).any(axis=1)
    return mask, js.q[mask] - ref[mask]


def read_joint_topics(bag: Path, joint_names: tuple[str, ...], namespace: str = "/"
                      ) -> tuple[dict[str, JointSeries], list[PlannedTrajectory]]:
    """Every JointState topic of the bag, ordered by joint name, keyed by topic, and the
    planned trajectories (``kr6/planned_trajectory`` in ``namespace``); PlotError without
    that namespace's joint states."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    plan_topic = names.resolve(names.PLANNED_TRAJECTORY, namespace)
    rows: dict[str, list] = {}
    plans: list[PlannedTrajectory] = []
    t0 = None
    try:
        with open(bag, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for schema, channel, message, msg in reader.iter_decoded_messages():
                t = message.log_time * 1e-9
                t0 = t if t0 is None else min(t0, t)
                if schema is not None and channel.topic == plan_topic:
                    plans.append(_planned(msg, joint_names))
                    continue
                if schema is None or schema.name != "sensor_msgs/msg/JointState":
                    continue
                order = ([list(msg.name).index(n) for n in joint_names]
                         if set(joint_names) <= set(msg.name) else list(range(6)))

                def pick(values, order=order):
                    return [values[i] for i in order] if len(values) >= 6 else []
                stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                rows.setdefault(channel.topic, []).append(
                    (t, pick(msg.position), pick(msg.velocity), pick(msg.effort), stamp))
    except OSError as exc:
        raise PlotError(f"{bag}: {exc.strerror}") from None
    except Exception as exc:  # mcap raises several types for a corrupt file
        raise PlotError(f"{bag}: not a readable MCAP file ({exc})") from None
    if names.resolve(names.JOINT_STATES, namespace) not in rows:
        raise PlotError(f"{bag}: no {names.resolve(names.JOINT_STATES, namespace)} messages")
    return {topic: _series(r, t0 or 0.0) for topic, r in rows.items()}, plans


def _planned(msg, joint_names: tuple[str, ...]) -> PlannedTrajectory:
    order = [list(msg.joint_names).index(n) for n in joint_names]
    start = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    t = np.array([start + p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                  for p in msg.points])
    q = np.array([[p.positions[i] for i in order] for p in msg.points], dtype=float)
    return PlannedTrajectory(t, q.reshape(len(t), 6))


def plot_bag(bag: Path, tool: str | None = None, namespace: str = "/") -> list[Path]:
    """Write the figures of ``bag`` (of the robot in ``namespace``); returns their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = default_model()
    series, plans = read_joint_topics(bag, model.joint_names, namespace)
    joint_states = names.resolve(names.JOINT_STATES, namespace)
    js = series[joint_states]
    robot = f"{namespace.strip('/').replace('/', '_')}_" if namespace != "/" else ""
    labels = [f"A{i}" for i in range(1, 7)]
    out: list[Path] = []

    def save(fig, suffix: str) -> None:
        path = bag.with_name(f"{bag.stem}_{robot}{suffix}.png")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out.append(path)

    for attr, title, unit in (("q", "Joint positions", "rad"),
                              ("v", "Joint velocities", "rad/s"),
                              ("tau", "Joint efforts", "N·m")):
        values = getattr(js, attr)
        if np.all(np.isnan(values)):
            continue
        fig, ax = plt.subplots(figsize=(9, 4.5))
        ax.plot(js.t, values)
        ax.set(title=f"{title} ({joint_states})", xlabel="time (s)",
               ylabel=f"{title.split()[1]} ({unit})")
        ax.grid(True)
        ax.legend(labels, ncol=6, loc="upper right", fontsize="small")
        save(fig, {"q": "positions", "v": "velocities", "tau": "efforts"}[attr])

    X_BT = dh_chain(model, js.q)[:, 5] @ model.tool(tool).X_FT
    p = X_BT[:, :3, 3]
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], label="tool0 (measured)")
    ax.set(title="TCP path in base_link", xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    ax.legend()
    save(fig, "tcp_path")

    mask, error = tracking_error(js, plans)
    if mask.sum() > 1:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        ax.plot(js.t[mask], np.rad2deg(error) * 1e3, ".", markersize=1.5)
        ax.set(title=f"Tracking error ({joint_states} − "
               f"{names.resolve(names.PLANNED_TRAJECTORY, namespace)} at "
               f"the same stamps)", xlabel="time (s)", ylabel="error (mdeg)")
        ax.grid(True)
        ax.legend(labels, ncol=6, loc="upper right", fontsize="small", markerscale=6)
        save(fig, "tracking_error")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kr6 plot", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--tool", help="tool for the TCP path (default: the model's)")
    parser.add_argument("--namespace", default="/",
                        help="the robot of a bag of several (default: the root namespace)")
    args = parser.parse_args(argv)
    try:
        namespace = names.normalize_namespace(args.namespace)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        for path in plot_bag(args.bag, args.tool, namespace):
            print(path)
    except (PlotError, KeyError) as exc:
        print(f"kr6 plot: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
