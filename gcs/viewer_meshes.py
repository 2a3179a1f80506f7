"""The viewer's geometry, vectorised over objects: every drone, track or ellipse of a kind in one mesh or line set.

Points are in the scene's units (km); meshes are (V, 3) vertices and (F, 3) faces, line sets
(K, n, 2, 2) segments (``lift`` puts them at a height as the (2K, 3) points meshcat draws).
"""

from __future__ import annotations

import math

import numpy as np


def _icosphere() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array(
        [
            (-1, t, 0),
            (1, t, 0),
            (-1, -t, 0),
            (1, -t, 0),
            (0, -1, t),
            (0, 1, t),
            (0, -1, -t),
            (0, 1, -t),
            (t, 0, -1),
            (t, 0, 1),
            (-t, 0, -1),
            (-t, 0, 1),
        ],
        dtype=float,
    )
    f = np.array(
        [
            (0, 11, 5),
            (0, 5, 1),
            (0, 1, 7),
            (0, 7, 10),
            (0, 10, 11),
            (1, 5, 9),
            (5, 11, 4),
            (11, 10, 2),
            (10, 7, 6),
            (7, 1, 8),
            (3, 9, 4),
            (3, 4, 2),
            (3, 2, 6),
            (3, 6, 8),
            (3, 8, 9),
            (4, 9, 5),
            (2, 4, 11),
            (6, 2, 10),
            (8, 6, 7),
            (9, 8, 1),
        ]
    )
    # one subdivision: 42 vertices, 80 faces, round enough at a few pixels
    edges: dict[tuple[int, int], int] = {}
    verts = list(v / np.linalg.norm(v, axis=1, keepdims=True))

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in edges:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            edges[key] = len(verts) - 1
        return edges[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    return np.array(verts), np.array(faces)


SPHERE_V, SPHERE_F = _icosphere()
# an arrowhead in the xy plane pointing along +x, unit length: nose, left wing, notch, right wing
ARROW_V = np.array([(1.0, 0.0), (-0.7, 0.65), (-0.35, 0.0), (-0.7, -0.65)])
ARROW_F = np.array([(0, 1, 2), (0, 2, 3)])


def instances(template_v: np.ndarray, template_f: np.ndarray, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copies of a (V, 3) template at (K, 3) centres: (K*V, 3) vertices and (K*F, 3) faces."""
    k, nv = centers.shape[0], template_v.shape[0]
    verts = (template_v[None, :, :] + centers[:, None, :]).reshape(-1, 3)
    faces = (template_f[None, :, :] + (np.arange(k) * nv)[:, None, None]).reshape(-1, 3)
    return verts, faces


def arrow_mesh(pos: np.ndarray, heading: np.ndarray, size: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """(N*4, 3) vertices and (N*2, 3) faces of arrowheads of length ``2*size`` along each heading."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    x = ARROW_V[None, :, 0] * size
    y = ARROW_V[None, :, 1] * size
    vx = pos[:, 0:1] + c * x - s * y
    vy = pos[:, 1:2] + s * x + c * y
    verts = np.stack((vx, vy, np.full_like(vx, z)), axis=2).reshape(-1, 3)
    faces = (ARROW_F[None, :, :] + (np.arange(pos.shape[0]) * 4)[:, None, None]).reshape(-1, 3)
    return verts, faces


def ellipse_segments(center: np.ndarray, cov: np.ndarray, scale: float, n: int = 32) -> np.ndarray:
    """(M, n, 2, 2) line segments of the ``scale``-sigma ellipses of (M, 2, 2) covariances."""
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    lam, vec = np.linalg.eigh(cov)
    lam = np.sqrt(np.clip(lam, 0.0, None)) * scale  # (M, 2) semi-axes
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    unit = np.stack((np.cos(a), np.sin(a)), axis=1)  # (n+1, 2)
    pts = center[:, None, :] + np.einsum("mij,mj,kj->mki", vec, lam, unit)  # (M, n+1, 2)
    return np.stack((pts[:, :-1], pts[:, 1:]), axis=2)


def circle_segments(center: np.ndarray, radius: float, n: int = 24) -> np.ndarray:
    """(K, n, 2, 2) segments of circles of one radius around (K, 2) centres."""
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    ring = radius * np.stack((np.cos(a), np.sin(a)), axis=1)
    pts = center[:, None, :] + ring[None, :, :]
    return np.stack((pts[:, :-1], pts[:, 1:]), axis=2)


def fan_mesh(radius: float, a0: float, a1: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat sector (apex at the origin) from angle a0 to a1."""
    a = np.linspace(a0, a1, n + 1)
    verts = np.vstack(([0.0, 0.0, 0.0], np.stack((radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)), 1)))
    faces = np.stack((np.zeros(n, dtype=int), np.arange(1, n + 1), np.arange(2, n + 2)), axis=1)
    return verts, faces


def lift(seg2: np.ndarray, z: float) -> np.ndarray:
    """(..., 2) points to (K, 3) at height z."""
    flat = seg2.reshape(-1, 2)
    return np.column_stack((flat, np.full(flat.shape[0], z)))
