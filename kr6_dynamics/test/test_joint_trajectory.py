"""joint_trajectory_controller core: validation, interpolation, tolerances, stops."""

from __future__ import annotations

import numpy as np
import pytest

from kr6_description.model import load_model
from kr6_description.ros.conversions import point_arrays
from kr6_dynamics.joint_trajectory import (GOAL_TOLERANCE_VIOLATED, INVALID_GOAL,
                                           INVALID_JOINTS, OLD_HEADER_TIMESTAMP,
                                           PATH_TOLERANCE_VIOLATED, SUCCESSFUL, Goal,
                                           SegmentTolerances, Tolerances,
                                           TrajectoryController, TrajectoryRejected,
                                           TrajectorySampler, goal_tolerances,
                                           segment_coefficients, stop_trajectory,
                                           validate_trajectory)

MODEL = load_model()
JOINTS = list(MODEL.joint_names)
EXACT = 1e-9
DT = 1e-3
RNG_SEED = 20261215


def _validate(names=JOINTS, start=None, t=(1.0,), q=None, v=None, a=None, effort=None,
              now=0.0, allow_moving_end=False):
    n = len(t)
    q = [[0.0] * len(names)] * n if q is None else q
    empty = [[]] * n
    return validate_trajectory(names, start, t, *(point_arrays(empty if x is None else x)
                                                  for x in (q, v, a, effort)),
                               controller_joints=JOINTS, q_min=MODEL.q_min, q_max=MODEL.q_max,
                               now=now, allow_nonzero_velocity_at_end=allow_moving_end)


def _polynomial(rng: np.random.Generator, degree: int, T: float):
    """A random polynomial q(s) per joint of ``degree`` on [0, T], with q, v, a at both ends."""
    c = rng.uniform(-0.3, 0.3, (degree + 1, 6)) / T ** np.arange(degree + 1)[:, None]

    def at(s):
        q = sum(c[p] * s ** p for p in range(degree + 1))
        v = sum(p * c[p] * s ** (p - 1) for p in range(1, degree + 1))
        a = sum(p * (p - 1) * c[p] * s ** (p - 2) for p in range(2, degree + 1))
        return q, v, a
    return at


@pytest.mark.parametrize("degree,carried", [(1, ""), (3, "v"), (5, "va")])
def test_linear_cubic_quintic_reproduce_polynomials_of_their_degree(degree, carried):
    rng = np.random.default_rng(RNG_SEED + degree)
    T = 0.7
    f = _polynomial(rng, degree, T)
    (q0, v0, a0), (q1, v1, a1) = f(0.0), f(T)
    use_v, use_a = "v" in carried, "a" in carried
    c = segment_coefficients(T, q0, v0 if use_v else None, a0 if use_a else None,
                             q1, v1 if use_v else None, a1 if use_a else None)
    for s in np.linspace(0.0, T, 11):
        np.testing.assert_allclose(sum(c[p] * s ** p for p in range(6)), f(s)[0], atol=EXACT)


def test_sampler_follows_points_and_bridges_from_the_start_state():
    rng = np.random.default_rng(RNG_SEED)
    f = _polynomial(rng, 5, 2.0)
    t = np.linspace(0.2, 2.0, 10)
    rows = [f(s) for s in t]
    points = _validate(t=t, q=[r[0].tolist() for r in rows], v=[r[1].tolist() for r in rows],
                       a=[r[2].tolist() for r in rows], allow_moving_end=True)
    q0, v0, a0 = f(0.0)
    sampler = TrajectorySampler(points, 10.0, q0, v0, a0)
    for s in np.arange(0.0, 2.0, 0.013):
        assert not sampler.sample(10.0 + s)
        q, v, a = f(s)
        np.testing.assert_allclose(sampler.reference.q, q, atol=EXACT)
        np.testing.assert_allclose(sampler.reference.v, v, atol=1e-7)
        np.testing.assert_allclose(sampler.reference.a, a, atol=1e-5)
    assert sampler.sample(12.5), "past the last point"
    np.testing.assert_allclose(sampler.reference.q, f(2.0)[0], atol=EXACT)


