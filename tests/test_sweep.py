"""``it3gen sweep``: the grid, the checks before it runs, runs on a LocalCluster and on a scheduler, the summary.

Clusters here have at most 2 worker processes of 1 thread, and the runs are
MINIMAL_CONFIG's at 0.3 s.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from codegen.cli import main
from codegen.errors import ConfigError
from codegen.pipeline import SimulateOptions
from codegen.sweep import (LOCAL_HTTP, VARIANTS, Axis, Run, SweepOptions, csv_columns, grid_points, parse_variants,
                           parse_vary, plan_sweep, result_row, summarize)

from conftest import ROOT

FAST = ["--duration", "0.3", "--quiet"]
BAD_QC = "channel[0].Qc=[[1, 0], [0, 1]],[[1, 0], [0, -1]]"     # the second parses, its design fails


def _exit_code(args: list[str]) -> int:
    """main's return, or the status of the SystemExit of an argparse error."""
    try:
        return main(args)
    except SystemExit as done:
        return done.code


def _read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [dict(zip(rows[0], row)) for row in rows[1:]]


# ---------------------------------------------------------------- the grid


def test_values_split_on_the_commas_outside_brackets_and_quotes():
    assert parse_vary("plant.params.m = 1.2, 1.5 ,2").values == ("1.2", "1.5", "2")
    poles = parse_vary("channel[0].controller_poles=[-5, -5],[[-4, 1]],[-8,-8]")
    assert poles.key == "channel[0].controller_poles" and poles.values == ("[-5, -5]", "[[-4, 1]]", "[-8,-8]")
    assert parse_vary('channel[0].name="a,b",\'c,d\',"e\\",f"').values == ('"a,b"', "'c,d'", '"e\\",f"')
    assert parse_vary("x={ a = 1, b = 2 },{ a = 3 }").values == ("{ a = 1, b = 2 }", "{ a = 3 }")


@pytest.mark.parametrize("item, words", [
    ("plant.params.m=1,,2", ["plant.params.m", "empty value (value 2)"]),
    ("plant.params.m=1,", ["plant.params.m", "empty value"]),
    ("channel[0].controller_poles=[-5, -5],[-8", ["channel[0].controller_poles", "unclosed bracket"]),
    ("channel[0].controller_poles=[-5]],[-8]", ["channel[0].controller_poles", "unbalanced"]),
    ('channel[0].name="a,b', ["channel[0].name", "unclosed string"]),
    ("plant.params.m=1,abc", ["plant.params.m", "'abc' is not a TOML value"]),
    ("plant.params.m=1,2,1.0", ["plant.params.m", "1.0 repeats"]),
    ("plant.params.m", ["expected KEY=V1,V2"]),
])
def test_a_bad_vary_names_its_key(item, words):
    with pytest.raises(ConfigError) as err:
        parse_vary(item)
    assert err.value.key == "--vary"
    for word in words:
        assert word in str(err.value)


def test_the_grid_is_the_product_of_the_axes_last_fastest():
    axes = (Axis("a", ("1", "2")), Axis("b", ("[1, 2]", "3", "4")))
    points = grid_points(axes)
    assert len(points) == 6 and len(set(points)) == 6
    assert points[0] == (("a", "1"), ("b", "[1, 2]")) and points[1] == (("a", "1"), ("b", "3"))
    assert points[-1] == (("a", "2"), ("b", "4"))
    assert grid_points(()) == [()]                      # no --vary: the config itself
    with pytest.raises(ConfigError, match="a is varied twice"):
        grid_points((Axis("a", ("1",)), Axis("a", ("2",))))


def test_every_variant_is_simulate_options_and_names_are_checked():
    for name, fields in VARIANTS.items():
        SimulateOptions(**fields)                       # a misspelt field or kind fails here
    assert parse_variants("frozen, type1") == ("frozen", "type1")
    assert parse_variants("type3,bias,linear") == ("type3", "bias", "linear")
    with pytest.raises(ConfigError, match="'type4' is not a variant"):
        parse_variants("type3,type4")
    with pytest.raises(ConfigError, match="type3 is given twice"):
        parse_variants("type3,type3")


def test_the_plan_checks_every_grid_point_first(write_config):
    path = write_config()
    plan = plan_sweep(path, SweepOptions(vary=(parse_vary("plant.params.m=1.0,2.0"),), variants=("type3", "frozen")))
    assert len(plan.runs) == 4 and plan.outputs == ["x"]
    assert {run.seed for run in plan.runs} == {0}       # the config's own seed without --seeds
    assert plan.warnings == []
    plan = plan_sweep(path, SweepOptions(seeds=3, variants=("type1",)))
    assert [run.seed for run in plan.runs] == [0, 1, 2]
    assert plan.warnings == ["the config without a disturbance (plant.disturbance): the seeds give the same run"]
    with pytest.raises(ConfigError) as err:
        plan_sweep(path, SweepOptions(vary=(parse_vary("plant.params.m=1.0,-2.0"),)))
    assert err.value.key == "plant.params.m" and "grid point plant.params.m=-2.0" in err.value.message
    with pytest.raises(ConfigError) as err:
        plan_sweep(path, SweepOptions(vary=(parse_vary("channel[1].b=1.0"),)))
    assert err.value.key == "--vary" and "channel[1].b" in err.value.message


