"""iacli.io: the one atomic writer and the input hash."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from iacli.errors import UsageError
from iacli.io.atomic import AtomicFile, atomic_open
from iacli.io.hashing import sha256_path


def test_atomic_file_appears_only_on_commit(tmp_path: Path) -> None:
    out = tmp_path / "r.bin"
    f = AtomicFile(out, "wb")
    f.fh.write(b"abc")
    assert not out.exists()
    f.commit()
    assert out.read_bytes() == b"abc"
    assert [p.name for p in tmp_path.iterdir()] == ["r.bin"]


def test_atomic_file_abort_keeps_the_old_file(tmp_path: Path) -> None:
    out = tmp_path / "r.csv"
    out.write_text("old\n", encoding="utf-8")
    f = AtomicFile(out)
    f.fh.write("new\n")
    f.abort()
    assert out.read_text(encoding="utf-8") == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_atomic_open_on_failure_and_missing_directory(tmp_path: Path) -> None:
    out = tmp_path / "r.txt"
    with pytest.raises(RuntimeError), atomic_open(out) as fh:
        fh.write("partial")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(UsageError, match=r"output directory .* does not exist"):
        AtomicFile(tmp_path / "no" / "r.txt")


def test_sha256_path_of_a_file(tmp_path: Path) -> None:
    p = tmp_path / "a"
    p.write_bytes(b"xyz")
    assert sha256_path(p) == hashlib.sha256(b"xyz").hexdigest()