@pytest.mark.parametrize("kwargs,code,text", [
    ({"names": []}, INVALID_JOINTS, "empty joint_names"),
    ({"names": JOINTS[:5]}, INVALID_JOINTS, "missing"),
    ({"names": JOINTS[:5] + ["joint_x"]}, INVALID_JOINTS, "unknown joints"),
    ({"names": JOINTS[:5] + [JOINTS[0]]}, INVALID_JOINTS, "repeat"),
    ({"t": ()}, INVALID_GOAL, "no points"),
    ({"t": (1.0, 1.0)}, INVALID_GOAL, "not strictly increasing"),
    ({"t": (2.0, 1.0)}, INVALID_GOAL, "not strictly increasing"),
    ({"t": (-1.0,)}, INVALID_GOAL, "negative"),
    ({"q": [[0.0] * 5]}, INVALID_GOAL, "5 values for 6 joints"),
    ({"q": [[0.0, float("nan"), 0, 0, 0, 0]]}, INVALID_GOAL, "not finite"),
    ({"q": [[0.0, 20.0, 0, 0, 0, 0]]}, INVALID_GOAL, "outside its limits"),
    ({"v": [[0.0, 0.1, 0, 0, 0, 0]]}, INVALID_GOAL, "last point"),
    ({"effort": [[1.0] * 6]}, INVALID_GOAL, "effort"),
    ({"start": 5.0, "now": 7.0}, OLD_HEADER_TIMESTAMP, "ends in the past"),
])
def test_bad_trajectories_are_refused_with_the_result_code(kwargs, code, text):
    with pytest.raises(TrajectoryRejected) as info:
        _validate(**kwargs)
    assert info.value.code == code
    assert text in str(info.value)


def test_joints_in_any_order_are_mapped_by_name():
    order = JOINTS[::-1]
    q = np.linspace(0.1, 0.6, 6)
    points = _validate(names=order, q=[q[::-1].tolist()])
    np.testing.assert_array_equal(points.q[0], q)
    assert _validate(start=5.0, t=(3.0,), now=7.0).start == 5.0, "ends in the future: fine"


def test_goal_tolerances_resolve_like_ros2_controllers():
    default = SegmentTolerances(Tolerances(position=np.full(6, 0.1)),
                                Tolerances(position=np.full(6, 0.01), velocity=np.full(6, 0.01)),
                                1.0)
    tol = goal_tolerances(default, JOINTS, [(JOINTS[1], 0.5, 0.0, 0.0)],
                          [(JOINTS[2], -1.0, 0.2, 0.0)], 0.0)
    assert tol.path.position[1] == 0.5 and tol.path.position[0] == 0.1
    assert tol.goal.position[2] == 0.0, "-1 erases the default"
    assert tol.goal.velocity[2] == 0.2 and tol.goal_time == 1.0
    with pytest.raises(TrajectoryRejected) as info:
        goal_tolerances(default, JOINTS, [("elbow", 0.1, 0, 0)], [], 0.0)
    assert info.value.code == INVALID_JOINTS
    with pytest.raises(TrajectoryRejected):
        goal_tolerances(default, JOINTS, [(JOINTS[0], -0.5, 0, 0)], [], 0.0)


def _controller(q0=None) -> TrajectoryController:
    q0 = np.zeros(6) if q0 is None else q0
    return TrajectoryController(JOINTS, MODEL.q_min, MODEL.q_max, MODEL.a_max, MODEL.j_max, q0)


def _run(ctrl: TrajectoryController, t0: float, seconds: float, track: bool = True,
         state: np.ndarray | None = None):
    """Steps the controller; a perfectly tracking robot unless ``state`` is fixed."""
    refs = []
    state = np.zeros(12) if state is None else state
    for k in range(int(round(seconds / DT))):
        ref = ctrl.reference_at(t0 + k * DT, state)
        if track:
            state = ref.qv.copy()
        refs.append(ref.packed.copy())
    return np.array(refs), state


