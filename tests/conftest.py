"""Shared fixtures: paths, a minimal valid design, a CLI runner, and the emulator guard.

The guard holds the ``emulator`` marker to its meaning: a test without it
that starts QEMU or simavr (itself or through the CLI) fails.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

# One profile cache per test session (codegen/profile.py), shared with the CLI subprocesses:
# each design's profiling run is paid once per session, never taken from an earlier one.
os.environ.setdefault("IT3GEN_CACHE_DIR", tempfile.mkdtemp(prefix="it3gen-test-cache-"))

# A small, fast, valid design (second-order plant, 2-input FLS for a, b known).
MINIMAL_CONFIG = """\
ts = 0.001
duration = 2.0

[plant]
model = "stepper_robot"

[[channel]]
name = "x"
order = 2
output = "position"
input = "force"
controller_poles = [-5, -5]
observer_poles = [-20, -20]
b = 0.5
u_limit = 50.0

[channel.reference]
kind = "sine"
amplitude = 0.2
frequency = 1.0

[channel.fls_a]
kind = "type3"
inputs = [{ state = 0, scale = 0.5 }, { state = 1, scale = 0.5 }]
sets = 3
lower_width = 0.4
upper_width = 0.8
sigma = [[0.2, 0.4], [0.6, 0.8]]

[channel.adaptation]
gamma_theta_a = 10.0
"""


@pytest.fixture
def write_config(tmp_path):
    """Write a config text (default: MINIMAL_CONFIG, edited by replacements) to a file."""
    def write(text: str = MINIMAL_CONFIG, replace: dict | None = None, name: str = "design.toml") -> Path:
        for old, new in (replace or {}).items():
            assert old in text, f"test bug: {old!r} not in config"
            text = text.replace(old, new)
        path = tmp_path / name
        path.write_text(text)
        return path
    return write


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``it3gen`` as a user would (a fresh interpreter)."""
    return subprocess.run([sys.executable, "-m", "codegen", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=600)


class HiddenState:
    """The float reference seen as a board sees it (``reports_estimates`` False): no ê, θ or bounds,
    diagnostics NaN."""

    def __init__(self, controller):
        from codegen.contract import ExternalChannelState, ExternalDiagnostics
        self.inner = controller
        self.freeze_adaptation = False
        self.reports_estimates = False
        self._external = ExternalChannelState, ExternalDiagnostics

    def initial_state(self):
        self._state = self.inner.initial_state()
        return self._hide()

    def _hide(self):
        return [self._external[0](np.full(st.ehat.shape, np.nan), st.u) for st in self._state]

    def step(self, state, y, refs, s_override=None):
        u, self._state, _ = self.inner.step(self._state, y, refs)
        return u, self._hide(), [self._external[1]() for _ in u]


def require_tool(name: str) -> str:
    """The path of a C tool (a compiler, objdump), or the test skipped when it is not installed."""
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} is not installed")
    return path


def compile_c(args: list, cwd: Path | None = None) -> None:
    """Run a compiler or linker command; it must succeed without a word on stderr."""
    done = subprocess.run([str(a) for a in args], capture_output=True, text=True, cwd=cwd, timeout=120)
    assert done.returncode == 0 and not done.stderr.strip(), f"{' '.join(map(str, args))}\n{done.stderr[-3000:]}"


def run_lines(exe: Path, lines: list[str]) -> list[str]:
    """Run a host C harness that reads commands on stdin, one a line; its output lines. It must exit 0 with
    nothing on stderr (sanitizers stop at their first finding and print it there)."""
    r = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=60,
                       env={"ASAN_OPTIONS": "abort_on_error=1:detect_leaks=1", "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert r.returncode == 0, f"harness failed ({r.returncode}):\n{r.stderr[-3000:]}"
    assert not r.stderr, r.stderr[-3000:]
    return r.stdout.splitlines()


EMULATORS = ("qemu-system-arm", "qemu-system-avr", "simavr")


@pytest.fixture(scope="session")
def _emulator_stubs(tmp_path_factory):
    """A directory of stand-ins for the emulators, each logging its start and failing."""
    stubs = tmp_path_factory.mktemp("emulator-stubs")
    log = stubs / "started.log"
    log.touch()
    for exe in EMULATORS:
        stub = stubs / exe
        stub.write_text(f'#!/bin/sh\necho {exe} >> "{log}"\n'
                        f'echo "{exe}: not started, the test is not marked emulator" >&2\nexit 126\n')
        stub.chmod(0o755)
    return stubs, log


@pytest.fixture(autouse=True)
def _emulators_only_where_marked(request, _emulator_stubs, monkeypatch):
    """Outside ``@pytest.mark.emulator`` the emulators on PATH are the stubs, and starting one fails the test.

    The test's PATH is set for the test and its function-scoped fixtures (and inherited by
    the CLI subprocesses they run), not for module- or session-scoped fixtures.
    """
    if request.node.get_closest_marker("emulator"):
        yield
        return
    stubs, log = _emulator_stubs
    monkeypatch.setenv("PATH", f"{stubs}{os.pathsep}{os.environ.get('PATH', '')}")
    before = log.stat().st_size
    yield
    with open(log) as f:
        f.seek(before)
        started = f.read().split()
    assert not started, f"{', '.join(sorted(set(started)))} started by a test not marked emulator"
