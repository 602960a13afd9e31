"""zoomvs: depth-adaptive zooming visual servoing (see README.md)."""

from .kernel_cache import refresh as _refresh_kernel_cache

_refresh_kernel_cache()