def test_goal_succeeds_then_holds_at_the_last_point():
    ctrl = _controller()
    target = np.array([0.3, -0.2, 0.1, 0.4, 0.5, -0.6])
    goal = Goal(ctrl.tolerances)
    ctrl.follow(_validate(t=(1.0,), q=[target.tolist()]), 0.0, np.zeros(6), np.zeros(6), goal)
    refs, _ = _run(ctrl, 0.0, 1.2)
    assert goal.outcome == (SUCCESSFUL, "Goal successfully reached!")
    assert not ctrl.active
    np.testing.assert_allclose(refs[-1][:6], target, atol=EXACT)
    np.testing.assert_allclose(refs[500][:6], 0.5 * target, atol=1e-3), "linear from the start"


def test_path_tolerance_violation_aborts_and_stops_jerk_limited():
    ctrl = _controller()
    goal = Goal(SegmentTolerances(Tolerances(position=np.full(6, 0.01))))
    ctrl.follow(_validate(t=(1.0,), q=[[0.5] * 6]), 0.0, np.zeros(6), np.zeros(6), goal)
    _run(ctrl, 0.0, 0.2, track=False)
    assert goal.outcome[0] == PATH_TOLERANCE_VIOLATED
    assert "joint_a1 position error" in goal.outcome[1]


def test_goal_time_tolerance_violation():
    ctrl = _controller()
    goal = Goal(SegmentTolerances(goal=Tolerances(position=np.full(6, 1e-3)), goal_time=0.1))
    ctrl.follow(_validate(t=(0.5,), q=[[0.2] * 6]), 0.0, np.zeros(6), np.zeros(6), goal)
    _run(ctrl, 0.0, 0.55, track=False)
    assert goal.outcome is None, "within goal_time after the end: still waiting"
    _run(ctrl, 0.55, 0.1, track=False)
    assert goal.outcome[0] == GOAL_TOLERANCE_VIOLATED
    assert "goal_time_tolerance exceeding by" in goal.outcome[1]


def test_a_new_trajectory_preempts_from_the_current_reference_continuously():
    ctrl = _controller()
    first = Goal(ctrl.tolerances)
    t = np.linspace(0.1, 2.0, 20)
    q = np.outer(t, np.full(6, 0.2))
    v = np.full((20, 6), 0.2)
    v[-1] = 0.0
    ctrl.follow(_validate(t=t, q=q.tolist(), v=v.tolist()), 0.0, np.zeros(6), np.zeros(6),
                first)
    before, _ = _run(ctrl, 0.0, 0.5)
    preempted = ctrl.follow(_validate(t=(1.0,), q=[[0.0] * 6], v=[[0.0] * 6]), 0.5 - DT,
                            np.zeros(6), np.zeros(6), Goal(ctrl.tolerances))
    assert preempted == [first]
    after, _ = _run(ctrl, 0.5, 0.1)
    jump = np.abs(after[0][:12] - before[-1][:12]).max()
    assert jump < 0.2 * DT * 10, f"reference continuous across preemption (jump {jump})"


def test_cancel_and_a_moving_end_come_to_rest_within_the_limits():
    ctrl = _controller()
    t = np.linspace(0.1, 0.5, 5)
    q = np.outer(t, np.full(6, 1.0))
    ctrl.follow(_validate(t=t, q=q.tolist(), v=np.full((5, 6), 1.0).tolist(),
                          allow_moving_end=True), 0.0, np.zeros(6), np.zeros(6))
    refs, _ = _run(ctrl, 0.0, 3.0)
    assert not ctrl.active, "stopped and holding"
    v, a = refs[500:, 6:12], refs[500:, 12:18]
    assert np.abs(v[-1]).max() == 0.0
    assert (np.abs(a) <= MODEL.a_max * (1 + 1e-6) + 1e-9).all(), "the stop after 0.5 s"
    jerk = np.abs(np.diff(a, axis=0)) / DT
    assert (jerk <= MODEL.j_max * 1.05).all(), "jerk-limited stop"
    assert ctrl.cancel() == [] and not ctrl.active, "nothing to cancel"


def test_stop_trajectory_from_rest_is_one_point_and_references_clamp_to_the_limits():
    stop = stop_trajectory(np.zeros(6), np.zeros(6), np.zeros(6), MODEL.a_max, MODEL.j_max)
    assert stop.v[-1].tolist() == [0.0] * 6
    ctrl = _controller(q0=MODEL.q_max + 0.5)
    np.testing.assert_allclose(ctrl.hold_q, MODEL.q_max)


