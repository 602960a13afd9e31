"""zoomvs.control: the controllers (installed from the top-level ``control/`` folder).

- :class:`PseudoInverseController`: the paper's law q̇ = −(Ĵ J_cam)⁺ λ s̃ with the paper's zoom rule;
- :class:`QPController`: the zoom-visibility QP over [q̇, ζ = ḟ/f, σ], composed of tasks
  (:mod:`.tasks`), constraint families (:mod:`.constraints`), both through the contracts of
  :mod:`.contract`, and a checked solve (:mod:`.solver`); strict priorities by default (two stages);
- :mod:`.gain`: the servo gain, fixed or adaptive λ(‖s̃‖, t), for both laws.
"""

from .base import Command, Controller, StepInput
from .gain import AdaptiveGain, FixedGain
from .contract import Constraint, Objective
from .constraints import JointLimits, LensLimits, VisibilityBarrier
from .pseudo_inverse import PseudoInverseController, least_squares
from .qp import QPController
from .solver import QPError, QPProblem, check_solvers, solve
from .tasks import DampingTask, FeatureTask, ZoomTask

__all__ = ["Command", "Controller", "StepInput", "PseudoInverseController", "least_squares", "QPController", "QPError",
           "QPProblem", "check_solvers", "solve", "FeatureTask", "ZoomTask", "DampingTask", "VisibilityBarrier",
           "JointLimits", "LensLimits", "AdaptiveGain", "FixedGain", "Objective", "Constraint"]
