"""Tests of the motion planning core (kr6_kinematics.motion): limits, paths, blends, errors.

Seeded random programs; every tolerance is named. Limits are checked on the planner's own
samples: v and a directly, the jerk analytically and by finite differences of a (and
the acceleration by finite differences of v), positions against the joint limits.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ruckig import InputParameter, Result, Ruckig, Trajectory

from kr6_kinematics import Kinematics
from kr6_kinematics.motion import (DEFAULT_DT, ERROR_CODES, MotionPlan, MotionPlanner,
                                   MotionPlanningError, MotionSegment, SegmentType,
                                   path_deviation)
from kr6_kinematics.motion_profile import calculate, make_input, make_stop_input, sample
from kr6_description.poses import rotation_angle, rotation_from_rpy

#: Relative slack on every joint velocity / acceleration / jerk limit.
LIMIT_RTOL = 1e-6
#: Joint position slack (rad) on the position limits.
POSITION_TOL = 1e-9
#: LIN deviation and CIRC radius / plane error allowed (m): 0.01 mm.
PATH_TOL = 1e-5
#: Agreement of the vectorised profile sampler with ruckig's at_time.
PROFILE_TOL = 1e-9
#: Agreement of PTP durations with ruckig's own calculate (s).
DURATION_TOL = 1e-12
#: End pose error of a motion (m, rad).
POSE_TOL = 1e-9
#: Blend distance slack (m).
BLEND_TOL = 1e-9
#: Cubic Hermite interpolation error of evaluate() between samples (rad): exact inside a
#: cubic (constant-jerk) phase, O(j_max dt^3) = 1.5e-4 rad at most across a phase switch.
HERMITE_TOL = 1e-5

Q_HOME = np.array([0.0, -1.2, 1.0, 0.4, 0.9, -0.5])


@pytest.fixture(scope="module")
def kinematics() -> Kinematics:
    return Kinematics()


@pytest.fixture(scope="module")
def planner(kinematics: Kinematics) -> MotionPlanner:
    return MotionPlanner(kinematics)


@pytest.fixture(scope="module")
def spindle_planner() -> MotionPlanner:
    return MotionPlanner(Kinematics(tool="milling_spindle"))


def assert_within_limits(planner: MotionPlanner, plan: MotionPlan) -> None:
    """Every sample within the model's position, velocity, acceleration and jerk limits."""
    dt = plan.dt
    scale = 1.0 + LIMIT_RTOL
    assert np.all(plan.q >= planner.q_min - POSITION_TOL)
    assert np.all(plan.q <= planner.q_max + POSITION_TOL)
    assert np.all(np.abs(plan.v) <= planner.v_max * scale)
    assert np.all(np.abs(plan.a) <= planner.a_max * scale)
    assert np.all(np.abs(plan.j) <= planner.j_max * scale)
    assert np.all(np.abs(np.diff(plan.v, axis=0)) <= planner.a_max * dt * scale)
    assert np.all(np.abs(np.diff(plan.a, axis=0)) <= planner.j_max * dt * scale)
    assert np.allclose(plan.t, dt * np.arange(len(plan.t)), rtol=0, atol=1e-12)


def pose(p: np.ndarray, rpy: np.ndarray = (math.pi, 0.0, 0.0)) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = rotation_from_rpy(np.asarray(rpy, dtype=float))
    X[:3, 3] = p
    return X


def shifted(X: np.ndarray, dp: np.ndarray) -> np.ndarray:
    out = X.copy()
    out[:3, 3] += dp
    return out


def random_q(rng: np.random.Generator, planner: MotionPlanner) -> np.ndarray:
    lo = np.maximum(planner.q_min, -2.5)
    hi = np.minimum(planner.q_max, 2.5)
    return rng.uniform(0.8 * lo, 0.8 * hi)


# -- profiles ------------------------------------------------------------------------------


