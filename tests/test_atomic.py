"""Atomic writes (:mod:`fmicpem.atomic`): the file appears only complete, and an error while writing leaves
the previous file and no temporary one."""

from __future__ import annotations

import pytest

from fmicpem.atomic import atomic_path, write_text_atomic


def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "summary.json"
    write_text_atomic(path, "old")
    with pytest.raises(RuntimeError), atomic_path(path) as partial:
        partial.write_text("half")
        assert path.read_text() == "old"  # not visible before the block ends
        raise RuntimeError("killed while writing")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]
    write_text_atomic(path, "new")
    assert path.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]
