"""PNG plots of a closed-loop run, in the manner of the paper's Figs. 5-11.

Each plot is built by a ``*_figure`` function (the figure, not saved, so a
test can measure it) and written by :func:`plot_run`. Every figure uses
matplotlib's constrained layout, which keeps axis labels and titles inside
the canvas.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .controller import LinearController  # noqa: E402
from .fileio import atomic_write  # noqa: E402


def save_png(fig, path: Path) -> Path:
    """Write the figure atomically as a PNG and close it."""
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)
    plt.close(fig)
    return path


def _title(result) -> str:
    sc = result.scenario
    variant = "linear, no FLS" if isinstance(sc.controller, LinearController) else f"{sc.fls_kind or 'config'} FLS"
    return f"{Path(sc.config.source).stem} ({variant})"


def _axes(rows: int, cols: int, width: float, row_height: float):
    return plt.subplots(rows, cols, figsize=(width, row_height * rows + 0.6), squeeze=False, sharex=True,
                        layout="constrained")


def _limit(ax, value: float, label: str, near: bool, **style) -> None:
    """A bound as a dotted line when the data comes near it, else only named in the legend
    (a line far off would squash the data)."""
    if near:
        ax.axhline(value, ls=":", lw=0.8, label=label, **style)
    else:
        ax.plot([], [], " ", label=f"{label} (off the plot)")


def _reaches(data, bound: float) -> bool:
    """The data gets at least half way from 0 to ``bound`` (either sign)."""
    data = np.asarray(data)
    data = data[np.isfinite(data)]
    if data.size == 0:
        return False
    return bool(data.max() >= bound / 2) if bound > 0 else bool(data.min() <= bound / 2)


def tracking_figure(result):
    """Reference, output and estimate x̂₁ of every channel (Figs. 5, 7, 9, 11); with measurement noise,
    the measured y (thin, light) under the true y (bold)."""
    names, n = result.channel_names, result.steps
    t = result.t[:n]
    fig, axes = _axes(len(names), 1, 8, 2.8)
    noisy = result.scenario.plant.noise_std
    for c, ax in enumerate(axes[:, 0]):
        if noisy[c] > 0:
            ax.plot(t, result.y[:n, c], color="lightsteelblue", lw=0.5, label="measured y + n")
        ax.plot(t, result.r[:n, c], "k--", lw=1.2, label="reference r")
        ax.plot(t, result.y_true[:n, c], "b", lw=1.8 if noisy[c] > 0 else 1.0,
                label="true output y" if noisy[c] > 0 else "output y")
        ax.plot(t, result.xhat[c][:n, 0], "r:", lw=1.0, label="estimate x̂₁")
        ax.set_ylabel(names[c])
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0, 0].set_title(f"Tracking: {_title(result)}")
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def errors_figure(result):
    """Tracking error and state estimation errors of every channel."""
    names, n = result.channel_names, result.steps
    t = result.t[:n]
    fig, axes = _axes(len(names), 2, 11, 2.8)
    for c in range(len(names)):
        axes[c, 0].plot(t, result.y_true[:n, c] - result.r[:n, c], "b", lw=1.0)
        axes[c, 0].set_ylabel(f"e₁ [{names[c]}]")
        for j in range(result.x[c].shape[1]):
            axes[c, 1].plot(t, result.x[c][:n, j] - result.xhat[c][:n, j], lw=0.9,
                            label=f"x{j + 1} − x̂{j + 1}")
        axes[c, 1].set_ylabel(f"estimation error [{names[c]}]")
        axes[c, 1].legend(loc="best", fontsize=7)
        for ax in axes[c]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("Tracking error y − r (true y)")
    axes[0, 1].set_title("State estimation errors")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return fig


def control_figure(result):
    """Control u (labelled with the plant input it drives) and compensator u_s of every channel."""
    channels, n = result.scenario.config.channels, result.steps
    t = result.t[:n]
    fig, axes = _axes(len(channels), 1, 8, 2.6)
    for c, (ch, ax) in enumerate(zip(channels, axes[:, 0])):
        ax.plot(t, result.u[:n, c], "b", lw=0.9, label=f"u of channel {ch.name}")
        ax.plot(t, result.u_s[:n, c], "g", lw=0.8, alpha=0.8, label="compensator u_s")
        for limit in ch.u_range:
            if limit != 0:
                _limit(ax, limit, f"u_limit {limit:g}", _reaches(result.u[:n, c], limit), color="r")
        ax.set_ylabel(f"u [{ch.input}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0, 0].set_title(f"Control: {_title(result)}")
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def adaptation_figure(result):
    """The adaptive bounds Ĵa, Ĵb, δ̂ of (38) and max |θa|, max |θb| of (36), with their limits."""
    channels, n = result.scenario.config.channels, result.steps
    t = result.t[:n]
    fig, axes = _axes(len(channels), 2, 11, 2.8)
    for c, ch in enumerate(channels):
        ad = ch.adaptation
        left, right = axes[c]
        left.plot(t, result.Ja[:n, c], lw=1.0, label="Ĵa")
        if ch.fls_b is not None or ad.Jb0 > 0:
            left.plot(t, result.Jb[:n, c], lw=1.0, label="Ĵb")
        left.plot(t, result.delta[:n, c], lw=1.0, label="δ̂")
        if ad.bound == "projection":
            bounds = np.concatenate([result.Ja[:n, c], result.Jb[:n, c], result.delta[:n, c]])
            _limit(left, ad.J_max, f"J_max = {ad.J_max:g}", _reaches(bounds, ad.J_max), color="r")
            if ad.delta_max != ad.J_max:
                _limit(left, ad.delta_max, f"delta_max = {ad.delta_max:g}", _reaches(bounds, ad.delta_max),
                       color="m")
        left.set_ylabel(f"bounds [{ch.name}]")
        right.plot(t, result.theta_a_max_abs[:n, c], "b", lw=1.0, label="max |θa|")
        if ch.fls_b is not None:
            right.plot(t, result.theta_b_max_abs[:n, c], "g", lw=1.0, label="max |θb|")
        if ad.bound == "projection":
            box = max(map(abs, ch.fls_a.theta_range))
            _limit(right, box, f"θa box {box:g}", _reaches(result.theta_a_max_abs[:n, c], box), color="b")
            if ch.fls_b is not None:
                box = max(map(abs, ch.fls_b.theta_range))
                _limit(right, box, f"θb box {box:g}", _reaches(result.theta_b_max_abs[:n, c], box), color="g")
        right.set_ylabel(f"consequents [{ch.name}]")
        for ax in (left, right):
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
    axes[0, 0].set_title(f"Adaptive bounds (38): {_title(result)}")
    axes[0, 1].set_title("Largest consequent (36)")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return fig


def approximation_figure(result):
    """â against the plant's true a and b̂ against its true b (18), every channel."""
    channels, n = result.scenario.config.channels, result.steps
    t = result.t[:n]
    fig, axes = _axes(len(channels), 2, 11, 2.8)
    for c, ch in enumerate(channels):
        left, right = axes[c]
        left.plot(t, result.a_true[:n, c], "k", lw=1.0, label="a (plant)")
        left.plot(t, result.a_hat[:n, c], "r--", lw=0.9, label="â")
        left.set_ylabel(f"a [{ch.name}]")
        right.plot(t, result.b_true[:n, c], "k", lw=1.0, label="b (plant)")
        right.plot(t, result.b_hat[:n, c], "r--", lw=0.9, label="b̂" if ch.fls_b else "b (known)")
        b_seen = np.abs(result.b_hat[:n, c])
        floor = ch.b_sign * ch.b_min                      # |b̂| >= b_min on the side of b's sign
        _limit(right, floor, f"{'' if ch.b_sign > 0 else '-'}b_min = {floor:g}",
               bool(np.isfinite(b_seen).any() and np.nanmin(b_seen) <= 2 * ch.b_min), color="m")
        right.set_ylabel(f"b [{ch.name}]")
        for ax in (left, right):
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
    axes[0, 0].set_title(f"Approximation of a: {_title(result)}")
    axes[0, 1].set_title("Approximation of b")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return fig


