"""A run's definition: what it is given (:class:`Scenario`: the scene, the camera, the servo's parts, the
plant, the start and the goal), when it stops and how it is judged (:class:`Tolerances`, :data:`OUTCOMES`).
:mod:`zoomvs.config` builds one from an experiment file; the loop (:func:`~zoomvs.simulation.simulate`),
the servo (:meth:`~zoomvs.servo.Servo.from_scenario`) and the run log read it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .camera import ZoomCamera
from .control import Controller
from .depth import DepthEstimator
from .errors import ConfigError
from .geometry import points_in_frame
from .plant import Plant
from .sensing import Sensing
from .spaces import FeatureSpace
from .zoom import FixedZoom, ZoomRule

if TYPE_CHECKING:
    from .robot import Robot

MAX_STEPS = 2_000_000  #: control steps a run may take (t_max / dt): its log then needs about 2 GB

#: run outcomes; only "converged" is a success
OUTCOMES = {
    "converged": "‖s̃‖ and the servo's estimate of the remaining motion, Ĵ⁺s̃, reached their tolerances and the "
                 "true camera pose error is within tolerance",
    "pose-mismatch": "the stop test passed but the camera pose is outside tolerance along a direction the feature "
                     "Jacobian cannot see (its numerical null space): the features cannot see the remaining error",
    "target-lost": "too few target points were in view for the feature space, and the zoom could not widen the view",
    "not-settled": "under pixel noise, the steady-state pose error at the time limit is above tolerance",
    "stall": "‖s̃‖ stopped decreasing before the stop test passed, and either the estimated remaining motion "
             "Ĵ⁺s̃ did too or what is left of s̃ lies outside Ĵ's range (a false equilibrium of the servo)",
    "timeout": "the time limit was reached before the stop test passed",
    "behind-camera": "a target point went behind the camera",
    "solver-failure": "no QP solver returned a valid command",
}


@dataclass(frozen=True)
class Tolerances:
    """When a noise-free run stops and how it is judged (the stop test of :func:`~zoomvs.simulation.simulate`):

    stop when ‖s̃‖ < ``features`` **and** the servo's own estimate of the motion still to go, Δx̂ = Ĵ⁺ s̃
    (a camera twist from Ĵ = Ĵ(ε̂), the controller's Jacobian, so the same test for every plant), is below
    ``stop_fraction`` of the pose tolerance: ‖Δt̂‖ < stop_fraction · translation and ‖Δθ̂‖ < stop_fraction ·
    rotation. A feature tolerance alone is not a pose tolerance: along a weakly conditioned direction
    (translation along the optical axis in front of a nearly planar target, singular value ≈ 0.005 of Ĵ
    against ≈ 1 for the others) ‖s̃‖ = 1e-6 can still leave 0.13 mm. The fraction 0.1 leaves a factor 10
    for Ĵ's own errors (Δx̂ is first order and built on the estimated depths and K̂; at the stop of the
    shipped runs the true error is 0.8–1.9 × Δx̂) and costs about ln(10)/λ ≈ 8 s of servo where it binds;
    where it does not (Δx̂ is already that small when ‖s̃‖ < 1e-6), the run stops where it used to.

    When the stop test passes, the true pose is judged: within ``translation`` / ``rotation`` →
    converged; else ``pose-mismatch`` only if what keeps it out of tolerance lies in Ĵ's numerical null
    space (singular values below :data:`~zoomvs.simulation.NULL_SPACE_RCOND` of the largest): the features cannot see it.
    Otherwise the run was stopped too early by a wrong Ĵ and keeps servoing.

    The stall test fires when the best ‖s̃‖ has not improved by 1 % in ``stall_window`` s and either the
    best estimated remaining motion has not either, or most of s̃ (‖P s̃‖ < ½‖s̃‖, P the projector on Ĵ's
    range) is a residual no camera motion reduces: a false equilibrium, Ĵᵀs̃ ≈ 0, into which Δx̂ itself
    decays. So a pose still converging along a weak direction (‖s̃‖ hardly changes, Δx̂, which weighs
    that direction by 1/σ, does, and s̃ lies in Ĵ's range) is not a stall. Until ‖s̃‖ < ``features``,
    Δx̂ is evaluated 50 times per stall window, then at every step."""

    features: float = 1e-6  #: ‖s − s*‖ below which the run may stop
    translation: float = 1e-4  #: m, largest axis of the pose error for success
    rotation: float = 1e-4  #: rad, total rotation error for success
    stall_window: float = 5.0  #: s without a 1 % improvement of the best ‖s̃‖ and of the best ‖Δx̂‖ → stall
    steady_window: float = 5.0  #: s at the end of a run over which the steady-state pose error is an RMS
    stop_fraction: float = 0.1  #: the estimated remaining motion Δx̂ must be below this fraction of the pose tolerance


@dataclass
class Scenario:
    """Everything one run needs. ``make_estimator`` and ``make_plant`` build fresh objects per run."""

    name: str
    points_W: np.ndarray
    camera: ZoomCamera
    space: FeatureSpace
    controller: Controller
    make_estimator: Callable[[], DepthEstimator]
    make_plant: Callable[[], Plant]
    zoom: ZoomRule | FixedZoom  #: the zoom policy and its visibility margins (zoom.margins: δ_min, δ_max), the one definition of them
    X_start: np.ndarray
    f_start: float
    X_goal: np.ndarray
    f_goal: float
    dt: float = 0.01
    t_max: float = 60.0
    tolerances: Tolerances = field(default_factory=Tolerances)
    report_time: float = 22.0  #: s, the paper's stated run time: the state there is reported too
    description: str = ""
    settings: dict | None = None  #: the validated experiment configuration, if built from a file
    robot: Robot | None = None  #: the arm's Robot, None for a free camera
    estimator: str = ""  #: name of the depth estimator make_estimator builds
    sensing: Sensing = field(default_factory=Sensing)  #: what the controller measures of the image and the lens
    camera_model: ZoomCamera | None = None  #: the controller's K̂(f) if it differs from the camera (calibration error)
    f_rate_max: float = math.inf  #: the lens's zoom-rate limit |ḟ| ≤ ḟ_max (m/s)

    @property
    def steps(self) -> int:
        """Control steps up to the time limit (the first at t = 0); at most :data:`MAX_STEPS`."""
        steps = self.t_max / self.dt + 1
        if not steps <= MAX_STEPS:
            raise ConfigError(f"run.t_max / run.dt = {self.t_max:g} s / {self.dt:g} s asks for {steps:.3g} control steps; "
                              f"a run may take at most {MAX_STEPS:,} (shorten t_max or lengthen dt)")
        return int(round(steps - 1)) + 1

    def desired_image(self) -> np.ndarray:
        return self.camera.project(points_in_frame(self.X_goal, self.points_W), self.f_goal)

    @property
    def f_goal_reading(self) -> float:
        """f̂* = c_f f*: the zoom encoder's reading of the desired image's focal length."""
        return self.sensing.f_scale * self.f_goal

    def desired_intrinsics(self) -> np.ndarray:
        """K̂(f̂*): the controller's camera model at the encoder's reading of the desired image's f."""
        return (self.camera_model or self.camera).intrinsics(self.f_goal_reading)
