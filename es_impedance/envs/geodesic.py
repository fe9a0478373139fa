"""Obstacle-aware (geodesic) distance to the goal in a plane with axis-aligned box walls.

The block's configuration space is the plane of its centre; a wall with centre c and
half-size h is the open box |p - c| < h + b (componentwise) for a block of half-size b.
The shortest path from p to the goal g that stays out of every such box is a polyline
whose inner vertices are box corners, so

    dist(p) = min over corners v visible from p (and g itself) of |p - v| + D(v)

where D(v) is the shortest corner-to-goal distance over the visibility graph (Dijkstra on
the corners, computed once) and "visible" means the segment does not enter the open
interior of any box. A point inside a box (a contact pressed a little into the wall) is
first moved to the nearest face of the box that lies outside all boxes, and that move is
added. Distances in m.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["GeodesicDistance"]

_GRAZE = 1e-9  # segments that only touch a box's boundary are visible


class GeodesicDistance:
    """dist(p): the length (m) of the shortest path from p to ``goal`` around ``boxes``.

    Args:
        goal: (2,) goal point (m); it may lie on a box boundary, not inside one.
        boxes: (B, 2, 2) array of (low corner, high corner) per box (m), low < high.
    """

    def __init__(self, goal, boxes) -> None:
        goal = np.asarray(goal, dtype=np.float64)
        boxes = np.asarray(boxes, dtype=np.float64)
        if goal.shape != (2,) or not np.isfinite(goal).all():
            raise InvalidInputError(f"goal: expected a finite (2,) point, got {goal!r}")
        if boxes.ndim != 3 or boxes.shape[1:] != (2, 2) or not np.isfinite(boxes).all():
            raise InvalidInputError(f"boxes: expected a finite (B, 2, 2) array of (low, high) corners, got shape {boxes.shape}")
        if not (boxes[:, 0] < boxes[:, 1]).all():
            raise InvalidInputError("boxes: every low corner must be below its high corner on both axes")
        self.goal, self.boxes = goal, boxes
        if self._inside(goal[None])[0].any():
            raise InvalidInputError(f"goal {goal.tolist()} lies inside a box")
        lo, hi = boxes[:, 0], boxes[:, 1]
        corners = np.concatenate([lo, hi, np.c_[lo[:, 0], hi[:, 1]], np.c_[hi[:, 0], lo[:, 1]]])
        corners = corners[~self._inside(corners).any(axis=1)]
        self.vertices = np.concatenate([goal[None], corners])
        self.vertex_distance = self._dijkstra()

    # ------------------------------------------------------------------ geometry
    def _inside(self, p: np.ndarray) -> np.ndarray:
        """(N, B) bool: p strictly inside box b."""
        lo, hi = self.boxes[:, 0], self.boxes[:, 1]
        q = p[:, None, :]
        return ((q > lo + _GRAZE) & (q < hi - _GRAZE)).all(axis=2)

    def _visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N, V) bool: segment a[n] -> b[v] enters no box's open interior (a (N, 2), b (V, 2)).

        Separating axes of a segment and a box: x, y and the segment's normal n. The
        segment misses the open box when its x- or y-extent ends at or before the box's,
        or when the box's projection on n lies on one side of the segment's: |(c - a) . n|
        >= hx |n_x| + hy |n_y| (c, h the box's centre and half-sizes); all within _GRAZE,
        so a segment along a face or through a corner is visible."""
        ax, ay = a[:, 0:1], a[:, 1:2]                         # (N, 1)
        bx, by = b[None, :, 0], b[None, :, 1]                 # (1, V)
        nx, ny = ay - by, bx - ax                             # (N, V) normal (unnormalised)
        norm = np.hypot(nx, ny)
        x_lo, x_hi = np.minimum(ax, bx), np.maximum(ax, bx)
        y_lo, y_hi = np.minimum(ay, by), np.maximum(ay, by)
        visible = np.ones(nx.shape, dtype=bool)
        for (lo_x, lo_y), (hi_x, hi_y) in self.boxes:
            cx, cy, hx, hy = 0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y), 0.5 * (hi_x - lo_x), 0.5 * (hi_y - lo_y)
            apart = (x_hi <= lo_x + _GRAZE) | (x_lo >= hi_x - _GRAZE) | (y_hi <= lo_y + _GRAZE) | (y_lo >= hi_y - _GRAZE)
            apart |= np.abs((cx - ax) * nx + (cy - ay) * ny) >= hx * np.abs(nx) + hy * np.abs(ny) - _GRAZE * norm
            visible &= apart
        return visible

    def _dijkstra(self) -> np.ndarray:
        V = self.vertices
        vis = self._visible(V, V)
        w = np.where(vis, np.linalg.norm(V[:, None] - V[None], axis=2), np.inf)
        dist = np.full(len(V), np.inf)
        dist[0] = 0.0
        done = np.zeros(len(V), dtype=bool)
        for _ in range(len(V)):
            k = int(np.argmin(np.where(done, np.inf, dist)))
            if not np.isfinite(dist[k]):
                break
            done[k] = True
            dist = np.minimum(dist, dist[k] + w[k])
        return dist

    def _outside(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p moved onto the nearest free face of a box it is inside, and the move's length."""
        q, moved = p.copy(), np.zeros(len(p))
        for _ in range(len(self.boxes)):
            inside = self._inside(q)
            rows = np.flatnonzero(inside.any(axis=1))
            if rows.size == 0:
                break
            b = inside[rows].argmax(axis=1)
            lo, hi = self.boxes[b, 0], self.boxes[b, 1]
            x = q[rows]
            cand = np.stack([np.c_[lo[:, 0], x[:, 1]], np.c_[hi[:, 0], x[:, 1]],
                             np.c_[x[:, 0], lo[:, 1]], np.c_[x[:, 0], hi[:, 1]]], axis=1)  # (n, 4, 2)
            gap = np.linalg.norm(cand - x[:, None], axis=2)
            free = ~self._inside(cand.reshape(-1, 2)).any(axis=1).reshape(-1, 4)
            gap_pick = np.where(free, gap, np.inf)
            gap_pick = np.where(free.any(axis=1, keepdims=True), gap_pick, gap)
            k = gap_pick.argmin(axis=1)
            q[rows] = cand[np.arange(len(rows)), k]
            moved[rows] += gap[np.arange(len(rows)), k]
        return q, moved

    # ------------------------------------------------------------------ query
    def __call__(self, points) -> np.ndarray:
        """Geodesic distance (m) of points (..., 2) to the goal; shape (...)."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise InvalidInputError(f"points: expected shape (..., 2), got {p.shape}")
        flat = p.reshape(-1, 2)
        q, moved = self._outside(flat)
        vis = self._visible(q, self.vertices)
        through = np.linalg.norm(q[:, None] - self.vertices[None], axis=2) + self.vertex_distance
        return (np.where(vis, through, np.inf).min(axis=1) + moved).reshape(p.shape[:-1])
