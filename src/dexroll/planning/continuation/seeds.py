"""Seeds of the continuation planner: sphere solutions re-expressed in a chart for the body.

With the ``short`` objective the first seeds are rivals: the locally shortest paths of the
body's best-fitting sphere and of two spheres 10 % smaller and larger (:func:`energy_seeds`:
the minimum-energy sphere planner, whose workspace is a constraint, so one leg fits where the
exact solutions need several). Then (:func:`sphere_seeds`) the exact sphere planner solves the
goal for the sphere; its straight segments (in the sphere
planner's chart) become chords in a chart whose poles the path avoids. Rotations too large
for one leg of rolling on the fingers are split into via-goals. Restarts perturb the seeds
(seeded).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dexroll.errors import ConvergenceError, UsageError
from dexroll.geometry.body import fibonacci_directions
from dexroll.geometry.charts import direction_inverse, direction_jet
from dexroll.kinematics.contact_state import XY
from dexroll.planning.continuation.problem import Boundary
from dexroll.planning.goals import Goal, PlanOptions
from dexroll.planning.sphere.energy import sample_energy
from dexroll.planning.sphere.flows import segment_ends
from dexroll.planning.sphere.planner import solve_shortest, solve_sphere, via_goals
from dexroll.planning.sphere.problem import solve_durations, sphere_problem, template_guesses

__all__ = ["ENERGY_SCALES", "compact_sphere_seeds", "energy_seeds", "energy_sphere_seed",
           "merged_sphere_path", "perturbed", "rechart_sphere_path", "seeds_with_restarts",
           "sphere_seeds"]

# The radii of the rival spheres, in units of the body's length scale (see energy_seeds).
ENERGY_SCALES = (1.0, 0.9, 1.1)


def _pole_away_from(dirs: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """A pole rotation whose poles are as far as possible from all directions ``(n, 3)``."""

    cand = fibonacci_directions(800)
    a = cand[int(np.argmin(np.max(np.abs(cand @ dirs.T), axis=1)))]
    x = toward - a * (a @ toward)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(a, x), a], -1)


def rechart_sphere_path(Q: np.ndarray, uv0: np.ndarray, delta: np.ndarray,
                        max_len: float = 0.5, samples: int = 24):
    """Re-express a chart path of the sphere in a chart whose poles it stays far from.

    The sphere planner's straight segments (in its chart ``Q``) may run over that chart's
    poles; here the path is mapped to the chart ``P`` whose poles are farthest from it, each
    segment replaced by chords of length <= ``max_len`` (the continuation's first corrector
    removes the chords' small error).

    Returns
    -------
    P : (3, 3) float
    delta : (M, 2) float
        Chart displacements in ``P``.
    """

    pts = [np.asarray(uv0, float)[None]]
    cuts = [np.asarray(uv0, float)[None]]
    a = np.asarray(uv0, float)
    for d in np.asarray(delta, float):
        L = float(np.linalg.norm(d))
        if L < 1e-12:
            continue
        k = max(1, math.ceil(L / max_len))
        pts.append(a + np.linspace(0, 1, samples)[1:, None] * d)
        cuts.append(a + (np.arange(1, k + 1) / k)[:, None] * d)
        a = a + d
    dirs = direction_jet(np.concatenate(pts), Q)[0]
    P = _pole_away_from(dirs, dirs[0])
    cut_dirs = direction_jet(np.concatenate(cuts), Q)[0]
    uv = direction_inverse(cut_dirs, P)
    uv[:, 0] = np.unwrap(uv[:, 0])
    return P, np.diff(uv, axis=0)


def merged_sphere_path(paths, chords: int = 24, samples: int = 16):
    """One chart path through several sphere legs, cut into equal chords.

    Parameters
    ----------
    paths : list of (Q (3, 3), delta (N, 2))
        Each leg's chart and displacements, starting at (0, 0) of its chart where the
        previous leg ended.

    Returns
    -------
    P : (3, 3) float
    delta : (chords, 2) float
    """

    dirs = []
    for Q, delta in paths:
        a = np.zeros(2)
        for d in np.asarray(delta, float):
            if np.linalg.norm(d) < 1e-12:
                continue
            dirs.append(direction_jet(a + np.linspace(0, 1, samples)[1:, None] * d, Q)[0])
            a = a + d
    return _chorded(np.concatenate([direction_jet(np.zeros((1, 2)), paths[0][0])[0], *dirs]),
                    chords)


def _chorded(dirs: np.ndarray, chords: int):
    """A chart (3, 3) whose poles are far from the directions ``(n, 3)`` of a path, and the
    path in it cut into ``chords`` equal chords (chords, 2)."""
    P = _pole_away_from(dirs, dirs[0])
    uv = direction_inverse(dirs, P)
    uv[:, 0] = np.unwrap(uv[:, 0])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(uv, axis=0), axis=1))])
    s = np.linspace(0, arc[-1], chords + 1)
    cut = np.stack([np.interp(s, arc, uv[:, 0]), np.interp(s, arc, uv[:, 1])], -1)
    return P, np.diff(cut, axis=0)


def energy_sphere_seed(radius: float, goal: Goal, options: PlanOptions, chords: int = 24):
    """The sphere's locally shortest path as a chart path: the seed of the ``short`` objective.

    The minimum-energy sphere plan (:func:`~dexroll.planning.sphere.planner.solve_shortest`,
    inside the workspace) rolls without spin, so its contact curve on the object, the
    directions ``R^T (-e_z)`` of its rows, determines it; that curve is cut into equal chords
    of a chart whose poles it avoids (the continuation's first corrector removes the chords'
    small error).

    Returns
    -------
    (P (3, 3), delta (chords, 2)), or None where the sphere planner found no such path.
    """

    try:
        sol = solve_shortest(radius, goal, options)
    except ConvergenceError:
        return None
    _, R, _ = sample_energy(sol, 2.0)
    return _chorded(np.einsum("nij,i->nj", R, np.array([0.0, 0.0, -1.0])), chords)


def energy_seeds(radius: float, goal: Goal, options: PlanOptions, scales=ENERGY_SCALES):
    """The ``short`` objective's rival seeds: :func:`energy_sphere_seed` of spheres of the
    radii ``radius * scales`` (lazily; those without a path are skipped).

    The sphere's locally shortest path is not the body's: on 40 random goals on an ellipsoid
    the sphere of the body's own length scale led 4 goals to paths 1.25-1.42x those of
    IPOPT's minimum-energy solution, where the shortest of the three radii here led to at
    most 1.18x (two radii: up to 1.32x). The planner continues each and keeps the shortest
    plan.

    Yields
    ------
    list of one ``(Boundary, P, delta)``
    """
    whole = Boundary(np.asarray(options.R_start, float), np.asarray(options.start_xy, float),
                     goal.R_goal, goal.contact_xy)
    for s in scales:
        seed = energy_sphere_seed(radius * s, goal, options)
        if seed is not None:
            yield [(whole, *seed)]


def compact_sphere_seeds(radius: float, goal: Goal, options: PlanOptions, keep: int = 2):
    """Single-leg sphere solutions of the goal, compact contact paths first (lazily).

    The sphere planner's holonomy templates (which come most compact first), each solved by
    its Levenberg-Marquardt without the workspace test; solutions whose contact path goes
    farther than 1.5 finger half sizes from the start are skipped (hopeless for the workspace
    descent). A generator: the next seed is solved only when the previous one failed.

    Yields
    ------
    (Q (3, 3), delta (N, 2))
    """

    opts = replace(options, variant="durations", objective="feasible")
    prob = sphere_problem(radius, goal, opts)
    room = 1.5 * float(np.min(options.finger_half_size)) / radius
    found = 0
    for tier in (0, 1):
        for g in template_guesses(prob, int(options.segments), tier=tier):
            fit = solve_durations(prob, g)
            if fit.residual > 1e-9:
                continue
            x = fit.x
            x0, y0 = prob.s0[XY]
            if max(math.hypot(px - x0, py - y0) for px, py in segment_ends(prob.s0, x)) > room:
                continue
            yield np.asarray(prob.Q, float), _as_delta(x)
            found += 1
            if found >= keep:
                return


def sphere_seeds(radius: float, goal: Goal, options: PlanOptions):
    """Seeds from the sphere planners: per leg its boundary, chart and displacements.

    Yields lists of ``(Boundary, P, delta)``: compact single-leg solutions; the planner's
    workspace-checked legs (merged into one path, then as they are); and the goal split into
    two and three via-goals (:func:`~dexroll.planning.sphere.planner.via_goals`), a compact
    solution per leg, for rotations too large for one leg of rolling on the fingers. With
    ``short`` the split comes before the planner's legs: those can be tens of legs (one goal
    of the benchmark: 32 legs, 8x the path of two).
    """

    opts = replace(options, variant="durations", objective="feasible")
    R0 = np.asarray(options.R_start, float)
    xy0 = np.asarray(options.start_xy, float)
    whole = Boundary(R0, xy0, goal.R_goal, goal.contact_xy)
    for Q, delta in compact_sphere_seeds(radius, goal, options):
        P, d = rechart_sphere_path(Q, np.zeros(2), delta)
        yield [(whole, P, d)]
    if options.objective == "short":  # two or three legs before the exact planner's many
        yield from _split_seeds(radius, goal, options)
    try:
        sol = solve_sphere(radius, goal, opts, check_workspace=True)
    except (ConvergenceError, UsageError):
        sol = None
    if sol is not None:
        paths = [(np.asarray(leg.problem.Q, float), _as_delta(leg.durations)) for leg in sol.legs]
        if len(paths) > 1:  # first all legs as one path, to be shortened as a whole
            yield [(whole, *merged_sphere_path(paths))]
        bnds = _via_boundaries(R0, xy0, via_goals(R0, xy0, goal, len(paths), radius))
        yield [(b, *rechart_sphere_path(Q, np.zeros(2), d)) for b, (Q, d) in zip(bnds, paths)]
    if options.objective != "short":
        yield from _split_seeds(radius, goal, options)


def _split_seeds(radius: float, goal: Goal, options: PlanOptions):
    """The goal split into two, then three via-goals, a compact sphere solution per leg."""
    R0 = np.asarray(options.R_start, float)
    xy0 = np.asarray(options.start_xy, float)
    for k in (2, 3):
        legs = []
        for b in _via_boundaries(R0, xy0, via_goals(R0, xy0, goal, k, radius)):
            leg_opts = replace(options, R_start=b.R_start, start_xy=tuple(b.xy_start))
            first = next(iter(compact_sphere_seeds(radius, Goal(b.R_goal, b.xy_goal), leg_opts,
                                                   keep=1)), None)
            if first is None:
                break
            legs.append((b, *rechart_sphere_path(first[0], np.zeros(2), first[1])))
        else:
            yield legs


def _via_boundaries(R0: np.ndarray, xy0: np.ndarray, vias: list) -> list[Boundary]:
    """The legs' boundaries through via-goals: each starts where the previous one ends."""
    starts = [(R0, xy0)] + [(g.R_goal, g.contact_xy) for g in vias[:-1]]
    return [Boundary(R, xy, g.R_goal, g.contact_xy) for (R, xy), g in zip(starts, vias)]


def _as_delta(durations) -> np.ndarray:
    """Alternating g1 (u), g2 (v) durations as chart displacements ``(N, 2)``."""
    t = np.asarray(durations, float)
    delta = np.zeros((t.size, 2))
    delta[0::2, 0] = t[0::2]
    delta[1::2, 1] = t[1::2]
    return delta


def perturbed(seed, rng, scale: float = 0.1):
    """A seed with its chart displacements scaled by ``1 + scale N(0, 1)`` (seeded)."""
    return [(b, P, d * (1 + scale * rng.standard_normal(d.shape))) for b, P, d in seed]


def seeds_with_restarts(seeds, rng, perturb_all: bool, restarts: int = 12):
    """The sphere seeds, then restarts: seeded random perturbations of them in turn."""
    pool = []
    for seed in seeds:
        pool.append(seed)
        yield perturbed(seed, rng) if perturb_all else seed
    for k in range(restarts if pool else 0):
        yield perturbed(pool[k % len(pool)], rng, 0.1 + 0.05 * k)