def test_a_future_start_waits_while_the_running_trajectory_goes_on():
    ctrl = _controller()
    ctrl.follow(_validate(t=(2.0,), q=[[0.4] * 6]), 0.0, np.zeros(6), np.zeros(6))
    later = _validate(start=1.0, t=(0.0, 0.5), q=[[0.2] * 6, [0.0] * 6], now=0.0)
    ctrl.follow(later, 0.0, np.zeros(6), np.zeros(6))
    refs, _ = _run(ctrl, 0.0, 2.0)
    np.testing.assert_allclose(refs[999][:6], 0.4 * 999 / 2000, atol=1e-9), "old one runs"
    np.testing.assert_allclose(refs[1000][:6], 0.2, atol=1e-9), "the new one from its start"
    np.testing.assert_allclose(refs[-1][:6], 0.0, atol=1e-9)


def test_queued_trajectories_each_run_from_their_start_until_the_next():
    """Windows that arrive before the robot reaches their start (a lagging robot) queue up
    in order; a later start replaces only what was queued after it."""
    ctrl = _controller()
    for k, level in enumerate((0.1, 0.2, 0.3)):
        points = _validate(start=0.5 * (k + 1), t=(0.0, 2.0), q=[[level] * 6, [level] * 6],
                           now=0.0)
        ctrl.follow(points, 0.0, np.zeros(6), np.zeros(6))
    refs, _ = _run(ctrl, 0.0, 2.0)
    assert refs[499][0] == 0.0 and refs[500][0] == pytest.approx(0.1)
    assert refs[1000][0] == pytest.approx(0.2) and refs[1500][0] == pytest.approx(0.3)


