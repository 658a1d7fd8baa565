"""FMUs packed in an ``.ssp`` archive, extracted for the runs that need them as files.

:func:`extracted` writes a member of the archive once per archive version (path and modification time) to a
private folder, removed when the process exits, keeping the member's path inside the archive; so a system
read from an ``.ssp`` runs like one read from its ``SystemStructure.ssd`` next to the unpacked resources.
"""

from __future__ import annotations

import atexit
import hashlib
import shutil
import tempfile
import zipfile
from pathlib import Path

_ROOT: Path | None = None


def extracted(archive: Path, member: str) -> Path:
    """The file ``member`` of the zip ``archive`` on disk; KeyError if the archive has no such member."""
    global _ROOT
    if _ROOT is None:
        _ROOT = Path(tempfile.mkdtemp(prefix="fmicpem-ssp-"))
        atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)
    archive = archive.resolve()
    version = hashlib.sha256(f"{archive}\0{archive.stat().st_mtime_ns}".encode()).hexdigest()[:16]
    target = _ROOT / version / member
    if not target.is_file():
        with zipfile.ZipFile(archive) as zf:
            data = zf.read(member)
        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(target.name + ".part")
        part.write_bytes(data)
        part.replace(target)
    return target
