"""Hostile input (issue 11): names and strings that reach the generated C, checked by full match or made
safe (item 1); configs the loader must answer in one line, not a traceback or a hang (item 5)."""

import os
import re
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, strategies as st

from codegen.cli import main
from codegen.render import c_comment

from conftest import EXAMPLES, ROOT

INJECTION = 'x */\\n#define INJECTED_BY_NAME 1\\n/*'


def _exit_code(args):
    try:
        return main(args)
    except SystemExit as done:
        return done.code


def test_a_channel_name_that_would_end_a_comment_is_refused(tmp_path, capsys):
    """The channel name of examples/patrol_robot.toml replaced by C that closes a comment: one line, exit 2,
    nothing written."""
    text = (EXAMPLES / "patrol_robot.toml").read_text()
    text = re.sub(r'name = "[^"]*"', lambda _: f'name = "{INJECTION}"', text, count=1)
    path = tmp_path / "inject.toml"
    path.write_text(text)
    assert _exit_code(["generate", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "channel[0].name" in err and "is not a name" in err
    assert not (tmp_path / "out").exists()


def test_names_are_full_matches(write_config, tmp_path, capsys):
    """A trailing newline, a non-ASCII letter or 33 characters is not a name, in a channel or in a plant."""
    equations = {'model = "stepper_robot"': 'model = "equations"\nstates = ["p", "v"]\ninputs = ["force"]\n'
                 'outputs = { position = "p" }\nrhs = ["v", "force"]'}
    cases = [({'name = "x"': 'name = "x\\n"'}, "channel[0].name"),
             ({'name = "x"': f'name = "{"x" * 33}"'}, "channel[0].name"),
             ({**equations, 'states = ["p", "v"]': 'states = ["p", "vé"]'}, "plant.states[1]")]
    for replace, key in cases:
        path = write_config(replace=replace)
        assert _exit_code(["check", str(path)]) == 2, replace
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and key in err, err


@given(st.text())
def test_c_comment_keeps_any_text_inside_a_block_comment(text):
    safe = c_comment(text)
    assert "*/" not in safe and "/*" not in safe
    assert all(" " <= ch <= "~" for ch in safe)
    assert len(safe) == len(text)


def test_deep_nesting_and_runs_too_long_for_memory_are_one_line(write_config, tmp_path, capsys):
    """50,000 nested brackets, duration = 1e9 s, ts = 1e-12 s, --duration 1e9: exit 2 with one line naming
    the key, before any array is allocated."""
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 50000 + "]" * 50000 + "\n")
    cases = [(["check", str(deep)], "nested too deeply"),
             (["check", str(write_config(replace={"duration = 2.0": "duration = 1e9"}, name="long.toml"))], "duration: "),
             (["check", str(write_config(replace={"ts = 0.001": "ts = 1e-12"}, name="fine.toml"))], "duration: "),
             (["simulate", str(write_config(name="ok.toml")), "--duration", "1e9", "--out", str(tmp_path / "sim")], "--duration: ")]
    for args, words in cases:
        assert _exit_code(args) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err and "Traceback" not in err, err
    assert not (tmp_path / "sim").exists()


def _children_named(pid: int, name: str) -> list[int]:
    """Live processes named ``name`` whose parent is ``pid`` or that were started by it (their session)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = open(f"/proc/{entry}/stat").read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        if comm.startswith(name) and fields[0] != "Z" and int(fields[1]) in (pid, 1):
            found.append(int(entry))
    return found


@pytest.mark.emulator
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killing_hil_ends_its_emulator(tmp_path, sig):
    """it3gen hil killed by SIGTERM (handled: it unwinds and stops QEMU) or SIGKILL (the kernel's parent-death
    signal stops QEMU): no QEMU of it is left running."""
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "hil", str(EXAMPLES / "flexible_joint.toml"),
                             "--target", "qemu-stm32f1", "--duration", "60", "--quiet", "--out", str(tmp_path / "hil")],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "stderr", "wb"),
                            start_new_session=True)
    deadline = time.monotonic() + 120
    qemu = []
    while not qemu and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.5)
        qemu = _children_named(proc.pid, "qemu-system")
        qemu = [q for q in qemu if int(open(f"/proc/{q}/stat").read().rsplit(")", 1)[1].split()[1]) == proc.pid]
    assert qemu, "QEMU never started"
    os.kill(proc.pid, sig)
    proc.wait(30)
    time.sleep(1.0)
    alive = [q for q in qemu if os.path.exists(f"/proc/{q}") and open(f"/proc/{q}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    assert not alive, f"QEMU {alive} still running after {sig.name}"
    if sig == signal.SIGTERM:
        assert proc.returncode == 128 + signal.SIGTERM
        assert "stopped by SIGTERM" in (tmp_path / "stderr").read_text()
