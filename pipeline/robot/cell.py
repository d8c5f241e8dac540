"""The cell term: what the cell adds to the base wrench as a smooth function of the configuration.

Cables, hoses and dress packs pull on the arm with a force that the robot's
pose sets and the rigid-body model does not hold. Seen at the base, such a
pull is a wrench ``[f; p × f]`` with ``p`` a point on a link and ``f`` a
smooth function of ``p``: a smooth, 2π-periodic function of the joint
angles. `CellTerm` holds its truncated Fourier series,

    w_cell(q) = C φ(q),  φ = the products of cos q_j, sin q_j of total degree 1 … ``degree``,

with ``C`` (6, terms) in S (``docs/method.md``, "The cell term"). Degree 2
holds a spring of zero rest length from any link point of the first two
joints' links to the floor exactly (its pull and its moment are linear in
the point, whose coordinates are degree-2 products there), and any smooth
pull approximately; the constant is the sensor bias's, so φ has none.
Being bounded, the series cannot run away in a pose the fit did not see,
which a polynomial in q would.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

DEGREES = (1, 2)


def term_labels(joints: tuple[str, ...], degree: int) -> list[str]:
    """A name for each term of φ, in its order (``"cos q2"``, ``"sin 2q1"``, ``"cos q1 sin q3"``)."""
    labels = [f"{f} {j}" for j in joints for f in ("cos", "sin")]
    if degree >= 2:
        labels += [f"{f} 2{j}" for j in joints for f in ("cos", "sin")]
        labels += [f"{a} {j} {b} {k}" for j, k in combinations(joints, 2)
                   for a in ("cos", "sin") for b in ("cos", "sin")]
    return labels


def cell_basis(q: np.ndarray, degree: int = 2) -> np.ndarray:
    """φ(q): (terms, N) from joint angles (n, N), the terms of `term_labels`."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    c, s = np.cos(q), np.sin(q)
    rows = [r for j in range(q.shape[0]) for r in (c[j], s[j])]
    if degree >= 2:
        rows += [r for j in range(q.shape[0]) for r in (c[j] * c[j] - s[j] * s[j], 2.0 * s[j] * c[j])]
        rows += [a * b for j, k in combinations(range(q.shape[0]), 2)
                 for a in (c[j], s[j]) for b in (c[k], s[k])]
    return np.array(rows)


def n_terms(n_joints: int, degree: int) -> int:
    return 2 * n_joints + (2 * n_joints + 4 * n_joints * (n_joints - 1) // 2 if degree >= 2 else 0)


@dataclass(frozen=True, eq=False)
class CellTerm:
    """A fitted cell term: ``joints`` (indices into the model's joints) and ``degree`` set φ, ``coefficients``
    (6, terms) in S (N, N·m) map it to the wrench; ``fitted`` says what it was fitted on."""

    joints: tuple[int, ...]
    degree: int
    coefficients: np.ndarray
    fitted: Mapping[str, object] = field(default_factory=dict)

    def wrench(self, q: np.ndarray) -> np.ndarray:
        """The cell's wrench in S, axis-major (6, N), from every joint's angles (n_joints, N)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        return self.coefficients @ cell_basis(q[list(self.joints)], self.degree)

    def digest(self) -> str:
        h = hashlib.sha256(np.asarray(self.joints, dtype=np.int64).tobytes() + bytes([self.degree]))
        h.update(np.ascontiguousarray(self.coefficients, dtype=float).tobytes())
        return h.hexdigest()[:16]
