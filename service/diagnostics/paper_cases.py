"""Run the paper's two simulation cases through both dynamics models and report.

Writes, for each case and model, a CSV sampled at 1 ms with columns
``t,x,y,z,roll,pitch,yaw,q1..q6,tau1..tau6`` (SI: pose of the platform frame, slider
positions, slider forces) and one PNG per case with both models' forces (paper Fig. 4/5).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from control.feedforward import slider_commands
from control.paper_cases import paper_case
from control.pose import rpy_from_matrix
from control.robot import Robot
from service.diagnostics.plots import plot_forces

Array = NDArray[np.float64]
COLUMNS = (
    ["t", "x", "y", "z", "roll", "pitch", "yaw"]
    + [f"q{i}" for i in range(1, 7)]
    + [f"tau{i}" for i in range(1, 7)]
)


@dataclass(frozen=True)
class CaseComparison:
    """How far the paper's model is from the complete one on one case, per slider [N]."""

    case: int
    name: str
    peak_complete: Array  # (6,) max |τ_i|
    peak_paper: Array  # (6,)
    rms_difference: Array  # (6,) RMS of τ_paper − τ_complete
    max_difference: Array  # (6,)


def run_paper_cases(robot: Robot, out: Path, dt: float = 1e-3) -> list[CaseComparison]:
    """Write the CSVs and plots for both cases into ``out`` and return the comparison."""
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for case in (1, 2):
        m = paper_case(robot, case, dt)
        taus = {}
        for model in ("complete", "paper"):
            cmd = slider_commands(robot, m.t, m.position, m.rotation, m.twist, m.accel, model=model)
            taus[model] = cmd.tau_ff
            table = np.column_stack(
                [m.t, m.position, rpy_from_matrix(m.rotation), cmd.q, cmd.tau_ff]
            )
            np.savetxt(
                out / f"case{case}_{model}.csv",
                table,
                delimiter=",",
                header=",".join(COLUMNS),
                comments="",
                fmt="%.10g",
            )
        plot_forces(
            m.t,
            taus,
            f"Case {case}: {m.name} at 0.2 m/s² (solid: complete model, dashed: paper's)",
            out / f"case{case}_forces.png",
        )
        diff = taus["paper"] - taus["complete"]
        results.append(
            CaseComparison(
                case=case,
                name=m.name,
                peak_complete=np.abs(taus["complete"]).max(axis=0),
                peak_paper=np.abs(taus["paper"]).max(axis=0),
                rms_difference=np.sqrt(np.mean(diff**2, axis=0)),
                max_difference=np.abs(diff).max(axis=0),
            )
        )
    return results


def format_comparison(results: list[CaseComparison]) -> str:
    """A Markdown table of the comparison (what the README shows)."""
    lines = [
        "| case | slider | peak complete [N] | peak paper [N] | RMS paper − complete [N] "
        "| max |Δ| [N] |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        for i in range(6):
            lines.append(
                f"| {r.case}: {r.name} | {i + 1} | {r.peak_complete[i]:.2f} | "
                f"{r.peak_paper[i]:.2f} | {r.rms_difference[i]:.2f} | {r.max_difference[i]:.2f} |"
            )
    return "\n".join(lines)
