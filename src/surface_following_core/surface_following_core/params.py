"""Physical parameters of the planar two-link arm.

The rigid-body model is the paper's Eq. (23) with the coupled parameter vector
``beta = (p1, p2, p3)`` of Section 4.1:

    p1 = I1 + m1 lc1^2 + I2 + m2 (l1^2 + lc2^2)
    p2 = I2 + m2 lc2^2
    p3 = m2 l1 lc2
    M(q) = [[p1 + 2 p3 c2, p2 + p3 c2], [p2 + p3 c2, p2]]

where ``Ii`` is link i's inertia about its COM (z axis), ``mi`` its mass and ``lci`` the
distance of its COM from its joint axis. "Link 2" is the whole rigid body distal to joint 2
(link 2, F/T sensor and tool lumped together).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from surface_following_core.arrays import FloatArray
from surface_following_core.errors import ConfigError
from surface_following_core.validation import finite_scalar, positive


@dataclass(frozen=True)
class LinkParams:
    """One rigid link of the planar arm.

    Attributes:
        length_m: joint axis to the next joint axis (or to the tool-tip centre) [m].
        mass_kg: mass [kg].
        com_m: distance of the COM from the link's own joint axis, along the link [m].
        inertia_kgm2: inertia about the COM, about the z axis [kg m^2].
    """

    length_m: float
    mass_kg: float
    com_m: float
    inertia_kgm2: float

    def __post_init__(self) -> None:
        for name in ("length_m", "mass_kg", "com_m", "inertia_kgm2"):
            object.__setattr__(self, name, positive(f"LinkParams.{name}", getattr(self, name)))


@dataclass(frozen=True)
class ArmParams:
    """Kinematic lengths and coupled inertial parameters of the arm.

    Attributes:
        link1_length_m: joint 1 to joint 2 [m].
        link2_length_m: joint 2 to the centre of the tool's tip sphere [m].
        beta: ``(p1, p2, p3)`` of Eq. (23) [kg m^2].
    """

    link1_length_m: float
    link2_length_m: float
    beta: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "link1_length_m", positive("ArmParams.link1_length_m", self.link1_length_m)
        )
        object.__setattr__(
            self, "link2_length_m", positive("ArmParams.link2_length_m", self.link2_length_m)
        )
        try:
            beta = tuple(np.asarray(self.beta, dtype=float).ravel().tolist())
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"ArmParams.beta must be 3 numbers, got {self.beta!r}") from exc
        if len(beta) != 3:
            raise ConfigError(f"ArmParams.beta must hold 3 values (p1, p2, p3), got {self.beta!r}")
        p1, p2, p3 = (finite_scalar(f"ArmParams.beta[{i}]", b) for i, b in enumerate(beta))
        # M(q) > 0 for every q  <=>  p2 > 0 and det M = p2 (p1 - p2) - p3^2 c2^2 > 0 at c2 = 1.
        if p2 <= 0.0 or p2 * (p1 - p2) - p3 * p3 <= 0.0:
            raise ConfigError(
                "ArmParams.beta must give a positive definite mass matrix for every q "
                f"(p2 > 0 and p2 (p1 - p2) > p3^2), got beta={beta!r}"
            )
        object.__setattr__(self, "beta", (p1, p2, p3))

    @classmethod
    def from_links(
        cls, link1: LinkParams, link2: LinkParams, link2_length_m: float | None = None
    ) -> ArmParams:
        """Build the model from two links.

        ``link2`` is the whole rigid body distal to joint 2 (link 2 + F/T sensor + tool).
        ``link2_length_m`` (joint 2 to tip centre) defaults to ``link2.length_m``.
        """
        if not isinstance(link1, LinkParams) or not isinstance(link2, LinkParams):
            raise ConfigError(
                "ArmParams.from_links needs two LinkParams, got "
                f"{type(link1).__name__} and {type(link2).__name__}"
            )
        l2 = link2.length_m if link2_length_m is None else link2_length_m
        l1 = link1.length_m
        p2 = link2.inertia_kgm2 + link2.mass_kg * link2.com_m**2
        p1 = link1.inertia_kgm2 + link1.mass_kg * link1.com_m**2 + p2 + link2.mass_kg * l1**2
        p3 = link2.mass_kg * l1 * link2.com_m
        return cls(link1_length_m=l1, link2_length_m=l2, beta=(p1, p2, p3))

    def beta_array(self) -> FloatArray:
        """Return a fresh copy of ``beta`` as an array of shape (3,)."""
        return np.array(self.beta, dtype=float)
