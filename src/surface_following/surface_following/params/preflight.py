"""Preflight: check a whole configuration the way the four nodes will see it, before any starts.

Each node checks its own parameters when it starts; ``bringup`` and ``experiment`` call
:func:`check` first, so that a bad file or ``-p`` override stops them before a process runs.
It takes every node's values from :func:`surface_following.params.merge.resolve` (the one
merge, rcl's order: see that module), which rejects a section naming no node of the graph,
a key the node does not declare, a wrong type or an out-of-range value; then it refuses

- a task parameter (``settings.SHARED``) that the nodes would not all agree on;
- whatever a node's builder (:mod:`surface_following.params.cores`, the one each node calls
  at start) refuses: the lockstep timing (F/T rate a multiple of the servo rate), the CDABC
  trajectory on the arm (the wall within reach), the F/T pipeline, the phase config, the
  control gains (``f_nd > 0``), the plant, the ``/clock`` divider and the watchdog bounds.

No ROS context, node or process is created, and no physics server (rclpy and pybullet are
imported, never initialised).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from surface_following.params import cores, merge


def import_pybullet_quietly() -> None:
    """Import pybullet (for the plant's config) without its build-time banner on stderr.

    The banner is written by pybullet's C code straight to file descriptor 2, so it would
    precede a one-line error message; it is silenced at the descriptor for the import.
    """
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w", encoding="utf-8") as null:
            os.dup2(null.fileno(), 2)
            import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def check_values(values: Mapping[str, Mapping[str, Any]]) -> None:
    """Build every node's core objects from its values; raise ParameterError if they
    disagree on a shared parameter or a node would refuse its values."""
    merge.agree_on_shared(values)
    import_pybullet_quietly()
    for node, own in values.items():
        cores.frames(node, own)
        cores.BUILDERS[node](own, node)


def check(param_files: Sequence[Path], overrides: Sequence[str] = ()) -> None:
    """Check the configuration of the whole graph; raise ParameterError (one line) if bad.

    Args:
        param_files: ROS 2 parameter files, in the order the nodes get them.
        overrides: ``key:=value`` / ``node.key:=value`` texts, as given to ``bringup -p``.
    """
    check_values(merge.resolve(param_files, overrides))
