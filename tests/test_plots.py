"""The plots of a run: every label inside the canvas, the control labelled by its input, the new plots."""

import dataclasses

import pytest

from codegen.config import load_config
from codegen.plots import control_figure, plot_builders
from codegen.simulate import build_scenario, run, write_outputs

from conftest import HiddenState
from test_diagnostics import FLS_B


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    from conftest import MINIMAL_CONFIG
    text = MINIMAL_CONFIG
    for old, new in FLS_B.items():
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("plots") / "design.toml"
    path.write_text(text)
    return run(build_scenario(load_config(path), duration=0.3))


def _outside(fig) -> list[str]:
    """The axis labels and titles of a figure that are drawn (partly) outside its canvas."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.canvas.get_width_height()
    out = []
    for ax in fig.axes:
        for text in (ax.xaxis.label, ax.yaxis.label, ax.title):
            box = text.get_window_extent(renderer)
            if text.get_text() and not (box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height):
                out.append(text.get_text())
    return out


def test_every_label_is_inside_the_canvas(result):
    import matplotlib.pyplot as plt
    builders = plot_builders(result)
    assert set(builders) == {"tracking.png", "errors.png", "control.png", "adaptation.png", "approximation.png"}
    for name, build in builders.items():
        fig = build(result)
        assert any(ax.get_xlabel() == "t [s]" for ax in fig.axes), name
        assert _outside(fig) == [], name
        plt.close(fig)


def test_the_control_is_labelled_with_its_input(result):
    import matplotlib.pyplot as plt
    fig = control_figure(result)
    assert fig.axes[0].get_ylabel() == "u [force]"
    plt.close(fig)


def test_the_new_plots_are_written_and_a_board_run_has_none(result, tmp_path):
    write_outputs(result, tmp_path)
    for png in ("adaptation.png", "approximation.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {p.name for p in result.files} >= {"trace.csv", "metrics.json", "adaptation.png", "approximation.png"}
    board = dataclasses.replace(result.scenario, controller=HiddenState(result.scenario.controller))
    assert set(plot_builders(run(dataclasses.replace(board, n_steps=50)))) == {"tracking.png", "errors.png",
                                                                                 "control.png"}
