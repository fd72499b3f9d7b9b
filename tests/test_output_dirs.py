"""``--out``: what it3gen writes into, what it refuses, and that nothing of the user's is moved or deleted."""

import json
import os
import stat
from pathlib import Path

import pytest

from codegen.cli import main
from codegen.errors import ConfigError
from codegen.fileio import MARKER, write_directory

from conftest import EXAMPLES, run_cli

PATROL = str(EXAMPLES / "patrol_robot.toml")
SIMULATE = ["simulate", PATROL, "--duration", "0.2", "--no-plots", "--quiet"]
GENERATE = ["generate", PATROL, "--quiet"]


def _tree(path: Path) -> dict:
    """Every entry under ``path`` (hidden ones too): file contents, symlink targets, directories."""
    tree = {}
    for p in sorted(path.rglob("*")):
        key = str(p.relative_to(path))
        tree[key] = f"-> {os.readlink(p)}" if p.is_symlink() else p.read_bytes() if p.is_file() else "dir"
    return tree


def test_the_issues_command_is_refused_and_precious_txt_kept(tmp_path):
    """mkdir o; echo x > o/precious.txt; it3gen generate examples/patrol_robot.toml --out o (issue 11, item 3)."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "precious.txt").write_text("x\n")
    proc = run_cli("generate", PATROL, "--out", str(out))
    assert proc.returncode == 2
    assert proc.stderr == (f"it3gen: error: --out: {out} is a directory it3gen did not write (no {MARKER} in it): "
                           "pass --force to write into it (its other files are kept)\n")
    assert _tree(tmp_path) == {"o": "dir", "o/precious.txt": b"x\n"}


def test_force_writes_beside_the_users_files_and_a_rerun_needs_no_force(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "precious.txt").write_text("x\n")
    assert main([*GENERATE, "--out", str(out), "--force", "--prefix", "ab"]) == 0
    marker = json.loads((out / MARKER).read_text())
    assert marker["written_by"] == "it3gen" and marker["command"] == "generate" and marker["version"]
    assert {"ab_controller.c", "ab_controller.h", "layout.json", "plan.json"} <= set(marker["files"])
    assert (out / "precious.txt").read_text() == "x\n" and (out / "ab_controller.c").exists()
    assert main([*GENERATE, "--out", str(out), "--prefix", "cd"]) == 0        # it3gen's now: no --force
    names = {p.name for p in out.iterdir()}
    assert names == {MARKER, "precious.txt", "cd_controller.c", "cd_controller.h", "layout.json", "plan.json",
                     "robot_config.h", "robot_tables.c"}                # the example has [robot]
    assert (out / "precious.txt").read_text() == "x\n"                    # ab_* were it3gen's: gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]            # no temporary, no .o.old
    capsys.readouterr()


def test_simulate_reruns_into_its_own_directory_and_adopts_an_empty_one(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    assert main([*SIMULATE, "--out", str(out)]) == 0
    assert json.loads((out / MARKER).read_text())["command"] == "simulate"
    first = (out / "metrics.json").read_bytes()
    assert main([*SIMULATE, "--out", str(out), "--seed", "3"]) == 0
    assert (out / "metrics.json").read_bytes() != first
    empty = tmp_path / "empty"                        # e.g. a fresh mkdir, or pytest's tmp_path
    empty.mkdir()
    assert main([*SIMULATE, "--out", str(empty)]) == 0
    assert {p.name for p in empty.iterdir()} == {MARKER, "metrics.json", "trace.csv"}
    capsys.readouterr()


@pytest.mark.parametrize("command", [GENERATE, SIMULATE])
@pytest.mark.parametrize("kind", ["file", "symlink to a directory", "dangling symlink", "under a file"])
def test_anything_but_a_directory_is_refused_and_left_as_it_is(command, kind, tmp_path, capsys):
    target = tmp_path / "target"
    target.mkdir()
    (target / "mine.txt").write_text("mine")
    out = tmp_path / "out"
    if kind == "file":
        out.write_text("not a directory")
    elif kind == "symlink to a directory":
        out.symlink_to(target)
    elif kind == "dangling symlink":
        out.symlink_to(tmp_path / "nowhere")
    else:
        out.write_text("a file")
        out = out / "sub"
    before = _tree(tmp_path)
    assert main([*command, "--out", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"it3gen: error: --out: {out} ") and err.count("\n") == 1
    assert _tree(tmp_path) == before


def _modes(path: Path) -> set:
    return {(p.name, "d" if p.is_dir() else "f", stat.S_IMODE(p.stat().st_mode)) for p in [path, *path.rglob("*")]}


@pytest.mark.parametrize("mask, dir_mode, file_mode", [(0o022, 0o755, 0o644), (0o077, 0o700, 0o600),
                                                       (0o002, 0o775, 0o664)])
@pytest.mark.parametrize("command", [GENERATE, SIMULATE])
def test_modes_follow_the_umask(command, mask, dir_mode, file_mode, tmp_path):
    out = tmp_path / "o"
    old = os.umask(mask)
    try:
        proc = run_cli(*command, "--out", str(out))
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    modes = _modes(out)
    assert {(name, kind, dir_mode if kind == "d" else file_mode) for name, kind, _ in modes} == modes
    assert any(name.endswith(".json") for name, _, _ in modes)


def test_generate_keeps_the_mode_of_the_directory_it_replaces(tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*GENERATE, "--out", str(out)]) == 0
    out.chmod(0o750)
    assert main([*GENERATE, "--out", str(out)]) == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o750
    capsys.readouterr()


def test_a_failed_command_leaves_no_directory_and_no_marker(tmp_path, capsys):
    """A config error (or any failure before a file is written): what --out was, it still is."""
    fresh, empty = tmp_path / "new" / "out", tmp_path / "empty"
    empty.mkdir()
    for out in (fresh, empty):
        assert main([*SIMULATE, "--set", "nosuch=1", "--out", str(out)]) == 2
    assert _tree(tmp_path) == {"empty": "dir"}
    capsys.readouterr()


def test_write_directory_interrupted_at_its_last_rename_puts_everything_back(tmp_path, monkeypatch):
    out = tmp_path / "gen"
    write_directory({"a.c": "old a", "b.h": "old b"}, out)
    (out / "notes.txt").write_text("the user's")
    before = _tree(tmp_path)
    real_rename = Path.rename

    def rename(self, target):
        if Path(target) == out and self.name.startswith(".gen.") and ".old." not in self.name:
            raise KeyboardInterrupt                   # ctrl-C after the old directory moved away
        return real_rename(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        write_directory({"a.c": "new a"}, out)
    assert _tree(tmp_path) == before
    monkeypatch.undo()
    write_directory({"a.c": "new a"}, out)            # b.h was the last write's: dropped; notes.txt carried
    assert {p.name: p.read_text() for p in out.iterdir() if p.name != MARKER} == {"a.c": "new a",
                                                                                  "notes.txt": "the user's"}


def test_write_directory_refuses_a_symlink_and_leaves_it(tmp_path):
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / "gen").symlink_to(target)
    with pytest.raises(ConfigError, match="is a symbolic link"):
        write_directory({"a.c": "x"}, tmp_path / "gen")
    assert _tree(tmp_path) == {"gen": f"-> {target}", "target": "dir"}
