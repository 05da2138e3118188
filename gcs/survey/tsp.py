"""Travelling-salesman tours over a distance matrix: open (fixed start) and closed.

Solvers
-------
``"elkai"``
    LKH-3 (Helsgaun) through the ``elkai`` wheel. An open tour from a fixed start
    with a free end is solved as a closed tour with one dummy node: the dummy is
    at distance 0 from the start and ``M = max(D) + 1`` from every other node, so
    every optimal closed tour passes start-dummy-end and, with the dummy removed,
    is an optimal open path from the start (any tour not using the start-dummy
    edge costs an extra ``M`` and can be rerouted for at most ``max(D)``).
``"numpy"``
    Nearest neighbour, then 2-opt and Or-opt (segments of 1-3 moved, either
    direction) to a local optimum, in vectorised numpy. No dependency.
:func:`ga_open_tour`
    The thesis' baseline: Joseph Kirk's fixed-start open genetic algorithm
    (``tspofs_ga``: groups of four, best of each group kept and mutated by flip,
    swap and slide), for the benchmark.

All functions are pure: a square symmetric float matrix in, an index array out.

Examples
--------
>>> import numpy as np
>>> xy = np.array([[0, 0], [3, 0], [1, 0], [2, 0]], float)
>>> D = distance_matrix(xy)
>>> open_tour(D, start=0, solver="numpy").tolist()
[0, 2, 3, 1]
>>> float(tour_length(D, open_tour(D, start=0)))
3.0
"""

from __future__ import annotations

import dataclasses
import logging
import threading

import numpy as np
import numpy.typing as npt

__all__ = [
    "SOLVERS",
    "GaParams",
    "TspParams",
    "closed_tour",
    "distance_matrix",
    "ga_open_tour",
    "open_tour",
    "tour_length",
]

logger = logging.getLogger(__name__)

SOLVERS = ("elkai", "numpy")

_LKH_LOCK = threading.Lock()  # LKH keeps its state in C globals: one solve at a time
_LKH_MAX_WEIGHT = 1_000_000  # keeps D * PRECISION(100) + pi inside LKH's int costs


