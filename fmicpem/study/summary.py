"""A JSON-ready summary of one co-simulation run (iterations, convergence, wall time, status)."""

from __future__ import annotations

from fmicpem.master import CoSimulationResult


def run_summary(result: CoSimulationResult) -> dict:
    """Status and message, number of steps, iterations per step (mean over steps 1..n, max including the initial
    algebraic loop at t = 0), the steps that hit max_iterations (count and the first 10), wall time [s], notes."""
    iterations = result["iterations"]
    return {
        "status": result.status,
        "message": result.message,
        "steps": len(iterations) - 1,
        "end_time_s": float(result.time[-1]) if len(iterations) else 0.0,
        "iterations": {"mean": round(float(iterations[1:].mean()), 4) if len(iterations) > 1 else 0.0,
                       "max": int(iterations.max()) if len(iterations) else 0},
        "non_converged_steps": len(result.non_converged),
        "first_non_converged": [int(n) for n in result.non_converged[:10]],
        "wall_time_s": round(result.wall_time, 3),
        "notes": list(result.notes),
    }
