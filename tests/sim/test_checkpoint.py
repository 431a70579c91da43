"""Checkpoints of a whole simulation: a restored run flies on exactly as the uninterrupted one;
damaged, unknown-version and hostile checkpoints are refused without running anything."""

import os
import pickle
import struct
import zlib
from pathlib import Path

import pytest

from uastb.scenario.loader import load_scenario
from uastb.sim import checkpoint
from uastb.sim.checkpoint import MAGIC, CheckpointError
from uastb.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parents[2]
KABUL = load_scenario(ROOT / "scenarios" / "kabul.xml")


def _figures(sim: Simulation) -> dict:
    m = sim.summary(1.0).metrics
    return {k: v for k, v in m.items() if k not in ("wall_seconds", "real_time_factor")}


@pytest.fixture(scope="module")
def kabul_run():
    """Kabul flown to 920 s without a break, with checkpoints taken on the way (in search at
    120 s, in the first formation at 900 s)."""
    sim = Simulation(KABUL, seed=11)
    sim.run(until_s=120.0)
    early = checkpoint.dumps(sim)
    sim.run(until_s=900.0)
    late = checkpoint.dumps(sim)
    sim.run(until_s=920.0)
    return sim, early, late


def test_a_restored_search_flies_on_exactly(kabul_run):
    whole, early, _ = kabul_run
    sim = checkpoint.loads(early).sim
    assert sim.t_s == pytest.approx(120.0)
    sim.run(until_s=200.0)
    assert sim.tracks.rows == [r for r in whole.tracks.rows if r[0] <= 200.0 + 1e-9]


def test_a_restored_formation_flies_on_exactly(kabul_run):
    whole, _, late = kabul_run
    restored = checkpoint.loads(late)
    sim = restored.sim
    assert any(p.spec.kind == "formation" and p.ended_s is None for p in sim.gcs.phases[-3:])
    sim.run(until_s=920.0)
    assert sim.tracks.rows == whole.tracks.rows
    assert (sim.world.uav.x_m == whole.world.uav.x_m).all()
    assert sim.events == whole.events
    assert _figures(sim) == _figures(whole)
    assert restored.header["t_s"] == pytest.approx(900.0)
    assert restored.header["format_version"] == checkpoint.FORMAT_VERSION


def test_extra_data_and_no_tracks(kabul_run):
    whole, _, late = kabul_run
    blob = checkpoint.dumps(whole, {"seats": {"observer:ann": "ann"}}, tracks=False)
    back = checkpoint.loads(blob)
    assert back.extra == {"seats": {"observer:ann": "ann"}}
    assert back.sim.tracks.rows == []
    assert len(blob) < len(late)


def test_wrong_magic_and_unknown_version_are_refused(kabul_run):
    _, early, _ = kabul_run
    with pytest.raises(CheckpointError, match="not a uastb checkpoint"):
        checkpoint.loads(b"PK\x03\x04" + early[4:])
    newer = MAGIC + struct.pack(">H", checkpoint.FORMAT_VERSION + 1) + early[len(MAGIC) + 2 :]
    with pytest.raises(CheckpointError, match=r"format version 2 is not readable.*refused"):
        checkpoint.loads(newer)
    with pytest.raises(CheckpointError, match="format version 2"):
        checkpoint.read_header(newer)
    with pytest.raises(CheckpointError, match="damaged"):
        checkpoint.loads(early[:-100])


class _Hostile:
    def __reduce__(self):
        return (os.system, ("touch hostile-was-run",))


def _with_body(obj) -> bytes:
    """A checkpoint with a valid header whose body is ``obj`` pickled plainly."""
    header = b'{"uastb":"0","t_s":0,"scenario":"x"}'
    body = zlib.compress(pickle.dumps(obj, protocol=5))
    return MAGIC + struct.pack(">HI", checkpoint.FORMAT_VERSION, len(header)) + header + body


def test_a_hostile_pickle_is_refused_without_running(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blob = _with_body({"sim": _Hostile()})
    with pytest.raises(CheckpointError, match=r"refers to posix\.system.*nothing was run"):
        checkpoint.loads(blob)
    assert not (tmp_path / "hostile-was-run").exists()


@pytest.mark.parametrize(
    "obj",
    [
        eval,  # builtins.eval
        Path,  # a class outside the pure layers
        checkpoint.loads,  # a function (only classes may be named)
        pickle.loads,
    ],
)
def test_only_allowed_names_may_be_looked_up(obj):
    with pytest.raises(CheckpointError, match="may not contain"):
        checkpoint.loads(_with_body({"sim": obj}))


def test_a_body_without_a_simulation_is_refused():
    with pytest.raises(CheckpointError, match="no simulation"):
        checkpoint.loads(_with_body({"sim": [1, 2]}))