@dataclasses.dataclass(frozen=True)
class TspParams:
    """Solver knobs.

    Parameters
    ----------
    runs : int
        LKH runs (elkai's default is 10; one run is already optimal or very close for n <= 400).
    max_trials : int or None
        LKH trials per run (None: LKH's default, the dimension). Capped at ``n``. 50 keeps
        every TSPLIB tour here optimal and halves the time on 100-node problems.
    trial_work : int or None
        Caps the trials further at ``trial_work / n`` (at least 10): a trial costs about ``n``,
        and with the ascent's candidates 10 trials are as good as 50 at 600-1000 nodes
        (None: no cap).
    ascent_period : int or None
        LKH's ``INITIAL_PERIOD``, the length of the subgradient ascent whose Held-Karp
        penalties give the alpha-nearness candidate edges. 100 is LKH's own value up to 200
        nodes; LKH's default ``n / 2`` makes the ascent slow above a few hundred, and no
        ascent (0: ``SUBGRADIENT = NO``) leaves open tours of 600-1000 road points 1-3 %
        longer. None: LKH's default.
    seed : int
        LKH's random seed (deterministic tours).
    """

    runs: int = 1
    max_trials: int | None = 50
    trial_work: int | None = 10_000
    ascent_period: int | None = 100
    seed: int = 1

    def trials(self, n: int) -> int | None:
        """``MAX_TRIALS`` for ``n`` nodes (None: LKH's default).

        >>> [TspParams().trials(n) for n in (30, 200, 600, 1000, 5000)]
        [30, 50, 16, 10, 10]
        """
        t = self.max_trials
        if self.trial_work is not None:
            t = min(t or n, max(10, self.trial_work // max(n, 1)))
        return None if t is None else max(1, min(t, n))


@dataclasses.dataclass(frozen=True)
class GaParams:
    """Knobs of the thesis' genetic algorithm (Kirk's ``tspofs_ga`` defaults)."""

    population: int = 100
    iterations: int = 1000


def distance_matrix(xy: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Return the Euclidean distance matrix of ``(n, 2)`` points."""
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"xy must have shape (n, 2), got {p.shape}")
    d = p[:, None, :] - p[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", d, d))


def tour_length(D: npt.ArrayLike, order: npt.ArrayLike, *, closed: bool = False) -> float:
    """Length of a path through ``order`` (plus the closing edge if ``closed``)."""
    M = np.asarray(D, dtype=float)
    o = np.asarray(order, dtype=int)
    if o.size < 2:
        return 0.0
    total = float(M[o[:-1], o[1:]].sum())
    if closed:
        total += float(M[o[-1], o[0]])
    return total


def _check_matrix(D: npt.ArrayLike) -> npt.NDArray[np.float64]:
    M = np.asarray(D, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"distance matrix must be square, got shape {M.shape}")
    if not np.all(np.isfinite(M)) or np.any(M < 0):
        raise ValueError("distance matrix must hold finite non-negative values")
    return M


def open_tour(
    D: npt.ArrayLike,
    *,
    start: int = 0,
    end: int | None = None,
    solver: str = "elkai",
    params: TspParams = TspParams(),
) -> npt.NDArray[np.int64]:
    """Shortest open path that starts at ``start``, visits every node once and ends anywhere (or at ``end``).

    Parameters
    ----------
    D : (n, n) array_like
        Symmetric distances.
    start : int
        Fixed first node.
    end : int, optional
        Fixed last node (for LKH the dummy is then 0 from both ``start`` and ``end``).
    solver : {"elkai", "numpy"}
    params : TspParams

    Returns
    -------
    ndarray of int
        A permutation of ``range(n)`` whose first element is ``start`` (and last ``end``).
    """
    M = _check_matrix(D)
    n = M.shape[0]
    for name, node in (("start", start), ("end", end)):
        if node is not None and not 0 <= node < n:
            raise ValueError(f"{name} {node} out of range for {n} nodes")
    if end is not None and end == start:
        raise ValueError("end must differ from start")
    if n <= 4:
        return _brute_open(M, start, end)
    if solver == "elkai":
        return _elkai_open(M, start, params, end)
    if solver == "numpy":
        return _numpy_tour(M, start, closed=False, end=end)
    raise ValueError(f"unknown solver {solver!r}; use one of {SOLVERS}")


def closed_tour(
    D: npt.ArrayLike, *, start: int = 0, solver: str = "elkai", params: TspParams = TspParams()
) -> npt.NDArray[np.int64]:
    """Shortest closed tour, returned as a permutation that begins at ``start``."""
    M = _check_matrix(D)
    n = M.shape[0]
    if n <= 3:
        return np.array([start] + [i for i in range(n) if i != start], dtype=np.int64)
    if solver == "elkai":
        return _rotate(_lkh(M, params), start)
    if solver == "numpy":
        return _numpy_tour(M, start, closed=True)
    raise ValueError(f"unknown solver {solver!r}; use one of {SOLVERS}")


def _brute_open(M: npt.NDArray[np.float64], start: int, end: int | None = None) -> npt.NDArray[np.int64]:
    import itertools

    rest = [i for i in range(M.shape[0]) if i not in (start, end)]
    tail = () if end is None else (end,)
    best = min(itertools.permutations(rest), key=lambda p: tour_length(M, (start, *p, *tail)), default=())
    return np.array([start, *best, *tail], dtype=np.int64)


def _rotate(tour: npt.NDArray[np.int64], start: int) -> npt.NDArray[np.int64]:
    k = int(np.flatnonzero(tour == start)[0])
    return np.roll(tour, -k)


# ----------------------------------------------------------------------------- LKH-3 (elkai)


def _lkh(M: npt.NDArray[np.float64], params: TspParams) -> npt.NDArray[np.int64]:
    """Solve the closed TSP on ``M`` with LKH-3; return the tour (no repeat of the first node)."""
    from elkai import _elkai  # the C entry point; elkai's wrappers format the same text

    n = M.shape[0]
    peak = float(M.max())
    scale = 1.0 if peak <= 0 else _LKH_MAX_WEIGHT / peak
    if np.all(M == np.rint(M)) and peak <= _LKH_MAX_WEIGHT:
        scale = 1.0  # integer instances (TSPLIB) are passed exactly
    W = np.rint(M * scale).astype(np.int64)
    lines = [f"RUNS = {params.runs}", "PROBLEM_FILE = :stdin:", f"SEED = {params.seed}"]
    if (trials := params.trials(n)) is not None:
        lines.append(f"MAX_TRIALS = {trials}")
    if params.ascent_period == 0:
        lines.append("SUBGRADIENT = NO")
    elif params.ascent_period is not None:
        lines.append(f"INITIAL_PERIOD = {params.ascent_period}")
    problem = (
        f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
        f"EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n{_full_rows(W)}\nEOF\n"
    )
    with _LKH_LOCK:
        solution = _elkai.solve_problem("\n".join(lines) + "\n", problem)
    tour = np.asarray(solution, dtype=np.int64) - 1
    if tour.size != n or np.unique(tour).size != n:
        raise RuntimeError(f"LKH returned an invalid tour of {tour.size} nodes for {n}")
    return tour


def _full_rows(W: npt.NDArray[np.int64]) -> str:
    # elkai's LKH build reads FULL_MATRIX only; %-formatting a row is ~4x faster than astype(str)
    row = " ".join(["%d"] * W.shape[1])
    return "\n".join(row % tuple(r) for r in W.tolist())


def _elkai_open(
    M: npt.NDArray[np.float64], start: int, params: TspParams, end: int | None = None
) -> npt.NDArray[np.int64]:
    n = M.shape[0]
    big = float(M.max()) + 1.0
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = M
    A[n, :n] = big
    A[:n, n] = big
    A[n, start] = A[start, n] = 0.0
    if end is not None:
        A[n, end] = A[end, n] = 0.0
    tour = _rotate(_lkh(A, params), n)  # dummy first: dummy, start, ..., end  (or reversed)
    path = tour[1:]
    if path[0] != start:
        path = path[::-1]
    if path[0] != start:  # the dummy was not next to the start: reroute (cannot happen at optimum)
        logger.warning("tsp: LKH tour did not use the start-dummy edge; rerouting")
        k = int(np.flatnonzero(path == start)[0])
        path = np.concatenate((path[k:], path[:k][::-1]))
    if end is not None and path[-1] != end:
        logger.warning("tsp: LKH tour did not end at the fixed end; moving it last")
        path = np.concatenate((path[path != end], [end]))
    return path.astype(np.int64)


# ----------------------------------------------------------------------------- numpy 2-opt + Or-opt

_EPS = 1e-9


def _augment(M: npt.NDArray[np.float64], start: int, closed: bool) -> npt.NDArray[np.float64]:
    """Add a terminal node T (index n): 0 from everything (open) or a copy of ``start`` (closed)."""
    n = M.shape[0]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = M
    if closed:
        A[n, :n] = M[start]
        A[:n, n] = M[:, start]
    return A


def _nearest_neighbour(A: npt.NDArray[np.float64], start: int, n: int) -> npt.NDArray[np.int64]:
    visited = np.zeros(n, bool)
    order = np.empty(n, np.int64)
    cur = start
    for k in range(n):
        order[k] = cur
        visited[cur] = True
        if k < n - 1:
            d = np.where(visited, np.inf, A[cur, :n])
            cur = int(np.argmin(d))
    return order


def _two_opt_pass(A: npt.NDArray[np.float64], p: npt.NDArray[np.int64]) -> bool:
    """One sweep of first-improvement 2-opt (best ``j`` for each ``i``); ``p`` ends at T."""
    m = p.size
    improved = False
    for i in range(m - 3):
        a, b = p[i], p[i + 1]
        js = np.arange(i + 2, m - 1)
        c, d = p[js], p[js + 1]
        delta = A[a, c] + A[b, d] - A[a, b] - A[c, d]
        k = int(np.argmin(delta))
        if delta[k] < -_EPS:
            j = int(js[k])
            p[i + 1 : j + 1] = p[i + 1 : j + 1][::-1].copy()
            improved = True
    return improved


def _or_opt_pass(A: npt.NDArray[np.float64], p: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.int64], bool]:
    """One sweep of Or-opt (segments of 1-3 moved, either way round); returns ``(p, improved)``."""
    improved = False
    for seg_len in (1, 2, 3):
        i = 1
        while i + seg_len <= p.size - 1:
            seg = p[i : i + seg_len]
            prev, nxt = p[i - 1], p[i + seg_len]
            gain = A[prev, seg[0]] + A[seg[-1], nxt] - A[prev, nxt]
            q = np.concatenate((p[:i], p[i + seg_len :]))
            u, v = q[:-1], q[1:]
            base = A[u, v]
            fwd = A[u, seg[0]] + A[seg[-1], v] - base
            rev = A[u, seg[-1]] + A[seg[0], v] - base
            kf, kr = int(np.argmin(fwd)), int(np.argmin(rev))
            best, k, flip = (fwd[kf], kf, False) if fwd[kf] <= rev[kr] else (rev[kr], kr, True)
            if best - gain < -_EPS:
                ins = seg[::-1] if flip else seg
                p = np.concatenate((q[: k + 1], ins, q[k + 1 :]))
                improved = True
            i += 1
    return p, improved


def _local_search(A: npt.NDArray[np.float64], p: npt.NDArray[np.int64], max_rounds: int = 50) -> npt.NDArray[np.int64]:
    for _ in range(max_rounds):
        two = _two_opt_pass(A, p)
        p, moved = _or_opt_pass(A, p)
        if not two and not moved:
            break
    return p


def _numpy_tour(
    M: npt.NDArray[np.float64], start: int, *, closed: bool, end: int | None = None
) -> npt.NDArray[np.int64]:
    n = M.shape[0]
    if end is not None:  # the fixed end is the terminal itself
        A = M.copy()
        A[:, end] = 1e300  # finite, so the end is picked last (visited nodes are inf)
        order = _nearest_neighbour(A, start, n)
        p = np.append(order[order != end], end)
        return _local_search(M, p).astype(np.int64)
    A = _augment(M, start, closed)
    p = np.append(_nearest_neighbour(A, start, n), n)
    p = _local_search(A, p)
    return p[:-1].astype(np.int64)


# ----------------------------------------------------------------------------- thesis GA baseline


def ga_open_tour(
    D: npt.ArrayLike,
    *,
    start: int = 0,
    params: GaParams = GaParams(),
    rng: np.random.Generator | int | None = None,
) -> npt.NDArray[np.int64]:
    """Fixed-start open tour by the thesis' genetic algorithm (Kirk's ``tspofs_ga``).

    The population holds permutations of the non-start nodes; every generation
    the population is shuffled into groups of four, and the best route of each
    group survives together with three mutants of it: a reversed segment (flip),
    two swapped nodes (swap) and a segment rotated by one (slide).
    """
    M = _check_matrix(D)
    n = M.shape[0]
    gen = np.random.default_rng(rng)
    rest = np.array([i for i in range(n) if i != start], dtype=np.int64)
    if rest.size < 3:
        return _brute_open(M, start)
    pop_size = max(4, params.population - params.population % 4)
    pop = np.stack([gen.permutation(rest) for _ in range(pop_size)])
    best_route, best_len = pop[0].copy(), np.inf
    for _ in range(params.iterations):
        lengths = M[start, pop[:, 0]] + M[pop[:, :-1], pop[:, 1:]].sum(axis=1)
        k = int(np.argmin(lengths))
        if lengths[k] < best_len:
            best_len, best_route = float(lengths[k]), pop[k].copy()
        pop = _ga_generation(pop, lengths, gen)
    return np.concatenate(([start], best_route)).astype(np.int64)


def _ga_generation(
    pop: npt.NDArray[np.int64], lengths: npt.NDArray[np.float64], gen: np.random.Generator
) -> npt.NDArray[np.int64]:
    pop_size, m = pop.shape
    perm = gen.permutation(pop_size).reshape(-1, 4)
    winners = perm[np.arange(perm.shape[0]), np.argmin(lengths[perm], axis=1)]
    ij = np.sort(gen.integers(0, m, size=(winners.size, 2)), axis=1)
    new = np.empty_like(pop)
    for g, (w, (i, j)) in enumerate(zip(winners, ij)):
        best = pop[w]
        new[4 * g] = best
        flip = best.copy()
        flip[i : j + 1] = flip[i : j + 1][::-1]
        swap = best.copy()
        swap[[i, j]] = swap[[j, i]]
        slide = best.copy()
        slide[i : j + 1] = np.roll(slide[i : j + 1], -1)
        new[4 * g + 1], new[4 * g + 2], new[4 * g + 3] = flip, swap, slide
    return new
