"""Atomic writes: the content lands whole, with the permissions a plain write would give."""

from __future__ import annotations

import os
import stat

import pytest

from trajopt_sat.files import atomic_write_text


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_write_gets_the_umask_permissions_of_a_plain_write(tmp_path, umask):
    old = os.umask(umask)
    try:
        p = atomic_write_text(tmp_path / "a.json", "{}\n")
        with open(tmp_path / "plain.json", "w") as fh:
            fh.write("{}\n")
    finally:
        os.umask(old)
    assert p.read_text() == "{}\n"
    assert stat.S_IMODE(p.stat().st_mode) == stat.S_IMODE((tmp_path / "plain.json").stat().st_mode) == 0o666 & ~umask
    assert [q.name for q in tmp_path.iterdir() if q.name.startswith(".")] == []


def test_atomic_write_keeps_the_permissions_of_the_file_it_replaces(tmp_path):
    p = tmp_path / "table.txt"
    p.write_text("old\n")
    os.chmod(p, 0o640)
    atomic_write_text(p, "new\n")
    assert p.read_text() == "new\n"
    assert stat.S_IMODE(p.stat().st_mode) == 0o640


def test_atomic_write_through_a_symlink_replaces_its_target(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old\n")
    os.chmod(target, 0o604)
    link = tmp_path / "link.json"
    link.symlink_to(target)
    atomic_write_text(link, "new\n")
    assert link.is_symlink() and link.read_text() == "new\n" and target.read_text() == "new\n"
    assert stat.S_IMODE(target.stat().st_mode) == 0o604
    assert sorted(q.name for q in tmp_path.iterdir()) == ["link.json", "real.json"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    from trajopt_sat.files import atomic_write_bytes

    p = tmp_path / "a.txt"
    p.write_text("old\n")
    with pytest.raises(TypeError):
        atomic_write_bytes(p, object())  # type: ignore[arg-type]  # fails in the write, after the temporary exists
    assert p.read_text() == "old\n"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.txt"]
