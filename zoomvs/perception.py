"""The controller's image at each control step (DESIGN "data flow": render ─▶ p + noise, latency).

Frames come from the :class:`~zoomvs.sensing.Sensor`. Between frames the controller holds the newest
frame's features and linearization ("hold"), or predicts the image from its own commands ("predict"):

    p̂_k = p̃(k_c) + Σ_{i=k_c}^{k−1} ṗ̂_i dt,   ṗ̂_i = J_p(p̂_i, ε̂) v_i + (p̂_i − c) ζ_i,

with k_c the step the newest delivered frame was taken at, so the prediction also bridges the latency.
Points outside the image are not measured: the features are those of the visible subset, with its own
desired features (:func:`~zoomvs.spaces.subset.restrict`; the three-point space picks new references if
one of its own is lost). The depth estimator runs once per delivered frame, on the feature change
between consecutive frames of the same visible subset and the mean commanded twist and zoom rate
between them; the depths of points not seen keep their estimates. The controller's camera model K̂ (calibration)
and the encoder's reading f̂ are used throughout; only the true projection uses the true camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .depth import DepthEstimator, DepthObservation
from .errors import GeometryError, TargetLost
from .geometry import points_in_frame
from .sensing import Frame
from .spaces import FeatureSpace, Linearization, linearize
from .spaces.subset import restrict


@dataclass(slots=True)
class Observation:
    """What the camera sees at one step, and its linearization."""

    P_C: np.ndarray  #: points in the camera frame (n×3)
    p: np.ndarray  #: measured pixels p̃ (n×3): what the controller sees
    lin: object  #: Linearization at p̃
    eps_true: np.ndarray
    p_true: np.ndarray  #: true pixels p (n×3)
    f: float  #: the focal length the controller reads (encoder f̂)
    space: FeatureSpace  #: the space of the points in view (the scenario's if all are)
    s_star: np.ndarray  #: its desired features
    points: np.ndarray | None = None  #: indices of the points in view (None: all); p and lin are theirs


@dataclass(slots=True)
class FrameView:
    """The features of one delivered frame: the space and desired features of its visible points."""

    space: FeatureSpace
    s_star: np.ndarray
    points: np.ndarray | None  #: indices of the visible points (None: all)
    key: tuple[int, ...]  #: the visible points as a tuple, naming the subset
    p: np.ndarray  #: their measured pixels
    lin: Linearization

    @property
    def references(self) -> tuple[int, ...] | None:
        """The three-point references as target indices (None for other spaces)."""
        refs = getattr(self.space, "references", None)
        if refs is None or self.points is None:
            return refs
        return tuple(int(self.points[r]) for r in refs)


class Perception:
    def __init__(self, sc, estimator: DepthEstimator, s_star: np.ndarray) -> None:
        self.sc, self.estimator = sc, estimator
        self.model = sc.camera_model or sc.camera  #: K̂(f): what the controller believes the camera is
        self.sensor = sc.sensing.sensor(sc.dt)
        self.p_star = sc.desired_image()
        self.subsets: dict[tuple[int, ...], tuple[FeatureSpace, np.ndarray]] = {tuple(range(len(sc.points_W))): (sc.space, s_star)}
        self.events: list[str] = []  #: changes of the visible subset and of the references, with their times
        self.last: tuple[Frame, FrameView] | None = None  #: the newest delivered frame
        predict = sc.sensing.between_frames == "predict"
        #: k -> M_k = Σ_{i<k} ṗ̂_i dt, the predicted pixel motion since the start (predict only), kept from
        #: the newest delivered frame's step on
        self.motion = {0: np.zeros((len(sc.points_W), 2))} if predict else None

    def view(self, k: int, plant, twists: np.ndarray, f_rates: np.ndarray):
        """The controller's :class:`Observation` at step k. ``twists`` and ``f_rates`` are the camera
        twists and zoom rates of the steps before k (the run log). Raises GeometryError if a point is
        behind the camera."""
        sc = self.sc
        P_C = points_in_frame(plant.X_WC, sc.points_W)
        p_true = sc.camera.project(P_C, plant.f)
        eps_true = 1.0 / P_C[:, 2]
        f_read = self.sensor.read_focal_length(plant.f)
        frame = self.sensor.deliver(k, p_true, eps_true, f_read)
        if frame is None and self.last is None:
            raise TargetLost(f"t = {k * sc.dt:.2f} s: no frame with enough points in view yet")
        if frame is not None:
            view = self._frame_view(frame)
            self._update_depth(frame, view, twists, f_rates)
            self.last = (frame, view)
            if self.motion is not None:  # the prediction starts from this frame: older motion is not read again
                self.motion = {i: M for i, M in self.motion.items() if i >= frame.k}
        frame, view = self.last
        p, lin = view.p, view.lin
        if self.motion is not None and k > frame.k:
            motion = self.motion[k] - self.motion[frame.k]
            p = p.copy()
            p[:, :2] += motion if view.points is None else motion[view.points]
            lin = linearize(view.space, p, self.model.intrinsics(f_read), f_read)
        return Observation(P_C, p, lin, eps_true, p_true, f_read, view.space, view.s_star, view.points)

    def lost(self, k: int) -> None:
        """Step k had too few points in view to servo (the servo waits): the next frame starts afresh,
        and the prediction carries no motion over the step."""
        self.last = None
        if self.motion is not None:
            self.motion[k + 1] = self.motion.get(k, np.zeros((len(self.sc.points_W), 2)))

    def advance(self, k: int, obs, J_p: np.ndarray, twist: np.ndarray, zeta: float) -> None:
        """Integrate the predicted pixel motion of the points in view over step k (predict only):
        ṗ̂ = J_p v + d ζ."""
        if self.motion is not None:
            rate = (J_p @ twist + obs.lin.d * zeta).reshape(-1, 2) * self.sc.dt
            M = self.motion[k].copy()
            if obs.points is None:
                M += rate
            else:
                M[obs.points] += rate
            self.motion[k + 1] = M

    def _frame_view(self, frame: Frame) -> FrameView:
        """Features of a frame's visible points; raises TargetLost if too few are visible."""
        sc = self.sc
        inside = sc.camera.inside(frame.p_true)
        points = None if inside.all() else np.flatnonzero(inside)
        key = tuple(np.flatnonzero(inside).tolist())
        if key not in self.subsets:
            in_use = None if self.last is None else self.last[1].references
            try:
                space = restrict(sc.space, points, self.p_star, frame.p, in_use)
            except GeometryError as exc:
                raise TargetLost(f"t = {frame.k * sc.dt:.2f} s: {exc}") from None
            self.subsets[key] = (space, space.features(self.p_star[points], sc.desired_intrinsics()))
        space, s_star = self.subsets[key]
        p = frame.p if points is None else frame.p[points]
        view = FrameView(space, s_star, points, key, p, linearize(space, p, self.model.intrinsics(frame.f), frame.f))
        if self.last is None or key != self.last[1].key:
            seen = "all points" if points is None else f"points {', '.join(str(i + 1) for i in points)}"
            refs = view.references
            self.events.append(f"t = {frame.k * sc.dt:.2f} s: {seen} in view"
                               + ("" if refs is None else f"; references {', '.join(str(i + 1) for i in refs)}"))
        return view

    def _update_depth(self, frame: Frame, view: FrameView, twists: np.ndarray, f_rates: np.ndarray) -> None:
        lin = view.lin
        s_tilde = view.space.error(lin.s, view.s_star)
        if self.last is None or self.last[1].key != view.key:  # a new subset: no feature change to read
            self.estimator.update(DepthObservation(s_tilde, frame.eps_true, ds_dp=lin.ds_dp))
            return
        before, view_before = self.last
        lin_before = view_before.lin
        span = slice(before.k, frame.k)
        dt = (frame.k - before.k) * self.sc.dt
        v, f_rate = twists[span].mean(axis=0), f_rates[span].mean()
        W = lin_before.regressor(v[:3])
        if view.points is not None:  # columns of the points not seen are zero: their depths keep their estimates
            W_all = np.zeros((len(W), len(frame.eps_true)))
            W_all[:, view.points] = W
            W = W_all
        self.estimator.update(DepthObservation(
            s_tilde, frame.eps_true, view.space.error(lin.s, lin_before.s) / dt, W,
            lin_before.J_R @ v[3:] + lin_before.s_f * f_rate, dt, lin.ds_dp))
