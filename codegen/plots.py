"""PNG plots of a closed-loop run, in the manner of the paper's Figs. 5-11."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .fileio import atomic_write  # noqa: E402


def save_png(fig, path: Path) -> Path:
    """Write the figure atomically as a PNG and close it."""
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)
    plt.close(fig)
    return path


def plot_run(result, out_dir: Path) -> list[Path]:
    """tracking.png, errors.png and control.png for every channel."""
    names = result.channel_names
    n = result.steps
    t = result.t[:n]
    count = len(names)
    title = f"{Path(result.scenario.config.source).stem} ({result.scenario.fls_kind or 'config'} FLS)"
    paths = []

    fig, axes = plt.subplots(count, 1, figsize=(8, 2.8 * count), squeeze=False, sharex=True)
    for c, ax in enumerate(axes[:, 0]):
        ax.plot(t, result.r[:n, c], "k--", lw=1.2, label="reference r")
        ax.plot(t, result.y[:n, c], "b", lw=1.0, label="output y")
        ax.plot(t, result.xhat[c][:n, 0], "r:", lw=1.0, label="estimate x̂₁")
        ax.set_ylabel(names[c])
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0, 0].set_title(f"Tracking: {title}")
    axes[-1, 0].set_xlabel("t [s]")
    paths.append(save_png(fig, out_dir / "tracking.png"))

    fig, axes = plt.subplots(count, 2, figsize=(11, 2.8 * count), squeeze=False, sharex=True)
    for c in range(count):
        axes[c, 0].plot(t, result.y[:n, c] - result.r[:n, c], "b", lw=1.0)
        axes[c, 0].set_ylabel(f"e₁ [{names[c]}]")
        for j in range(result.x[c].shape[1]):
            axes[c, 1].plot(t, result.x[c][:n, j] - result.xhat[c][:n, j], lw=0.9,
                            label=f"x{j + 1} − x̂{j + 1}")
        axes[c, 1].set_ylabel(f"estimation error [{names[c]}]")
        axes[c, 1].legend(loc="best", fontsize=7)
        for ax in axes[c]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("Tracking error y − r")
    axes[0, 1].set_title("State estimation errors")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    paths.append(save_png(fig, out_dir / "errors.png"))

    fig, axes = plt.subplots(count, 1, figsize=(8, 2.6 * count), squeeze=False, sharex=True)
    for c, ax in enumerate(axes[:, 0]):
        ax.plot(t, result.u[:n, c], "b", lw=0.9, label="u")
        ax.plot(t, result.u_s[:n, c], "g", lw=0.8, alpha=0.8, label="compensator u_s")
        ax.set_ylabel(names[c])
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0, 0].set_title(f"Control: {title}")
    axes[-1, 0].set_xlabel("t [s]")
    paths.append(save_png(fig, out_dir / "control.png"))
    return paths
