"""Reference trajectories: z_d(t) written once, its three derivatives derived symbolically."""
from __future__ import annotations

from .block import Block
from .lazy import lazy

sp = lazy("sympy")  # imported on first use (blocks.lazy): a warm run needs none


class Reference(Block):
    """Base of reference blocks: subclasses give ``path(eq, t) -> (x(t), y(t))`` in metres."""

    def path(self, eq, t):  # pragma: no cover - abstract
        """The reference point [x(t), y(t)] [m] as SymPy expressions of time ``t``, declaring its
        parameters on ``eq``."""
        raise NotImplementedError

    def declare(self, eq):
        t = eq.time
        z = sp.Matrix(self.path(eq, t))
        names = [("zd", "m", "reference z_d"), ("zd_dot", "m/s", "reference velocity"),
                 ("zd_ddot", "m/s2", "reference acceleration"),
                 ("zd_dddot", "m/s3", "reference jerk")]
        for name, unit, text in names:
            eq.output(name, list(z), unit, text)
            z = z.diff(t)


class StraightLine(Reference):
    """z_d = z0 + v t; the paper's reference is v = (0.05, 0.05) m/s from the origin."""

    def path(self, eq, t):
        """(x0 + vx t, y0 + vy t) [m]."""
        vx = eq.parameter("vx", 0.05, "m/s", "reference velocity, x")
        vy = eq.parameter("vy", 0.05, "m/s", "reference velocity, y")
        x0 = eq.parameter("x0", 0.0, "m", "start point, x")
        y0 = eq.parameter("y0", 0.0, "m", "start point, y")
        return [x0 + vx * t, y0 + vy * t]


class Circle(Reference):
    """Counter-clockwise circle of ``radius`` around (cx, cy) at ``speed``, starting at
    (cx + radius, cy)."""

    def path(self, eq, t):
        """The circle of ``radius`` about (cx, cy) at path ``speed``, counter-clockwise [m]."""
        R = eq.parameter("radius", 1.0, "m", "circle radius", min=0, min_exclusive=True)
        v = eq.parameter("speed", 0.05, "m/s", "path speed")
        cx = eq.parameter("cx", -1.0, "m", "centre, x")
        cy = eq.parameter("cy", 0.0, "m", "centre, y")
        w = v / R
        return [cx + R * sp.cos(w * t), cy + R * sp.sin(w * t)]


class FigureEight(Reference):
    """Lemniscate of Gerono-like figure eight x = A sin(w t), y = (A/2) sin(2 w t)."""

    def path(self, eq, t):
        """(A sin(w t), A/2 sin(2 w t)) [m], a figure eight of half width A."""
        A = eq.parameter("amplitude", 1.0, "m", "half width", min=0, min_exclusive=True)
        w = eq.parameter("omega", 0.05, "rad/s", "angular frequency")
        return [A * sp.sin(w * t), A / 2 * sp.sin(2 * w * t)]
