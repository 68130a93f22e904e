"""Floquet multipliers, eigenmodes and mode sensitivities (section III, Figs. 7 to 10).

For a fixed point ``v*`` with step-map Jacobian ``A``:

* the Floquet multipliers are the eigenvalues of ``A``;
* a real mode is named by the sign of its multiplier: ``speed`` (positive: a
  monotonic return to the nominal speed, McGeer's name) or ``totter`` (negative: an
  alternation of short fast and long slow steps); a complex pair is ``oscillatory``;
* eigenvectors are scaled to unit length with a negative ``thetadot`` component
  (a perturbation that makes the walker faster), as drawn in Fig. 8;
* the *energy content* of a perturbation ``w`` is ``dE = grad E(v*) . w`` with
  ``E`` the mechanical energy of the start-of-step state;
* ``dT_norm/dE_eig = (dT/dv . w) / T* / dE`` (Fig. 9): the change of the normalized
  step time of the perturbed step per unit energy added in the mode;
* ``dE_impact/dE_eig = -(d loss/dv . w) / dE`` (Fig. 10): the change of the energy
  change at that step's heel strike per unit energy added; -1 means the impact
  removes all of it, and a mode with zero energy content (the totter mode at
  ``phibar = 0``) has neither sensitivity (``None``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a mode whose energy content is below this fraction of |grad E| |w| has none
ZERO_ENERGY = 1e-8


@dataclass(frozen=True)
class FloquetMode:
    """One eigenmode of the step-to-step map.

    Attributes
    ----------
    multiplier : complex
    eigenvector : ndarray, shape (n_v,) over the dynamic states (see :func:`dynamic_states`)
        Unit length, faster-than-nominal sign (real for real multipliers).
    name : str
        ``"speed"``, ``"totter"`` or ``"oscillatory"``.
    energy_content : float or None
        ``grad E . w`` [model energy units per unit eigenvector].
    step_time_sensitivity : float or None
        ``dT_norm/dE_eig`` [1 / model energy unit].
    impact_sensitivity : float or None
        ``dE_impact/dE_eig`` [-].
    """

    multiplier: complex
    eigenvector: np.ndarray
    name: str
    energy_content: float | None
    step_time_sensitivity: float | None
    impact_sensitivity: float | None


@dataclass(frozen=True)
class FloquetAnalysis:
    """All modes of a fixed point, largest multiplier first."""

    modes: tuple

    @property
    def multipliers(self) -> np.ndarray:
        return np.array([m.multiplier for m in self.modes])

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.multipliers)))

    @property
    def stable(self) -> bool:
        """All multipliers strictly inside the unit circle."""
        return self.spectral_radius < 1.0

    @property
    def dominant(self) -> FloquetMode:
        return self.modes[0]

    def mode(self, name: str) -> FloquetMode | None:
        return next((m for m in self.modes if m.name == name), None)


def dynamic_states(walker) -> list:
    """Indices of the states that Floquet analysis sees: all but the walker's
    ``disturbance_states`` (states that only carry the last disturbance, such as the
    seven-link walker's trailing floor offset; their rows of A are zero, so each adds
    an exact zero multiplier and nothing else)."""
    skip = set(walker.disturbance_states)
    return [i for i, name in enumerate(walker.state_names) if name not in skip]


def floquet_analysis(walker, fixed_point) -> FloquetAnalysis:
    """Floquet multipliers, named modes and their sensitivities at ``fixed_point``."""
    step = fixed_point.step
    keep = dynamic_states(walker)
    A = fixed_point.jacobian[np.ix_(keep, keep)]
    values, vectors = np.linalg.eig(A)
    grad_energy = walker.energy_gradient(fixed_point.state)[keep]
    dT = step.derivative("step_time")[0, :-1][keep]
    dloss = step.derivative("impact_energy_loss")[0, :-1][keep]
    names = [walker.state_names[i] for i in keep]
    speed_index = names.index("thetadot") if "thetadot" in names else -1
    modes = []
    for lam, w in zip(values, vectors.T):
        real = abs(lam.imag) <= 1e-12 * max(1.0, abs(lam))
        if real:
            lam = complex(lam.real, 0.0)
            w = np.real(w)
            w = w / np.linalg.norm(w)
            if speed_index >= 0 and w[speed_index] > 0:
                w = -w
            name = "speed" if lam.real >= 0 else "totter"
            energy = float(grad_energy @ w)
            if abs(energy) > ZERO_ENERGY * np.linalg.norm(grad_energy):
                t_sens = float(dT @ w) / walker.nominal_step_time / energy
                i_sens = -float(dloss @ w) / energy
            else:
                t_sens = i_sens = None
        else:
            name, energy, t_sens, i_sens = "oscillatory", None, None, None
        modes.append(FloquetMode(complex(lam), w, name, energy, t_sens, i_sens))
    modes.sort(key=lambda m: -abs(m.multiplier))
    return FloquetAnalysis(tuple(modes))
