"""Array types of the core's annotations (numpy's own generic types, named once)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

FloatArray: TypeAlias = NDArray[np.float64]  # every vector and matrix of the core [SI units]
BoolArray: TypeAlias = NDArray[np.bool_]  # per-sample flags (metrics windows and masks)
