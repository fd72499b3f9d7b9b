"""The config loader under hostile input (issue 11): whatever the bytes, encoding, nesting, types or
magnitudes, ``it3gen check`` answers 0 or 2 with one line, never a traceback, within a few seconds.

Each case is a file written from an example: raw bytes, the example re-encoded or cut short, arrays
nested deeply, or the example's document with one value replaced (another type, an extreme number, a
huge count) or one key dropped or added. The slowest case is printed at the end (``pytest -s``).
"""

import contextlib
import io
import json
import math
import sys
import time
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from codegen.cli import main

from conftest import EXAMPLES

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

EXAMPLE_FILES = sorted(EXAMPLES.glob("*.toml"))
DOCUMENTS = {path.name: tomllib.loads(path.read_text()) for path in EXAMPLE_FILES}
CASE_SECONDS = 5.0            # a case slower than this is a failure (the loader must answer within seconds)
SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

_timings: list[tuple[float, str]] = []


@pytest.fixture(scope="module", autouse=True)
def slowest_case():
    """Print the case count and the slowest case of the module."""
    yield
    if _timings:
        seconds, label = max(_timings)
        print(f"\nconfig fuzz: {len(_timings)} cases, slowest {seconds:.3f} s: {label}")


# ---------------------------------------------------------------- a TOML writer for the mutated documents

_BARE_KEY = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes, which TOML shares, plus DEL, which JSON leaves raw."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(key: str) -> str:
    return key if key and set(key) <= _BARE_KEY else _toml_string(key)