def test_usage_errors_are_one_line_and_exit_2(write_config, tmp_path, capsys):
    path = str(write_config())
    for args in (["--vary", "plant.params.m=1.0,-2.0"], ["--vary", "plant.params.m=1,abc"],
                 ["--variants", "type3,nope"], ["--seeds", "0"], ["--workers", "2", "--scheduler", "tcp://h:1"],
                 ["--scheduler", "nonsense"]):
        assert _exit_code(["sweep", path, "--out", str(tmp_path / "out"), *FAST, *args]) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_refused_within_its_timeout(write_config, tmp_path, capsys):
    with socket.socket() as s:                          # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.perf_counter()
    code = main(["sweep", str(write_config()), "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "1",
                 "--out", str(tmp_path / "out"), *FAST])
    assert code == 2 and time.perf_counter() - start < 8
    assert capsys.readouterr().err.startswith(f"it3gen: error: --scheduler: cannot connect to tcp://127.0.0.1:{port}")


def test_a_scheduler_without_workers_is_refused_within_its_timeout(write_config, tmp_path, capsys):
    from distributed import LocalCluster
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None, scheduler_kwargs=LOCAL_HTTP) as cluster:
        code = main(["sweep", str(write_config()), "--scheduler", cluster.scheduler_address, "--connect-timeout", "1",
                     "--out", str(tmp_path / "out"), *FAST])
    assert code == 2
    assert capsys.readouterr().err == (f"it3gen: error: --scheduler: {cluster.scheduler_address} has no worker "
                                       "(waited 1 s)\n")


# ---------------------------------------------------------------- the summary


def _fake_row(index, point, variant, seed, status, rms):
    run = Run(index, (("m", point),), variant, seed, "", "", (), None)
    if status == "failed":
        return result_row(run, error="RuntimeError: boom")
    measured = {"rms_e_tail": rms, "sqrt_sum_e2": rms, "sqrt_sum_u2": rms, "diagnostics": [{"u_saturated": 0.0}] * 2,
                "lost": [{"message": "lost"} if status == "lost" else None, None]}
    if status == "diverged":
        measured["diverged"] = {"time": 0.1, "signal": "u[x]"}
    return result_row(run, measured)


def test_the_summary_takes_medians_over_seeds_and_ratios_to_frozen():
    rng = np.random.default_rng(3)
    axes = (Axis("m", ("1", "2")),)
    rows, tails = [], {}
    for point in ("1", "2"):
        for variant in ("type3", "frozen"):
            for seed in range(3):
                rms = list(rng.uniform(0.1, 1.0, 2))
                rows.append(_fake_row(len(rows), point, variant, seed, "ok", rms))
                tails.setdefault((point, variant), []).append(rms)
    # a failed and a diverged run at m = 2 count in their columns, not in the medians
    rows.append(_fake_row(len(rows), "2", "type3", 3, "failed", None))
    rows.append(_fake_row(len(rows), "2", "type3", 4, "diverged", [1e6, 1e6]))
    rows.append(_fake_row(len(rows), "2", "type3", 5, "lost", [0.5, 0.5]))
    tails[("2", "type3")].append([0.5, 0.5])
    summary = summarize(rows, axes, ("type3", "frozen"), 2)
    assert [(e["point"]["m"], e["variant"]) for e in summary] == [("1", "type3"), ("1", "frozen"),
                                                                   ("2", "type3"), ("2", "frozen")]
    for entry in summary:
        expected = np.median(tails[(entry["point"]["m"], entry["variant"])], axis=0)
        frozen = np.median(tails[(entry["point"]["m"], "frozen")], axis=0)
        assert np.allclose(entry["median_rms_e_tail"], expected)
        assert np.allclose(entry["ratio_to_frozen"], expected / frozen)
    last = summary[2]
    assert (last["runs"], last["ok"], last["lost"], last["diverged"], last["failed"]) == (6, 3, 1, 1, 1)
    assert "ratio_to_frozen" not in summarize(rows, axes, ("type3",), 2)[0]


def test_a_run_that_ends_lost_or_diverged_is_a_result_not_a_failure():
    statuses = [_fake_row(0, "1", "type3", 0, status, [1.0, 1.0])["status"] for status in ("ok", "lost", "diverged")]
    assert statuses == ["ok", "lost", "diverged"]
    failed = _fake_row(0, "1", "type3", 0, "failed", None)
    assert failed["status"] == "failed" and failed["point"] == {"m": "1"} and failed["error"] == "RuntimeError: boom"


# ---------------------------------------------------------------- on a cluster


