"""Presets and constants of the paper's scenario (docs/presets.md and docs/model.md give the
reasons and the numbers).

* ``reproduction`` (the default): Table 1 and section 3 with a gear ratio of 10 between motor
  and wheel (an assumption: the paper's "simple motor model" gives no transmission), so the
  wheel-side limit is 5 N.m.
* ``paper``: Table 1 and section 3 taken literally (0.5 N.m motor limit acting at the wheel).
  The platform cannot hold the reference speed: rolling resistance alone needs about 1.7 N.m
  per side. It stalls.
* ``exact``: no torque limit effect (limit far above any command): the tracker's law acts
  undisturbed; used by the tests and the load-sweep baseline.
"""
from __future__ import annotations

import math

PRESETS = {
    "reproduction": dict(gear_ratio=10.0, tau_max=0.5),
    "paper": dict(gear_ratio=1.0, tau_max=0.5),
    "exact": dict(gear_ratio=1.0, tau_max=1e6),
}
DEFAULT_PRESET = "reproduction"
#: the scenario's trackers (cosim.duct.scenarios builds them; docs/tracker-observer.md,
#: docs/tracker-adaptive.md)
TRACKERS = ("paper", "observer", "adaptive")

#: section 3: initial wheel speed 0.01 m/s, yaw rate 0.02 rad/s; heading along the path.
INITIAL = dict(p1=0.01, omega=0.02, phi=math.pi / 4)
DURATION = 60.0  # s, section 3
STEP = 1e-3  # s: macro step of the main job and the sweeps (converged: docs/model.md)
TRANSIENT = 10.0  # s: errors are judged after it (slowest designed pole -0.5 1/s: e^-5)