def plot_builders(result) -> dict:
    """File name -> figure builder of every plot of a run; adaptation and approximation only when
    the controller shows its state (``result.reports_adaptation``)."""
    builders = {"tracking.png": tracking_figure, "errors.png": errors_figure, "control.png": control_figure}
    if result.reports_adaptation:
        builders |= {"adaptation.png": adaptation_figure, "approximation.png": approximation_figure}
    return builders


def plot_run(result, out_dir: Path) -> list[Path]:
    """Every plot of :func:`plot_builders` as a PNG in ``out_dir``."""
    return [save_png(build(result), out_dir / name) for name, build in plot_builders(result).items()]


def ablation_figure(summary: dict):
    """Tail RMS of the tracking error per ablation variant (codegen.ablation), a bar per channel, log
    scale (no bar where there is no positive figure); the status of a variant not ok (diverged, lost,
    failed) written at the foot of its bars."""
    names, outputs = list(summary["variants"]), summary["outputs"]
    fig, ax = plt.subplots(figsize=(1.3 * len(names) + 3, 4), layout="constrained")
    width = 0.8 / len(outputs)
    x = np.arange(len(names))
    for c, output in enumerate(outputs):
        tails = [np.nan if e["rms_e_tail"] is None else e["rms_e_tail"][c] for e in summary["variants"].values()]
        heights = np.array([v if np.isfinite(v) and v > 0 else np.nan for v in tails])
        ax.bar(x + (c - (len(outputs) - 1) / 2) * width, heights, width, label=output)
    ax.set_yscale("log")
    for i, entry in enumerate(summary["variants"].values()):
        if entry["status"] != "ok":
            ax.annotate(entry["status"], (x[i], 0.02), xycoords=("data", "axes fraction"), ha="center",
                        rotation=90, fontsize=8, color="r")
    ax.set_xticks(x, names)
    ax.set_ylabel("tail RMS of e = y − r (last quarter)")
    ax.set_title(f"Ablation: {Path(summary['source']).stem}, T = {summary['T']:g} s")
    ax.grid(alpha=0.3, axis="y", which="both")
    if len(outputs) > 1:
        ax.legend(fontsize=8)
    return fig