def toml_text(value) -> str:
    """Any value of a parsed TOML document (tables inline) as TOML text."""
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_text(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    return value.isoformat()          # a date or time


def document_text(document: dict) -> str:
    return "".join(f"{_toml_key(key)} = {toml_text(value)}\n" for key, value in document.items())


def test_the_writer_round_trips_every_example():
    for name, document in DOCUMENTS.items():
        assert tomllib.loads(document_text(document)) == document, name


# ---------------------------------------------------------------- running a case

def check(path: Path, label: str) -> None:
    """``it3gen check`` on the file: exit 0, or exit 2 with one line naming the file; timed."""
    out, err = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")           # a warning would be more lines on the user's terminal
        try:
            code = main(["check", str(path)])
        except SystemExit as done:
            code = done.code
    seconds = time.perf_counter() - start
    _timings.append((seconds, label))
    message = err.getvalue()
    assert code in (0, 2), f"{label}: exit {code}: {message}"
    assert not caught, f"{label}: {caught[0].category.__name__}: {caught[0].message}"
    if code == 2:
        assert message.count("\n") == 1 and message.startswith(f"it3gen: error: {path}"), f"{label}: {message!r}"
    assert seconds < CASE_SECONDS, f"{label}: {seconds:.1f} s"


# ---------------------------------------------------------------- bytes, encodings, nesting

@SETTINGS
@given(st.binary(max_size=4096))
def test_any_bytes(tmp_path, data):
    path = tmp_path / "bytes.toml"
    path.write_bytes(data)
    check(path, f"{len(data)} random bytes")


@SETTINGS
@given(st.sampled_from(EXAMPLE_FILES), st.sampled_from(["utf-16", "utf-32", "utf-8-sig", "latin-1", "cp1252"]),
       st.text(alphabet="éßµ°±→θ", min_size=1, max_size=4))
def test_examples_in_other_encodings(tmp_path, example, encoding, accents):
    text = example.read_text().replace('# ', f"# {accents} ", 1)
    path = tmp_path / "encoded.toml"
    path.write_bytes(text.encode(encoding, errors="replace"))
    check(path, f"{example.name} in {encoding}")


@SETTINGS
@given(st.sampled_from(EXAMPLE_FILES), st.data())
def test_examples_cut_short(tmp_path, example, data):
    raw = example.read_bytes()
    cut = data.draw(st.integers(0, len(raw) - 1))
    path = tmp_path / "cut.toml"
    path.write_bytes(raw[:cut])
    check(path, f"{example.name} cut at byte {cut}")


@SETTINGS
@given(st.integers(1, 200_000), st.sampled_from(["ts = {open}", "x = {open}", "[channel]\nname = {open}"]),
       st.sampled_from([("[", "]"), ("{ a = ", "}")]), st.booleans())
def test_deep_nesting(tmp_path, depth, line, brackets, closed):
    open_, close = brackets
    text = line.format(open=open_ * depth + "1" + (close * depth if closed else ""))
    path = tmp_path / "nested.toml"
    path.write_text(text + "\n")
    check(path, f"nesting {depth} of {open_!r}")


# ---------------------------------------------------------------- types and magnitudes of one value

def _leaves(value, path=()):
    """Every (path, value) of a document, tables and arrays included."""
    yield path, value
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        yield from _leaves(item, path + (key,))


def _replaced(document, path, new):
    """A copy of the document with the value at ``path`` replaced (``new`` None: removed)."""
    if not path:
        return new if isinstance(new, dict) else {}
    head, rest = path[0], path[1:]
    if isinstance(document, dict):
        copy = dict(document)
        if rest or new is not None:
            copy[head] = _replaced(document[head], rest, new) if rest else new
        else:
            del copy[head]
        return copy
    copy = list(document)
    if rest or new is not None:
        copy[head] = _replaced(document[head], rest, new) if rest else new
    else:
        del copy[head]
    return copy


EXTREMES = [0, -1, 1, 2, 60, 10 ** 6, 10 ** 9, 10 ** 30, -(10 ** 30), 2 ** 63 - 1, -(2 ** 63),
            0.0, -0.0, 1e-300, -1e-300, 1e-40, 1e-12, 1e308, -1e308, 1e5, 3.5, math.inf, -math.inf, math.nan]
OTHER_TYPES = st.one_of(st.booleans(), st.text(max_size=40), st.lists(st.integers(-3, 3), max_size=5),
                        st.dictionaries(st.sampled_from(["kind", "x", "name", "scale"]), st.integers(0, 3), max_size=2),
                        st.lists(st.lists(st.floats(-2, 2), max_size=3), max_size=3),
                        st.lists(st.sampled_from(EXTREMES), min_size=1, max_size=4),
                        st.dates())
NEW_VALUES = st.one_of(st.sampled_from(EXTREMES), OTHER_TYPES, st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(-(2 ** 63), 2 ** 63 - 1))


@SETTINGS
@given(st.sampled_from(sorted(DOCUMENTS)), st.data(), st.one_of(st.none(), NEW_VALUES))
def test_one_value_replaced(tmp_path, name, data, new):
    """One value of an example (None: the key dropped) replaced by another type or an extreme magnitude."""
    document = DOCUMENTS[name]
    path, _ = data.draw(st.sampled_from(list(_leaves(document))[1:]))
    mutated = _replaced(document, path, new)
    file = tmp_path / "mutated.toml"
    file.write_text(document_text(mutated), encoding="utf-8")
    check(file, f"{name}: {'.'.join(map(str, path))} = {new!r}")


@SETTINGS
@given(st.sampled_from(sorted(DOCUMENTS)), st.data(), st.sampled_from(EXTREMES))
def test_one_number_at_an_extreme(tmp_path, name, data, new):
    """One number of an example (a count, a rate, a pole, a scale) at an extreme magnitude."""
    document = DOCUMENTS[name]
    numbers = [path for path, value in _leaves(document)
               if isinstance(value, (int, float)) and not isinstance(value, bool)]
    path = data.draw(st.sampled_from(numbers))
    file = tmp_path / "extreme.toml"
    file.write_text(document_text(_replaced(document, path, new)), encoding="utf-8")
    check(file, f"{name}: {'.'.join(map(str, path))} = {new!r}")


@SETTINGS
@given(st.sampled_from(sorted(DOCUMENTS)), st.data(), st.sampled_from(["sets", "order", "substeps", "inputs"]),
       st.sampled_from([10 ** 30, 10 ** 9, 10 ** 6, 4096, 200, 60]))
def test_counts_at_any_size(tmp_path, name, data, key, count):
    """A count (sets, order, substeps) or a list (the FLS inputs) of any size: answered within seconds."""
    document = DOCUMENTS[name]
    tables = [path for path, value in _leaves(document) if isinstance(value, dict)
              and (key in value or key in ("sets", "inputs") and "inputs" in value
                   or key == "order" and "output" in value or key == "substeps" and "model" in value)]
    path = data.draw(st.sampled_from(tables))
    table = dict(_leaves(document))[path]
    if key == "inputs":
        value = [table["inputs"][0]] * min(count, 4096)
    else:
        value = count
    file = tmp_path / "count.toml"
    file.write_text(document_text(_replaced(document, path + (key,), value)), encoding="utf-8")
    check(file, f"{name}: {'.'.join(map(str, path + (key,)))} = {count}")
