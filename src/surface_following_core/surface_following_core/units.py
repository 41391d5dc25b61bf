"""Units shared by the whole workspace: time is integer nanoseconds in tools and stamps."""

from __future__ import annotations

NS_PER_S = 1_000_000_000  # nanoseconds per second
