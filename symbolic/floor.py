"""Random floors: the floor disturbance model shared by every walker.

The disturbance of a step is the floor height ``h`` of its landing foot below the
stance foot (positive = step-down).  Two readings of the paper's "Gaussian floor
height distribution" (section V-E) are offered:

* ``"differences"`` (default): the height difference met at each step is
  Gaussian, ``h_k = sigma z_k``; this is the input of the step-to-step system,
  so it matches the GSN's white-noise interpretation;
* ``"levels"``: the floor *level* under footstep ``k`` is Gaussian,
  ``y_k = sigma z_k`` (with the starting foot at level 0), and the walker meets
  the differences ``h_k = y_{k-1} - y_k``, whose standard deviation is
  ``sqrt(2) sigma``.

In both, the disturbance size is ``2 sigma``: 95 % of the values lie within
``+-2 sigma``.  Each trial's normal sequence depends only on ``(seed, trial)``.
"""

from __future__ import annotations

import numpy as np

FLOOR_KINDS = ("differences", "levels")


def floor_normals(seed: int, trials: int, steps: int) -> np.ndarray:
    """Standard normal sequences, shape (trials, steps); row i depends only on (seed, i)."""
    return np.array(
        [np.random.default_rng(np.random.SeedSequence([seed, i])).standard_normal(steps) for i in range(trials)]
    )


def check_floor_kind(kind: str) -> str:
    """``kind`` if it is one of :data:`FLOOR_KINDS`, else a ValueError that names it."""
    if kind not in FLOOR_KINDS:
        raise ValueError(f"unknown floor kind {kind!r}; choose from {', '.join(FLOOR_KINDS)}")
    return kind


def floor_heights(normals: np.ndarray, sigma: float, kind: str = "differences") -> np.ndarray:
    """Per-step floor height differences (positive = step-down) for ``sigma`` [any length unit]."""
    check_floor_kind(kind)
    if kind == "differences":
        return sigma * normals
    levels = sigma * normals
    previous = np.concatenate([np.zeros(levels.shape[:-1] + (1,)), levels[..., :-1]], axis=-1)
    return previous - levels