def test_profile_sampler_matches_ruckig_at_time() -> None:
    """Vectorised sampling == Trajectory.at_time, with brake profiles and target states."""
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(300):
        n = int(rng.integers(1, 7))
        v_lim = rng.uniform(1.0, 3.0, n)
        a_lim, j_lim = 10.0 * v_lim, 200.0 * v_lim
        q0, q1 = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)
        v0 = rng.uniform(-1.5, 1.5, n) * v_lim
        a0 = rng.uniform(-1, 1, n) * a_lim
        if rng.random() < 0.2:
            inp = make_stop_input(q0, v0, a0, a_lim, j_lim)
        else:
            inp = make_input(q0, v0, a0, q1, rng.uniform(-0.5, 0.5, n) * v_lim, None,
                             v_lim, a_lim, j_lim)
        traj = calculate(inp)
        t = np.linspace(0.0, traj.duration, 41)
        p, v, a, _ = sample(traj, t)
        ref = np.array([traj.at_time(x) for x in t])
        np.testing.assert_allclose(p, ref[:, 0], rtol=0, atol=PROFILE_TOL)
        np.testing.assert_allclose(v, ref[:, 1], rtol=0, atol=PROFILE_TOL)
        np.testing.assert_allclose(a, ref[:, 2], rtol=0, atol=PROFILE_TOL)
        checked += 1
    assert checked == 300


# -- PTP -----------------------------------------------------------------------------------


