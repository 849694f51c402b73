"""Request-field conversions of kr6_description.ros.conversions: the fast paths give what
the general paths give, and the same errors."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from kr6_description.model import default_model
from kr6_description.ros.conversions import (ABSURD_POSITION_MARGIN, MessageConversionError,
                                             absurd_positions, fill_joint_state,
                                             outside_bounds, q_from_joint_state, status_values)

SEED = 1223
NAMES = list(default_model().joint_names)


def test_joint_states_in_order_shuffled_or_unnamed_give_the_same_q():
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        q = rng.uniform(-4.0, 4.0, 6)
        order = rng.permutation(6)
        named = q_from_joint_state(JointState(name=NAMES, position=q.tolist()), NAMES)
        shuffled = q_from_joint_state(JointState(name=[NAMES[i] for i in order],
                                                 position=q[order].tolist()), NAMES)
        unnamed = q_from_joint_state(JointState(position=q.tolist()), NAMES)
        for result in (named, shuffled, unnamed):
            np.testing.assert_array_equal(result, q)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("named", [True, False])
def test_a_non_finite_position_is_named_in_either_order(bad, named):
    q = [0.1, 0.2, bad, 0.3, 0.4, 0.5]
    msg = JointState(name=NAMES if named else [], position=q)
    with pytest.raises(MessageConversionError, match="NaN or infinity"):
        q_from_joint_state(msg, NAMES, "seed")


def test_huge_finite_positions_pass_the_conversion():
    msg = JointState(name=NAMES, position=[1e308, 1e308, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(q_from_joint_state(msg, NAMES)[:2], [1e308, 1e308])


def test_outside_bounds_names_the_first_element_outside():
    lower, upper = -np.ones(6), np.ones(6)
    assert outside_bounds(np.zeros(6), lower, upper, "f", NAMES, "rad") == ""
    assert outside_bounds(np.ones(6), lower, upper, "f", NAMES, "rad") == ""
    values = np.array([0.0, 0.5, -1.5, 2.0, 0.0, 0.0])
    assert outside_bounds(values, lower, upper, "f", NAMES, "rad") == \
        "f: joint_a3 = -1.5 rad outside [-1, 1] rad"
    assert outside_bounds(np.array([0.0, 1001.0, 0.0]), -1000.0, 1000.0, "p", "xyz", "m") == \
        "p: y = 1001 m outside [-1000, 1000] m"
    assert outside_bounds(np.array([0.0, math.nan, 0.0]), -1.0, 1.0, "p", "xyz", "m") == ""
    long = np.zeros(100)
    long[57] = 2.0
    assert outside_bounds(long, -1.0, 1.0, "v", [str(i) for i in range(100)], "m") == \
        "v: 57 = 2 m outside [-1, 1] m"


def test_absurd_positions_lie_a_turn_beyond_the_limits():
    model = default_model()
    at_edge = model.q_max + ABSURD_POSITION_MARGIN
    assert absurd_positions(at_edge, model.q_min, model.q_max, "q", NAMES) == ""
    beyond = at_edge.copy()
    beyond[4] = np.nextafter(beyond[4], np.inf)
    assert absurd_positions(beyond, model.q_min, model.q_max, "q", NAMES).startswith(
        "q: joint_a5 = ")


def test_fill_joint_state_writes_names_and_positions():
    q = np.array([0.5, -0.5, 0.25, 0.1, -0.2, 3.0])
    msg = fill_joint_state(JointState(), NAMES, q)
    assert list(msg.name) == NAMES
    assert list(msg.position) == q.tolist()
    fill_joint_state(msg, NAMES, q[::-1])
    assert list(msg.position) == q[::-1].tolist()


def test_status_values_are_the_first_status_key_values():
    msg = DiagnosticArray(status=[DiagnosticStatus(name="sim_robot", values=[
        KeyValue(key="rtf", value="1.000"), KeyValue(key="stalls", value="0")])])
    assert status_values(msg) == {"rtf": "1.000", "stalls": "0"}
