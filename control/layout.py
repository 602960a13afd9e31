"""The QP's decision vector x = [q̇ (nv), ζ, σ]: joint velocities, the log-zoom rate ζ = ḟ/f (1/s) and
the visibility slack σ ≥ 0 (px/s). ζ keeps the zoom column on the scale of the joint columns
(∂p/∂ln f = p − c, in pixels), and the paper's zoom rule is a rule on ln f."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property


@dataclass(frozen=True)
class Layout:
    nv: int

    @cached_property
    def qdot(self) -> slice:
        return slice(0, self.nv)

    @cached_property
    def zeta(self) -> int:
        return self.nv

    @cached_property
    def sigma(self) -> int:
        return self.nv + 1

    @cached_property
    def nx(self) -> int:
        return self.nv + 2
