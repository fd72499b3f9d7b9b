"""The generated C of the four examples, held byte for byte by its SHA-256.

Every example in both numeric modes and both FLS evaluations (16 variants,
prefix ``ctl``, the ranges of the full design run) must render exactly the
C recorded in ``tests/golden/generated_c.json``. A refactoring of the
generator keeps them; a deliberate change of the generated C updates them:
run ``IT3GEN_UPDATE_GOLDEN=1 .venv/bin/python -m pytest tests/test_generated_golden.py``
and say in the commit why the C changed.
"""

import hashlib
import json
import os
from pathlib import Path

import pytest

from codegen.config import load_config
from codegen.lower import build_plan
from codegen.ranges import closed_loop_ranges
from codegen.render import render
from codegen.simulate import build_scenario

from conftest import EXAMPLES

GOLDEN = Path(__file__).parent / "golden" / "generated_c.json"
EXAMPLE_NAMES = ["patrol_robot", "flexible_joint", "two_link_manipulator", "inverted_pendulums"]
VARIANTS = [(numeric, fls_eval) for numeric in ("fixed", "float") for fls_eval in ("sparse", "dense")]
C_FILES = ("ctl_controller.c", "ctl_controller.h")


def _hashes(name: str) -> dict[str, dict[str, str]]:
    cfg = load_config(EXAMPLES / f"{name}.toml")
    scenario, out = build_scenario(cfg), {}
    ranges = closed_loop_ranges(scenario)
    for numeric, fls_eval in VARIANTS:
        plan = build_plan(scenario.controller, ranges, "ctl", numeric, fls_eval=fls_eval)
        files = render(plan)
        out[f"{name}/{numeric}/{fls_eval}"] = {f: hashlib.sha256(files[f].encode()).hexdigest() for f in C_FILES}
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", EXAMPLE_NAMES)
def test_generated_c_is_byte_identical(name):
    golden = json.loads(GOLDEN.read_text())
    got = _hashes(name)
    if os.environ.get("IT3GEN_UPDATE_GOLDEN") == "1":
        golden.update(got)
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    changed = sorted(f"{variant}: {f}" for variant, files in got.items() for f, h in files.items()
                     if golden[variant][f] != h)
    assert not changed, "generated C differs from tests/golden/generated_c.json: " + ", ".join(changed)