def robot_figures(trace: dict, summary: dict) -> dict:
    """The virtual robot's run (it3gen robot-sim): ``robot_tracking`` (r, the true position and the measured
    y; the tracking error) and ``robot_drive`` (the force u, the step rate, lost steps and the robot's
    state with each fault's onset)."""
    t = trace["t"]
    r, y = trace["r_um"] * 1e-6, trace["y_um"] * 1e-6
    title = f"virtual robot, {summary['T']:g} s at ts = {summary['ts'] * 1e3:g} ms"
    fig, ax = _axes(2, 1, 8.0, 2.4)
    ax[0, 0].plot(t, r, lw=1.0, label="r")
    ax[0, 0].plot(t, trace["position_true"], lw=1.0, label="true position")
    ax[0, 0].plot(t, y, lw=0.8, ls="--", label="measured y")
    ax[0, 0].set_ylabel("m")
    ax[0, 0].legend(loc="upper right", fontsize=8)
    ax[0, 0].set_title(title)
    ax[1, 0].plot(t, (trace["position_true"] - r) * 1e3, lw=0.8)
    ax[1, 0].set_ylabel("e = position - r (mm)")
    ax[1, 0].set_xlabel("t (s)")
    figures = {"robot_tracking": fig}

    fig, ax = _axes(3, 1, 8.0, 2.0)
    ax[0, 0].plot(t, trace["u_mN"] * 1e-3, lw=0.8)
    ax[0, 0].set_ylabel("u (N)")
    ax[0, 0].set_title(title)
    ax[1, 0].plot(t, trace["rate"], lw=0.8, label="commanded rate")
    ax[1, 0].set_ylabel("microsteps/s")
    lost = ax[1, 0].twinx()
    lost.plot(t, trace["lost_microsteps"], lw=0.8, color="tab:red", label="lost microsteps")
    lost.set_ylabel("lost microsteps", color="tab:red")
    ax[2, 0].step(t, trace["state"], where="post", lw=0.8)
    ax[2, 0].set_yticks([0, 1, 2, 3, 4], ["boot", "running", "stopping", "stopped", "done"])
    for entry in summary.get("injected", []):
        ax[2, 0].axvline(entry["at"], color="tab:red", ls=":", lw=0.8)
        ax[2, 0].annotate(entry["kind"], (entry["at"], 3.5), fontsize=8, color="tab:red")
    ax[2, 0].set_xlabel("t (s)")
    figures["robot_drive"] = fig
    return figures


