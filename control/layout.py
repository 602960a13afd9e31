"""The QP's decision vector x = [q̇ (nv), ζ, σ]: joint velocities, the log-zoom rate ζ = ḟ/f (1/s) and,
with a visibility barrier (which owns it), the visibility slack σ ≥ 0 (px/s); without one, x = [q̇, ζ].
ζ keeps the zoom column on the scale of the joint columns (∂p/∂ln f = p − c, in pixels), and the paper's
zoom rule is a rule on ln f."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property


@dataclass(frozen=True)
class Layout:
    nv: int
    slack: bool = True  #: x ends with the barrier's slack σ

    @cached_property
    def qdot(self) -> slice:
        return slice(0, self.nv)

    @cached_property
    def zeta(self) -> int:
        return self.nv

    @cached_property
    def sigma(self) -> int | None:
        return self.nv + 1 if self.slack else None

    @cached_property
    def nx(self) -> int:
        return self.nv + 1 + self.slack
