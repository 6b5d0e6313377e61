"""Issue 22 items 8 and 9: a path that cannot serve -- a directory where a file is read, a file
where a directory is, a missing or unreadable one, an empty scene file -- stops every command
that takes a path with one line naming it, exit status 2, no traceback, nothing written."""

import os
from pathlib import Path

import pytest

from phagompi.commands import cli


@pytest.fixture
def place(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("hello\n")
    (tmp_path / "empty.toml").write_text("")
    (tmp_path / "comments.toml").write_text("# a comment, no key\n\n")
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00")
    (tmp_path / "locked.toml").write_text("name = 'x'\n")
    (tmp_path / "lockeddir").mkdir()
    real_access, real_read = os.access, Path.read_text

    def access(path, mode, **kw):          # unreadable, also for root (who reads anything)
        return False if Path(path).name.startswith("locked") else real_access(path, mode, **kw)

    def read_text(self, *a, **kw):
        if self.name.startswith("locked"):
            raise PermissionError(13, "Permission denied", str(self))
        return real_read(self, *a, **kw)

    monkeypatch.setattr(os, "access", access)
    monkeypatch.setattr(Path, "read_text", read_text)
    return tmp_path


CASES = [
    (["run", "adir"], "'adir' is a directory, not a file"),
    (["run", "empty.toml"], "'empty.toml' holds no keys"),
    (["run", "comments.toml"], "'comments.toml' holds no keys"),
    (["run", "binary.toml"], "'binary.toml' is not a text file"),
    (["run", "locked.toml"], "'locked.toml' cannot be read"),
    (["run", "missing.toml"], "'missing.toml' does not exist"),
    (["run", "demo", "--out", "afile"], "--out afile: is a file, not a directory"),
    (["run", "demo", "--out", "afile/sub"], "--out afile/sub: afile is a file, not a directory"),
    (["run", "demo", "--out", "lockeddir/sub"], "--out lockeddir/sub: lockeddir cannot be written"),
    (["resume", "afile"], "afile: is a file, not a directory"),
    (["resume", "missing"], "missing: does not exist"),
    (["resume", "lockeddir"], "lockeddir: cannot be read"),
    (["resume", "adir", "--checkpoint", "adir"], "--checkpoint adir: is a directory, not a file"),
    (["inspect", "adir"], "adir: is a directory, not a file"),
    (["inspect", "missing.h5"], "missing.h5: does not exist"),
    (["inspect", "locked.h5"], None),        # written below: unreadable
    (["plot", "afile"], "afile: is a file, neither a directory nor a sweep table (.csv)"),
    (["plot", "adir", "--out", "afile"], "--out afile: is a file, not a directory"),
    (["plot", "adir", "--reference", "missing"], "--reference missing: does not exist"),
    (["sweep", "adir"], "sweep file 'adir' is a directory, not a file"),
    (["sweep", "empty.toml"], "sweep file 'empty.toml' holds no keys"),
    (["sweep", "uptake-diagram", "--out", "afile"], "--out afile: is a file, not a directory"),
    (["reduced", "adir"], "reduced scene file 'adir' is a directory, not a file"),
    (["reduced", "empty.toml"], "reduced scene file 'empty.toml' holds no keys"),
    (["reduced", "fig5", "--out", "afile/x"], "--out afile/x: afile is a file, not a directory"),
]


@pytest.mark.parametrize("argv,line", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_a_path_that_cannot_serve_is_one_line_and_exit_2(argv, line, place, capsys):
    if line is None:
        (place / argv[-1]).write_bytes(b"\x89HDF\r\n")
        line = f"{argv[-1]}: cannot be read (permission denied)"
    before = sorted(p.relative_to(place) for p in place.rglob("*"))
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"phagompi: error: {err[0].split('error: ', 1)[1]}"] and line in err[0], err
    assert sorted(p.relative_to(place) for p in place.rglob("*")) == before   # nothing written


def test_a_built_in_name_wins_over_a_directory_of_that_name(place, monkeypatch):
    from phagompi.setup.scene import load_scene

    (place / "demo").mkdir()
    assert load_scene("demo")["origin"] == "built-in:demo"
