"""Small blocks several test modules share (imported as ``helpers``: pytest puts tests/ on
sys.path)."""
import math

import numpy as np

from blocks.block import Block
from blocks.library import PI
from cosim.system import System


class Blowup(Block):
    """x' = x^2, x(0) = x0: x = x0 / (1 - x0 t), infinite at t = 1/x0 (overflows just after)."""

    def declare(self, eq):
        x = eq.state("x", 1, "1", start=1.0)
        eq.der(x, x ** 2)
        eq.output("y", x, "1")


class MassSpringDamper(Block):
    """x' = v, m v' = F - c v - k x (the msd test FMU's equations)."""

    def declare(self, eq):
        m = eq.parameter("m", 1.0, "kg")
        c = eq.parameter("c", 0.4, "N.s/m")
        k = eq.parameter("k", 4.0, "N/m")
        F = eq.input("F", 1, "N")
        x = eq.state("pos", 1, "m", start=0.1)
        v = eq.state("vel", 1, "m/s", start=0.0)
        eq.der(x, v)
        eq.der(v, (F - c * v - k * x) / m)
        eq.output("x", x, "m")
        eq.output("v", v, "m/s")


def exact_ball(h0, v0, g, e, t_end, t_push=math.inf, dv_push=0.0):
    """Event times and piecewise-parabola segments (t0, h, v) of the bouncing ball."""
    t, h, v, events, segments = 0.0, h0, v0, [], [(0.0, h0, v0)]
    while True:
        s = (v + math.sqrt(v * v + 2 * g * h)) / g
        if t + s > t_end and t_push > t_end:
            return events, segments
        if t_push < t + s:
            dt = t_push - t
            h, v, t = h + v * dt - g * dt * dt / 2, v - g * dt + dv_push, t_push
            t_push = math.inf
        else:
            h, v, t = 0.0, -e * (v - g * s), t + s
        events.append(t)
        segments.append((t, h, v))


def ball_height(segments, g, times):
    starts = np.array([s[0] for s in segments])
    out = []
    for tq in times:
        t0, h, v = segments[int(np.searchsorted(starts, tq, side="right")) - 1]
        dt = tq - t0
        out.append(h + v * dt - g * dt * dt / 2)
    return np.array(out)


def pi_loop(plant, substeps=4):
    """F = kp (r - x) + ki xi, xi' = r - x, r = 0.5 m."""
    s = System("pi_loop")
    s.add(PI("pi", unit_in="m", unit_out="N", kp=8.0, ki=5.0), substeps=substeps)
    if isinstance(plant, Block):
        s.add(plant, substeps=substeps)
    else:
        s.add(plant)
    s.set_input("pi.u_s", 0.5)
    s.connect("msd.x", "pi.u_m")
    s.connect("pi.y", "msd.F")
    return s.simulate(0.0, 5.0, 0.01, record=["msd.x", "msd.v", "pi.y"])


def fmpy_run_of_the_exported_loop_matches_compiled(loop, names, path, stop=2.0, step=1e-3):
    """Export ``loop`` (FMI 2.0 CS, outputs ``names``) to ``path``, run it with
    fmpy.simulate_fmu and assert every output within 1e-9 of its largest magnitude of the
    compiled engine's run; returns that run (for checks of what it shows)."""
    import fmpy
    from fmu.export import export
    reference = loop.simulate(0.0, stop, step, output_interval=step, record=names,
                              engine="compiled")
    export(loop, path, fmi_version=2, step=step, stop_time=stop, exposed_outputs=names)
    fields = list(reference.dtype.names[1:])
    result = fmpy.simulate_fmu(str(path), stop_time=stop, step_size=step, output_interval=step,
                               output=fields)
    assert len(result) == len(reference)
    for name in fields:
        scale = max(float(np.max(np.abs(reference[name]))), 1e-300)
        err = float(np.max(np.abs(result[name] - reference[name])))
        assert err <= 1e-9 * scale, f"{name}: {err:.3g} of {scale:.3g}"
    return reference


#: FMI 2.0 messages reach Python through fmpy's native proxy (it formats the printf arguments),
#: which holds ONE logger for the whole process: ``simulate_fmu(logger=f)`` points it at a
#: ctypes thunk that dies with that call, and the next FMI 2.0 message of any FMU calls a
#: dangling pointer (a crash). :func:`simulate_logged` points it at thunks that live as long
#: as the process: a collector during its call, fmpy's printer after (:func:`pin_fmi2_printer`,
#: also for a test calling an FMI 2.0 FMU through fmpy's default callbacks).
_FMI2_LOG = {"sink": None}


def pin_fmi2_printer():
    """Point fmpy's FMI 2.0 logging proxy at fmpy's printer, in a thunk that never dies."""
    _pin_fmi2_logger(collect=False)


def _pin_fmi2_logger(collect: bool):
    from ctypes import byref

    from fmpy.fmi1 import printLogMessage
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.logging import addLoggerProxy
    if "pin" not in _FMI2_LOG:
        def collector(component, instance, status, category, message):
            _FMI2_LOG["sink"].append((status, category.decode(), message.decode()))
        _FMI2_LOG.update(pin=fmi2CallbackFunctions(),
                         collect=fmi2CallbackLoggerTYPE(collector),
                         print=fmi2CallbackLoggerTYPE(printLogMessage))
    pin = _FMI2_LOG["pin"]
    pin.logger = _FMI2_LOG["collect" if collect else "print"]
    addLoggerProxy(byref(pin))  # the proxy's logger := pin.logger (pin.logger := the proxy)


def simulate_logged(path, messages: list, **kwargs):
    """``fmpy.simulate_fmu(path, **kwargs)`` (FMI 2.0 or 3.0), appending each message the
    FMU logs to ``messages`` as (status, category, text), also when the call raises."""
    import fmpy
    md = kwargs.get("model_description") or fmpy.read_model_description(str(path))
    if md.fmiVersion != "2.0":
        return fmpy.simulate_fmu(str(path), logger=lambda env, status, category, text:
                                 messages.append((status, category.decode(), text.decode())),
                                 **kwargs)
    _FMI2_LOG["sink"] = messages
    _pin_fmi2_logger(collect=True)
    try:
        return fmpy.simulate_fmu(str(path), **kwargs)
    finally:
        pin_fmi2_printer()
        _FMI2_LOG["sink"] = None


def run_cli(capsys, *argv):
    """``cosim.cli.main(argv)`` as the shell sees it: (exit code, stdout, stderr); argparse's
    own errors (SystemExit) give their code too. Arguments may be paths or numbers."""
    from cosim.cli import main
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exit_:
        code = exit_.code
    out, err = capsys.readouterr()
    return code, out, err