def test_segment_matrices_equal_the_one_segment_formulation():
    """Chunks of segments (linear, cubic, quintic, zero-length, mixed) give exactly the
    matrices and start times of one segment at a time."""
    from kr6_dynamics.joint_trajectory import (SEGMENT_CHUNK, TrajectoryPoints,
                                               TrajectorySampler, segment_matrices)
    rng = np.random.default_rng(1223)
    for trial in range(40):
        n = int(rng.integers(2, 3 * SEGMENT_CHUNK))
        t = np.cumsum(rng.uniform(0.001, 0.05, n))
        if trial % 4 == 3:
            t[n // 2] = t[n // 2 - 1]          # a zero-length segment
        has_v = rng.random(n) < (1.0 if trial % 3 else 0.7)
        has_a = has_v & (rng.random(n) < (1.0 if trial % 2 else 0.6))
        q, v, a = (rng.uniform(-1, 1, (n, 6)) for _ in range(3))
        v[~has_v] = 0.0
        a[~has_a] = 0.0
        points = TrajectoryPoints(float(rng.uniform(0, 100)), t, q, v, a, has_v, has_a)
        sampler = TrajectorySampler(points, 0.0, np.zeros(6), np.zeros(6), np.zeros(6))
        first = int(rng.integers(1, n))
        t0s, matrices = segment_matrices(points, sampler.start, first, n)
        for j, k in enumerate(range(first, n)):
            t0, matrix = sampler.segment_matrix(k)
            assert t0s[j] == t0
            np.testing.assert_array_equal(matrices[j], matrix)


def test_query_state_gives_the_loops_reference_without_changing_it():
    """query_state at the time of each step equals the reference that step then uses, bit
    for bit (quintic points, a segment bridged from the start, the clamp at a limit), and
    queries at other times in between leave the run exactly as without them."""
    rng = np.random.default_rng(RNG_SEED + 7)
    f = _polynomial(rng, 5, 1.5)
    t = np.linspace(0.3, 1.5, 13)
    rows = [f(s) for s in t]
    q = np.array([r[0] for r in rows])
    q[:, 1] = np.clip(q[:, 1] + MODEL.q_max[1] - 0.01, None, MODEL.q_max[1])
    points = _validate(t=t, q=q.tolist(), v=[r[1].tolist() for r in rows],
                       a=[r[2].tolist() for r in rows], allow_moving_end=True)
    quiet, queried = _controller(), _controller()
    for ctrl in (quiet, queried):
        ctrl.follow(points, 0.0, np.zeros(6), np.zeros(6))
    state = np.zeros(12)
    clamped = queried.clamped_steps
    for k in range(int(round(t[-1] / DT))):
        now = k * DT
        answer = queried.query(now, state[:6], state[6:])
        for other in rng.uniform(-0.5, 2.0, 3):
            queried.query(float(other), state[:6], state[6:])
        ref = queried.reference_at(now, state).packed.copy()
        np.testing.assert_array_equal(ref, quiet.reference_at(now, state).packed)
        assert answer.success and answer.message == ""
        np.testing.assert_array_equal(answer.q, ref[:6])
        np.testing.assert_array_equal(answer.v, ref[6:12])
        np.testing.assert_array_equal(answer.a, ref[12:18])
    assert queried.clamped_steps > clamped, "the limit was reached: the clamp is compared"


def test_query_state_says_why_outside_the_running_trajectory():
    ctrl = _controller()
    measured_q, measured_v = np.full(6, 0.01), np.full(6, -0.02)
    holding = ctrl.query(0.5, measured_q, measured_v)
    assert not holding.success and "holding" in holding.message
    np.testing.assert_array_equal(holding.q, np.zeros(6))
    assert not holding.v.any() and not holding.a.any()

    target = np.array([0.3, -0.2, 0.1, 0.4, 0.5, -0.6])
    ctrl.follow(_validate(t=(1.0,), q=[target.tolist()]), 2.0, np.zeros(6), np.zeros(6))
    before = ctrl.query(1.5, measured_q, measured_v)
    assert not before.success and "earlier than the start" in before.message
    np.testing.assert_array_equal(before.q, measured_q)
    np.testing.assert_array_equal(before.v, measured_v)
    assert before.a is None, "no acceleration is measured"
    middle = ctrl.query(2.5, measured_q, measured_v)
    assert middle.success
    np.testing.assert_allclose(middle.q, 0.5 * target, atol=EXACT), "linear from the start"
    after = ctrl.query(3.5, measured_q, measured_v)
    assert not after.success and "past the end" in after.message
    np.testing.assert_array_equal(after.q, target)

    later = _validate(start=2.8, t=(0.0, 0.5), q=[[0.2] * 6, [0.0] * 6], now=2.0)
    ctrl.follow(later, 2.0, np.zeros(6), np.zeros(6))
    assert ctrl.query(2.7, measured_q, measured_v).success, "the running one until then"
    queued = ctrl.query(2.8, measured_q, measured_v)
    assert not queued.success and "queued to start at 2.800000 s" in queued.message
    np.testing.assert_array_equal(queued.q, measured_q)


def test_state_at_equals_sample_bit_for_bit():
    """The sampler's side-effect-free state_at against sample, at random times of random
    trajectories (linear, cubic, quintic and mixed segments, before and after the end)."""
    from kr6_dynamics.joint_trajectory import TrajectoryPoints
    rng = np.random.default_rng(RNG_SEED + 11)
    for trial in range(20):
        n = int(rng.integers(1, 80))
        t = np.cumsum(rng.uniform(0.001, 0.05, n))
        has_v = rng.random(n) < (1.0 if trial % 3 else 0.7)
        has_a = has_v & (rng.random(n) < (1.0 if trial % 2 else 0.6))
        q, v, a = (rng.uniform(-1, 1, (n, 6)) for _ in range(3))
        v[~has_v] = 0.0
        a[~has_a] = 0.0
        start = float(rng.uniform(0, 10))
        points = TrajectoryPoints(start, t, q, v, a, has_v, has_a)
        sampler = TrajectorySampler(points, start - 0.01, *rng.uniform(-1, 1, (3, 6)))
        for now in np.sort(rng.uniform(start - 0.01, start + t[-1] + 0.05, 200)):
            where, packed = sampler.state_at(float(now))
            past = sampler.sample(float(now))
            assert where == (1 if past else 0)
            np.testing.assert_array_equal(packed, sampler.reference.packed)
        assert sampler.state_at(start - 0.02) == (-1, None)
