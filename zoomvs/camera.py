"""Pinhole zoom camera: intrinsics K(f), projection, pixel Jacobians (SPEC §1–2).

Conventions: camera frame x right, y down, z along the optical axis; normalized point m = P_C / Z,
inverse depth ε = 1/Z, pixel point p = K m. Twists v_c = (v, ω) are expressed in the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, GeometryError


@dataclass(frozen=True)
class ZoomCamera:
    """Intrinsics of eq. (3) with a variable focal length f (m).

    K(f) = [[f ku, −f ku cot θ, u0], [0, f kv / sin θ, v0], [0, 0, 1]]; the image is ``width`` ×
    ``height`` pixels and the lens reaches f ∈ ``f_range``.
    """

    ku: float = 20000.0
    kv: float = 20000.0
    u0: float = 256.0
    v0: float = 256.0
    theta: float = np.pi / 2
    width: float = 512.0
    height: float = 512.0
    f_range: tuple[float, float] = (0.005, 0.05)

    def __post_init__(self) -> None:
        if not (self.ku > 0 and self.kv > 0):
            raise ConfigError(f"camera: ku and kv must be positive (got ku={self.ku}, kv={self.kv})")
        if not 0 < self.theta < np.pi:
            raise ConfigError(f"camera: the axis angle theta_deg must be in (0, 180)° (got {np.rad2deg(self.theta):g}°)")
        if not (self.width > 0 and self.height > 0):
            raise ConfigError(f"camera: the image_size must be positive (got {self.width:g}×{self.height:g})")
        lo, hi = self.f_range
        if not 0 < lo < hi:
            raise ConfigError(f"camera: the lens range f_range_mm must satisfy 0 < min < max (got [{lo * 1e3:g}, {hi * 1e3:g}] mm)")
        object.__setattr__(self, "_tan_theta", float(np.tan(self.theta)))
        object.__setattr__(self, "_sin_theta", float(np.sin(self.theta)))
        object.__setattr__(self, "_K", {})  # K(f) by f, for the few focal lengths in use at a time

    def check_focal_length(self, f: float, what: str = "f") -> float:
        """Return ``f`` if it lies in the lens range, else raise :class:`ConfigError`."""
        lo, hi = self.f_range
        if not lo <= f <= hi:
            raise ConfigError(f"{what} = {f * 1e3:g} mm is outside the lens range [{lo * 1e3:g}, {hi * 1e3:g}] mm")
        return f

    def intrinsics(self, f: float) -> np.ndarray:
        """K(f), 3×3 upper triangular, read-only: one array per focal length is kept (the zoom holds f
        most of the time, and the desired image has its own f)."""
        K = self._K.get(f)
        if K is None:
            fku = f * self.ku
            K = np.array(((fku, -fku / self._tan_theta, self.u0), (0.0, f * self.kv / self._sin_theta, self.v0),
                          (0.0, 0.0, 1.0)))
            K.flags.writeable = False
            if len(self._K) >= 16:
                self._K.clear()
            self._K[f] = K
        return K

    def intrinsics_rate(self) -> np.ndarray:
        """∂K/∂f (independent of f)."""
        return np.array([
            [self.ku, -self.ku / np.tan(self.theta), 0.0],
            [0.0, self.kv / np.sin(self.theta), 0.0],
            [0.0, 0.0, 0.0],
        ])

    def project(self, points_C: np.ndarray, f: float, K: np.ndarray | None = None) -> np.ndarray:
        """Homogeneous pixel points p = K P_C / Z (n×3), K = K(f) unless given; raises if a point is not
        in front of the camera."""
        Z = points_C[:, 2]
        if min(Z.tolist()) <= 1e-9:
            behind = np.flatnonzero(Z <= 1e-9)
            which = ", ".join(f"{i + 1} (Z = {Z[i]:.3g} m)" for i in behind)
            raise GeometryError(f"point{'s' if len(behind) > 1 else ''} {which} {'are' if len(behind) > 1 else 'is'} behind the camera")
        return (points_C / Z[:, None]).dot((self.intrinsics(f) if K is None else K).T)

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Boolean mask of the points with 0 ≤ u ≤ W and 0 ≤ v ≤ H (p: (..., 2) or (..., 3) pixels)."""
        u, v = p[..., 0], p[..., 1]
        return (u >= 0) & (u <= self.width) & (v >= 0) & (v <= self.height)

    def border_distance(self, p: np.ndarray) -> float:
        """δ = min over all points of min(u, v, W − u, H − v) (px); negative when a point is outside."""
        u, v = p[:, 0].tolist(), p[:, 1].tolist()
        return float(min(min(u), min(v), self.width - max(u), self.height - max(v)))


def normalized(p: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of m = K⁻¹ p for pixel points p (n×3), K upper triangular."""
    y = (p[:, 1] - K[1, 2]) / K[1, 1]
    return (p[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0], y


def interaction_matrix(x: np.ndarray, y: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """L(m, ε) of each normalized point m = (x, y, 1), stacked n×2×6 (the zero third row is dropped).

    L = [[−ε, 0, ε x, x y, −(1+x²), y], [0, −ε, ε y, 1+y², −x y, −x]].
    """
    xy, zero = x * y, 0.0 * x
    return np.array((
        (-eps, zero, eps * x, xy, -1.0 - x * x, y),
        (zero, -eps, eps * y, 1.0 + y * y, -xy, -x),
    )).transpose(2, 0, 1)


def pixel_jacobians(x: np.ndarray, y: np.ndarray, K: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """J_i = K · L(m_i, ε_i) at normalized points (x, y), stacked n×2×6: ṗ_i = J_i v_c."""
    L = interaction_matrix(x, y, eps)
    return np.array((K[0, 0] * L[:, 0] + K[0, 1] * L[:, 1], K[1, 1] * L[:, 1])).transpose(1, 0, 2)


def zoom_jacobian(x: np.ndarray, y: np.ndarray, dK_df: np.ndarray) -> np.ndarray:
    """∂p_i/∂f = (∂K/∂f) m_i at normalized points (x, y), stacked n×2."""
    return np.array((dK_df[0, 0] * x + dK_df[0, 1] * y, dK_df[1, 1] * y)).T
