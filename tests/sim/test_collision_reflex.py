"""The collision reflex (sim.uav_agent): the weakest command that keeps the separation plus a
buffer, hysteresis while evading, and — whatever the geometry — a resolution whenever one of its
candidates has one (checked against an independent integration of the unicycle)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.kinematics import UavLimits, integrate_unicycle
from uastb.autonomy.trajectory import PlannerConfig
from uastb.domain.messages import ObstacleTrack, ObstacleTracks
from uastb.sim.uav_agent import AgentConfig, UavAgent

LIM = UavLimits()  # 22–40 m/s, ω ≤ 0.189 rad/s
CFG = AgentConfig(limits=LIM, planner=PlannerConfig())
SEP, BUF = CFG.uav_separation_m, CFG.reflex_buffer_m


def agent_seeing(*intruders: tuple[float, float, float, float]) -> UavAgent:
    """UAV 1 at t = 0 with other UAVs tracked at (x, y, vx, vy)."""
    a = UavAgent(1, CFG)
    tracks = tuple(
        ObstacleTrack(f"UAV-{k + 2}", 0.0, x, y, vx, vy, 1.5, True)
        for k, (x, y, vx, vy) in enumerate(intruders)
    )
    a.receive(0.0, ObstacleTracks(0.0, tracks))
    return a


def least_gap(cmd, intruders, horizon_s: float = CFG.reflex_horizon_s) -> float:
    """Least distance to the intruders (flying straight) over the horizon, own UAV at the origin
    heading east flying ``cmd`` (independent of the agent's own prediction)."""
    taus = np.arange(0.5, horizon_s + 1e-9, 0.5)
    x, y, _ = integrate_unicycle(0.0, 0.0, 0.0, cmd[0], cmd[1], taus)
    return min(
        float(np.min(np.hypot(x - (ix + vx * taus), y - (iy + vy * taus))))
        for ix, iy, vx, vy in intruders
    )


def test_no_conflict_no_reflex():
    a = agent_seeing((600.0, 400.0, 30.0, 0.0))  # flying alongside, 400 m off
    assert a._collision_reflex(0.0, 0.0, 0.0, 0.0, 30.0, 0.0) is None


def test_head_on_both_turn_right_and_keep_the_buffer():
    intruder = (600.0, 0.0, -30.0, 0.0)
    a = agent_seeing(intruder)
    cmd = a._collision_reflex(0.0, 0.0, 0.0, 0.0, 30.0, 0.0)
    assert cmd is not None and cmd[1] < 0.0  # right (clockwise) turn
    assert least_gap(cmd, [intruder]) >= SEP + BUF - 1.0


def test_slowing_down_is_preferred_to_turning_when_it_suffices():
    # overtaking a slower UAV 200 m ahead: at 30 m/s the gap closes to 104 m in 12 s; at v_min
    # it stays 200 m. Slowing departs less from the command (8/18) than a hard turn (1/2)
    intruder = (200.0, 0.0, 22.0, 0.0)
    a = agent_seeing(intruder)
    assert least_gap((30.0, 0.0), [intruder]) < SEP
    assert a._collision_reflex(0.0, 0.0, 0.0, 0.0, 30.0, 0.0) == (LIM.v_min_mps, 0.0)


def test_evading_continues_until_the_command_keeps_the_buffer():
    # the command would keep 160 m: enough not to start an evasion, not enough to end one
    intruder = (256.0, 0.0, 22.0, 0.0)
    assert SEP < least_gap((30.0, 0.0), [intruder]) < SEP + BUF
    a = agent_seeing(intruder)
    assert a._collision_reflex(0.0, 0.0, 0.0, 0.0, 30.0, 0.0) is None
    a._evading = True
    assert a._collision_reflex(0.0, 0.0, 0.0, 0.0, 30.0, 0.0) == (LIM.v_min_mps, 0.0)


@settings(max_examples=150, deadline=None)
@given(
    r=st.floats(160.0, 690.0),
    bearing=st.floats(-math.pi, math.pi),
    course=st.floats(-math.pi, math.pi),
    speed=st.floats(LIM.v_min_mps, LIM.v_max_mps),
    v1=st.floats(LIM.v_min_mps, LIM.v_max_mps),
    v2=st.floats(-LIM.omega_max_rps, LIM.omega_max_rps),
)
def test_any_geometry_gets_a_resolution_when_a_candidate_has_one(r, bearing, course, speed, v1, v2):
    intruder = (
        r * math.cos(bearing),
        r * math.sin(bearing),
        speed * math.cos(course),
        speed * math.sin(course),
    )
    a = agent_seeing(intruder)
    cmd = a._collision_reflex(0.0, 0.0, 0.0, 0.0, v1, v2)
    gap = least_gap((v1, v2), [intruder])
    if gap >= SEP - 1.0:  # the command keeps the separation: left alone (within rounding)
        assert cmd is None or gap < SEP + 1.0
        return
    assert cmd is not None
    assert LIM.v_min_mps <= cmd[0] <= LIM.v_max_mps and abs(cmd[1]) <= LIM.omega_max_rps
    w = LIM.omega_max_rps
    candidates = [(v, om) for v in (v1, LIM.v_min_mps, LIM.v_max_mps) for om in (v2, 0.0, w, -w)]
    best = max(least_gap(c, [intruder]) for c in candidates)
    if best >= SEP + BUF + 1.0:
        assert least_gap(cmd, [intruder]) >= SEP + BUF - 1.0
    else:  # nothing keeps the buffer: the largest margin there is
        assert least_gap(cmd, [intruder]) >= best - 1.0
