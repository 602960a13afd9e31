"""What a controller reads each step, what it returns, and the contract of a control law."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(slots=True)
class StepInput:
    """The state of one control step, in plain numpy (see docs/method.md §12.5).

    Pixel rows are ordered (u_1, v_1, u_2, v_2, …)."""

    s_tilde: np.ndarray  #: s − s* (m,)
    J_s: np.ndarray  #: Ĵ(ε̂), feature Jacobian w.r.t. the camera twist (m×6)
    s_f: np.ndarray  #: ∂s/∂f (m,), zero in the invariant spaces
    J_p: np.ndarray  #: pixel Jacobians at ε̂, ∂p/∂v_c (2n×6)
    p: np.ndarray  #: pixel points (n×3)
    dp_dlnf: np.ndarray  #: ∂p/∂ln f = p − (u0, v0) (2n,)
    J_cam: np.ndarray  #: camera Jacobian, v_c = J_cam q̇ (6×nv)
    q: np.ndarray | None  #: joint positions (None for a free camera)
    f: float  #: focal length (m)
    delta: float  #: visibility margin δ (px); zoomvs.zoom.UNSEEN (−∞) while a target point is out of view
    dt: float  #: control period (s)
    t: float = math.inf  #: time since the servo started or resumed (s), for the gain's smooth start; inf: long ago
    #: the focal length (encoder reading) the features need, the zoom policy returns to it: the desired
    #: image's f̂* while the moment-affine space reads its affine frame (biased by a principal-point error
    #: unless f = f*); None: the zoom is free
    f_home: float | None = None


@dataclass(slots=True)
class Command:
    """q̇ and ḟ for the next period, with the step's diagnostics."""

    qdot: np.ndarray
    f_rate: float  #: ḟ (m/s)
    slack: float = 0.0  #: visibility slack σ used (px/s)
    solve_time: float = 0.0  #: s
    active_rows: int = 0  #: visibility rows active at the solution
    limits_active: int = 0  #: joint bounds (position or velocity) active at the solution
    zoom_limited: bool = False  #: the zoom rate sits on a lens or zoom-rate bound
    solver_failures: int = 0  #: solvers that failed before the one that answered
    solver: str = ""
    waiting: bool = False  #: too few points in view: the camera is held while the zoom zooms out


class Controller(Protocol):
    """A control law: (q̇, ḟ) from one step's :class:`StepInput`."""

    name: str

    def command(self, inp: StepInput) -> Command: ...
