"""The paper's mathematics of stable contact transition, free of ROS.

numpy arrays and frozen dataclasses in, arrays and dataclasses out; every error derives
from :class:`surface_following_core.errors.SurfaceFollowingError`.
"""

__version__ = "0.1.0"
