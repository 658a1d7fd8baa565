"""Build the project's substructure FMUs from the C sources in ``fmus/``.

Each model folder holds ``model.toml`` (the variable table) and its C physics; ``fmus/common/`` holds the
generic FMI 2.0 Co-Simulation layer. A build writes a binary FMU (modelDescription.xml, the shared library
in ``binaries/<platform>/`` and the sources in ``sources/``) into the build folder (``fmus/build/`` by default
or ``$FMICPEM_BUILD_DIR``). It is redone only when a source, the variable table or the compiler flags
change (a content hash is stored next to the FMU), and is safe when several processes ask at once.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

from fmicpem.fmu.modeldesc import ModelSpec, model_description, read_spec, vars_header

SOURCE_ROOT = Path(os.environ.get("FMICPEM_FMU_SOURCES", Path(__file__).resolve().parents[2] / "fmus"))
MODELS = {"Oscillator": "oscillator", "CableSegment": "cable"}
# -ffp-contract=off: no fused multiply-add, so results do not depend on the compiler (clang fuses by default)
CFLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wall", "-Wextra",
          "-Werror=implicit-function-declaration"]


class BuildError(RuntimeError):
    """A project FMU could not be built (missing sources or compiler, compile error)."""


def build_dir() -> Path:
    """Folder that receives built FMUs."""
    return Path(os.environ.get("FMICPEM_BUILD_DIR", SOURCE_ROOT / "build"))


def _platform() -> tuple[str, str]:
    if sys.platform.startswith("linux"):
        return fmpy.platform, ".so"
    if sys.platform == "darwin":
        return fmpy.platform, ".dylib"
    raise BuildError(f"building the project FMUs on {sys.platform} is not supported (Linux and macOS are)")


def _source_files(spec: ModelSpec) -> list[Path]:
    common = SOURCE_ROOT / "common"
    return [common / "model.h", common / "fmi2_cs.c", spec.folder / "model.toml",
            *[spec.folder / s for s in spec.sources]]


def _digest(spec: ModelSpec, compiler: str) -> str:
    h = hashlib.sha256(" ".join([compiler, *CFLAGS, fmpy.__version__]).encode())
    for path in _source_files(spec):
        h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()


def fmu_path(model: str) -> Path:
    """Path of the built FMU of ``model`` ("Oscillator" or "CableSegment"), building it first if needed."""
    if model not in MODELS:
        raise BuildError(f"unknown project FMU {model!r}; known: {', '.join(MODELS)}")
    folder = SOURCE_ROOT / MODELS[model]
    if not (folder / "model.toml").is_file():
        raise BuildError(f"FMU sources for {model} not found in {folder} (set FMICPEM_FMU_SOURCES)")
    spec = read_spec(folder)
    compiler = os.environ.get("CC", "cc")
    out_dir = build_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{model}.fmu"
    stamp = out_dir / f"{model}.sha256"
    digest = _digest(spec, compiler)
    with open(out_dir / f".{model}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.is_file() and stamp.is_file() and stamp.read_text() == digest:
            return target
        _build(spec, compiler, target)
        stamp.write_text(digest)
    return target


def _build(spec: ModelSpec, compiler: str, target: Path) -> None:
    platform, ext = _platform()
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "vars.h").write_text(vars_header(spec))
        (work / "modelDescription.xml").write_text(model_description(spec))
        sources = [p for p in _source_files(spec) if p.suffix in (".c", ".h")]
        for path in sources:
            shutil.copy(path, work / path.name)
        library = work / f"{spec.model_identifier}{ext}"
        cmd = [compiler, *CFLAGS, f"-I{work}", f"-I{headers}", "-o", str(library),
               *[str(work / p.name) for p in sources if p.suffix == ".c"], "-lm"]
        try:
            result = subprocess.run(cmd, capture_output=True, text=True)
        except FileNotFoundError:
            raise BuildError(f"C compiler {compiler!r} not found: install gcc or clang, or set CC") from None
        if result.returncode != 0:
            raise BuildError(f"compiling {spec.model_identifier} failed:\n{result.stderr}")
        partial = target.with_suffix(".fmu.partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(work / "modelDescription.xml", "modelDescription.xml")
            z.write(library, f"binaries/{platform}/{library.name}")
            for path in sources + [work / "vars.h"]:
                z.write(path, f"sources/{path.name}")
        partial.replace(target)


def build_all() -> dict[str, Path]:
    """Build (or find up to date) every project FMU; returns {model: path}. Systems in ``models/`` refer to
    them as ``fmus/build/<Model>.fmu`` relative to the repository, so commands call this before reading one."""
    return {model: fmu_path(model) for model in MODELS}
