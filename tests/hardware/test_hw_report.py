"""The ``--report`` of ``dexroll execute --backend hardware``: its JSON keys and their order."""

from __future__ import annotations

import json

from dexroll.app.commands.hw import HardwareExecuteReport

FIGURES = {"mode": "closed_loop", "status": "ok", "position_error_mm": 0.4,
           "rotation_error_deg": None, "duration_s": 3.2, "rotation_judged": False}


def test_a_finished_run_lists_its_figures_then_the_judgement():
    rep = HardwareExecuteReport("plan.csv", "rig.toml", "ok", "the rotation was not judged",
                                figures=FIGURES, extra={"scale": 1.0}, tolerance_deg=1.0,
                                tolerance_mm=0.5, time_scale=1.25, loop={"cycles": 10},
                                motors=[{"id": 1}])
    d = rep.to_dict()
    assert list(d) == ["plan", "backend", "rig", *FIGURES, "message", "extra",
                       "tolerance_deg", "tolerance_mm", "time_scale", "loop", "motors"]
    assert d["backend"] == "hardware" and d["rotation_judged"] is False
    assert d["status"] == "ok" and d["time_scale"] == 1.25
    json.dumps(d)


def test_a_run_that_raised_before_its_end_has_no_timing():
    d = HardwareExecuteReport("plan.csv", "rig.toml", "slip", "slipped", figures=FIGURES,
                              tolerance_deg=1.0, tolerance_mm=0.5).to_dict()
    assert "time_scale" not in d and "loop" not in d and list(d)[-1] == "tolerance_mm"


def test_a_run_cut_short_has_its_status_message_and_loop_only():
    d = HardwareExecuteReport("plan.csv", "rig.toml", "fault", "F/T silent",
                              loop=None).to_dict()
    assert d == {"plan": "plan.csv", "backend": "hardware", "rig": "rig.toml",
                 "status": "fault", "message": "F/T silent", "loop": None}
    assert list(d) == ["plan", "backend", "rig", "status", "message", "loop"]
