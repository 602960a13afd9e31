"""The controller's image at each control step (DESIGN "data flow": render ─▶ p + noise, latency).

Frames come from the :class:`~zoomvs.sensing.Sensor`. Between frames the controller holds the newest
frame's features and linearization ("hold"), or predicts the image from its own commands ("predict"):

    p̂_k = p̃(k_c) + Σ_{i=k_c}^{k−1} ṗ̂_i dt,   ṗ̂_i = J_p(p̂_i, ε̂) v_i + (p̂_i − c) ζ_i,

with k_c the step the newest delivered frame was taken at, so the prediction also bridges the latency.
The depth estimator runs once per delivered frame, on the feature change between consecutive frames
and the mean commanded twist and zoom rate between them. The controller's camera model K̂ (calibration)
and the encoder's reading f̂ are used throughout; only the true projection uses the true camera.
"""

from __future__ import annotations

import numpy as np

from .depth import DepthEstimator, DepthObservation
from .geometry import points_in_frame
from .sensing import Frame
from .spaces import Linearization, linearize


class Perception:
    def __init__(self, sc, estimator: DepthEstimator, s_star: np.ndarray, steps: int) -> None:
        self.sc, self.space, self.estimator, self.s_star = sc, sc.space, estimator, s_star
        self.model = sc.camera_model or sc.camera  #: K̂(f): what the controller believes the camera is
        self.sensor = sc.sensing.sensor(sc.dt)
        self.last: tuple[Frame, Linearization] | None = None  #: the newest delivered frame
        predict = sc.sensing.between_frames == "predict"
        #: M_k = Σ_{i<k} ṗ̂_i dt, the predicted pixel motion since the start (predict only)
        self.motion = np.zeros((steps + 1, len(sc.points_W), 2)) if predict else None

    def view(self, k: int, plant, twists: np.ndarray, f_rates: np.ndarray):
        """The controller's :class:`~zoomvs.simulation.Observation` at step k. ``twists`` and ``f_rates``
        are the commands of the steps before k (the run log). Raises GeometryError if a point is
        behind the camera."""
        from .simulation import Observation

        sc = self.sc
        P_C = points_in_frame(plant.X_WC, sc.points_W)
        p_true = sc.camera.project(P_C, plant.f)
        eps_true = 1.0 / P_C[:, 2]
        f_read = self.sensor.read_focal_length(plant.f)
        frame = self.sensor.deliver(k, p_true, eps_true, f_read)
        if frame is not None:
            lin = linearize(self.space, frame.p, self.model.intrinsics(frame.f), frame.f)
            self._update_depth(frame, lin, twists, f_rates)
            self.last = (frame, lin)
        frame, lin = self.last
        p = frame.p
        if self.motion is not None and k > frame.k:
            p = frame.p.copy()
            p[:, :2] += self.motion[k] - self.motion[frame.k]
            lin = linearize(self.space, p, self.model.intrinsics(f_read), f_read)
        return Observation(P_C, p, lin, eps_true, p_true, f_read)

    def advance(self, k: int, J_p: np.ndarray, d: np.ndarray, twist: np.ndarray, zeta: float) -> None:
        """Integrate the predicted pixel motion over step k (predict only): ṗ̂ = J_p v + d ζ."""
        if self.motion is not None:
            rate = J_p @ twist + d * zeta
            self.motion[k + 1] = self.motion[k] + rate.reshape(-1, 2) * self.sc.dt

    def _update_depth(self, frame: Frame, lin: Linearization, twists: np.ndarray, f_rates: np.ndarray) -> None:
        s_tilde = self.space.error(lin.s, self.s_star)
        if self.last is None:
            self.estimator.update(DepthObservation(s_tilde, frame.eps_true))
            return
        before, lin_before = self.last
        span = slice(before.k, frame.k)
        dt = (frame.k - before.k) * self.sc.dt
        v, f_rate = twists[span].mean(axis=0), f_rates[span].mean()
        self.estimator.update(DepthObservation(
            s_tilde, frame.eps_true, self.space.error(lin.s, lin_before.s) / dt, lin_before.regressor(v[:3]),
            lin_before.J_R @ v[3:] + lin_before.s_f * f_rate, dt))
