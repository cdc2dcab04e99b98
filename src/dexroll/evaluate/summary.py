"""``summary.json``: success rates and error statistics per object and per perturbation.

For every group of cases (all of them; each object; each value of each grid axis): the number
of cases, the count per status, the success rate (the fraction ``ok``) and, for each error of
:data:`dexroll.evaluate.cases.ERRORS`, the median and the 90th percentile over the cases that
produced the figure (failed cases included when their run gave it). No timings: the summary of
a resumed suite equals an uninterrupted run's byte for byte.
"""

from __future__ import annotations

from dexroll.evaluate.cases import ERRORS, STATUSES, CaseResult, percentile
from dexroll.evaluate.suite import GRID_KEYS, Suite


def group_stats(task: str, results: list[CaseResult]) -> dict:
    """Counts, success rate and median/p90 of each error over ``results``.

    Kept as plain JSON data: keyed by the task's figure names, it is written as and read back
    from ``summary.json`` only (:mod:`dexroll.viz.evaluate` renders the file).
    """
    n = len(results)
    counts = {s: sum(r.status == s for r in results) for s in STATUSES}
    errors = {}
    for k in ERRORS[task]:
        vals = [r.figures.get(k) for r in results]
        errors[k] = {"median": percentile(vals, 50), "p90": percentile(vals, 90),
                     "n": sum(v is not None for v in vals)}
    return {"cases": n, "counts": counts, "success_rate": counts["ok"] / n if n else None,
            "errors": errors}


def summarize(suite: Suite, results: list[CaseResult]) -> dict:
    """The ``summary.json`` of a suite's results (in the suite's order)."""
    task = suite.task
    out = {"format": "dexroll.evaluate.summary", "version": 1, "suite": suite.name,
           "task": task, "all": group_stats(task, results)}
    objects = list(dict.fromkeys(r.params["object"] for r in results))
    out["per_object"] = {o: group_stats(task, [r for r in results if r.params["object"] == o])
                         for o in objects}
    per = {}
    if task != "estimate":
        for k in GRID_KEYS:
            values = getattr(suite.grid, k)
            per[k] = {f"{v:g}": group_stats(task, [r for r in results if r.params[k] == v])
                      for v in values}
    out["per_perturbation"] = per
    return out
