"""Tests for formation slots, consensus control and sensing schedules (eqs. 7–10, §2, §5.3–5.5)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.autonomy.formation import (
    Formation,
    SensingSchedule,
    Slot,
    assign_slots,
    augment_with_leader,
    consensus_correction,
    formation_velocity,
    is_lower_triangularly_complete,
    is_sequentially_complete,
    slot_reference,
    unreached_from_leader,
)
from uastb.autonomy.path import PathFrame, ReferencePath


def _with_links(links: list[tuple[int, int]]) -> np.ndarray:
    """Identity plus receiver←source links, UAVs numbered 1–6 (§5.5)."""
    m = np.eye(6, dtype=int)
    for rx, src in links:
        m[rx - 1, src - 1] = 1
    return m


S1 = _with_links([(2, 1), (4, 2)])
S2 = _with_links([(3, 1), (5, 3), (5, 4)])
S3 = _with_links([(2, 3), (3, 2), (6, 5)])
B1 = np.array([True, False, False, False, False, False])
LOOP_M = np.array(
    [
        (-4000, 800),
        (-1000, 600),
        (2000, 900),
        (2900, 2400),
        (2000, 4000),
        (-1000, 4200),
        (-4000, 4000),
        (-5000, 2400),
    ],
    dtype=float,
)


def _bool_product(*mats: np.ndarray) -> np.ndarray:
    """Binary product of the matrices applied in order (x⁺ = S x): ... S_b·S_a."""
    out = np.eye(6, dtype=int)
    for m in mats:
        out = ((m @ out) > 0).astype(int)
    return out


def _circle_frame(radius_m: float, s_m: float) -> PathFrame:
    """Exact Frenet frame of a counter-clockwise circle about the origin."""
    a = s_m / radius_m
    p = radius_m * np.array([math.cos(a), math.sin(a)])
    t = np.array([-math.sin(a), math.cos(a)])
    return PathFrame(p, t, np.array([-t[1], t[0]]), 1.0 / radius_m)


# ---------------------------------------------------------------------- slots


def test_triangle6_matches_table() -> None:
    f = Formation.triangle6()
    got = [(s.uav_id, s.along_m, s.cross_m) for s in f.slots]
    want = [
        (1, 346.4, 0.0),
        (2, 86.6, 150.0),
        (3, 86.6, -150.0),
        (4, -173.2, 300.0),
        (5, -173.2, 0.0),
        (6, -173.2, -300.0),
    ]
    for (gi, gl, gd), (wi, wl, wd) in zip(got, want, strict=True):
        assert gi == wi and gl == pytest.approx(wl, abs=0.05) and gd == pytest.approx(wd)
    xy = np.array([[s.along_m, s.cross_m] for s in f.slots])
    np.testing.assert_allclose(xy.mean(axis=0), 0.0, atol=1e-9)
    sep = [np.linalg.norm(a - b) for a, b in itertools.combinations(xy, 2)]
    assert min(sep) == pytest.approx(300.0, rel=1e-9)
    assert f.slot(4) == Slot(4, pytest.approx(-173.205, abs=1e-3), 300.0)
    assert f.index_of(6) == 5
    with pytest.raises(ValueError):
        Formation([Slot(1, 0, 0), Slot(1, 10, 0)])


def test_slot_reference_straight_leg() -> None:
    fr = PathFrame(np.array([10.0, 20.0]), np.array([0.6, 0.8]), np.array([-0.8, 0.6]), 0.0)
    slot = Slot(2, 86.6, 150.0)
    for align in ("slot", "path"):
        psi, psi_dot = slot_reference(fr, slot, 30.0, 150.0, align=align)
        np.testing.assert_allclose(psi, fr.p + 236.6 * fr.T + 150.0 * fr.N, atol=1e-12)
        np.testing.assert_allclose(psi_dot, 30.0 * fr.T, atol=1e-12)


@pytest.mark.parametrize("align", ["slot", "path"])
@pytest.mark.parametrize("slot", [Slot(1, 346.4, 0.0), Slot(6, -173.2, -300.0)])
def test_slot_reference_velocity_is_time_derivative_on_a_circle(align: str, slot: Slot) -> None:
    """ψ̇ must equal d/dt ψ(s₀ + Vt) (Frenet–Serret feed-forward, §2.2)."""
    radius, v, look, h = 1200.0, 30.0, 150.0, 1e-3
    s0 = 700.0
    psi_a, _ = slot_reference(_circle_frame(radius, s0 - v * h), slot, v, look, align)
    psi_b, _ = slot_reference(_circle_frame(radius, s0 + v * h), slot, v, look, align)
    _, psi_dot = slot_reference(_circle_frame(radius, s0), slot, v, look, align)
    np.testing.assert_allclose(psi_dot, (psi_b - psi_a) / (2 * h), atol=1e-6)


def test_slot_alignment_puts_the_aircraft_in_the_slot_on_a_turn() -> None:
    """With align='slot', an aircraft at the slot point heading along the slot velocity has its
    look-ahead point exactly at ψ; with align='path' it is off by ≈ L·|T − ĥ|."""
    fr = _circle_frame(1500.0, 0.0)
    slot = Slot(1, 346.4, 0.0)
    q = fr.p + slot.along_m * fr.T
    h = (fr.T + slot.along_m * fr.kappa * fr.N) / math.hypot(1.0, slot.along_m * fr.kappa)
    psi_slot, _ = slot_reference(fr, slot, 30.0, 150.0, "slot")
    psi_path, _ = slot_reference(fr, slot, 30.0, 150.0, "path")
    np.testing.assert_allclose(psi_slot, q + 150.0 * h, atol=1e-9)
    assert np.linalg.norm(psi_path - (q + 150.0 * h)) > 30.0
    with pytest.raises(ValueError):
        slot_reference(fr, slot, 30.0, 150.0, "bogus")


# ---------------------------------------------------------------------- consensus law


def test_consensus_correction_closed_form() -> None:
    eye = np.eye(2)
    x_i, x_j = np.array([10.0, -4.0]), np.array([2.0, 6.0])
    # no leader: u = (x_i + x_j)/2, e = k(u − x_i)
    e = consensus_correction(x_i, [x_j], False, eye, 0.2, 100.0)
    np.testing.assert_allclose(e, 0.2 * ((x_i + x_j) / 2 - x_i))
    # with the virtual leader (x₀ = 0): u = (0 + x_i + x_j)/3
    e = consensus_correction(x_i, [x_j], True, eye, 0.2, 100.0)
    np.testing.assert_allclose(e, 0.2 * ((x_i + x_j) / 3 - x_i))
    # alone with the leader: e = −k x_i/2; alone without: no correction
    np.testing.assert_allclose(consensus_correction(x_i, [], True, eye, 0.2, 100), -0.1 * x_i)
    np.testing.assert_allclose(consensus_correction(x_i, [], False, eye, 0.2, 100), 0.0)
    # coupling K_c acts on every held error (own term included)
    kc = np.array([[0.7, 0.3], [0.3, 0.7]])
    e = consensus_correction(x_i, [x_j], False, kc, 1.0, 100.0)
    np.testing.assert_allclose(e, (kc @ x_i + kc @ x_j) / 2 - x_i)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-5000, 5000), min_size=2, max_size=2),
    st.lists(st.lists(st.floats(-5000, 5000), min_size=2, max_size=2), max_size=5),
    st.booleans(),
)
def test_consensus_correction_is_saturated(own: list, others: list, leader: bool) -> None:
    e = consensus_correction(
        np.array(own), [np.array(o) for o in others], leader, np.eye(2), 0.2, 10.0
    )
    raw = consensus_correction(
        np.array(own), [np.array(o) for o in others], leader, np.eye(2), 0.2, 1e12
    )
    assert np.linalg.norm(e) <= 10.0 + 1e-9
    if np.linalg.norm(raw) > 1e-9:
        np.testing.assert_allclose(
            e / max(np.linalg.norm(e), 1e-300), raw / np.linalg.norm(raw), atol=1e-9
        )


def test_formation_velocity_and_lookahead_controls() -> None:
    w = formation_velocity(np.array([30.0, 0.0]), np.array([0.0, 3.0]))
    np.testing.assert_allclose(w, [30.0, 3.0])
    theta, look = 0.3, 150.0
    v1 = w[0] * math.cos(theta) + w[1] * math.sin(theta)
    v2 = (-w[0] * math.sin(theta) + w[1] * math.cos(theta)) / look
    phi_dot = np.array(
        [
            v1 * math.cos(theta) - look * v2 * math.sin(theta),
            v1 * math.sin(theta) + look * v2 * math.cos(theta),
        ]
    )
    np.testing.assert_allclose(phi_dot, w, atol=1e-12)


# ---------------------------------------------------------------------- schedules and LTC


def test_cyclic_schedule() -> None:
    sched = SensingSchedule([S1, S2, S3], [B1], period_s=2.0, mode="cyclic")
    assert [sched.index_at(t) for t in (0.0, 1.99, 2.0, 4.5, 6.0, 7.9, -1.0)] == [
        0,
        0,
        1,
        2,
        0,
        0,
        0,
    ]
    np.testing.assert_array_equal(sched.matrix_at(3.0), S2.astype(bool))
    np.testing.assert_array_equal(sched.leader_at(5.0), B1)
    assert sched.neighbours(4, 2.5) == [2, 3]  # UAV 5 hears UAVs 3 and 4 in S2
    assert sched.neighbours(5, 0.5) == []
    assert sched.neighbours(1, 4.1) == [2]
    assert sched.size == 6


def test_schedule_leader_per_matrix() -> None:
    b_off = np.zeros(6, dtype=bool)
    sched = SensingSchedule([S1, S2, S3], [B1, B1, b_off], period_s=1.0)
    assert [bool(sched.leader_at(t)[0]) for t in (0.5, 1.5, 2.5, 3.5)] == [True, True, False, True]
    with pytest.raises(ValueError):
        SensingSchedule([S1, S2, S3], [B1, B1], period_s=1.0)
    with pytest.raises(ValueError):
        SensingSchedule([S1], [B1], period_s=1.0, mode="random")


def test_random_schedule_is_a_pure_function_of_seed_and_period() -> None:
    times = np.arange(0.0, 2000.0, 0.7)
    a = SensingSchedule([S1, S2, S3], [B1], 2.0, "random", np.random.default_rng(42))
    b = SensingSchedule([S1, S2, S3], [B1], 2.0, "random", np.random.default_rng(42))
    forward = [a.index_at(t) for t in times]
    backward = [b.index_at(t) for t in times[::-1]][::-1]
    assert forward == backward
    assert forward == [a.index_at(t) for t in times]  # repeated queries agree
    assert set(forward) == {0, 1, 2}
    assert all(a.index_at(t) == a.index_at(2.0 * math.floor(t / 2.0)) for t in times[:50])


def test_ltc_facts_of_section_5_5() -> None:
    singles = [S1, S2, S3]
    assert not any(is_lower_triangularly_complete(m) for m in singles)
    for a, b in itertools.combinations(singles, 2):
        assert not is_lower_triangularly_complete(a | b)
    union = S1 | S2 | S3
    assert is_lower_triangularly_complete(union)
    # unique root UAV 1: removing its out-links breaks completeness
    cut = union.copy()
    cut[:, 0] = 0
    cut[0, 0] = 1
    assert not is_lower_triangularly_complete(cut)
    # The Boolean product of one cycle S3·S2·S1 is LTC, as its union is (s_ii = 1, §2.3), but
    # UAV 1's own value reaches only UAVs 2 and 3 within one cycle and everyone within two.
    # (algorithms §5.5 words this as "the product is not LTC"; the graph test says it is.)
    once = _bool_product(S1, S2, S3)
    twice = _bool_product(S1, S2, S3, S1, S2, S3)
    assert is_lower_triangularly_complete(once) and is_lower_triangularly_complete(twice)
    np.testing.assert_array_equal(once[:, 0], [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(twice[:, 0], 1)
    assert is_lower_triangularly_complete(np.ones((3, 3)))
    assert is_lower_triangularly_complete(np.tril(np.ones((4, 4))))
    assert not is_lower_triangularly_complete(np.eye(2))


def test_lost_relays_cut_off_the_uavs_only_they_reached() -> None:
    """§5.5's S1–S3 with the leader at UAV 1: UAV 4 hears only UAV 2 (S1), so losing UAV 2
    cuts 4 off; losing 3 cuts nobody off (5 hears 4 in S2, 6 hears 5); losing UAV 1, which
    alone has leader access, cuts everyone off."""

    def cut(*lost: int) -> list[int]:
        alive = [i not in lost for i in range(1, 7)]
        mask = unreached_from_leader([S1, S2, S3], [B1], alive)
        return [i + 1 for i in np.flatnonzero(mask)]

    assert cut() == []
    assert cut(2) == [4]
    assert cut(3) == []  # 5 still hears 4 (S2), 4 hears 2, 2 hears 1
    assert cut(2, 3) == [4, 5, 6]
    assert cut(1) == [2, 3, 4, 5, 6]
    assert cut(6) == []
    sched = SensingSchedule([S1, S2, S3], [B1], period_s=1.0)
    np.testing.assert_array_equal(
        sched.cut_off([True, False, True, True, True, True]), [0, 0, 0, 1, 0, 0]
    )


def test_sequential_completeness_with_and_without_leader() -> None:
    seq = [S1, S2, S3]
    assert is_sequentially_complete(seq)
    assert not is_sequentially_complete(seq, window=2)
    assert is_sequentially_complete(seq * 3, window=3)
    assert not is_sequentially_complete([S1, S2, S1, S2])
    assert is_sequentially_complete(seq, leader_access=B1)
    # leader at UAV 1 only in S1 and S2 still roots node 0
    b_off = np.zeros(6, dtype=bool)
    assert is_sequentially_complete(seq, leader_access=[B1, B1, b_off])
    # no one holds the reference: the root would be UAV 1, not node 0
    assert not is_sequentially_complete(seq, leader_access=b_off)
    # the leader at UAV 6 alone cannot reach UAV 1
    b6 = np.zeros(6, dtype=bool)
    b6[5] = True
    assert not is_sequentially_complete(seq, leader_access=b6)
    aug = augment_with_leader(S1, B1)
    assert aug.shape == (7, 7) and aug[1, 0] and not aug[0, 1:].any()


# ---------------------------------------------------------------------- closed loops


def _run_error_dynamics(schedule: SensingSchedule, x0: np.ndarray, t_end_s: float, dt_s: float):
    """x⁺ = x + dt·e_i, each UAV using only its own error and what its neighbours sent."""
    x = x0.copy()
    for k in range(round(t_end_s / dt_s)):
        t = k * dt_s
        b = schedule.leader_at(t)
        e = np.array(
            [
                consensus_correction(
                    x[i],
                    [x[j] for j in schedule.neighbours(i, t)],
                    bool(b[i]),
                    np.eye(2),
                    0.2,
                    10.0,
                )
                for i in range(len(x))
            ]
        )
        x = x + dt_s * e
    return x


def test_consensus_error_dynamics_converge_only_when_sequentially_complete() -> None:
    rng = np.random.default_rng(5)
    ang = rng.uniform(0, 2 * np.pi, 6)
    x0 = 1000.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    cyc = SensingSchedule([S1, S2, S3], [B1], 2.0, "cyclic")
    x = _run_error_dynamics(cyc, x0, 600.0, 0.1)
    assert np.max(np.linalg.norm(x, axis=1)) < 1.0
    only_s1 = SensingSchedule([S1], [B1], 2.0, "cyclic")
    x = _run_error_dynamics(only_s1, x0, 600.0, 0.1)
    np.testing.assert_allclose(x[5], x0[5])  # UAV 6 is never reached: its error stays
    assert np.linalg.norm(x[5]) == pytest.approx(1000.0)
    assert np.max(np.linalg.norm(x[[0, 1, 3]], axis=1)) < 1.0  # the chain 1→2→4 does converge


def _fly_formation(seed: int, t_end_s: float = 900.0, dt_s: float = 0.2):
    """6 unicycles on the closed §5.4 loop, §5.5 cyclic schedule, virtual leader at UAV 1.
    Returns (times, worst slot error per step, final slot errors, saturation share)."""
    path = ReferencePath.from_waypoints(LOOP_M, closed=True)
    form = Formation.triangle6()
    sched = SensingSchedule([S1, S2, S3], [B1], 2.0, "cyclic")
    v, look, kc, dv, v_min, v_max, w_max = 30.0, 150.0, 0.2, 10.0, 22.0, 40.0, 0.189
    rng = np.random.default_rng(seed)
    fr = path.frame(0.0)
    state = np.empty((6, 3))
    for i, sl in enumerate(form.slots):
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(300, 800)
        state[i, :2] = (
            fr.p
            + sl.along_m * fr.T
            + sl.cross_m * fr.N
            + dist * np.array([math.cos(ang), math.sin(ang)])
        )
        state[i, 2] = math.atan2(fr.T[1], fr.T[0]) + rng.uniform(-0.6, 0.6)
    steps = round(t_end_s / dt_s)
    worst = np.empty(steps)
    saturated = 0
    for k in range(steps):
        t = k * dt_s
        fr = path.frame(v * t)
        x, psi_dot, slot_err = np.empty((6, 2)), np.empty((6, 2)), np.empty(6)
        for i, sl in enumerate(form.slots):
            psi, psi_dot[i] = slot_reference(fr, sl, v, look)
            heading = np.array([math.cos(state[i, 2]), math.sin(state[i, 2])])
            x[i] = state[i, :2] + look * heading - psi
            slot_err[i] = np.linalg.norm(
                state[i, :2] - (fr.p + sl.along_m * fr.T + sl.cross_m * fr.N)
            )
        worst[k] = slot_err.max()
        b = sched.leader_at(t)
        for i in range(6):
            held = [x[j] for j in sched.neighbours(i, t)]
            w = formation_velocity(
                psi_dot[i], consensus_correction(x[i], held, bool(b[i]), np.eye(2), kc, dv)
            )
            c, s = math.cos(state[i, 2]), math.sin(state[i, 2])
            v1, v2 = w[0] * c + w[1] * s, (-w[0] * s + w[1] * c) / look
            saturated += not (v_min <= v1 <= v_max and abs(v2) <= w_max)
            v1, v2 = min(max(v1, v_min), v_max), min(max(v2, -w_max), w_max)
            mid = state[i, 2] + 0.5 * v2 * dt_s
            state[i] += (v1 * dt_s * math.cos(mid), v1 * dt_s * math.sin(mid), v2 * dt_s)
    return np.arange(steps) * dt_s, worst, slot_err, saturated / (6 * steps)


@pytest.mark.parametrize("seed", [3, 11])
def test_kinematic_formation_converges_on_the_loop(seed: int) -> None:
    times, worst, final, sat = _fly_formation(seed)
    assert worst[0] > 250.0
    above = np.flatnonzero(worst >= 15.0)
    settle_s = times[above[-1]] + (times[1] - times[0])
    rms = float(np.sqrt(np.mean(final**2)))
    print(f"seed {seed}: settle {settle_s:.1f} s, final RMS {rms:.2f} m, saturated {sat:.3f}")
    assert settle_s < 700.0  # worst slot error stays < 15 m from then on to 900 s
    assert rms < 10.0


# -- who takes which slot (assign_slots) -----------------------------------------------------------
def test_two_uavs_on_the_wrong_sides_swap_slots() -> None:
    # UAV 0 is north, UAV 1 south; slot 0 is south, slot 1 north: they take the near ones
    pick = assign_slots([[0.0, 500.0], [0.0, -500.0]], [[1000.0, -150.0], [1000.0, 150.0]])
    assert pick.tolist() == [1, 0]


def test_fewer_uavs_than_slots_take_the_nearest_free_ones() -> None:
    slots = [[0.0, 0.0], [0.0, 300.0], [0.0, -300.0], [500.0, 0.0]]
    assert assign_slots([[480.0, 20.0], [10.0, -290.0]], slots).tolist() == [3, 2]
    with pytest.raises(ValueError):
        assign_slots(np.zeros((3, 2)), np.zeros((2, 2)))


coords = st.floats(-5000.0, 5000.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(2, 6).flatmap(
        lambda n: st.tuples(
            st.lists(st.tuples(coords, coords), min_size=n, max_size=n),
            st.lists(st.tuples(coords, coords), min_size=n, max_size=n),
        )
    )
)
def test_assigned_uavs_flying_to_their_slots_together_keep_apart(case) -> None:
    """The least squared-distance assignment (checked against every permutation): flying
    straight to their slots and arriving together, no pair comes closer than the CAPT bound
    min(start distance, slot distance)/√2."""
    p, q = (np.array(a) for a in case)
    pick = assign_slots(p, q)
    assert sorted(pick.tolist()) == list(range(len(p)))
    cost = ((p - q[pick]) ** 2).sum()
    best = min(((p - q[list(perm)]) ** 2).sum() for perm in itertools.permutations(range(len(p))))
    assert cost <= best * (1 + 1e-9) + 1e-6
    t = np.linspace(0.0, 1.0, 201)[:, None]
    for i, j in itertools.combinations(range(len(p)), 2):
        a, b = p[i] - p[j], q[pick[i]] - q[pick[j]]
        closest = np.hypot(*((1 - t) * a + t * b).T).min()
        assert closest >= min(np.hypot(*a), np.hypot(*b)) / math.sqrt(2.0) - 1e-6
