"""dexroll.explore: the closed loop on an unknown object (docs/architecture.md, "the one loop").

* :mod:`~dexroll.explore.exploration` -- the exploration policy (the exploratory rolling of
  :mod:`dexroll.datasets.synth`, tapered back to the joint origin) driving a backend, samples
  streamed through tactile sensing into the estimator (iSAM2 rounds on the accumulated stream);
* :mod:`~dexroll.explore.buffer` -- backend samples -> the estimator's 100 Hz tactile stream;
* :mod:`~dexroll.explore.loop` -- :func:`run_explore`: explore, fit (``model.json``,
  ``surface.ply``, ``poses.csv``), plan on the fitted model (continuation planner, warm-start
  replanning), execute with the tracking controller, ``report.json`` against the truth;
* :mod:`~dexroll.explore.demo` -- the ``dexroll demo`` stage.

Usage::

    from dexroll.explore import run_explore
    report = run_explore(Ellipsoid([0.03, 0.025, 0.02]), rotate_deg=(0, 0, 30),
                         contact_xy=(0, 0), out_dir="out")
"""

from dexroll.explore.exploration import Exploration, ExploreConfig, explore
from dexroll.explore.loop import run_explore

__all__ = ["ExploreConfig", "Exploration", "explore", "run_explore"]
