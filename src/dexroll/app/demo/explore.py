"""``dexroll demo`` stage: the closed loop on an unknown ellipsoid, end to end (short run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexroll.explore.exploration import ExploreConfig
from dexroll.explore.loop import explore_simulated
from dexroll.geometry import Ellipsoid

FIGURES = ("position_error_mm", "rotation_error_deg", "tracking_rms_mm")
RECONSTRUCTION = ("chamfer_explored_mm", "fscore_explored_1mm", "pose_rotation_rms_deg",
                  "pose_translation_rms_mm")


def run_demo(out_dir: Path, seconds: float = 12.0) -> dict:
    """Explore a hidden 30/25/20 mm ellipsoid for ``seconds``, plan a 30 deg turn about the
    vertical (relative to its pose after exploring) on the fitted model, execute it.

    Writes ``out_dir/explore/`` (model.json, surface.ply, poses.csv, plan.csv, report.json);
    prints a few lines; returns the headline figures.
    """


    out = Path(out_dir) / "explore"
    lines: list[str] = []
    report = explore_simulated(Ellipsoid(np.array([0.03, 0.025, 0.02])), (0.0, 0.0, 30.0),
                               (0.0, 0.0), out,
                               ExploreConfig(seconds=seconds, estimate_every=seconds / 2),
                               progress=False, log=lines.append)
    for line in lines:
        if not line.startswith("  estimate at"):
            print("      " + line.strip().replace("\n  ", "\n      "))
    figures = {k: (report.reorientation or {}).get(k) for k in FIGURES}
    rec = {} if report.reconstruction is None else report.reconstruction.to_dict()
    figures.update({k: rec.get(k) for k in RECONSTRUCTION})
    figures.update(reached_goal=report.reached_goal, out=str(out),
                   estimation_seconds=report.exploration.estimation_seconds)
    return figures
