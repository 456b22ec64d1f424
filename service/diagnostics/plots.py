"""Pictures for people: workspace slices and the paper's force plots (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from control.robot import Robot
from control.workspace import slice_grid


def plot_slices(robot: Robot, path: str | Path) -> None:
    """Write a PNG with an X–Y and a Y–Z slice of the workspace through home (README)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), dpi=110, gridspec_kw={"wspace": 0.35})
    specs = [("xy", ((-0.6, 0.6), (-0.25, 0.25))), ("yz", ((-0.25, 0.25), (-0.2, 0.2)))]
    for ax, (plane, extent) in zip(axes, specs, strict=True):
        u, v, cond = slice_grid(robot, plane, extent=extent)
        mesh = ax.pcolormesh(
            u * 1e3, v * 1e3, cond, shading="auto", cmap="viridis_r", vmin=1, vmax=25
        )  # the same colour scale on both, so one colour bar serves
        ax.set_xlabel(f"platform {plane[0]} [mm]")
        ax.set_ylabel(f"platform {plane[1]} [mm]")
        ax.set_aspect("equal")
        ax.set_title(f"{plane.upper()} slice through home")
    fig.colorbar(mesh, ax=axes, label="condition number of [J_v, J_ω/L] (blank: unreachable)")
    fig.suptitle(f"{robot.name}: reachable workspace at the home orientation")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def plot_forces(
    t: NDArray[np.float64],
    forces: dict[str, NDArray[np.float64]],
    title: str,
    path: str | Path,
) -> None:
    """The six slider forces over time, one line style per model (the paper's Fig. 4/5)."""
    fig, ax = plt.subplots(figsize=(8, 4.8), dpi=110)
    styles = ["-", "--", ":"]
    for (label, tau), style in zip(forces.items(), styles, strict=False):
        for i in range(tau.shape[1]):
            ax.plot(t, tau[:, i], style, color=f"C{i}", label=f"τ{i + 1} {label}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("slider force [N]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(ncol=2, fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
