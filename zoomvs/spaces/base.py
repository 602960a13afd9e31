"""The contract of a feature space and the linearization every controller and estimator reads.

A space maps the pixel points p (n×3, homogeneous) to a feature vector s and gives its sensitivity
∂s/∂p (m×n×2). Everything else follows once, here, for every space: with ṗ_i = J_i v_c + (∂p_i/∂f) ḟ,

    ṡ = Σ_i ∂s/∂p_i ṗ_i = W(v) ε + J_R ω + s_f ḟ,

where W(v)[:, i] = ∂s/∂p_i · K L_t(m_i) v is linear in v and free of depth, J_R = Σ_i ∂s/∂p_i K L_R(m_i)
and s_f = Σ_i ∂s/∂p_i ∂p_i/∂f (zero in the invariant spaces). So Ĵ(ε̂) = [W-part(ε̂) | J_R].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..camera import pixel_jacobians, zoom_jacobian


class FeatureSpace(ABC):
    """Features s(p) built from one image, with their pixel sensitivity ∂s/∂p."""

    #: short name used in experiment files and reports
    name: str = ""
    #: True if s does not depend on the intrinsics K (SPEC §3)
    invariant: bool = True

    @abstractmethod
    def features(self, p: np.ndarray) -> np.ndarray:
        """s(p), shape (m,)."""

    @abstractmethod
    def sensitivity(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, ∂s/∂p) with ∂s/∂p of shape (m, n, 2), from one factorization."""

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        """s̃ = s − s* (spaces with angles wrap them)."""
        return s - s_star

    def validate(self, p: np.ndarray, image: str) -> None:
        """Raise :class:`~zoomvs.errors.GeometryError` if ``p`` is degenerate for this space."""


@dataclass(frozen=True)
class Linearization:
    """s and its first-order model at one image: ṡ = W(v) ε + J_R ω + s_f ḟ."""

    s: np.ndarray  #: features (m,)
    ds_dp: np.ndarray  #: ∂s/∂p (m, n, 2)
    translation_basis: np.ndarray  #: (m, n, 3): W(v) = translation_basis @ v
    J_R: np.ndarray  #: rotational part (m, 3)
    s_f: np.ndarray  #: ∂s/∂f (m,)

    def jacobian(self, eps: np.ndarray) -> np.ndarray:
        """Ĵ(ε) (m×6), twist order (v, ω)."""
        return np.hstack((np.einsum("mnk,n->mk", self.translation_basis, eps), self.J_R))

    def regressor(self, v: np.ndarray) -> np.ndarray:
        """W(v) (m×n): the translational feature velocity is W(v) ε."""
        return self.translation_basis @ v


def linearize(space: FeatureSpace, p: np.ndarray, K: np.ndarray, dK_df: np.ndarray) -> Linearization:
    """Evaluate s and its model at pixel points p seen with intrinsics K (zoom encoder)."""
    s, D = space.sensitivity(p)
    J_unit = pixel_jacobians(p, K, np.ones(len(p)))  # n×2×6 at unit inverse depth
    DJ = np.einsum("mnc,ncj->mnj", D, J_unit)
    s_f = np.einsum("mnc,nc->m", D, zoom_jacobian(p, K, dK_df))
    return Linearization(s=s, ds_dp=D, translation_basis=DJ[:, :, :3], J_R=DJ[:, :, 3:].sum(axis=1), s_f=s_f)
