"""The servo's image at each control step (docs/method.md §12: frames ─▶ features, depth estimate).

Frames (:class:`~zoomvs.sensing.Frame`) arrive at the camera's rate, possibly late. Between frames the
servo holds the newest frame's features and linearization ("hold"), or predicts the image from what the
camera did ("predict"):

    p̂_k = p̃(k_c) + Σ_{i=k_c}^{k−1} ṗ̂_i dt,   ṗ̂_i = J_p(p̂_i, ε̂) v_i + (p̂_i − c) ζ_i,

with k_c the step the newest delivered frame was taken at, so the prediction also bridges the latency.
Points not seen (NaN rows) are not measured: the features are those of the visible subset, with its own
desired features (:func:`~zoomvs.spaces.subset.restrict`; the three-point space picks new references if
one of its own is lost). The depth estimator runs once per delivered frame, on the feature change
between consecutive frames of the same visible subset and the mean camera twist and zoom rate between
them; the depths of points not seen keep their estimates. The servo's camera model K̂ (calibration) and
the encoder's readings f̂ are used throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import ZoomCamera
from .depth import DepthEstimator, DepthObservation
from .errors import GeometryError, TargetLost
from .jit import njit
from .sensing import Frame
from .spaces import FeatureSpace, Linearization, linearize
from .spaces.base import depth_regressor, depth_regressor_reference
from .spaces.subset import restrict


@dataclass(slots=True)
class Observation:
    """What the servo sees at one step, and its linearization."""

    p: np.ndarray  #: the servo's pixels (n×3 of the points in view): measured p̃, or predicted between frames
    lin: Linearization  #: at p
    f: float  #: the focal length the servo reads (encoder f̂)
    space: FeatureSpace  #: the space of the points in view (the servo's if all are)
    s_star: np.ndarray  #: its desired features
    s_tilde: np.ndarray  #: s − s* (the space's error, angles wrapped)
    points: np.ndarray | None = None  #: indices of the points in view (None: all); p and lin are theirs


@dataclass(slots=True)
class FrameView:
    """One delivered frame: the step it was taken at, its visible subset and what the servo sees in it (the
    :class:`Observation` of its measured pixels, read with the encoder's reading then: its f)."""

    k: int  #: the control step the frame was taken at
    eps_true: np.ndarray | None
    key: tuple[int, ...]  #: the visible points as a tuple, naming the subset
    obs: Observation  #: its pixels' features (space and desired features of its visible points), linearization

    @property
    def references(self) -> tuple[int, ...] | None:
        """The three-point references as target indices (None for other spaces)."""
        refs = getattr(self.obs.space, "references", None)
        if refs is None or self.obs.points is None:
            return refs
        return tuple(int(self.obs.points[r]) for r in refs)


@njit(cache=True)
def seen_rows(p: np.ndarray) -> np.ndarray:
    """The indices of the rows of the pixels p (n×2 or n×3) whose u and v are numbers (not NaN): the
    points seen; np.flatnonzero(~np.isnan(p[:, :2]).any(axis=1)) in one compiled pass."""
    seen, count = np.empty(len(p), dtype=np.int64), 0
    for i in range(len(p)):
        if not (np.isnan(p[i, 0]) or np.isnan(p[i, 1])):
            seen[count] = i
            count += 1
    return seen[:count]


def seen_rows_reference(p: np.ndarray) -> np.ndarray:
    """The plain form of :func:`seen_rows`."""
    return np.flatnonzero(~np.isnan(p[:, :2]).any(axis=1))


def homogeneous(p: np.ndarray) -> np.ndarray:
    """Pixels (n×2 or n×3) as homogeneous rows (u, v, 1), as floats."""
    p = np.asarray(p, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        return p
    rows = np.empty((len(p), 3))  # np.hstack's (and np.ones's) work without their Python-level calls
    rows[:, :2] = p
    rows[:, 2] = 1.0
    return rows


@njit(cache=True)
def _motion_model(D: np.ndarray, J_1: np.ndarray, J_R: np.ndarray, s_f: np.ndarray, v: np.ndarray,
                  f_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(W(v), J_R ω + s_f ḟ) of a linearization (D, J_1, J_R, s_f) for the twist v = (v, ω) and the zoom rate
    ḟ: the regressor of the depths (:func:`~zoomvs.spaces.base.depth_regressor`) and the feature rate
    that does not depend on them, in one compiled call."""
    known = np.empty(len(s_f))
    for a in range(len(s_f)):
        known[a] = J_R[a, 0] * v[3] + J_R[a, 1] * v[4] + J_R[a, 2] * v[5] + s_f[a] * f_rate
    return depth_regressor(D, J_1, v[:3]), known


def _motion_model_reference(D: np.ndarray, J_1: np.ndarray, J_R: np.ndarray, s_f: np.ndarray, v: np.ndarray,
                            f_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`_motion_model`."""
    return depth_regressor_reference(D, J_1, v[:3]), J_R.dot(v[3:]) + s_f * f_rate


@njit(cache=True)
def _frame_rows(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, seen): the pixels p (n×2 or n×3) as homogeneous rows (u, v, 1) (an n×3 p's rows as they are) and
    :func:`seen_rows` of p, in one compiled call."""
    rows = np.empty((p.shape[0], 3))
    for i in range(p.shape[0]):
        rows[i, 0], rows[i, 1] = p[i, 0], p[i, 1]
        rows[i, 2] = 1.0 if p.shape[1] == 2 else p[i, 2]
    return rows, seen_rows(p)


def _frame_rows_reference(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`_frame_rows`."""
    return homogeneous(p).copy(), seen_rows_reference(p)


class Perception:
    """Frames to features for the servo: visible subsets, hold or predict between frames, and the depth
    estimator's update at each delivered frame."""

    def __init__(self, space: FeatureSpace, p_star: np.ndarray, K_star: np.ndarray, model: ZoomCamera,
                 estimator: DepthEstimator, dt: float, predict: bool = False) -> None:
        n = len(p_star)
        self.model, self.estimator, self.dt = model, estimator, dt  #: model: K̂(f), what the servo believes the camera is
        self.p_star, self.K_star = p_star, K_star  #: the desired image (n×3) and K̂(f̂*) it was taken with
        self.every_point = tuple(range(n))  #: the key of the full set of points
        self.subsets: dict[tuple[int, ...], tuple[FeatureSpace, np.ndarray]] = {
            self.every_point: (space, space.features(p_star, K_star))}
        self.events: list[str] = []  #: changes of the visible subset and of the references, with their times
        self.last: FrameView | None = None  #: the newest delivered frame
        #: k -> M_k = Σ_{i<k} ṗ̂_i dt, the predicted pixel motion since the start (predict only), kept from
        #: the newest delivered frame's step on
        self.motion = {0: np.zeros((n, 2))} if predict else None
        self._K: tuple[float, np.ndarray] | None = None  # (f̂, K̂(f̂)) of the latest reading

    @property
    def s_star(self) -> np.ndarray:
        """The desired features of every point."""
        return self.subsets[self.every_point][1]

    def view(self, k: int, frame: Frame | None, f_read: float, twists: np.ndarray, f_rates: np.ndarray) -> Observation:
        """The servo's :class:`Observation` at step k, given the frame delivered at k (None: none) and
        the encoder's reading now. ``twists`` and ``f_rates`` are the camera twists and zoom rates of the
        steps before k. Raises TargetLost if too few points are in view."""
        if frame is None and self.last is None:
            raise TargetLost(f"t = {k * self.dt:.2f} s: no frame with enough points in view yet")
        if frame is not None:
            delivered = self._frame_view(frame, k if frame.k is None else frame.k)
            self._update_depth(delivered, twists, f_rates)
            self.last = delivered
            if self.motion is not None:  # the prediction starts from this frame: older motion is not read again
                self.motion = {i: M for i, M in self.motion.items() if i >= delivered.k}
        view = self.last
        assert view is not None  # a frame was delivered now or at an earlier step (checked above)
        seen = view.obs
        if self.motion is not None and k > view.k:
            motion = self.motion[k] - self.motion[view.k]
            p = seen.p.copy()
            p[:, :2] += motion if seen.points is None else motion[seen.points]
            lin = linearize(seen.space, p, self._intrinsics(f_read), f_read)
            return Observation(p=p, lin=lin, f=f_read, space=seen.space, s_star=seen.s_star,
                               s_tilde=seen.space.error(lin.s, seen.s_star), points=seen.points)
        if f_read != seen.f:  # the frame's features, read with the encoder's reading now
            return Observation(p=seen.p, lin=seen.lin, f=f_read, space=seen.space, s_star=seen.s_star,
                               s_tilde=seen.s_tilde, points=seen.points)
        return seen

    def lost(self, k: int) -> None:
        """Step k had too few points in view to servo (the servo waits): the next frame starts afresh,
        and the prediction carries no motion over the step."""
        self.last = None
        if self.motion is not None:
            self.motion[k + 1] = self.motion.get(k, np.zeros((len(self.p_star), 2)))

    def advance(self, k: int, obs: Observation, J_p: np.ndarray, twist: np.ndarray, zeta: float) -> None:
        """Integrate the predicted pixel motion of the points in view over step k (predict only):
        ṗ̂ = J_p v + d ζ."""
        if self.motion is not None:
            rate = (J_p.dot(twist) + obs.lin.d * zeta).reshape(-1, 2) * self.dt
            M = self.motion[k].copy()
            if obs.points is None:
                M += rate
            else:
                M[obs.points] += rate
            self.motion[k + 1] = M

    def _intrinsics(self, f: float) -> np.ndarray:
        """K̂(f̂), computed again only when the reading changes (a lens at rest reads the same f̂); the
        linearizations that share it only read it."""
        if self._K is None or self._K[0] != f:
            self._K = (f, self.model.intrinsics(f))
        return self._K[1]

    def _frame_view(self, frame: Frame, k: int) -> FrameView:
        """Features of a frame's visible points; raises TargetLost if too few are visible."""
        p_all = np.asarray(frame.p, dtype=float)
        if p_all.ndim != 2 or p_all.shape[0] != len(self.p_star) or p_all.shape[1] not in (2, 3):
            raise ValueError(f"frame: pixels of shape {np.shape(frame.p)}; expected ({len(self.p_star)}, 2), a row per "
                             f"target point (NaN: not seen)")
        p_all, seen = _frame_rows(p_all)
        points = None if len(seen) == len(p_all) else seen
        key = self.every_point if points is None else tuple(points.tolist())
        if key not in self.subsets:  # a subset: the full set of points is always there
            assert points is not None
            in_use = None if self.last is None else self.last.references
            try:
                space = restrict(self.subsets[self.every_point][0], points, self.p_star, p_all, in_use)
            except GeometryError as exc:
                raise TargetLost(f"t = {k * self.dt:.2f} s: {exc}") from None
            self.subsets[key] = (space, space.features(self.p_star[points], self.K_star))
        space, s_star = self.subsets[key]
        p = p_all if points is None else p_all[points]
        lin = linearize(space, p, self._intrinsics(frame.f), frame.f)
        obs = Observation(p=p, lin=lin, f=frame.f, space=space, s_star=s_star, s_tilde=space.error(lin.s, s_star),
                          points=points)
        view = FrameView(k=k, eps_true=frame.eps_true, key=key, obs=obs)
        if self.last is None or key != self.last.key:
            seen = "all points" if points is None else f"points {', '.join(str(i + 1) for i in points)}"
            refs = view.references
            self.events.append(f"t = {k * self.dt:.2f} s: {seen} in view"
                               + ("" if refs is None else f"; references {', '.join(str(i + 1) for i in refs)}"))
        return view

    def _update_depth(self, view: FrameView, twists: np.ndarray, f_rates: np.ndarray) -> None:
        lin, s_tilde = view.obs.lin, view.obs.s_tilde
        before = self.last
        if before is None or before.key != view.key:  # a new subset: no feature change to read
            self.estimator.update(DepthObservation(s_tilde=s_tilde, eps_true=view.eps_true, ds_dp=lin.ds_dp))
            return
        frames = view.k - before.k
        dt = frames * self.dt
        if frames == 1:  # the twist and zoom rate of the step between the frames
            v, f_rate = twists[before.k], f_rates[before.k]
        else:  # their means over the frames (np.mean's sum and division, without its overhead)
            span = slice(before.k, view.k)
            v, f_rate = np.add.reduce(twists[span]) / frames, np.add.reduce(f_rates[span]) / frames
        model = before.obs.lin
        W, known_rate = _motion_model(model.ds_dp, model.J_1, model.J_R, model.s_f, v, f_rate)
        points = view.obs.points
        if points is not None:  # columns of the points not seen are zero: their depths keep their estimates
            W_all = np.zeros((len(W), len(self.p_star)))
            W_all[:, points] = W
            W = W_all
        self.estimator.update(DepthObservation(
            s_tilde=s_tilde, eps_true=view.eps_true, s_rate=view.obs.space.error(lin.s, model.s) / dt, regressor=W,
            known_rate=known_rate, dt=dt, ds_dp=lin.ds_dp))
