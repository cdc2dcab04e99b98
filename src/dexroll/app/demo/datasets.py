"""``dexroll demo`` stage: the shipped sample recording, validated, described and replayed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexroll.datasets import is_valid, load_recording, validate
from dexroll.datasets.info import describe
from dexroll.datasets.sample import write_sample
from dexroll.estimation.io import tactile_contacts
from dexroll.viz.dataset import plot_summary


def run_demo(out_dir: Path) -> dict:
    """Write the sample dataset into ``out_dir``, validate it and draw its summary plots.

    Returns the figures: duration, messages per topic, validity, the object's largest
    rotation and the lower contact's span (from tactile sensing).
    """


    out_dir = Path(out_dir)
    path = write_sample(out_dir)
    issues = validate(path)
    info = describe(path)
    rec = load_recording(path)
    contacts = tactile_contacts(rec)
    plots = plot_summary(rec, out_dir / "dataset_plots", contacts)
    ok = np.isfinite(contacts.lower).all(axis=1)
    span = (np.ptp(contacts.lower[ok, :2], axis=0) * 1e3).tolist() if ok.any() else [0.0, 0.0]
    q = rec.pose.quat_wxyz
    turn = float(np.degrees(2 * np.arccos(np.clip(np.abs(q @ q[0]), 0, 1))).max())
    figures = {
        "file": str(path),
        "valid": is_valid(issues),
        "issues": [str(i) for i in issues],
        "duration_s": info.duration,
        "messages": {t: e.messages for t, e in info.topics.items()},
        "max_rotation_deg": turn,
        "lower_contact_span_mm": span,
        "plots": [str(p) for p in plots],
    }
    print(f"  sample {path.name}: {info.duration:.1f} s, {info.messages} messages, "
          f"{'valid' if figures['valid'] else 'INVALID'}; object turned up to {turn:.0f} deg, "
          f"lower contact spans {span[0]:.0f} x {span[1]:.0f} mm (tactile)")
    return figures
