"""Each task builder, directly: what it poses (the paper's §IV tasks), checked against Pinocchio."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from problems import acrobot, solo, solo8_bowing, solo12_spin


def _terms(spec):
    return {t.name: t for t in spec.terms}


def test_acrobot_swings_up_from_hanging_to_upright_at_rest():
    spec = acrobot.build(T=2.0)
    t = _terms(spec)
    np.testing.assert_array_equal(spec.q0, [np.pi, 0.0])
    assert spec.robot.nu == 1 and spec.robot.B[:, 0].tolist() == [0.0, 1.0]  # the elbow alone
    assert t["upright"].hard and t["upright"].times == [2.0] and np.all(t["upright"].target == 0)
    assert t["at_rest"].hard and t["at_rest"].times == [2.0]
    assert not t["control"].hard and t["control"].times == "running"


@pytest.mark.parametrize("build, robot_name", [(solo8_bowing.build, "solo8"), (solo12_spin.build, "solo12")])
def test_solo_tasks_stand_on_four_level_feet_at_rest(build, robot_name):
    spec = build()
    r = spec.robot
    assert r.name == robot_name and list(spec.contact_frames) == list(solo.FEET)
    assert spec.integrators == ("variational_constrained",)
    heights = [r.frame_position(spec.q0, f)[2] for f in solo.FEET]
    np.testing.assert_allclose(heights, 0.0, atol=1e-12)  # feet on the ground plane z = 0
    assert np.all(spec.v0 == 0)


def test_solo8_bows_down_and_nose_down_at_half_time():
    spec = solo8_bowing.build(T=1.0, bow_depth=0.05, bow_pitch=0.2)
    bow = _terms(spec)["bow"]
    assert bow.hard and bow.times == [0.5] and bow.selection == [2, 4]
    np.testing.assert_allclose(bow.target[:3] - spec.q0[:3], [0.0, 0.0, -0.05], atol=1e-15)  # base lowered
    np.testing.assert_array_equal(bow.target[7:], spec.q0[7:])  # joints as standing
    R0 = pin.Quaternion(spec.q0[6], *spec.q0[3:6]).toRotationMatrix()
    R1 = pin.Quaternion(bow.target[6], *bow.target[3:6]).toRotationMatrix()
    np.testing.assert_allclose(R1 @ R0.T, pin.rpy.rpyToMatrix(0.0, 0.2, 0.0), atol=1e-12)


def test_solo12_yaws_left_then_right_and_returns():
    spec = solo12_spin.build(T=1.5, yaw=0.3)
    t = _terms(spec)
    assert t["yaw_left"].times == [pytest.approx(0.5)] and t["yaw_right"].times == [pytest.approx(1.0)]
    for name, sign in (("yaw_left", 1.0), ("yaw_right", -1.0)):
        q = t[name].target
        R0 = pin.Quaternion(spec.q0[6], *spec.q0[3:6]).toRotationMatrix()
        R1 = pin.Quaternion(q[6], *q[3:6]).toRotationMatrix()
        np.testing.assert_allclose(R1 @ R0.T, pin.rpy.rpyToMatrix(0.0, 0.0, sign * 0.3), atol=1e-12)
    assert t["back_to_start"].hard and t["back_to_start"].times == [1.5]
    np.testing.assert_array_equal(t["back_to_start"].target, spec.q0)