def monitor_figure(telemetry: dict, title: str, fault_bits: dict[str, int], fig=None):
    """The robot's radio telemetry (it3gen monitor, hil/monitor.py): r and y; the force u; the adaptive
    quantities max |θa|, Ĵa, δ̂; the faults, a row per bit that was set. ``telemetry`` holds the columns of
    telemetry.csv (SI units); ``fig``: a figure of this function to draw again (the live window)."""
    if fig is None:
        fig, ax = _axes(4, 1, 8.0, 2.0)
    else:
        ax = np.array(fig.axes).reshape(4, 1)
        for a in ax[:, 0]:
            a.cla()
    t = np.asarray(telemetry["t"], dtype=float)
    ax[0, 0].plot(t, np.asarray(telemetry["r"]) * 1e3, lw=1.0, label="r")
    ax[0, 0].plot(t, np.asarray(telemetry["y"]) * 1e3, lw=0.8, ls="--", label="y")
    ax[0, 0].set_ylabel("mm")
    ax[0, 0].legend(loc="upper right", fontsize=8)
    ax[0, 0].set_title(title)
    ax[1, 0].plot(t, telemetry["u"], lw=0.8)
    ax[1, 0].set_ylabel("u (N)")
    # a log scale: the three live on different scales (Example 1: θa near 1, Ĵa and δ̂ near 1e-4); a zero
    # (the telemetry's binary16 rounds below 6e-8 to it) is not drawn
    for name, label in (("theta_a_max", "max |θa|"), ("ja_hat", "Ĵa"), ("delta_hat", "δ̂")):
        values = np.asarray(telemetry[name], dtype=float)
        ax[2, 0].plot(t, np.where(values > 0, values, np.nan), lw=0.8, label=label)
    if any(np.any(np.asarray(telemetry[n], dtype=float) > 0) for n in ("theta_a_max", "ja_hat", "delta_hat")):
        ax[2, 0].set_yscale("log")
    ax[2, 0].set_ylabel("y⁽ⁿ⁾ units (m/s²)")
    ax[2, 0].legend(loc="upper right", fontsize=8)
    faults = np.asarray(telemetry["faults"], dtype=int)
    seen = [(name, bit) for name, bit in fault_bits.items() if np.any(faults & bit)]
    for row, (name, bit) in enumerate(seen):
        ax[3, 0].plot(t, np.where(faults & bit, row, np.nan), lw=4, solid_capstyle="butt", color="tab:red")
    ax[3, 0].set_yticks(range(len(seen)), [name for name, _ in seen])
    ax[3, 0].set_ylim(-0.5, max(len(seen), 1) - 0.5)
    if not seen:
        ax[3, 0].annotate("no fault", (0.5, 0.5), xycoords="axes fraction", ha="center", va="center", fontsize=9)
    ax[3, 0].set_ylabel("faults")
    ax[3, 0].set_xlabel("t = period · ts (s)")
    return fig


def monitor_window():
    """it3gen monitor's live window: a function ``draw(telemetry, title, fault_bits)`` that shows
    :func:`monitor_figure` and draws it again on each call, when there is a display and an interactive
    backend (this module otherwise draws with Agg); None when there is none. Call it from the main thread."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return None
    for backend in ("QtAgg", "TkAgg", "GTK3Agg"):
        try:
            plt.switch_backend(backend)
            break
        except (ImportError, RuntimeError):
            continue
    else:
        return None
    shown = []

    def draw(telemetry: dict, title: str, fault_bits: dict[str, int]) -> None:
        fig = monitor_figure(telemetry, title, fault_bits, shown[0] if shown else None)
        if not shown:
            shown.append(fig)
            fig.show()
        fig.canvas.draw_idle()
        fig.canvas.flush_events()

    return draw
