"""Error types of the control core.

Every error raised by the core derives from :class:`SurfaceFollowingError` and names the
quantity and the value that caused it.
"""

from __future__ import annotations


class SurfaceFollowingError(Exception):
    """Base class of every error raised by ``surface_following_core``."""


class ConfigError(SurfaceFollowingError, ValueError):
    """A configuration value is missing, of the wrong type, or out of its range."""


class ShapeError(SurfaceFollowingError, ValueError):
    """An array has the wrong shape."""


class NonFiniteError(SurfaceFollowingError, ValueError):
    """An array or scalar holds NaN or infinity."""


class SingularityError(SurfaceFollowingError):
    """A configuration is (near) singular where a quantity is undefined, e.g. ``P_phi``."""


class ReachError(SurfaceFollowingError):
    """A Cartesian target or a wall lies outside the arm's workspace."""