def test_ptp_duration_matches_ruckig_calculate(planner: MotionPlanner) -> None:
    """The PTP duration is exactly ruckig's own calculate for the same (scaled) input."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        q0, q1 = random_q(rng, planner), random_q(rng, planner)
        vs, acs = float(rng.uniform(0.2, 1.0)), float(rng.uniform(0.2, 1.0))
        plan = planner.plan([MotionSegment.ptp(q1, velocity_scaling=vs,
                                               acceleration_scaling=acs)], q0)
        inp = InputParameter(6)
        inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
        inp.max_velocity = (planner.model.v_max * vs).tolist()
        inp.max_acceleration = (planner.model.a_max * acs).tolist()
        inp.max_jerk = (planner.model.j_max * acs).tolist()
        traj = Trajectory(6)
        assert Ruckig(6).calculate(inp, traj) == Result.Working
        assert abs(plan.segments[0].duration - traj.duration) <= DURATION_TOL
        assert abs(planner.ptp_duration(q0, q1, velocity_scaling=vs,
                                        acceleration_scaling=acs) - traj.duration) <= DURATION_TOL
        assert plan.duration == pytest.approx(math.ceil(traj.duration / plan.dt - 1e-9) * plan.dt)


def test_ptp_random_within_limits_and_synchronised(planner: MotionPlanner) -> None:
    """Random PTPs: within every limit, end exactly at the target at rest, axes synchronised."""
    rng = np.random.default_rng(3)
    for _ in range(30):
        q0, q1 = random_q(rng, planner), random_q(rng, planner)
        plan = planner.plan([MotionSegment.ptp(q1, velocity_scaling=float(rng.uniform(0.1, 1)),
                                               acceleration_scaling=float(rng.uniform(0.1, 1)))],
                            q0)
        assert_within_limits(planner, plan)
        np.testing.assert_array_equal(plan.q[0], q0)
        np.testing.assert_array_equal(plan.q[-1], q1)
        assert np.all(plan.v[-1] == 0.0) and np.all(plan.a[-1] == 0.0)
        moving = np.abs(q1 - q0) > 1e-3
        last_motion = [np.flatnonzero(np.abs(plan.v[:, i]) > 0)[-1]
                       for i in np.flatnonzero(moving)]
        assert max(last_motion) - min(last_motion) <= 1


def test_ptp_to_pose_takes_closest_solution_within_limits(planner: MotionPlanner,
                                                         kinematics: Kinematics) -> None:
    target = kinematics.forward_kinematics(np.array([0.8, -0.9, 0.6, -0.5, 1.1, 0.7]))
    plan = planner.plan([MotionSegment.ptp(X_BT=target)], Q_HOME)
    expected = kinematics.inverse_kinematics(target, seed=Q_HOME).solutions[0]
    assert expected.within_limits
    np.testing.assert_allclose(plan.q[-1], expected.q, rtol=0, atol=POSE_TOL)
    np.testing.assert_allclose(kinematics.forward_kinematics(plan.q[-1]), target, atol=POSE_TOL)
    assert math.isnan(plan.max_path_deviation)


def test_evaluate_is_exact_at_samples_and_hermite_between(planner: MotionPlanner) -> None:
    q1 = np.array([1.0, -0.8, 0.5, -0.4, 1.2, 0.5])
    plan = planner.plan([MotionSegment.ptp(q1)], Q_HOME)
    q, v, a = plan.evaluate(plan.t)
    np.testing.assert_array_equal(q, plan.q)
    np.testing.assert_array_equal(v, plan.v)
    np.testing.assert_array_equal(a, plan.a)
    traj = calculate(planner.ptp_input(Q_HOME, q1))
    t_mid = plan.t[:-2] + 0.5 * plan.dt
    q_ref, _, _, _ = sample(traj, t_mid)
    np.testing.assert_allclose(plan.evaluate(t_mid)[0], q_ref, rtol=0, atol=HERMITE_TOL)
    q_end, v_end, _ = plan.evaluate(plan.duration + 1.0)
    np.testing.assert_array_equal(q_end, q1)
    assert np.all(v_end == 0.0)


# -- LIN / CIRC ------------------------------------------------------------------------------


def test_lin_follows_the_line_with_slerped_orientation(planner: MotionPlanner,
                                                       kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    X1 = shifted(X0, [0.3, 0.25, -0.2])
    X1[:3, :3] = X0[:3, :3] @ rotation_from_rpy(np.array([0.3, -0.2, 0.4]))
    plan = planner.plan([MotionSegment.lin(X1)], Q_HOME)
    assert_within_limits(planner, plan)
    X = kinematics.forward_kinematics_batch(plan.q)
    p0, p1 = X0[:3, 3], X1[:3, 3]
    d = p1 - p0
    fraction = (X[:, :3, 3] - p0) @ d / (d @ d)
    off_line = np.linalg.norm(X[:, :3, 3] - p0 - fraction[:, None] * d, axis=1)
    assert np.max(off_line) <= PATH_TOL
    assert plan.max_path_deviation <= PATH_TOL
    assert np.all(np.diff(fraction) >= -1e-12) and fraction[0] == pytest.approx(0.0, abs=1e-12)
    theta = rotation_angle(X0[:3, :3], X1[:3, :3])
    angles = rotation_angle(np.broadcast_to(X0[:3, :3], X[:, :3, :3].shape), X[:, :3, :3])
    np.testing.assert_allclose(angles, fraction * theta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(X[-1], X1, rtol=0, atol=POSE_TOL)


def test_lin_with_the_milling_spindle_moves_its_tcp_on_the_line(
        spindle_planner: MotionPlanner) -> None:
    kinematics = spindle_planner.kinematics
    X0 = kinematics.forward_kinematics(Q_HOME)
    X1 = shifted(X0, [0.0, 0.5, 0.0])
    plan = spindle_planner.plan([MotionSegment.lin(X1, cartesian_velocity=0.25)], Q_HOME)
    assert_within_limits(spindle_planner, plan)
    assert plan.max_path_deviation <= PATH_TOL
    p = kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
    assert np.max(np.abs(p[:, [0, 2]] - X0[[0, 2], 3])) <= PATH_TOL
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / plan.dt
    assert np.max(speed) <= 0.25 * (1 + 1e-6)
    assert np.max(speed) >= 0.25 * 0.95


def test_b7_circle_routine_with_the_milling_spindle(spindle_planner: MotionPlanner) -> None:
    """Thesis B7 ``circleA`` (points in m, spindle TCP): zones, fine stops, the circle."""
    kinematics = spindle_planner.kinematics
    q_start = np.radians([0.0, 0.0, 0.0, 0.0, 90.0, 0.0])
    R = kinematics.forward_kinematics(q_start)[:3, :3]

    def target(p: list[float]) -> np.ndarray:
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, p
        return X

    tp0, tp1, tp2 = [0.7, 0.2033, 0.4], [0.7, 0.2033, 0.2], [0.66, 0.2433, 0.2]
    tp3, tp4 = [0.7, 0.2833, 0.2], [0.74, 0.2433, 0.2]
    segments = [MotionSegment.lin(target(tp0), blend_radius=0.1),
                MotionSegment.lin(target(tp1)),
                MotionSegment.circ(np.array(tp2), target(tp3)),
                MotionSegment.circ(np.array(tp4), target(tp1)),
                MotionSegment.ptp(X_BT=target(tp1)),
                MotionSegment.lin(target(tp0), blend_radius=0.1)]
    plan = spindle_planner.plan(segments, q_start)
    assert_within_limits(spindle_planner, plan)
    assert plan.segments[0].blend_radius == pytest.approx(0.1)
    assert plan.max_path_deviation <= 0.1 + BLEND_TOL
    p = kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
    for k in (2, 3):
        on_arc = plan.segment_index == k
        radial, height = plan.paths[k].radial_errors(p[on_arc])
        assert plan.paths[k].radius == pytest.approx(0.04, abs=1e-4)
        assert np.max(np.abs(radial)) <= PATH_TOL and np.max(np.abs(height)) <= PATH_TOL
    np.testing.assert_allclose(p[-1], tp0, atol=POSE_TOL)


def test_random_lin_and_circ_within_limits(planner: MotionPlanner,
                                           kinematics: Kinematics) -> None:
    """Random LIN / CIRC segments: planned ones respect every limit and their path."""
    rng = np.random.default_rng(4)
    planned = {SegmentType.LIN: 0, SegmentType.CIRC: 0}
    slowed = 0
    for _ in range(60):
        q0 = random_q(rng, planner)
        X0 = kinematics.forward_kinematics(q0)
        X1 = shifted(X0, rng.uniform(-0.25, 0.25, 3))
        X1[:3, :3] = X0[:3, :3] @ rotation_from_rpy(rng.uniform(-0.3, 0.3, 3))
        options = dict(velocity_scaling=float(rng.choice([0.0, 0.5])),
                       acceleration_scaling=float(rng.choice([0.0, 0.3])))
        if rng.random() < 0.5:
            segment = MotionSegment.lin(X1, **options)
        else:
            p_via = 0.5 * (X0[:3, 3] + X1[:3, 3]) + rng.uniform(-0.08, 0.08, 3)
            segment = MotionSegment.circ(p_via, X1, **options)
        try:
            plan = planner.plan([segment], q0)
        except MotionPlanningError as exc:
            assert exc.code in ERROR_CODES
            continue
        planned[segment.type] += 1
        slowed += plan.segments[0].slowed
        assert_within_limits(planner, plan)
        assert plan.max_path_deviation <= PATH_TOL
        np.testing.assert_allclose(kinematics.forward_kinematics(plan.q[-1]), X1, atol=POSE_TOL)
    assert planned[SegmentType.LIN] >= 10 and planned[SegmentType.CIRC] >= 10
    assert slowed >= 1


@pytest.mark.parametrize("via_deg, end_deg", [(90.0, 180.0), (135.0, 270.0), (-60.0, -100.0)])
def test_circ_keeps_radius_and_plane(planner: MotionPlanner, kinematics: Kinematics,
                                     via_deg: float, end_deg: float) -> None:
    """The arc through start, via and end (also the long way round): radius, plane, via."""
    X0 = kinematics.forward_kinematics(Q_HOME)
    radius = 0.12
    u, w = np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    centre = X0[:3, 3] - radius * u

    def on_circle(deg: float) -> np.ndarray:
        phi = math.radians(deg)
        return centre + radius * (math.cos(phi) * u + math.sin(phi) * w)

    p_via = on_circle(via_deg)
    X1 = shifted(X0, on_circle(end_deg) - X0[:3, 3])
    X1[:3, :3] = X0[:3, :3] @ rotation_from_rpy(np.array([0.0, 0.2, 0.0]))
    plan = planner.plan([MotionSegment.circ(p_via, X1)], Q_HOME)
    assert_within_limits(planner, plan)
    path = plan.paths[0]
    np.testing.assert_allclose(path.centre, centre, atol=1e-12)
    assert path.radius == pytest.approx(radius, abs=1e-12)
    assert path.arc_angle == pytest.approx(math.radians(abs(end_deg)), abs=1e-9)
    assert path.distance(p_via[None])[0] <= 1e-12
    p = kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
    radial, height = path.radial_errors(p)
    assert np.max(np.abs(radial)) <= PATH_TOL
    assert np.max(np.abs(height)) <= PATH_TOL
    assert np.max(np.abs(np.linalg.norm(p - centre, axis=1) - radius)) <= PATH_TOL
    assert plan.max_path_deviation <= PATH_TOL
    assert np.min(np.linalg.norm(p - p_via, axis=1)) <= planner.cartesian_v_max * plan.dt
    np.testing.assert_allclose(kinematics.forward_kinematics(plan.q[-1]), X1, atol=POSE_TOL)


def test_joint_rates_are_consistent_with_positions(planner: MotionPlanner,
                                                   kinematics: Kinematics) -> None:
    """Identity: the sampled v and a are the time derivatives of the sampled q and v."""
    X0 = kinematics.forward_kinematics(Q_HOME)
    plan = planner.plan([MotionSegment.circ(X0[:3, 3] + [0.1, 0.1, 0.0],
                                            shifted(X0, [0.0, 0.2, 0.0]))], Q_HOME)
    dt = plan.dt
    v_fd = (plan.q[2:] - plan.q[:-2]) / (2 * dt)
    a_fd = (plan.v[2:] - plan.v[:-2]) / (2 * dt)
    assert np.max(np.abs(v_fd - plan.v[1:-1])) <= 0.5 * np.max(planner.j_max) * dt ** 2
    assert np.max(np.abs(a_fd - plan.a[1:-1])) <= 0.05 * np.max(planner.a_max)


def test_pure_reorientation_uses_the_equivalent_length(planner: MotionPlanner,
                                                       kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    X1 = X0.copy()
    X1[:3, :3] = X0[:3, :3] @ rotation_from_rpy(np.array([0.0, 0.0, 0.8]))
    plan = planner.plan([MotionSegment.lin(X1)], Q_HOME)
    assert_within_limits(planner, plan)
    assert plan.segments[0].path_length == pytest.approx(0.8 * planner.orientation_radius)
    p = kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
    assert np.max(np.linalg.norm(p - X0[:3, 3], axis=1)) <= PATH_TOL
    np.testing.assert_allclose(kinematics.forward_kinematics(plan.q[-1]), X1, atol=POSE_TOL)


# -- blending ------------------------------------------------------------------------------


def square_program(X0: np.ndarray, side: float, blend: float) -> tuple[list, list]:
    corners = [X0[:3, 3] + d for d in ([side, 0, 0], [side, side, 0], [0, side, 0], [0, 0, 0])]
    return [MotionSegment.lin(shifted(X0, c - X0[:3, 3]), blend_radius=blend)
            for c in corners], corners


def test_blended_square_is_continuous_and_stays_in_the_zones(planner: MotionPlanner,
                                                              kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    radius = 0.05
    segments, corners = square_program(X0, 0.2, radius)
    plan = planner.plan(segments, Q_HOME)
    fine = planner.plan(square_program(X0, 0.2, 0.0)[0], Q_HOME)
    assert_within_limits(planner, plan)
    assert plan.duration < fine.duration - 0.1
    p = kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
    deviation = path_deviation(plan, plan.q)
    for k in range(3):
        used = plan.segments[k].blend_radius
        assert used == pytest.approx(radius)
        in_blend = plan.blend & (plan.segment_index == k)
        assert np.count_nonzero(in_blend) > 5
        assert np.max(np.linalg.norm(p[in_blend] - corners[k], axis=1)) <= used + BLEND_TOL
        assert np.max(deviation[in_blend]) <= used + BLEND_TOL
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / plan.dt
        assert np.min(speed[np.flatnonzero(in_blend)]) > 0.1
    assert plan.segments[3].blend_radius == 0.0
    assert np.max(deviation[~plan.blend]) <= PATH_TOL
    assert plan.max_path_deviation == pytest.approx(np.nanmax(deviation))
    assert np.all(plan.v[-1] == 0.0)


def test_blended_mixed_program_within_limits(planner: MotionPlanner,
                                             kinematics: Kinematics) -> None:
    """PTP -> LIN -> CIRC -> PTP -> PTP with blends: limits, continuity, zones."""
    X0 = kinematics.forward_kinematics(Q_HOME)
    q_a = Q_HOME + np.array([0.3, 0.1, -0.1, 0.2, 0.1, 0.3])
    X_a = kinematics.forward_kinematics(q_a)
    segments = [MotionSegment.ptp(q_a, blend_radius=0.05),
                MotionSegment.lin(shifted(X_a, [0.0, 0.0, -0.2]), blend_radius=0.04),
                MotionSegment.circ(X_a[:3, 3] + [0.08, 0.0, -0.28],
                                   shifted(X_a, [0.0, 0.0, -0.36]), blend_radius=0.03),
                MotionSegment.ptp(X_BT=X0, blend_radius=0.1, velocity_scaling=0.5),
                MotionSegment.ptp(q_a, acceleration_scaling=0.5)]
    plan = planner.plan(segments, Q_HOME)
    assert_within_limits(planner, plan)
    p = kinematics.forward_kinematics_batch(plan.q)[:, :3, 3]
    corners = [X_a[:3, 3], X_a[:3, 3] + [0, 0, -0.2], X_a[:3, 3] + [0, 0, -0.36], X0[:3, 3]]
    for k, corner in enumerate(corners):
        used = plan.segments[k].blend_radius
        assert 0.0 < used <= segments[k].blend_radius
        in_blend = plan.blend & (plan.segment_index == k)
        assert np.max(np.linalg.norm(p[in_blend] - corner, axis=1)) <= used + BLEND_TOL
    assert np.all(np.diff(plan.segment_index) >= 0)
    starts = [s.t_start for s in plan.segments]
    assert starts == sorted(starts)


def test_blend_radius_is_capped_at_half_the_segment(planner: MotionPlanner,
                                                    kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    segments = [MotionSegment.lin(shifted(X0, [0.06, 0.0, 0.0]), blend_radius=0.2),
                MotionSegment.lin(shifted(X0, [0.06, 0.2, 0.0]))]
    plan = planner.plan(segments, Q_HOME)
    assert_within_limits(planner, plan)
    assert 0.0 < plan.segments[0].blend_radius <= 0.03 + 1e-12
    assert plan.segments[0].blend_requested == 0.2


def test_blend_into_a_standstill_falls_back_to_fine(planner: MotionPlanner,
                                                    kinematics: Kinematics) -> None:
    """No blend is possible into a zero-length segment: the corner is run fine, recorded."""
    X0 = kinematics.forward_kinematics(Q_HOME)
    X1 = shifted(X0, [0.1, 0.0, 0.0])
    plan = planner.plan([MotionSegment.lin(X1, blend_radius=0.05), MotionSegment.lin(X1)],
                        Q_HOME)
    assert plan.segments[0].blend_requested == 0.05
    assert plan.segments[0].blend_radius == 0.0
    assert not np.any(plan.blend)
    assert_within_limits(planner, plan)


def test_fine_corner_stops(planner: MotionPlanner, kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    segments, corners = square_program(X0, 0.1, 0.0)
    plan = planner.plan(segments, Q_HOME)
    for k in range(3):
        i = int(round(plan.segments[k].t_end / plan.dt))
        assert np.all(plan.v[i] == 0.0)
        np.testing.assert_allclose(kinematics.forward_kinematics(plan.q[i])[:3, 3], corners[k],
                                   atol=POSE_TOL)
        assert plan.segments[k + 1].t_start == plan.segments[k].t_end
    assert not np.any(plan.blend)


# -- preemption and stop -------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.8])
def test_preemption_keeps_velocity_continuous(planner: MotionPlanner, kinematics: Kinematics,
                                              fraction: float) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    running = planner.plan([MotionSegment.lin(shifted(X0, [0.3, 0.3, -0.2]))], Q_HOME)
    i = int(fraction * (len(running.t) - 1))
    q, v, a = running.evaluate(running.t[i])
    assert np.linalg.norm(v) > 0.1
    new = planner.plan([MotionSegment.ptp(np.array([-0.5, -1.0, 0.8, 0.0, 1.0, 0.0]),
                                          velocity_scaling=0.5)], q, v, a)
    assert_within_limits(planner, new)
    np.testing.assert_array_equal(new.q[0], q)
    np.testing.assert_array_equal(new.v[0], v)
    joined_v = np.vstack([running.v[:i + 1], new.v[1:]])
    joined_a = np.vstack([running.a[:i + 1], new.a[1:]])
    assert np.all(np.abs(np.diff(joined_v, axis=0)) <= planner.a_max * planner.dt
                  * (1 + LIMIT_RTOL))
    assert np.all(np.abs(np.diff(joined_a, axis=0)) <= planner.j_max * planner.dt
                  * (1 + LIMIT_RTOL))


def test_cartesian_motion_cannot_start_moving(planner: MotionPlanner,
                                              kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    with pytest.raises(MotionPlanningError) as info:
        planner.plan([MotionSegment.lin(shifted(X0, [0.1, 0, 0]))], Q_HOME, np.full(6, 0.1))
    assert info.value.code == "INVALID_GOAL" and "rest" in str(info.value)


def test_stop_from_full_speed(planner: MotionPlanner) -> None:
    q0 = np.array([-2.0, -1.5, -0.5, -3.0, -1.5, -4.0])
    q1 = -q0 * np.array([1, 0.1, -1.5, 1, 1, 1])
    running = planner.plan([MotionSegment.ptp(q1)], q0)
    i = int(np.argmax(np.abs(running.v[:, 0])))
    assert abs(running.v[i, 0]) >= 0.99 * planner.v_max[0]
    q, v, a = running.q[i], running.v[i], running.a[i]
    stop = planner.plan_stop(q, v, a)
    assert_within_limits(planner, stop)
    np.testing.assert_array_equal(stop.v[0], v)
    assert np.all(stop.v[-1] == 0.0) and np.all(stop.a[-1] == 0.0)
    assert stop.duration <= 0.25
    assert np.all(np.abs(np.diff(np.vstack([running.v[:i + 1], stop.v[1:]]), axis=0))
                  <= planner.a_max * planner.dt * (1 + LIMIT_RTOL))
    assert stop.segments[0].type == SegmentType.PTP and math.isnan(stop.max_path_deviation)


# -- rejections ----------------------------------------------------------------------------


def assert_rejected(planner: MotionPlanner, segments: list, q0: np.ndarray, code: str,
                    *words: str) -> MotionPlanningError:
    with pytest.raises(MotionPlanningError) as info:
        planner.plan(segments, q0)
    assert info.value.code == code, str(info.value)
    for word in words:
        assert word in str(info.value), str(info.value)
    return info.value


def test_rejects_unreachable_pose(planner: MotionPlanner) -> None:
    target = pose([2.0, 0.0, 0.5])
    error = assert_rejected(planner, [MotionSegment.ptp(X_BT=target)], Q_HOME,
                            "NO_IK_SOLUTION", "segment 0 (PTP)", "(2.0000, 0.0000, 0.5000)",
                            "out of reach")
    assert error.segment == 0
    assert_rejected(planner, [MotionSegment.lin(target)], Q_HOME, "NO_IK_SOLUTION",
                    "segment 0 (LIN)", "(2.0000, 0.0000, 0.5000)", "100.0 % along")


def test_rejects_pose_reachable_only_outside_the_limits(planner: MotionPlanner,
                                                        kinematics: Kinematics) -> None:
    target = kinematics.forward_kinematics(np.array([0.884, -1.811, -2.066, -5.907, 2.738,
                                                     5.043]))
    assert not kinematics.inverse_kinematics(target).ok
    assert_rejected(planner, [MotionSegment.ptp(X_BT=target)], Q_HOME, "NO_IK_SOLUTION",
                    "violate joint limits", "p_BT")


def test_rejects_joint_target_outside_the_limits(planner: MotionPlanner) -> None:
    q = Q_HOME.copy()
    q[4] = 2.5
    assert_rejected(planner, [MotionSegment.ptp(q)], Q_HOME, "JOINT_LIMITS_VIOLATED",
                    "joint_a5", "143.24 deg")


def test_rejects_lin_through_the_wrist_singularity(planner: MotionPlanner,
                                                   kinematics: Kinematics) -> None:
    q_singular = np.array([0.0, -0.5, 0.8, 0.0, 0.0, 0.0])
    X_singular = kinematics.forward_kinematics(q_singular)
    X_a = shifted(X_singular, [0.0, 0.0, -0.1])
    q_a = kinematics.inverse_kinematics(X_a, seed=q_singular + [0, 0, 0, 0, 0.3, 0]).solutions[0].q
    assert abs(q_a[4]) > 0.1
    error = assert_rejected(planner, [MotionSegment.lin(shifted(X_singular, [0, 0, 0.1]))], q_a,
                            "INVALID_GOAL", "wrist singularity", "s = ", "% along", "p_BT = ")
    assert "segment 0 (LIN)" in str(error)


def test_rejects_lin_through_the_a1_axis(planner: MotionPlanner,
                                         kinematics: Kinematics) -> None:
    q_a = np.array([0.0, -1.399, 1.166, 0.053, 0.663, 2.843])
    p_W = kinematics.forward_kinematics(q_a, "link_5")[:3, 3]
    X_a = kinematics.forward_kinematics(q_a)
    X_b = shifted(X_a, [-2.0 * p_W[0], -2.0 * p_W[1], 0.0])
    assert_rejected(planner, [MotionSegment.lin(X_b)], q_a, "INVALID_GOAL",
                    "shoulder (A1 axis) singularity", "s = ", "p_BT = ")


def test_rejects_lin_leaving_the_joint_limits(planner: MotionPlanner,
                                              kinematics: Kinematics) -> None:
    X_a = pose([0.2, 0.0, 1.085])
    seed = np.array([0.0, -0.5, 0.5, 0.0, 1.5, 0.0])
    q_a = kinematics.inverse_kinematics(X_a, seed=seed).solutions[0].q
    error = assert_rejected(planner, [MotionSegment.lin(shifted(X_a, [-0.4, 0.0, 0.0]))], q_a,
                            "JOINT_LIMITS_VIOLATED", "joint_a5", "deg outside", "s = ", "p_BT")
    assert error.segment == 0


def test_rejection_happens_before_anything_is_planned(planner: MotionPlanner,
                                                      kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    segments = [MotionSegment.lin(shifted(X0, [0.1, 0.0, 0.0])),
                MotionSegment.ptp(X_BT=pose([2.0, 0.0, 0.5]))]
    error = assert_rejected(planner, segments, Q_HOME, "NO_IK_SOLUTION", "segment 1 (PTP)")
    assert error.segment == 1


@pytest.mark.parametrize("segment, words", [
    (MotionSegment.ptp(Q_HOME, velocity_scaling=1.5), "velocity_scaling"),
    (MotionSegment.ptp(Q_HOME, acceleration_scaling=-0.1), "acceleration_scaling"),
    (MotionSegment.ptp(Q_HOME, blend_radius=-0.01), "blend_radius"),
    (MotionSegment.ptp(np.zeros(5)), "joint_target"),
    (MotionSegment.ptp(), "no target pose"),
    (MotionSegment.lin(np.eye(3)), "pose"),
    (MotionSegment.lin(pose([0.8, 0, 1.0]), cartesian_velocity=2.0), "cartesian_velocity"),
    (MotionSegment(SegmentType.CIRC, X_BT=pose([0.8, 0, 1.0])), "via"),
    (MotionSegment(7, X_BT=pose([0.8, 0, 1.0])), "unknown type"),
])
def test_rejects_malformed_segments(planner: MotionPlanner, segment: MotionSegment,
                                    words: str) -> None:
    assert_rejected(planner, [segment], Q_HOME, "INVALID_GOAL", "segment 0", words)


def test_rejects_collinear_circ(planner: MotionPlanner, kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    X1 = shifted(X0, [0.2, 0.0, 0.0])
    assert_rejected(planner, [MotionSegment.circ(X0[:3, 3] + [0.1, 0, 0], X1)], Q_HOME,
                    "INVALID_GOAL", "collinear")


def test_rejects_empty_program_and_bad_start(planner: MotionPlanner) -> None:
    assert_rejected(planner, [], Q_HOME, "INVALID_GOAL", "no segments")
    with pytest.raises(MotionPlanningError) as info:
        planner.plan([MotionSegment.ptp(Q_HOME)], np.array([0, 0, 0, 0, 2.5, 0]))
    assert info.value.code == "JOINT_LIMITS_VIOLATED"


# -- path deviation ------------------------------------------------------------------------


def test_path_deviation_of_an_arbitrary_trajectory(planner: MotionPlanner,
                                                   kinematics: Kinematics) -> None:
    X0 = kinematics.forward_kinematics(Q_HOME)
    q_b = Q_HOME + np.array([0.2, 0.1, 0.0, 0.0, 0.1, 0.0])
    plan = planner.plan([MotionSegment.lin(shifted(X0, [0.2, 0.0, 0.0])),
                         MotionSegment.ptp(q_b)], Q_HOME)
    deviation = plan.path_deviation(plan.q)
    on_lin = plan.segment_index == 0
    assert np.nanmax(deviation[on_lin]) <= PATH_TOL
    assert np.all(np.isnan(deviation[~on_lin]))
    rng = np.random.default_rng(7)
    rows = np.flatnonzero(on_lin)
    offset = np.zeros((len(rows), 6))
    offset[:, 0] = rng.uniform(0.001, 0.002, len(rows))
    disturbed = plan.q[rows] + offset
    actual = path_deviation(plan, disturbed, plan.t[rows] + 0.3 * plan.dt)
    J = np.array([kinematics.jacobian(q)[:3, 0] for q in plan.q[rows]])
    expected = np.linalg.norm(J, axis=1) * offset[:, 0]
    np.testing.assert_allclose(actual, expected, rtol=0.05, atol=PATH_TOL)
    with pytest.raises(ValueError):
        plan.path_deviation(plan.q[:3])


def test_dt_is_the_sampling_period(kinematics: Kinematics) -> None:
    planner = MotionPlanner(kinematics, dt=0.002)
    plan = planner.plan([MotionSegment.ptp(Q_HOME + 0.2)], Q_HOME)
    assert plan.dt == 0.002 and DEFAULT_DT == 0.004
    assert_within_limits(planner, plan)
    assert plan.paths == (None,)
