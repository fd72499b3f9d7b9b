"""The structure the code relies on: layering, the controller contract, the typed plan and its emitters."""

import ast
import dataclasses
import typing
from pathlib import Path

import numpy as np
import pytest

from codegen import emit, ir, pipeline
from codegen.config import load_config
from codegen.contract import StepController
from codegen.errors import ConfigError
from codegen.lower import build_plan
from codegen.ranges import closed_loop_ranges
from codegen.simulate import build_scenario

from conftest import EXAMPLES, ROOT

TEMPLATES = ROOT / "templates"


def _imports(path: Path) -> set[str]:
    """Every module a Python file imports (relative imports resolved within its package)."""
    package = path.parent.name
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            found.add(f"{package}.{node.module or ''}".rstrip(".") if node.level else node.module)
    return found


def test_hil_imports_nothing_of_codegen():
    """The link to boards is the lower layer: codegen uses hil, never the other way (no import cycle)."""
    for path in (ROOT / "hil").glob("*.py"):
        assert not {m for m in _imports(path) if m.split(".")[0] == "codegen"}, path.name


def test_the_contract_is_a_neutral_module():
    assert not {m for m in _imports(ROOT / "codegen" / "contract.py") if m.startswith("codegen")}


@pytest.fixture(scope="module")
def minimal_plan(tmp_path_factory):
    from conftest import MINIMAL_CONFIG
    path = tmp_path_factory.mktemp("plan") / "design.toml"
    path.write_text(MINIMAL_CONFIG.replace("u_limit = 50.0", "u_limit = 10000.0"))
    scenario = build_scenario(load_config(path), duration=0.5)
    return scenario, build_plan(scenario.controller, closed_loop_ranges(scenario), "tp", "fixed")


def test_every_controller_meets_the_contract(minimal_plan, tmp_path):
    """The float reference, the host C and a board all satisfy StepController."""
    from codegen.board import BoardController
    from codegen.fileio import write_directory
    from codegen.render import render
    from codegen.verify import CController, CLibrary, compile_shared
    import json
    scenario, plan = minimal_plan
    files = render(plan)
    write_directory(files, tmp_path / "gen")
    layout = json.loads(files["layout.json"])
    clib = CLibrary(compile_shared(tmp_path / "gen", tmp_path, "tp"), layout)
    controllers = [scenario.controller, CController(clib, 1), BoardController(board=None, layout=layout)]
    for ctrl in controllers:
        assert isinstance(ctrl, StepController), type(ctrl).__name__
    assert [c.reports_estimates for c in controllers] == [True, True, False]
    # the contract is what simulate.run uses: the C steps like the reference
    state = controllers[1].initial_state()
    u, state, diags = controllers[1].step(state, np.array([0.01]), [np.zeros(3)])
    assert u.shape == (1,) and np.isfinite(u[0]) and len(state) == len(diags) == 1


def test_the_plan_is_immutable(minimal_plan):
    _, plan = minimal_plan
    ch = plan.channels[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ch.u_frac = 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        ch.fls[0].update_shift = 2
    with pytest.raises(TypeError):
        ch.signals["u"] = ch.signals["e1"]
    assert isinstance(ch.ops, tuple) and isinstance(ch.fls[0].inputs, tuple)


def test_every_operation_has_an_emitter_and_an_unknown_one_is_refused(minimal_plan):
    _, plan = minimal_plan
    assert set(typing.get_args(ir.Op)) == set(emit.EMITTERS)
    target = emit.Target("tp", fixed=True, sparse=True)
    for op in plan.channels[0].pre_ops + plan.channels[0].ops:
        assert emit.emit(op, target).endswith("\n")

    @dataclasses.dataclass(frozen=True)
    class Unknown:
        out: None = None
    with pytest.raises(TypeError, match="no C emitter for operation Unknown"):
        emit.emit(Unknown(), target)


def test_the_templates_take_numbers_from_the_plan():
    """No template quantises a value or picks a format: the plan (lower.py) does."""
    for path in TEMPLATES.glob("*.j2"):
        text = path.read_text()
        for helper in ("q(", "q64(", "cbits(", "frac_bits(", "bit_length"):
            assert helper not in text, f"{path.name} computes with {helper}"


def test_gains_are_named_beside_their_values(minimal_plan):
    _, plan = minimal_plan
    from codegen.render import render
    c = render(plan)["tp_controller.c"]
    design = minimal_plan[0].designs[0]
    assert f"/* -Kc[0] = {emit.real(-design.Kc[0])} */" in c
    assert "/* kappa = " in c and "/* Bd[0] = " in c


def test_accumulator_words_rebuild_the_box(minimal_plan):
    _, plan = minimal_plan
    for acc in plan.channels[0].accs.values():
        (hh, hl), (lh, ll) = acc.high_words, acc.low_words
        assert hh * 65536 + hl == acc.high_ext and lh * 65536 + ll == acc.low_ext
        assert 0 <= hl < 65536 and 0 <= ll < 65536
        assert acc.low_ext * 2.0 ** -(acc.frac + 16) >= acc.low
        assert acc.high_ext * 2.0 ** -(acc.frac + 16) <= acc.high


def test_pipeline_options_are_checked_without_argparse():
    with pytest.raises(ConfigError, match="--prefix"):
        pipeline.CodegenOptions(prefix="9x")
    with pytest.raises(ConfigError, match="--prefix"):
        pipeline.CodegenOptions(prefix="ctl\n")
    with pytest.raises(ConfigError, match="--headroom"):
        pipeline.CodegenOptions(headroom=1.0)
    with pytest.raises(ConfigError, match="--numeric"):
        pipeline.CodegenOptions(numeric="double")
    with pytest.raises(ConfigError, match="exactly one of --target and --port"):
        pipeline.HilOptions()
    with pytest.raises(ConfigError, match="exactly one of --target and --port"):
        pipeline.HilOptions(target="host", port="/dev/ttyUSB0")


@pytest.mark.slow
def test_pipeline_generate_is_a_library_call(tmp_path):
    """generate with typed options: the C, its layout and the plan come back; nothing parses arguments."""
    config = load_config(EXAMPLES / "flexible_joint.toml")
    done = pipeline.generate(config, tmp_path / "gen", pipeline.CodegenOptions(prefix="fj", numeric="float"))
    assert (tmp_path / "gen" / "fj_controller.c").is_file() and done.layout["numeric"] == "float"
    assert done.plan.prefix == "fj" and "fj_controller.h" in done.files
