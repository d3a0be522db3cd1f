"""The results of ``scripts/bench_plant.py`` and how they are reported: the records of each
comparison, the table it prints and the JSON object it prints last."""

import argparse
import os
import platform
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
import scipy

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]
TARGET_REALTIME_FACTOR = 10.0
STATE_NAMES = ("x_m", "v_m_per_s", "p1_pa", "p2_pa", "spool", "spool_rate_per_s")
SEED = 1
# Error scales: what counts as "one unit" of error in each state.
ERROR_SCALES: Vec = np.array([1e-6, 1e-5, 1e3, 1e3, 1e-5, 1e-2])
# Typical full-scale magnitudes: atol_i = rtol * FULL_SCALE_i for solve_ivp.
FULL_SCALE: Vec = np.array([0.1, 0.2, 7e6, 7e6, 1.0, 100.0])


@dataclass(frozen=True, slots=True)
class IvpTrial:
    method: str
    rtol: float
    error: float
    final_error: float
    wall_s: float
    nfev_per_period: float
    ok: bool


@dataclass(frozen=True, slots=True)
class Rk4Accuracy:
    """The plant's RK4 replayed on the recording, against the finer-step reference."""

    ref: Mat
    replay_exact: bool  # the replay reproduces the Simulator's states bit for bit
    ref_self_error: float  # reference against twice its substeps
    error: float
    final_error: float
    per_state: Vec
    replay_realtime_factor: float


@dataclass(frozen=True, slots=True)
class IvpComparison:
    """The tolerance search of every solve_ivp method and the timing of the matching ones."""

    searches: dict[str, list[IvpTrial]]
    matched: dict[str, IvpTrial]
    timed: dict[str, float]
    best: str | None
    best_trial: IvpTrial | None
    realtime_factor: float | None


@dataclass(frozen=True, slots=True)
class Figures:
    """Everything the table and the JSON object report."""

    period_s: float
    substeps: int
    sim_seconds: float
    ivp_seconds: float
    runs: list[float]
    rtf_median: float
    rk4: Rk4Accuracy
    ivp: IvpComparison
    ratio: float | None
    ratio_replay: float | None
    total_wall_s: float


def fmt_rtf(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}x"


def table_rows(args: argparse.Namespace, fig: Figures) -> list[tuple[str, str]]:
    """Section 3: the (figure, value) rows of the summary table."""
    ivp = fig.ivp
    rows: list[tuple[str, str]] = [
        (f"Simulator realtime factor, median of {args.repeats}",
         f"{fig.rtf_median:.2f}x"),
        (f"  target >= {TARGET_REALTIME_FACTOR:g}x met",
         str(fig.rtf_median >= TARGET_REALTIME_FACTOR)),
        ("  runs", " ".join(f"{r:.1f}" for r in fig.runs)),
        (f"RK4({fig.substeps}) error vs RK4({args.ref_substeps}) [scaled]", f"{fig.rk4.error:.3e}"),
        ("reference self-error estimate [scaled]", f"{fig.rk4.ref_self_error:.3e}"),
        (f"RK4({fig.substeps}) bare replay realtime factor",
         f"{fig.rk4.replay_realtime_factor:.2f}x"),
    ]
    for method, trials in ivp.searches.items():
        last = trials[-1]
        status = "matched" if method in ivp.matched else "NOT matched"
        rows.append((f"{method}: {status} at rtol, error",
                     f"{last.rtol:.0e}, {last.error:.3e}"))
        if method in ivp.timed:
            rows.append((f"  {method} realtime factor", f"{ivp.timed[method]:.3f}x"))
    rows += [
        ("fastest matched solve_ivp method", str(ivp.best)),
        ("solve_ivp realtime factor", fmt_rtf(ivp.realtime_factor)),
        ("speed ratio Simulator RK4 / solve_ivp",
         "n/a" if fig.ratio is None else f"{fig.ratio:.1f}"),
        ("speed ratio bare RK4 replay / solve_ivp",
         "n/a" if fig.ratio_replay is None else f"{fig.ratio_replay:.1f}"),
        ("script wall time", f"{fig.total_wall_s:.1f} s"),
    ]
    return rows


def print_table(rows: list[tuple[str, str]]) -> None:
    print("\n" + "=" * 78)
    print(f"{'figure':52s} {'value':>24s}")
    print("-" * 78)
    for name, value in rows:
        print(f"{name:52s} {value:>24s}")
    print("=" * 78)


def candidate_summaries(ivp: IvpComparison) -> dict[str, Any]:
    """Per solve_ivp method: matched or not, its last tolerance, timing and search trials."""
    return {
        m: {
            "matched": m in ivp.matched,
            "rtol": t[-1].rtol,
            "error": t[-1].error,
            "realtime_factor": ivp.timed.get(m),
            "search": [
                {"rtol": x.rtol, "error": x.error, "nfev_per_period": x.nfev_per_period,
                 "wall_s": x.wall_s, "success": x.ok}
                for x in t
            ],
        }
        for m, t in ivp.searches.items()
    }


def result_json(args: argparse.Namespace, fig: Figures) -> dict[str, Any]:
    """The JSON object printed last, with every figure."""
    rk4, ivp, best_trial = fig.rk4, fig.ivp, fig.ivp.best_trial
    return {
        "plant_realtime_factor_median": fig.rtf_median,
        "plant_realtime_factor_runs": fig.runs,
        "plant_realtime_factor_target_met": fig.rtf_median >= TARGET_REALTIME_FACTOR,
        "rk4_substeps": fig.substeps,
        "rk4_step_s": fig.period_s / fig.substeps,
        "rk4_error": rk4.error,
        "rk4_final_state_error": rk4.final_error,
        "rk4_error_per_state": dict(zip(STATE_NAMES, rk4.per_state.tolist(), strict=True)),
        "rk4_replay_matches_simulator": rk4.replay_exact,
        "rk4_replay_realtime_factor": rk4.replay_realtime_factor,
        "reference_substeps": args.ref_substeps,
        "reference_self_error": rk4.ref_self_error,
        "error_metric": "max over period boundaries and states of |y - y_ref| / scale",
        "error_scales": dict(zip(STATE_NAMES, ERROR_SCALES.tolist(), strict=True)),
        "solve_ivp_atol_rule": "atol_i = rtol * full_scale_i",
        "solve_ivp_full_scale": dict(zip(STATE_NAMES, FULL_SCALE.tolist(), strict=True)),
        "solve_ivp_rhs": "python function calling sim_node.plant.rhs_vector (numba rhs)",
        "solve_ivp_method": ivp.best,
        "solve_ivp_rtol": best_trial.rtol if best_trial else None,
        "solve_ivp_error": best_trial.error if best_trial else None,
        "solve_ivp_final_state_error": best_trial.final_error if best_trial else None,
        "solve_ivp_nfev_per_period": best_trial.nfev_per_period if best_trial else None,
        "solve_ivp_realtime_factor": ivp.realtime_factor,
        "speed_ratio_rk4_over_solve_ivp": fig.ratio,
        "speed_ratio_rk4_replay_over_solve_ivp": fig.ratio_replay,
        "solve_ivp_candidates": candidate_summaries(ivp),
        "sim_seconds": fig.sim_seconds,
        "ivp_seconds": fig.ivp_seconds,
        "repeats": args.repeats,
        "ivp_repeats": args.ivp_repeats,
        "seed": SEED,
        "script_wall_s": fig.total_wall_s,
        "cpu_count": os.cpu_count(),
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "scipy": scipy.__version__, "numba": numba.__version__},
    }
