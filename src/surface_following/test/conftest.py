"""Unit tests of the ROS package; the folders mirror the package's subpackages.

This file's folder is on ``sys.path`` (pytest's default import mode), so that tests in any
subfolder share the helpers kept here, such as ``synthetic_bag``.
"""
