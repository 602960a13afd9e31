"""Exception types. Every error a user can cause derives from :class:`ZoomvsError`; the CLI prints its
message on one line and exits with status 2."""


class ZoomvsError(Exception):
    """Base class of the errors that bad input can cause."""


class ConfigError(ZoomvsError, ValueError):
    """An experiment file or a parameter is invalid (the message names the key and the file)."""


class GeometryError(ZoomvsError, ValueError):
    """The scene cannot be imaged or servoed as asked: degenerate reference points, a point behind the
    camera, a degenerate moment matrix."""


class DepthInitializationError(ZoomvsError, ValueError):
    """The initial inverse-depth estimates cannot drive the servo (e.g. all equal with a three-point space)."""


class TargetLost(GeometryError):
    """Too few target points are visible for the feature space."""


class RunLogError(ZoomvsError):
    """A file is not a readable zoomvs run log."""
