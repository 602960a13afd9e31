"""Classical pixel IBVS features (docs/method.md §4.7): s = (u_1, v_1, …, u_n, v_n). Not K-invariant: valid only
when the desired image was taken with the current intrinsics. The ablation baseline."""

from __future__ import annotations

import numpy as np

from .base import FeatureSpace


class PixelSpace(FeatureSpace):
    name = "pixel"
    invariant = False
    min_points = 3

    def features(self, p: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        return p[:, :2].ravel()

    def sensitivity(self, p: np.ndarray, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        return self.features(p), np.eye(2 * len(p))
