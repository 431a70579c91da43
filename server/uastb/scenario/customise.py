"""A scenario customised for one run: the first n UAVs, their cruise speed and sensor radius,
the telemetry rate and the link model — what a training session's parameters and a what-if
batch's knobs change. Pure: a Scenario in, a re-validated Scenario out."""

from __future__ import annotations

from dataclasses import dataclass

from uastb.scenario.schema import Scenario


class CustomisationError(ValueError):
    """The changes do not make a valid scenario (the cause, if any, is the validation error)."""


@dataclass(frozen=True)
class Customisation:
    """What may be changed (None: as the scenario has it)."""

    n_uavs: int | None = None
    cruise_mps: float | None = None
    sensor_radius_m: float | None = None
    telemetry_rate_hz: float | None = None  # state reports per second (UAV → GCS, neighbours)
    link_latency_s: float | None = None
    link_loss: float | None = None  # telemetry loss probability


def customise(scenario: Scenario, params: Customisation) -> Scenario:
    """The scenario with ``params`` applied (first n UAVs, speeds, sensor radius, telemetry
    rate, link); CustomisationError (its cause the validation error) when that is no valid
    scenario."""
    uavs = list(scenario.uavs)
    update: dict = {}
    if params.n_uavs is not None:
        if not 1 <= params.n_uavs <= len(uavs):
            raise CustomisationError(f"n_uavs must be 1…{len(uavs)} for scenario {scenario.name}")
        uavs = uavs[: params.n_uavs]
        keep = {u.id for u in uavs}
        n = len(uavs)
        if scenario.sensing is not None:
            sens = scenario.sensing
            update["sensing"] = sens.model_copy(
                update={
                    "matrices": tuple(tuple(row[:n] for row in m[:n]) for m in sens.matrices),
                    "leader_access": tuple(b[:n] for b in sens.leader_access),
                }
            )
        update["formations"] = tuple(
            f.model_copy(update={"slots": tuple(s for s in f.slots if s.uav_id in keep)})
            for f in scenario.formations
        )
    if params.cruise_mps is not None or params.sensor_radius_m is not None:
        new = []
        for u in uavs:
            changes: dict = {}
            if params.cruise_mps is not None:
                lim = u.limits.model_copy(update={"cruise_mps": params.cruise_mps})
                changes.update(limits=lim, speed_mps=params.cruise_mps)
            if params.sensor_radius_m is not None:
                changes["sensor_radius_m"] = params.sensor_radius_m
            new.append(u.model_copy(update=changes))
        uavs = new
    update["uavs"] = tuple(uavs)
    if params.telemetry_rate_hz is not None:
        update["sim"] = scenario.sim.model_copy(update={"state_rate_hz": params.telemetry_rate_hz})
    link = {
        k: v
        for k, v in (("latency_s", params.link_latency_s), ("loss", params.link_loss))
        if v is not None
    }
    if link:
        update["links"] = scenario.links.model_copy(update=link)
    data = scenario.model_dump(exclude_unset=True)
    for key, value in update.items():
        if isinstance(value, tuple):
            data[key] = [v.model_dump(exclude_unset=True) for v in value]
        else:
            data[key] = value.model_dump(exclude_unset=True)
    try:
        return Scenario.model_validate(data)  # re-checks sizes, references, limits
    except ValueError as exc:
        raise CustomisationError(f"parameters do not make a valid scenario: {exc}") from exc
