"""Probabilistic description of an artefact parameter (thesis Table 5.1, Sec. 3.3.1) and its OpenTURNS form.

Kinds and parameters (in the unit of the driven parameter): "normal" mu, sigma (> 0), N(mu, sigma) with sigma
the standard deviation; "uniform" a, b (a < b), U(a, b).
"""

from __future__ import annotations

from dataclasses import dataclass

import openturns as ot

KINDS: dict[str, tuple[str, ...]] = {"normal": ("mu", "sigma"), "uniform": ("a", "b")}


@dataclass(frozen=True)
class Distribution:
    """A marginal distribution: ``kind`` (a key of :data:`KINDS`) and its parameters."""

    kind: str
    params: dict[str, float]

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown distribution '{self.kind}' (known: {', '.join(KINDS)})")
        expected = set(KINDS[self.kind])
        if set(self.params) != expected:
            raise ValueError(f"a {self.kind} distribution takes {', '.join(KINDS[self.kind])}, "
                             f"got {', '.join(self.params) or 'nothing'}")
        p = self.params
        if self.kind == "normal" and not p["sigma"] > 0:
            raise ValueError(f"normal: sigma must be > 0, got {p['sigma']}")
        if self.kind == "uniform" and not p["a"] < p["b"]:
            raise ValueError(f"uniform: a must be < b, got a = {p['a']}, b = {p['b']}")

    def openturns(self) -> ot.Distribution:
        """The OpenTURNS marginal."""
        p = self.params
        return ot.Normal(p["mu"], p["sigma"]) if self.kind == "normal" else ot.Uniform(p["a"], p["b"])

    def __str__(self) -> str:
        return f"{self.kind.capitalize()}({', '.join(f'{self.params[k]:g}' for k in KINDS[self.kind])})"


def joint_distribution(names: list[str], marginals: list[Distribution]) -> ot.JointDistribution:
    """Independent components (thesis Sec. 3.3.1, Table 5.1), described by ``names``."""
    joint = ot.JointDistribution([m.openturns() for m in marginals])
    joint.setDescription(names)
    return joint
