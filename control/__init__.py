"""zoomvs.control: the controllers (installed from the top-level ``control/`` folder)."""

from .pseudo_inverse import PseudoInverseLaw

__all__ = ["PseudoInverseLaw"]
