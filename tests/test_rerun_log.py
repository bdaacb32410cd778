"""The 3D log: a run saved to .rrd and read back with Rerun's dataframe API."""

import pytest

from nvp_hri.app.events import Event
from nvp_hri.errors import ConfigError

rr = pytest.importorskip("rerun")


def _entities(path):
    recording = rr.dataframe.load_recording(str(path))
    return {c.entity_path for c in recording.schema().component_columns()}, recording


def test_a_saved_run_holds_every_entity_per_frame(tmp_path):
    from nvp_hri.app.demo import DemoSession
    from nvp_hri.feedback.rerun_log import RerunLog
    from nvp_hri.sim.scenarios import load_scenarios

    path = tmp_path / "run.rrd"
    log = RerunLog(save=str(path))
    rec = DemoSession(observers=[log]).run(load_scenarios()["S3"], 0)
    # A rejected attempt's collision point, as the planner's feedback loop reports it.
    log(Event("plan", 9.0, {"ok": False, "attempts": [{"ok": False, "collisions": [
        {"step": 2, "obstacle": 3, "point": [0.5, 0.1, 0.2]}], "problems": []}]}))
    log.close()
    assert rec.success
    entities, recording = _entities(path)
    for e in ("/world/points", "/world/clusters", "/world/clusters/points", "/world/skeleton",
              "/world/skeleton/bones", "/world/ray", "/world/target", "/world/plan/path", "/world/plan/swept",
              "/world/plan/collisions", "/camera/image", "/log"):
        assert e in entities, (e, sorted(entities))
    # Per frame: the skeleton is logged at camera rate on the session timeline.
    table = recording.view(index="session", contents="/world/skeleton").select().read_all()
    assert table.num_rows > 60  # S3's command sequence is ~4 s at 30 Hz
    boxes = recording.view(index="session", contents="/world/clusters").select().read_all()
    assert boxes.num_rows >= 1


def test_bad_arguments_are_refused():
    from nvp_hri.feedback.rerun_log import RerunLog

    with pytest.raises(ConfigError, match="save"):
        RerunLog()