def test_a_sweep_on_a_local_cluster_of_two_workers(write_config, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["sweep", str(write_config()), "--vary", "plant.params.m=1.0,2.0", "--seeds", "2",
                 "--variants", "type3,frozen", "--workers", "2", "--out", str(out), *FAST])
    printed = capsys.readouterr().out
    assert code == 0, printed
    header, rows = _read_csv(out / "sweep.csv")
    assert header == csv_columns((Axis("plant.params.m", ()),), ["x"])
    assert len(rows) == 2 * 2 * 2 and [int(r["run"]) for r in rows] == list(range(8))
    assert {(r["plant.params.m"], r["variant"], r["seed"]) for r in rows} == {
        (m, v, s) for m in ("1.0", "2.0") for v in ("type3", "frozen") for s in ("0", "1")}
    assert all(r["status"] == "ok" and float(r["rms_e_tail[x]"]) > 0 and r["error"] == "" for r in rows)
    document = json.loads((out / "sweep.json").read_text(), parse_constant=pytest.fail)
    assert document["counts"]["ok"] == 8 and "local cluster of 2 workers" in document["cluster"]
    assert [run["point"]["plant.params.m"] for run in document["runs"]] == [1.0] * 4 + [2.0] * 4

    def tails(m: float, variant: str) -> list[float]:
        return [float(r["rms_e_tail[x]"]) for r in rows if float(r["plant.params.m"]) == m and r["variant"] == variant]

    for entry in document["summary"]:          # the summary is the median of the csv's rows
        m, variant = entry["point"]["plant.params.m"], entry["variant"]
        assert entry["median_rms_e_tail"][0] == pytest.approx(np.median(tails(m, variant)))
        assert entry["ratio_to_frozen"][0] == pytest.approx(np.median(tails(m, variant)) / np.median(tails(m, "frozen")))
    assert "| plant.params.m | variant | runs | median tail RMS e[x] | / frozen [x] |" in printed


@pytest.fixture(scope="module")
def scheduler():
    """A running distributed.LocalCluster of 2 worker processes, 1 thread each; its scheduler's address."""
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      scheduler_kwargs=LOCAL_HTTP) as cluster:
        yield cluster.scheduler_address


def test_a_failing_grid_point_is_a_row_with_its_parameters_and_exit_1(write_config, tmp_path, capsys, scheduler):
    out = tmp_path / "out"
    code = main(["sweep", str(write_config()), "--vary", BAD_QC, "--vary", "plant.params.m=1.0,2.0",
                 "--variants", "type3", "--scheduler", scheduler, "--out", str(out), *FAST])
    err = capsys.readouterr().err
    assert code == 1
    _, rows = _read_csv(out / "sweep.csv")
    assert len(rows) == 4
    failed = [r for r in rows if r["status"] == "failed"]
    assert {r["plant.params.m"] for r in failed} == {"1.0", "2.0"}
    assert all(r["channel[0].Qc"] == "[[1, 0], [0, -1]]" and r["rms_e_tail[x]"] == "" for r in failed)
    assert all("channel[0].Qc: must be symmetric positive definite" in r["error"] for r in failed)
    assert all(r["status"] == "ok" for r in rows if r not in failed)
    assert "run 2 (channel[0].Qc=[[1, 0], [0, -1]], plant.params.m=1.0, type3, seed 0) failed" in err
    assert err.strip().endswith(f"2 of 4 runs failed; their rows are in {out}/sweep.csv")


def test_a_sweep_on_a_running_scheduler(write_config, tmp_path, capsys, scheduler):
    out = tmp_path / "out"
    code = main(["sweep", str(write_config()), "--vary", "channel[0].controller_poles=[-5, -5],[-8, -8]",
                 "--variants", "type1,frozen", "--scheduler", scheduler, "--out", str(out), *FAST])
    assert code == 0
    document = json.loads((out / "sweep.json").read_text())
    assert document["cluster"] == f"the cluster at {scheduler} (2 workers)" and document["counts"]["ok"] == 4
    assert [run["point"]["channel[0].controller_poles"] for run in document["runs"]] == [[-5, -5]] * 2 + [[-8, -8]] * 2
    faster = {run["variant"]: run["rms_e_tail"][0] for run in document["runs"][2:]}
    slower = {run["variant"]: run["rms_e_tail"][0] for run in document["runs"][:2]}
    assert faster != slower                             # the grid value reached the workers


@pytest.mark.slow
def _interruptible() -> None:
    """In the child before exec: SIGINT at its default and unblocked, as in a shell's foreground job,
    whatever the test runner's own disposition (ignored and blocked signals are inherited across exec)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_ctrl_c_cancels_the_runs_and_closes_the_cluster(write_config, tmp_path):
    """SIGINT to the process group, as a terminal's ctrl-C: exit 130, one line, no worker left."""
    psutil = pytest.importorskip("psutil")
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "sweep", str(write_config()), "--seeds", "40",
                             "--variants", "type3", "--duration", "1", "--workers", "1",
                             "--out", str(tmp_path / "out")],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_interruptible)
    try:
        for line in proc.stderr:                       # wait until the runs are submitted
            if "0/40 runs" in line:
                break
        assert proc.poll() is None
        workers = psutil.Process(proc.pid).children(recursive=True)
        assert workers
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "Traceback" not in err and err.strip().endswith("it3gen: interrupted"), err
    assert not (tmp_path / "out").exists()              # nothing written: not even the directory
    time.sleep(0.5)
    assert not [w for w in workers if w.is_running() and w.status() != psutil.STATUS_ZOMBIE]
