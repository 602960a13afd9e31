"""The two contracts of the QP (in the manner of pink's tasks and limits): what
:meth:`QPController.build <zoomvs.control.QPController.build>` loops over.

- An :class:`Objective` adds its ½ xᵀ H x + cᵀ x to the problem (in place: a term is a few entries of a
  (nv+2)² matrix, and building per-term matrices to add them would cost more than the term), and says
  in which stage of the strict priorities it counts (1: with the feature task; 2: in the freedom stage 1
  leaves; both: a regularization).
- A :class:`Constraint` narrows the box bounds (lb, ub) of x in place and/or returns inequality rows
  G x ≤ h (None if it has none).

A family that needs decision variables of its own owns them: the visibility barrier's slack σ exists in
x only when the barrier is in the problem (:class:`.layout.Layout`), and its cost is the barrier's
objective term. No caller reads x's layout: :meth:`QPController.decode` gives the command.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .base import StepInput
from .layout import Layout


class Objective(Protocol):
    stages: tuple[int, ...]

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None: ...


class Constraint(Protocol):
    def constrain(self, box: np.ndarray, inp: StepInput, lay: Layout) -> tuple[np.ndarray, np.ndarray] | None: ...
