"""zoomvs: depth-adaptive zooming visual servoing (see README.md)."""
