"""Fast per-step access to one FMU instance for the master loop (libcosim's "slave"), FMI 2.0 and FMI 3.0.

The master calls these methods up to millions of times, so they call the FMI C functions directly: through
prototype-less ctypes pointers (no per-call argument conversion or checks) with preallocated ctypes arrays and
scalars, which halves the cost of a call compared with fmpy's typed entry points (about 0.5 us instead of 1 us
here). Values are 64-bit floats (FMI 2.0 Real, FMI 3.0 Float64) in the FMU's units. Any status worse than
Warning (Discard, Error, Fatal) raises :class:`fmicpem.fmu.instance.FMUError` naming file, component, function,
time and the FMU's last error message.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

from fmicpem.fmu.instance import FMUError, FMUInstance

_C = ctypes.c_void_p


def _untyped(function) -> ctypes._CFuncPtr:  # noqa: ANN001
    """The same C function as a pointer without argument types: ctypes passes our ctypes objects as they are."""
    return ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(function, ctypes.c_void_p).value)


class Slave:
    """One initialised FMU instance with fixed lists of Real inputs (set every pass) and outputs (read).

    Buffers (ctypes arrays, indexable like lists): ``values`` and ``slopes`` [unit/s] of the inputs, sent by
    :meth:`set_inputs`; ``outputs`` filled by :meth:`read`. ``interpolate`` tells whether the slopes are sent
    (FMI 2.0 input derivatives of order 1, a linear ramp over the step); otherwise inputs are held.
    ``rollback`` tells whether :meth:`save` / :meth:`restore` may be used.
    """

    def __init__(self, instance: FMUInstance, inputs: Sequence[str], outputs: Sequence[str],
                 hold_inputs: bool = False):
        self.instance, self.name = instance, instance.name
        self.input_names, self.output_names = list(inputs), list(outputs)
        self.rollback = instance.can_rollback
        self.interpolate = instance.can_interpolate and not hold_inputs and bool(inputs)
        n_in, n_out = len(inputs), len(outputs)
        self.values, self.slopes = (ctypes.c_double * n_in)(), (ctypes.c_double * n_in)()
        self.outputs = (ctypes.c_double * n_out)()
        self._in_vr = (ctypes.c_uint32 * n_in)(*[instance.variable(v).valueReference for v in inputs])
        self._out_vr = (ctypes.c_uint32 * n_out)(*[instance.variable(v).valueReference for v in outputs])
        self._n_in, self._n_out = ctypes.c_size_t(n_in), ctypes.c_size_t(n_out)
        self._c = _C(instance.fmu.component)
        self._t, self._h = ctypes.c_double(), ctypes.c_double()
        self._state = _C()
        self._state_ref = ctypes.byref(self._state)
        self._no_set_prior = ctypes.c_int(0 if self.rollback else 1)
        self._fmi3 = instance.fmi_version == 3
        fmu = instance.fmu
        if instance.fmi_version == 2:
            self._set_real, self._get_real = _untyped(fmu.dll.fmi2SetReal), _untyped(fmu.dll.fmi2GetReal)
            self._do_step = _untyped(fmu.dll.fmi2DoStep)
            self._set_der = _untyped(fmu.dll.fmi2SetRealInputDerivatives)
            self._order = (ctypes.c_int * n_in)(*[1] * n_in)
            names = ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate")
            self._in_args = (self._c, self._in_vr, self._n_in, self.values)
            self._out_args = (self._c, self._out_vr, self._n_out, self.outputs)
            self._step_args: tuple = (self._c, self._t, self._h, self._no_set_prior)
        else:
            self._set_real, self._get_real = _untyped(fmu.dll.fmi3SetFloat64), _untyped(fmu.dll.fmi3GetFloat64)
            self._do_step = _untyped(fmu.dll.fmi3DoStep)
            names = ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState")
            self._in_args = (self._c, self._in_vr, self._n_in, self.values, self._n_in)
            self._out_args = (self._c, self._out_vr, self._n_out, self.outputs, self._n_out)
            self._flags = [ctypes.c_bool() for _ in range(3)]  # eventHandlingNeeded, terminate, earlyReturn
            self._last_time = ctypes.c_double()
            self._step_args = (self._c, self._t, self._h, ctypes.c_bool(not self.rollback),
                               *[ctypes.byref(f) for f in self._flags], ctypes.byref(self._last_time))
        if self.rollback:
            self._get_state, self._set_state, self._free_state = (_untyped(getattr(fmu.dll, n)) for n in names)

    def _fail(self, what: str, status: int) -> None:
        raise self.instance.status_failure(what, status)

    def set_inputs(self, t: float) -> None:
        """Send ``values`` (at the start ``t`` [s] of the step) and, when interpolating, ``slopes`` [unit/s]."""
        self._t.value = t
        status = self._set_real(*self._in_args)
        if status > 1:
            self._fail(f"setting inputs at t = {self._t.value:.9g} s", status)
        if self.interpolate:
            status = self._set_der(self._c, self._in_vr, self._n_in, self._order, self.slopes)
            if status > 1:
                self._fail(f"setting input derivatives at t = {self._t.value:.9g} s", status)

    def step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` [s]."""
        self._t.value, self._h.value = t, h
        status = self._do_step(*self._step_args)
        if status > 1:
            self._fail(f"doStep at t = {t:.9g} s", status)
        if self._fmi3 and (self._flags[1].value or self._flags[2].value):
            reason = "it requested to terminate" if self._flags[1].value else "it returned early"
            raise FMUError(f"{self.instance.path.name}: component {self.name}: doStep at t = {t:.9g} s "
                           f"did not complete: {reason}")

    def read(self) -> None:
        """Read the outputs into ``outputs``."""
        status = self._get_real(*self._out_args)
        if status > 1:
            self._fail(f"getting outputs at t = {self._t.value + self._h.value:.9g} s", status)

    def save(self) -> None:
        """Store the FMU state so that :meth:`restore` can roll back to it.

        The previous state is freed first: FMI allows an FMU to ignore a state passed back for reuse, and some
        (pythonfmu) then leak it.
        """
        if self._state.value:
            self._free_state(self._c, self._state_ref)
        status = self._get_state(self._c, self._state_ref)
        if status > 1:
            self._fail(f"getting the FMU state at t = {self._t.value + self._h.value:.9g} s", status)

    def restore(self) -> None:
        """Roll the FMU back to the state stored by :meth:`save`."""
        status = self._set_state(self._c, self._state)
        if status > 1:
            self._fail(f"setting the FMU state at t = {self._t.value:.9g} s", status)

    def close(self) -> None:
        """Free the stored state and the instance (idempotent)."""
        if self._state.value and self.instance.fmu is not None:
            self._free_state(self._c, self._state_ref)
            self._state.value = None
        self.instance.close()
