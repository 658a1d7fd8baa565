"""Fast per-step access to one FMU instance for the master loop (libcosim's "slave").

The master calls these methods up to millions of times, so they use fmpy's raw ctypes entry points with
preallocated numpy buffers instead of fmpy's converting wrappers. Any status worse than Warning raises
:class:`fmicpem.fmu.instance.FMUError` carrying the FMU's last error message.
"""

from __future__ import annotations

import ctypes

import numpy as np

from fmicpem.fmu.instance import FMUError, FMUInstance

_DBL = ctypes.POINTER(ctypes.c_double)
_UINT = ctypes.POINTER(ctypes.c_uint)
_INT = ctypes.POINTER(ctypes.c_int)


def _ptr(array: np.ndarray, kind):  # noqa: ANN001
    return array.ctypes.data_as(kind)


class _Port:
    """Value references of a list of Real variables and a buffer holding their values."""

    def __init__(self, instance: FMUInstance, names: list[str], causalities: tuple[str, ...]):
        for name in names:
            v = instance.variable(name)
            if v.type != "Real":
                raise FMUError(f"{instance.path.name}: component {instance.name}: {name} is {v.type}, "
                               "only Real variables can be exchanged")
            if v.causality not in causalities:
                raise FMUError(f"{instance.path.name}: component {instance.name}: {name} has causality "
                               f"{v.causality}, expected {' or '.join(causalities)}")
        self.names = list(names)
        self.vr = np.array([instance.variable(n).valueReference for n in names], dtype=np.uint32)
        self.values = np.zeros(len(names))
        self.vr_p, self.values_p = _ptr(self.vr, _UINT), _ptr(self.values, _DBL)


class Slave:
    """One FMU instance with fixed lists of inputs (set every step) and outputs (read every step)."""

    def __init__(self, instance: FMUInstance, inputs: list[str], outputs: list[str]):
        self.instance = instance
        self.name = instance.name
        self.can_rollback = instance.can_rollback
        self.can_interpolate = instance.can_interpolate
        self.inputs = _Port(instance, inputs, ("input",))
        self.outputs = _Port(instance, outputs, ("output", "local"))
        self.slopes = np.zeros(len(inputs))
        self._order = np.ones(len(inputs), dtype=np.int32)
        self._slopes_p, self._order_p = _ptr(self.slopes, _DBL), _ptr(self._order, _INT)
        dll, self._c = instance.fmu.dll, instance.fmu.component
        self._set_real, self._get_real = dll.fmi2SetReal, dll.fmi2GetReal
        self._do_step = dll.fmi2DoStep
        self._set_der = dll.fmi2SetRealInputDerivatives if self.can_interpolate else None
        self._state = ctypes.c_void_p()
        self._get_state, self._set_state = (dll.fmi2GetFMUstate, dll.fmi2SetFMUstate) if self.can_rollback else (None, None)
        self._free_state = dll.fmi2FreeFMUstate if self.can_rollback else None

    def _check(self, status: int, what: str) -> None:
        if status > 1:
            self.instance._call(what, _raise_status, status)

    def set_inputs(self) -> None:
        """Send ``inputs.values`` (at the start of the step) and, if supported, ``slopes`` [unit/s]."""
        n = len(self.inputs.names)
        if n:
            self._check(self._set_real(self._c, self.inputs.vr_p, n, self.inputs.values_p), "fmi2SetReal")
            if self._set_der is not None:
                self._check(self._set_der(self._c, self.inputs.vr_p, n, self._order_p, self._slopes_p),
                            "fmi2SetRealInputDerivatives")

    def step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h``."""
        self._check(self._do_step(self._c, t, h, 1), f"fmi2DoStep at t = {t:.9g}")

    def read(self) -> np.ndarray:
        """Read the outputs into ``outputs.values`` and return that buffer."""
        n = len(self.outputs.names)
        if n:
            self._check(self._get_real(self._c, self.outputs.vr_p, n, self.outputs.values_p), "fmi2GetReal")
        return self.outputs.values

    def save(self) -> None:
        """Store the FMU state (reusing the previous buffer) so that :meth:`restore` can roll back to it."""
        self._check(self._get_state(self._c, ctypes.byref(self._state)), "fmi2GetFMUstate")

    def restore(self) -> None:
        """Roll the FMU back to the state stored by :meth:`save`."""
        self._check(self._set_state(self._c, self._state), "fmi2SetFMUstate")

    def close(self) -> None:
        """Free the stored state and the instance."""
        if self._state.value and self._free_state is not None:
            self._free_state(self._c, ctypes.byref(self._state))
        self.instance.close()


def _raise_status(status: int) -> None:
    raise FMUError(f"status {status}")
