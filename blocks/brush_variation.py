"""BrushForceVariation: a brush force that varies slowly in time, for robustness studies of
trackers that estimate it (docs/tracker-adaptive.md)."""
from __future__ import annotations

from .block import Block
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class BrushForceVariation(Block):
    """Scale the brush's wheel loads as the brush force F_s(t) = F_s (1 + depth sin(2 pi f t)).

    Every wheel load of :class:`~blocks.brush.BrushArmLoad` (dFz, dFy; the wall reaction's
    too) is proportional to F_s in each contact case, so scaling them between the brush and the
    platform is exactly the brush with the force F_s(t). ``depth`` < 1 keeps the force positive.
    """

    def declare(self, eq):
        depth = eq.parameter("depth", 0.2, "1", "relative amplitude of the force variation",
                             min=0, max=1, max_exclusive=True)
        freq = eq.parameter("frequency", 0.1, "Hz", "frequency of the force variation", min=0)
        dFz = eq.input("dFz_in", 4, "N", "brush: extra normal load per wheel at the force F_s",
                       start=0.0)
        dFy = eq.input("dFy_in", 4, "N", "brush: extra lateral force per wheel at the force F_s",
                       start=0.0)
        scale = 1 + depth * sp.sin(2 * sp.pi * freq * eq.time)
        eq.output("dFz", [scale * f for f in dFz], "N", "extra normal load per wheel at F_s(t)")
        eq.output("dFy", [scale * f for f in dFy], "N", "extra lateral force per wheel at F_s(t)")
        eq.output("scale", scale, "1", "F_s(t) / F_s")
