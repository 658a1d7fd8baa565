"""A thin, error-friendly wrapper around one FMI 2.0 Co-Simulation instance (fmpy's ``FMU2Slave``).

It sets parameters by name, turns FMI errors into :class:`FMUError` messages that name the file, the
component and the variable, and keeps the FMU's own log messages (so the reason of a failure is not lost).
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from ctypes import byref
from pathlib import Path

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi1 import calloc, free
from fmpy.model_description import ModelDescription

_EXTRACTED: dict[tuple[str, float], Path] = {}
_EXTRACT_ROOT = Path(tempfile.mkdtemp(prefix="fmicpem-fmus-"))
atexit.register(shutil.rmtree, _EXTRACT_ROOT, ignore_errors=True)
_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class FMUError(RuntimeError):
    """An FMU refused a call or was used wrongly; the message names file, component and variable."""


def _unzipped(path: Path) -> Path:
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _EXTRACTED:
        _EXTRACTED[key] = Path(fmpy.extract(str(path), unzipdir=tempfile.mkdtemp(dir=_EXTRACT_ROOT)))
    return _EXTRACTED[key]


class FMUInstance:
    """An initialised FMI 2.0 Co-Simulation instance of the FMU at ``path``, named ``name``.

    ``parameters`` maps variable names to values set before initialisation (parameters, or start values
    of inputs). After construction the instance is in step mode at ``start_time``.
    """

    def __init__(self, path: str | Path, name: str | None = None, parameters: dict | None = None,
                 start_time: float = 0.0):
        self.path = Path(path)
        if not self.path.is_file():
            raise FMUError(f"{self.path}: FMU file not found")
        self.description: ModelDescription = fmpy.read_model_description(str(self.path))
        if self.description.coSimulation is None:
            raise FMUError(f"{self.path.name}: the FMU does not support Co-Simulation")
        if not self.description.fmiVersion.startswith("2."):
            raise FMUError(f"{self.path.name}: FMI {self.description.fmiVersion} is not supported by "
                           "FMUInstance (FMI 2.0 Co-Simulation only)")
        self.name = name or self.description.modelName
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.messages: list[tuple[str, str]] = []
        cs = self.description.coSimulation
        self.can_rollback = bool(cs.canGetAndSetFMUstate)
        self.can_interpolate = bool(cs.canInterpolateInputs)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(self._callbacks))
        self.fmu = FMU2Slave(guid=self.description.guid, unzipDirectory=str(_unzipped(self.path)),
                             modelIdentifier=cs.modelIdentifier, instanceName=self.name)
        self._call("instantiate", self.fmu.instantiate, callbacks=self._callbacks)
        self._call("setupExperiment", self.fmu.setupExperiment, startTime=start_time)
        self._call("enterInitializationMode", self.fmu.enterInitializationMode)
        for key, value in (parameters or {}).items():
            self.set(key, value)
        self._call("exitInitializationMode", self.fmu.exitInitializationMode)
        self.time = start_time

    def _log(self, env, instance_name, status, category, message):  # noqa: ANN001 (ctypes callback)
        self.messages.append((_STATUS[status] if status < len(_STATUS) else str(status), message.decode()))

    def _call(self, what: str, func, *args, **kwargs):  # noqa: ANN001
        try:
            return func(*args, **kwargs)
        except (FMICallException, Exception) as exc:
            errors = [m for s, m in self.messages if s in ("Error", "Fatal", "Discard")]
            reason = errors[-1] if errors else str(exc)
            raise FMUError(f"{self.path.name}: component {self.name}: {what} failed: {reason}") from None

    def variable(self, name: str):
        """The fmpy ScalarVariable called ``name``; FMUError naming file, component and variable if absent."""
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(f"{self.path.name}: component {self.name}: no variable named {name!r}") from None

    def set(self, name: str, value: float | int | bool | str) -> None:
        """Set one variable by name (Real, Integer, Boolean or String)."""
        v = self.variable(name)
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                  "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[v.type]
        if v.type == "Integer" and float(value) != int(value):
            raise FMUError(f"{self.path.name}: component {self.name}: {name} is an Integer, got {value!r}")
        cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[v.type]
        self._call(f"setting {name} = {value!r}", setter, [v.valueReference], [cast(value)])

    def get(self, name: str) -> float:
        """Current value of one Real or Integer variable."""
        v = self.variable(name)
        getter = self.fmu.getReal if v.type == "Real" else self.fmu.getInteger
        return self._call(f"getting {name}", getter, [v.valueReference])[0]

    def do_step(self, step: float) -> None:
        """Advance the instance by ``step`` seconds."""
        self._call(f"doStep at t = {self.time}", self.fmu.doStep, self.time, step)
        self.time += step

    def close(self) -> None:
        """Terminate and free the instance (idempotent)."""
        if getattr(self, "fmu", None) is not None:
            try:
                self.fmu.terminate()
            finally:
                self.fmu.freeInstance()
                self.fmu = None

    def __enter__(self) -> "FMUInstance":
        return self

    def __exit__(self, *exc) -> None:  # noqa: ANN002
        self.close()
