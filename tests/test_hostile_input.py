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


@pytest.mark.slow
@pytest.mark.parametrize("setting, words", [
    ("channel[0].fls_a.inputs[0].scale=1e-40", "channel[0].fls_a.inputs[0].scale: xhat[x][0] / 1e-40 reaches"),
    ("channel[0].compensator.width=1e-300", "signal tanh_arg (s / width, width = 1e-300): its terms reach"),
    ("channel[0].epsilon=1e308", "signal brace ({Ĵa + Ĵb|u⁻| + δ̂ + eps u⁻ + cross} (56)): its terms reach inf"),
    ("channel[0].compensator.epsilon=1e-300", "signal s_den_inv: range +-1e+300 does not fit"),
])
def test_a_constant_beyond_its_c_type_is_refused_at_plan_time(tmp_path, capsys, setting, words):
    """Item 4: a constant the C's integers cannot hold (a 1e-40 input scale, a 1e-300 compensator width, a
    1e308 epsilon) is one line naming the signal, exit 2, and no C written (gcc would refuse it, or
    int64 arithmetic overflow)."""
    out = tmp_path / "gen"
    args = ["generate", str(EXAMPLES / "patrol_robot.toml"), "--set", "duration=0.2", "--set", setting,
            "--out", str(out), "--quiet"]
    assert _exit_code(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not out.exists()


def test_a_prefix_with_a_final_newline_is_refused(tmp_path, capsys):
    """Item 4: the prefix "ctl\\n" (a $ regex matches before it) is not a prefix: no file named with a newline."""
    out = tmp_path / "gen"
    assert _exit_code(["generate", str(EXAMPLES / "patrol_robot.toml"), "--prefix", "ctl\n", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--prefix" in err, err
    assert not out.exists()


THREE_INPUTS = "channel[0].fls_a.inputs=[{state=0, scale=0.6}, {state=1, scale=1.2}, {state=0, scale=0.6}]"


@pytest.mark.parametrize("settings, words", [
    (["channel[0].fls_a.sets=1000000000000000000000000000000"], "channel[0].fls_a.sets: must be <= 32, got 1,"),
    (["channel[0].fls_a.sets=60"], "channel[0].fls_a.sets: must be <= 32, got 60"),
    ([THREE_INPUTS, "channel[0].fls_a.sets=[16, 16, 17]"], "channel[0].fls_a.sets: sets [16, 16, 17] make 4,352 rules"),
    (["plant.substeps=1000000000"], "plant.substeps: must be <= 1,000, got 1,000,000,000"),
    (["channel[0].fls_b.sets=1"], "channel[0].fls_b.sets: must be >= 2"),
    (["channel[0].reference.amplitude=-1e308"], "channel[0].reference.amplitude: must be > 0"),
])
def test_sizes_and_counts_are_limited(capsys, settings, words):
    """Item 5: counts that made `check` run past 60 s (sets = 10^30, substeps = 10^9) or generate for
    minutes (sets = 60) are one line and exit 2, like more than 4,096 rules, fewer than 2 sets and a
    negative amplitude."""
    args = ["check", str(EXAMPLES / "patrol_robot.toml")] + [a for s in settings for a in ("--set", s)]
    assert _exit_code(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err


def test_counts_at_their_limits_are_accepted(capsys):
    """The limits refuse only beyond them: 16 x 16 x 16 = 4,096 rules and 1,000 substeps are a design."""
    args = ["check", str(EXAMPLES / "patrol_robot.toml"), "--set", THREE_INPUTS,
            "--set", "channel[0].fls_a.sets=[16, 16, 16]", "--set", "plant.substeps=1000"]
    assert _exit_code(args) == 0, capsys.readouterr().err
    assert "4096 rules" in capsys.readouterr().out


@pytest.mark.parametrize("data, words", [
    (b"ts = 0.001\n# \xe9t\xe9\n", "not UTF-8 text (byte 13 is 0xe9)"),
    ("ts = 0.001\n".encode("utf-16"), "not UTF-8 text (byte 0 is 0xff)"),
    (bytes(range(256)), "not UTF-8 text (byte 128 is 0x80)"),
    (b"ts = 0.001\x00\n", "not valid TOML"),
])
def test_any_bytes_are_one_line(tmp_path, capsys, data, words):
    """Item 5: a Latin-1, UTF-16 or binary file is one line naming the file and the first bad byte."""
    path = tmp_path / "bytes.toml"
    path.write_bytes(data)
    assert _exit_code(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"it3gen: error: {path}: {words}"), err


def test_a_device_is_read_only_up_to_the_size_limit(capsys):
    """Item 5: /dev/zero (endless) is refused after MAX_CONFIG_BYTES, not read until memory runs out."""
    assert _exit_code(["check", "/dev/zero"]) == 2
    assert "more than 1,048,576 bytes" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["check", str(EXAMPLES / "two_link_manipulator.toml")],
                                  ["simulate", str(EXAMPLES / "patrol_robot.toml"), "--duration", "0.05",
                                   "--no-plots", "--quiet"]])
def test_a_reader_that_went_away_is_no_traceback(tmp_path, args):
    """Item 9: stdout a pipe nobody reads (`it3gen ... | head` once head has exited): exit 1, nothing on
    stderr, no BrokenPipeError traceback."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    if args[0] == "simulate":
        args = args + ["--out", str(tmp_path / "sim")]
    try:
        done = subprocess.run([sys.executable, "-m", "codegen", *args], stdout=write_end, stderr=subprocess.PIPE,
                              text=True, cwd=ROOT, timeout=300)
    finally:
        os.close(write_end)
    assert done.returncode == 1 and done.stderr == "", done.stderr
