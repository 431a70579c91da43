"""Run metrics name UAVs by their ids, not by their rows in the world's arrays."""

import numpy as np

from uastb.sim.metrics import MetricsCollector


def test_closest_pair_and_obstacle_are_named_by_uav_id():
    m = MetricsCollector((5, 7, 9))
    pos = np.array([[0.0, 0.0], [5000.0, 0.0], [5120.0, 0.0]])
    obstacles = np.array([[0.0, 900.0, 0.0, 0.0, 600.0]])
    m.observe(10.0, pos, np.array([True, True, True]), obstacles, ["O1"])
    assert m.min_separation_m == 120.0 and m.min_separation_at == (10.0, 7, 9)
    assert m.min_clearance_m == 300.0 and m.min_clearance_at == (10.0, 5, "O1")


def test_a_lost_uav_is_left_out_and_the_others_keep_their_ids():
    m = MetricsCollector((5, 7, 9))
    pos = np.array([[0.0, 0.0], [5000.0, 0.0], [5120.0, 0.0]])
    m.observe(3.0, pos, np.array([True, False, True]), np.zeros((0, 5)), [])
    assert m.min_separation_m == 5120.0 and m.min_separation_at == (3.0, 5, 9)
