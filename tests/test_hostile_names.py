"""Names and strings that reach the generated C (issue 11, item 1): checked by full match, or made safe."""

import re

from hypothesis import given, strategies as st

from codegen.cli import main
from codegen.render import c_comment

from conftest import EXAMPLES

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
