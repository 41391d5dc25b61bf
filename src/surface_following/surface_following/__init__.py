"""ROS 2 nodes and tools of the surface-following contact-transition controller."""

__version__ = "0.1.0"
