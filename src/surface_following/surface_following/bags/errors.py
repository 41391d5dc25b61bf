"""The bags' one error family: every failure to read, write, repair or load a bag is a
:class:`BagError`; the subclasses say what kind, so that a caller may treat one kind apart
(``report`` names ``--accept-truncated`` on a :class:`TruncatedBagError`). Each message
names the bag and what is wrong, in one line.
"""

from __future__ import annotations


class BagError(Exception):
    """A path that is not a readable bag, a bag that cannot be written or repaired, or a
    bag that cannot be loaded as a run."""


class NotABagError(BagError):
    """The path is not a rosbag2 bag (no such directory, no metadata.yaml and no MCAP file,
    a metadata file that is not rosbag2 metadata)."""


class BagReadError(BagError):
    """A file of the bag cannot be read or decoded (corrupt metadata, a storage file that is
    missing or not MCAP, unreadable data, a message that does not decode)."""


class TruncatedBagError(BagError):
    """The bag or the recorded run is incomplete: refused unless the caller accepts it."""


class MissingTopicError(BagError):
    """A topic the run needs is absent from the bag or has no message."""


class TopicTypeError(BagError):
    """A topic is recorded with another message type than the graph publishes (or with
    several types)."""


class ParamsError(BagError):
    """The run's parameters are missing or malformed."""
