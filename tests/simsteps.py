"""Shared test support: step a headless Simulation for a stretch of simulated time."""

from __future__ import annotations

from collections.abc import Callable

from uastb.sim.simulation import Simulation


def step_for(sim: Simulation, seconds: float, every: Callable[[Simulation], None] | None = None):
    """``round(seconds / dt)`` ticks (the mission's end does not stop them, as ``run`` would);
    ``every(sim)`` after each."""
    for _ in range(round(seconds / sim.dt)):
        sim.step()
        if every is not None:
            every(sim)
