"""A thin, error-friendly wrapper around one FMI 2.0 or FMI 3.0 Co-Simulation instance (fmpy's slaves).

:func:`read_description` checks an FMU archive before anything is extracted or loaded (file present, a zip
archive, no entry that would land outside the extraction folder, a readable modelDescription.xml, FMI 2.0 or
3.0, Co-Simulation). :class:`FMUInstance` sets parameters by name, turns FMI errors into :class:`FMUError`
messages that name the file, the component and the variable, and keeps the FMU's own log messages (so the
reason of a failure is not lost). Every message is one line.
"""

from __future__ import annotations

import atexit
import functools
import itertools
import shutil
import tempfile
import weakref
import zipfile
from collections import deque
from ctypes import byref
from pathlib import Path, PurePosixPath

import fmpy
from fmpy.fmi1 import calloc, free, printLogMessage
from fmpy.fmi2 import FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy
from fmpy.model_description import ModelDescription

_EXTRACTED: dict[tuple[str, float], Path] = {}
_EXTRACT_ROOT = Path(tempfile.mkdtemp(prefix="fmicpem-fmus-"))
atexit.register(shutil.rmtree, _EXTRACT_ROOT, ignore_errors=True)
_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]
REAL_TYPES = ("Real", "Float64")
"""Variable types the master exchanges: FMI 2.0 Real and FMI 3.0 Float64 (64-bit IEEE floats)."""


# FMI 2.0 loggers are variadic, so fmpy formats their messages in a native proxy that forwards to ONE process-wide
# Python logger (the last one given to addLoggerProxy). That logger must never die and must serve every FMU:
# it is this module's router, which finds the instance from the componentEnvironment key it was instantiated
# with, and hands messages of FMUs it does not know (fmpy's own simulate_fmu) to fmpy's default printer.
_ROUTES: weakref.WeakValueDictionary[int, FMUInstance] = weakref.WeakValueDictionary()
_KEYS = itertools.count(1)


def _route(env, instance_name, status, category, message):  # noqa: ANN001 (ctypes callback)
    instance = _ROUTES.get(env or 0)
    if instance is None:
        printLogMessage(env, instance_name, status, category, message)
    else:
        instance._log(status, message)


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_route)


