"""Direct calls into an FMU's binary with their arguments built once: the importer's hot path.

fmpy's convenience methods (``FMU2Slave.getReal``, ``setReal``, ``doStep``...) build fresh
ctypes arrays, convert every argument through the declared ``argtypes`` and pass a Python
status wrapper on every call: about 0.8-2 us, more than a small FMU's own work. Here each call
is a pointer to the same C function fmpy loaded, called with ready ctypes objects (value
references, a value buffer, sizes), which skips the conversions: about 0.3 us.
:class:`ValueChannel` is one fmiGet/fmiSet of fixed same-typed variables; :func:`do_step`
the fmi2DoStep/fmi3DoStep. Calls return the FMI status as an int: the component turns
Warning/Discard/Error/Fatal into its own reports and typed errors, which name the FMU, the call
and the time. The pointers are valid while fmpy keeps the library loaded (the component's
lifetime).
"""
from __future__ import annotations

from ctypes import CFUNCTYPE, byref, c_bool, c_double, c_int, c_size_t, c_void_p, cast
from functools import partial

# No argument types: every argument is passed as the ctypes object it already is.
_UNCHECKED = CFUNCTYPE(c_int)


def _pointer(fmu, function: str):
    """(unchecked pointer to ``function``, fmpy's declared argtypes, the instance)."""
    declared = fmu._functions[function]
    return _UNCHECKED(cast(declared, c_void_p).value), declared.argtypes, c_void_p(fmu.component)


class ValueChannel:
    """``fmi<2|3>Get<Type>``/``Set<Type>`` of fixed variables of one type, buffers reused."""

    def __init__(self, fmu, function: str, vrs):
        fn, argtypes, instance = _pointer(fmu, function)
        n = len(vrs)
        vr_type, value_type = argtypes[1]._type_, argtypes[3]._type_
        self.function = function
        self.values = (value_type * n)()
        size = c_size_t(n)
        n_values = (size,) if len(argtypes) == 5 else ()  # FMI 3.0 also passes nValues
        #: () -> status: fmiGet fills ``values``, fmiSet sends them (assign them first)
        self.call = partial(fn, instance, (vr_type * n)(*vrs), size, self.values, *n_values)


def do_step(fmu, fmi_version: int):
    """(call, t, h, flags): ``call() -> status`` calls the FMU's doStep directly from the
    ctypes doubles ``t`` and ``h`` (set their ``.value`` [s] first); ``flags`` are FMI 3.0's
    (terminateSimulation, earlyReturn, lastSuccessfulTime) outputs of the latest call as
    ctypes objects (None for FMI 2.0, which reports termination through fmi2GetStatus).
    noSetFMUStatePriorToCurrentPoint is true: a retry restores the state of the step's own
    start, never an earlier one."""
    t_arg, h_arg = c_double(), c_double()
    if fmi_version == 2:
        fn, _, instance = _pointer(fmu, "fmi2DoStep")
        call = partial(fn, instance, t_arg, h_arg, c_int(1))
        flags = None
    else:
        fn, _, instance = _pointer(fmu, "fmi3DoStep")
        event, terminate, early, last = c_bool(), c_bool(), c_bool(), c_double()
        call = partial(fn, instance, t_arg, h_arg, c_bool(True), byref(event), byref(terminate),
                       byref(early), byref(last))
        flags = (terminate, early, last)
    return call, t_arg, h_arg, flags


__all__ = ["ValueChannel", "do_step"]
