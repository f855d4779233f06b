"""Convex polygons for prismatic parts and their holes (twin-physics section 8).

A part's section is a convex polygon given by its vertices in the part frame,
counter-clockwise, around the part's axis (where the three-finger gripper
centres it). Everything a sensor or the outcome rule needs follows from the
vertices: the support function along a direction (how far the part reaches
towards a beam), its edges' outward normals and distances from the axis (a
hole's walls; the sniffer's level set), its edges moved out or in by a
distance (a hole grown by half the clearance, a chamfer's thinner tip section,
the mitred polygon whose every edge moved by that distance), and its
rotational symmetry (a square's angle is known modulo 90 deg).

Arrays are (..., V, 2) vertices, mm; angles rad. Nothing here reads a truth.
"""

from __future__ import annotations

import numpy as np

#: two vertices closer than this are the same vertex, mm; a turn smaller than this is straight, mm^2
TOL_MM = 1e-6


def validate_vertices(vertices) -> np.ndarray:
    """(V, 2) float vertices of a convex, counter-clockwise polygon around the
    origin, or ValueError naming what is wrong (the first problem found)."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError("vertices must be a list of [x, y] pairs")
    if len(v) < 3:
        raise ValueError(f"a polygon needs at least 3 vertices, got {len(v)}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite numbers")
    nxt = np.roll(v, -1, axis=0)
    edge = nxt - v
    short = np.flatnonzero(np.linalg.norm(edge, axis=1) < TOL_MM)
    if short.size:
        i = int(short[0])
        raise ValueError(f"vertices {i} and {(i + 1) % len(v)} coincide: the polygon is degenerate")
    area = 0.5 * float(np.sum(v[:, 0] * nxt[:, 1] - nxt[:, 0] * v[:, 1]))
    if abs(area) < TOL_MM:
        raise ValueError("the polygon has no area: it is degenerate")
    if area < 0:
        raise ValueError("the vertices run clockwise: list them counter-clockwise")
    turn = edge[:, 0] * np.roll(edge, -1, axis=0)[:, 1] - edge[:, 1] * np.roll(edge, -1, axis=0)[:, 0]
    bad = np.flatnonzero(turn <= TOL_MM * np.linalg.norm(edge, axis=1))
    if bad.size:
        i = (int(bad[0]) + 1) % len(v)
        what = "concave" if turn[bad[0]] < 0 else "straight (three vertices in a line)"
        raise ValueError(f"the polygon is {what} at vertex {i} ({v[i, 0]:g}, {v[i, 1]:g}): it must be convex")
    # a convex polygon whose turns are all left winds once: its angles sum to 2 pi
    ang = np.arctan2(turn, np.sum(edge * np.roll(edge, -1, axis=0), axis=1))
    if abs(float(np.sum(ang)) - 2 * np.pi) > 1e-6:
        raise ValueError("the polygon crosses itself: it must be convex and simple")
    if np.any(edge_offsets(v) <= TOL_MM):
        raise ValueError("the part's axis (the origin of its vertices) must lie inside the polygon")
    return v


def edge_normals(v: np.ndarray) -> np.ndarray:
    """(..., E, 2) outward unit normals of edges v_e -> v_(e+1) (counter-clockwise)."""
    edge = np.roll(v, -1, axis=-2) - v
    n = np.stack([edge[..., 1], -edge[..., 0]], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def edge_offsets(v: np.ndarray) -> np.ndarray:
    """(..., E) each edge line's distance from the origin (its support along its normal), mm."""
    return np.sum(edge_normals(v) * v, axis=-1)


def miters(v: np.ndarray) -> np.ndarray:
    """(..., V, 2): vertex i moves by t * miters[i] when every edge moves out by t."""
    n = edge_normals(v)
    prev = np.roll(n, 1, axis=-2)  # the edge ending at vertex i
    return (prev + n) / (1.0 + np.sum(prev * n, axis=-1, keepdims=True))


def moved(v: np.ndarray, t) -> np.ndarray:
    """The polygon with every edge moved outward by t (inward for t < 0), mitred."""
    return v + np.asarray(t, dtype=float)[..., None, None] * miters(v)


def centroid(v: np.ndarray) -> np.ndarray:
    """(2,) the polygon's area centroid, mm."""
    nxt = np.roll(v, -1, axis=0)
    cross = v[:, 0] * nxt[:, 1] - nxt[:, 0] * v[:, 1]
    return np.sum((v + nxt) * cross[:, None], axis=0) / (3.0 * np.sum(cross))


def inradius(v: np.ndarray) -> float:
    """The smallest edge distance from the origin: the deepest inward move that leaves a polygon."""
    return float(np.min(edge_offsets(v)))


def rotate(v: np.ndarray, phi) -> np.ndarray:
    """Vertices (V, 2) or (..., V, 2) turned by phi (...,) rad about the origin: (..., V, 2)."""
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi)[..., None], np.sin(phi)[..., None]
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def support(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """max_i v_i . n: how far the polygon reaches along unit direction n.
    v (..., V, 2), n (..., 2) broadcast over the leading axes."""
    return np.max(v[..., 0] * n[..., None, 0] + v[..., 1] * n[..., None, 1], axis=-1)


def symmetry_order(v: np.ndarray, tol: float = 1e-6) -> int:
    """The largest k for which turning the polygon by 2 pi / k maps it onto itself."""
    nv = len(v)
    for k in range(nv, 1, -1):
        if nv % k:
            continue
        w = rotate(v, np.asarray(2 * np.pi / k))
        d = np.linalg.norm(w[:, None, :] - v[None, :, :], axis=-1)
        if np.all(d.min(axis=1) < tol):
            return k
    return 1


def wrap_symmetric(phi, order: int):
    """phi wrapped to (-pi / order, pi / order]: the least turn that matches a shape of that symmetry."""
    period = 2 * np.pi / order
    return phi - period * np.round(np.asarray(phi) / period)


def square(side: float) -> np.ndarray:
    """A square of `side` around the origin, edges along the axes, counter-clockwise."""
    h = 0.5 * side
    return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