class FMUError(RuntimeError):
    """An FMU refused a call or was used wrongly; the message names file, component and variable."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _check_members(path: Path, archive: zipfile.ZipFile) -> None:
    """Refuse entries that would be written outside the extraction folder (zip-slip) before extracting."""
    for member in archive.namelist():
        parts = PurePosixPath(member.replace("\\", "/")).parts
        if member.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
            raise FMUError(f"{path.name}: archive entry {member!r} would be extracted outside the FMU folder; "
                           "refusing to open the FMU")


def read_description(path: str | Path) -> ModelDescription:
    """The model description of the FMU at ``path``, after checking that the master can use the archive.

    FMUError (one line) if the file is missing, is not a zip archive, has an unsafe entry name, has no
    readable modelDescription.xml, is neither FMI 2.0 nor FMI 3.0, or does not support Co-Simulation.
    Read once per file version (path, modification time and size) and shared: a diagnosis replays a model
    hundreds of times, and every run would read each FMU's description twice. Do not modify it.
    """
    path = Path(path)
    if not path.is_file():
        raise FMUError(f"{path}: FMU file not found")
    stat = path.stat()
    return _checked_description(path, str(path.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=256)
def _checked_description(path: Path, resolved: str, mtime_ns: int, size: int) -> ModelDescription:
    """:func:`read_description` of one file version (``resolved``, ``mtime_ns``, ``size`` are the cache key;
    messages name ``path`` as given). A failure raises and is not cached."""
    try:
        with zipfile.ZipFile(path) as archive:
            _check_members(path, archive)
            if "modelDescription.xml" not in archive.namelist():
                raise FMUError(f"{path.name}: not an FMU (no modelDescription.xml in the archive)")
    except zipfile.BadZipFile:
        raise FMUError(f"{path.name}: not an FMU (not a zip archive, or a corrupt one)") from None
    try:
        with open(path, "rb") as file:  # closed even when fmpy's parser fails
            description = fmpy.read_model_description(file, validate=False)
    except Exception as exc:  # noqa: BLE001 (XML syntax or schema errors, of many types)
        raise FMUError(f"{path.name}: cannot read modelDescription.xml: {_one_line(exc)}") from None
    if not description.fmiVersion.startswith(("2.", "3.")):
        raise FMUError(f"{path.name}: FMI {description.fmiVersion} is not supported (FMI 2.0 and 3.0 are)")
    if description.coSimulation is None:
        kinds = [k for k, v in (("Model Exchange", description.modelExchange),
                                ("Scheduled Execution", getattr(description, "scheduledExecution", None))) if v]
        raise FMUError(f"{path.name}: the FMU does not support Co-Simulation "
                       f"(only {' and '.join(kinds) or 'no interface'})")
    return description


def capabilities(description: ModelDescription) -> tuple[bool, bool]:
    """``(can_rollback, can_interpolate)`` of a Co-Simulation FMU: get/set FMU state, and FMI 2.0 input
    derivatives (FMI 3.0 Co-Simulation has none; it moved intermediate inputs to intermediate update mode)."""
    cs = description.coSimulation
    return bool(cs.canGetAndSetFMUstate), description.fmiVersion.startswith("2.") and bool(cs.canInterpolateInputs)


def _unzipped(path: Path) -> Path:
    """Extract (once per file version) into a private folder; member names are checked by read_description."""
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _EXTRACTED:
        target = Path(tempfile.mkdtemp(dir=_EXTRACT_ROOT))
        with zipfile.ZipFile(path) as archive:
            _check_members(path, archive)
            archive.extractall(target)
        _EXTRACTED[key] = target
    return _EXTRACTED[key]


_CAST = {"Real": float, "Float64": float, "Float32": float, "Boolean": bool, "String": str}


class FMUInstance:
    """An initialised FMI 2.0 or 3.0 Co-Simulation instance of the FMU at ``path``, named ``name``.

    ``parameters`` maps variable names to values set during initialisation (parameters, or start values
    of inputs). After construction the instance is in step mode at ``start_time`` [s].

    Attributes used by the master: ``fmi_version`` (2 or 3), ``fmu`` (fmpy's ``FMU2Slave``/``FMU3Slave``),
    ``can_rollback`` (get/set FMU state), ``can_interpolate`` (FMI 2.0 input derivatives; FMI 3.0 has none).
    """

    def __init__(self, path: str | Path, name: str | None = None, parameters: dict | None = None,
                 start_time: float = 0.0):
        self.path = Path(path)
        self.description: ModelDescription = read_description(self.path)
        self.fmi_version = int(self.description.fmiVersion[0])
        self.name = name or self.description.modelName
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.messages: deque[tuple[str, str]] = deque(maxlen=100)  # (status, text), the latest last
        cs = self.description.coSimulation
        self.can_rollback, self.can_interpolate = capabilities(self.description)
        self.time = start_time
        self.fmu = None
        slave = FMU2Slave if self.fmi_version == 2 else FMU3Slave
        self.fmu = self._call("loading the binary", slave, guid=self.description.guid,
                              unzipDirectory=str(_unzipped(self.path)), modelIdentifier=cs.modelIdentifier,
                              instanceName=self.name)
        try:
            if self.fmi_version == 2:
                self._instantiate_fmi2(start_time)
            else:
                self._call("instantiate", self.fmu.instantiate, loggingOn=True, logMessage=self._log_fmi3)
                self._call("enterInitializationMode", self.fmu.enterInitializationMode, startTime=start_time)
            for key, value in (parameters or {}).items():
                self.set(key, value)
            self._call("exitInitializationMode", self.fmu.exitInitializationMode)
        except BaseException:
            self.close()
            raise

    def _instantiate_fmi2(self, start_time: float) -> None:
        self._key = next(_KEYS)
        _ROUTES[self._key] = self
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _FMI2_LOGGER
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks.componentEnvironment = self._key
        addLoggerProxy(byref(self._callbacks))
        self._call("instantiate", self.fmu.instantiate, callbacks=self._callbacks, loggingOn=True)
        self._call("setupExperiment", self.fmu.setupExperiment, startTime=start_time)
        self._call("enterInitializationMode", self.fmu.enterInitializationMode)

    def _log_fmi3(self, env, status, category, message):  # noqa: ANN001 (ctypes callback)
        self._log(status, message)

    def _log(self, status: int, message: bytes | None) -> None:
        if status > 0:  # debug logging is on (some FMUs report errors only then): keep warnings and worse
            text = message.decode(errors="replace") if message else ""
            self.messages.append((_STATUS[status] if status < len(_STATUS) else str(status), _one_line(text)))

    def status_failure(self, what: str, status: int) -> FMUError:
        """The FMUError for an FMI call ``what`` that returned ``status`` (see :meth:`failure`)."""
        return self.failure(what, f"status {status} ({_STATUS[status] if 0 <= status < len(_STATUS) else '?'})")

    def failure(self, what: str, reason: str = "") -> FMUError:
        """An FMUError "<file>: component <name>: <what> failed: <reason>", the reason defaulting to the
        FMU's last error message (or ``reason`` if the FMU logged none)."""
        errors = [m for s, m in self.messages if s in ("Error", "Fatal", "Discard")]
        reason = errors[-1] if errors else reason
        return FMUError(_one_line(f"{self.path.name}: component {self.name}: {what} failed: {reason}"))

    def _call(self, what: str, func, *args, **kwargs):  # noqa: ANN001
        try:
            return func(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 (fmpy raises FMICallException or plain Exception)
            raise self.failure(what, str(exc)) from None

    def variable(self, name: str):
        """The fmpy model variable called ``name``; FMUError naming file, component and variable if absent."""
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(f"{self.path.name}: component {self.name}: no variable named {name!r}") from None

    def set(self, name: str, value: float | int | bool | str) -> None:
        """Set one scalar variable by name (any FMI 2.0 or 3.0 scalar type but Binary and Clock)."""
        v = self.variable(name)
        vtype = "Integer" if v.type == "Enumeration" and self.fmi_version == 2 else v.type
        vtype = "Int64" if vtype == "Enumeration" else vtype
        cast = _CAST.get(vtype, int)
        if cast is int and float(value) != int(value):
            raise FMUError(f"{self.path.name}: component {self.name}: {name} is an {v.type}, got {value!r}")
        self._call(f"setting {name} = {value!r}", getattr(self.fmu, "set" + vtype), [v.valueReference], [cast(value)])

    def get(self, name: str) -> float:
        """Current value of one numeric scalar variable (Real/Float64, or an integer type)."""
        v = self.variable(name)
        vtype = v.type if v.type in REAL_TYPES or self.fmi_version == 3 else "Integer"
        return self._call(f"getting {name}", getattr(self.fmu, "get" + vtype), [v.valueReference])[0]

    def do_step(self, step: float) -> None:
        """Advance the instance by ``step`` seconds."""
        result = self._call(f"doStep at t = {self.time:.9g} s", self.fmu.doStep, self.time, step)
        if self.fmi_version == 3 and result[1]:
            raise self.failure(f"doStep at t = {self.time:.9g} s", "the FMU requested to terminate")
        self.time += step

    def close(self) -> None:
        """Terminate and free the instance, and unload the binary (idempotent)."""
        fmu, self.fmu = getattr(self, "fmu", None), None
        if fmu is None:
            return
        if not fmu.component:
            fmu.freeLibrary()
            return
        try:
            fmu.terminate()
        except Exception:  # noqa: BLE001 (an FMU that failed may refuse to terminate; free it anyway)
            pass
        finally:
            fmu.freeInstance()

    def __enter__(self) -> "FMUInstance":
        return self

    def __exit__(self, *exc) -> None:  # noqa: ANN002
        self.close()
