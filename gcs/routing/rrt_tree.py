"""Search structures of :func:`gcs.routing.rrt.plan_rrt`: road buckets, trees, frontier, sampler.

:class:`_Buckets` groups road pixels in square buckets for uniform sampling and spatial
lookups; :class:`_Tree` is one RRT with its node buckets and its sampling frontier;
:func:`_free_near` / :func:`_best_free` find the nearest nodes with an on-road segment
(see :mod:`gcs.routing.rrt`).
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import numpy.typing as npt

from gcs.routing.collision import OffsetTable


class _Buckets:
    """Road pixels grouped by square bucket, for uniform sampling inside a bucket."""

    def __init__(self, mask: npt.NDArray[np.bool_], size_px: int) -> None:
        self.size = size_px
        h, w = mask.shape
        self.nbx = (w + size_px - 1) // size_px
        self.nby = (h + size_px - 1) // size_px
        ys, xs = np.nonzero(mask)
        bid = (ys // size_px) * self.nbx + xs // size_px
        order = np.argsort(bid, kind="stable")
        self.xs = xs[order].astype(np.int64)
        self.ys = ys[order].astype(np.int64)
        sb = bid[order]
        nb = self.nbx * self.nby
        self.start = np.searchsorted(sb, np.arange(nb), side="left")
        self.count = np.searchsorted(sb, np.arange(nb), side="right") - self.start
        self.start_l = self.start.tolist()
        self.count_l = self.count.tolist()
        self._near: dict[tuple[int, int], list[int]] = {}

    def of(self, x: float, y: float) -> int:
        return int(y) // self.size * self.nbx + int(x) // self.size

    def neighbours(self, b: int, r: int = 1) -> list[int]:
        key = (b, r)
        got = self._near.get(key)
        if got is not None:
            return got
        by, bx = divmod(b, self.nbx)
        out: list[int] = []
        self._near[key] = out
        for yy in range(max(0, by - r), min(self.nby, by + r + 1)):
            row = yy * self.nbx
            for xx in range(max(0, bx - r), min(self.nbx, bx + r + 1)):
                out.append(row + xx)
        return out

    def centre(self, b: int) -> tuple[float, float]:
        by, bx = divmod(b, self.nbx)
        return (bx + 0.5) * self.size, (by + 0.5) * self.size


class _Tree:
    """One RRT: nodes, parent links, node buckets and its sampling frontier."""

    def __init__(self, buckets: _Buckets, root: tuple[int, int], target: tuple[float, float],
                 max_fail: int) -> None:
        self.bk = buckets
        self.xs: list[int] = []
        self.ys: list[int] = []
        self.parent: list[int] = []
        self.X = np.zeros(1024, np.intp)  # node coordinates / costs as arrays for vector lookups
        self.Y = np.zeros(1024, np.intp)
        self.C = np.zeros(1024)
        self.nodes_in: dict[int, list[int]] = {}
        self.frontier: list[int] = []
        self.pos: dict[int, int] = {}
        self.fails: dict[int, int] = {}
        self.max_fail = max_fail
        self.target = target
        self.heap: list[tuple[float, int]] = []
        self.add(int(root[0]), int(root[1]), -1)

    def _push_frontier(self, b: int) -> None:
        if b in self.pos or b in self.nodes_in or self.bk.count_l[b] == 0:
            return
        self.pos[b] = len(self.frontier)
        self.frontier.append(b)
        self.fails[b] = 0
        cx, cy = self.bk.centre(b)
        heapq.heappush(self.heap, (math.hypot(cx - self.target[0], cy - self.target[1]), b))

    def _drop_frontier(self, b: int) -> None:
        i = self.pos.pop(b, None)
        if i is None:
            return
        last = self.frontier.pop()
        if last != b:
            self.frontier[i] = last
            self.pos[last] = i

    def add(self, x: int, y: int, parent: int) -> int:
        k = len(self.xs)
        if k == len(self.X):
            self.X = np.concatenate([self.X, np.zeros_like(self.X)])
            self.Y = np.concatenate([self.Y, np.zeros_like(self.Y)])
            self.C = np.concatenate([self.C, np.zeros_like(self.C)])
        self.xs.append(x)
        self.ys.append(y)
        self.parent.append(parent)
        self.X[k], self.Y[k] = x, y
        self.C[k] = 0.0 if parent < 0 else \
            self.C[parent] + math.hypot(x - self.xs[parent], y - self.ys[parent])
        b = self.bk.of(x, y)
        lst = self.nodes_in.get(b)
        if lst is None:
            self.nodes_in[b] = [k]
            self._drop_frontier(b)
            for nb in self.bk.neighbours(b):
                self._push_frontier(nb)
        else:
            lst.append(k)
        return k

    def fail(self, b: int) -> None:
        if b in self.pos:
            self.fails[b] += 1
            if self.fails[b] >= self.max_fail:
                self._drop_frontier(b)

    def nearest_to_target(self) -> int | None:
        while self.heap:
            _, b = self.heap[0]
            if b in self.pos:
                return b
            heapq.heappop(self.heap)
        return None

    def near(self, x: float, y: float, radius_b: int = 2) -> list[int]:
        out: list[int] = []
        for b in self.bk.neighbours(self.bk.of(x, y), radius_b):
            lst = self.nodes_in.get(b)
            if lst:
                out.extend(lst)
        return out

    def branch(self, k: int) -> list[tuple[float, float]]:
        out = []
        while k >= 0:
            out.append((self.xs[k], self.ys[k]))
            k = self.parent[k]
        return out  # node .. root


def _free_near(mask_p: npt.NDArray[np.bool_], table: OffsetTable, tree: _Tree, x: int, y: int,
               n: int, cap: float) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` nearest nodes within ``cap`` whose segment to (x, y) is on road.

    ``mask_p`` is the mask padded by ``table.r`` on every side. Returns node indices and
    their distances.
    """
    cand = tree.near(x, y)
    if not cand:
        return _EMPTY_I, _EMPTY_F
    c = np.array(cand, np.intp)
    dx = x - tree.X[c]
    dy = y - tree.Y[c]
    d2 = dx * dx + dy * dy
    if len(c) > n:
        sel = np.argpartition(d2, n)[:n]
        c, dx, dy, d2 = c[sel], dx[sel], dy[sel], d2[sel]
    keep = d2 <= cap * cap
    if not keep.all():
        c, dx, dy, d2 = c[keep], dx[keep], dy[keep], d2[keep]
        if len(c) == 0:
            return _EMPTY_I, _EMPTY_F
    free = table.free_padded(mask_p, tree.X[c], tree.Y[c], dx, dy)
    return c[free], np.sqrt(d2[free])


_EMPTY_I = np.zeros(0, np.intp)
_EMPTY_F = np.zeros(0)


def _best_free(mask_p: npt.NDArray[np.bool_], table: OffsetTable, tree: _Tree, x: int, y: int,
               n: int, cap: float) -> tuple[int, float]:
    """Among :func:`_free_near`, the node giving the least cost-to-root through it."""
    ids, d = _free_near(mask_p, table, tree, x, y, n, cap)
    if len(ids) == 0:
        return -1, math.inf
    costs = tree.C[ids] + d
    best = int(np.argmin(costs))
    return int(ids[best]), float(costs[best])


class _Sampler:
    """Pre-drawn uniform numbers from the injected generator (fast scalar access)."""

    def __init__(self, rng: np.random.Generator, chunk: int = 8192) -> None:
        self.rng, self.chunk = rng, chunk
        self.buf: list[float] = []

    def u(self) -> float:
        if not self.buf:
            self.buf = self.rng.random(self.chunk).tolist()
        return self.buf.pop()
