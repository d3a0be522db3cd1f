#!/usr/bin/env python
"""Benchmark the simulated axis: fixed-step RK4 (numba) against scipy ``solve_ivp``.

All figures come from one run of this script:

1. Plant + sensors speed. A :class:`sim_node.simulator.Simulator` (healthy
   ``config/plant.yaml``, seed 1) is driven for ``--seconds`` simulated seconds by a
   proportional loop closed on ``sim.measure().position_m`` toward
   x_d = 0.05 sin(pi t): u = clip(40 (x_d - x) + 2.9 v_d, -1, 1), one ``measure()`` and
   one ``step(u)`` per 1 ms period (the plant's RK4 runs 10 substeps of 0.1 ms). This is
   repeated ``--repeats`` times; the median realtime factor (simulated s per wall s) is
   reported. A first, untimed run warms up numba and records the command ``u_k`` and
   the disturbance force ``f_k = sim.disturbance_n()`` of every period over the first
   ``--ivp-seconds`` seconds.

2. Accuracy-matched ``solve_ivp``. On the recorded (u_k, f_k) sequence, with the same
   zero-order hold per 1 ms period, a reference trajectory is integrated by RK4 with
   ``--ref-substeps`` (default 100) substeps per period. The error of a method is the
   maximum over every period boundary and every state of |y - y_ref| / s_i, with the
   per-state scales s_i of ERROR_SCALES (position 1e-6 m, pressure 1e3 Pa, ...), so
   the error is in units of "one scale", 1.0 = one sensor count of position. For each
   method (RK45, DOP853, LSODA) rtol steps down a decade grid, with
   atol_i = rtol * FULL_SCALE_i (per-state magnitudes), until its error is <= the error
   of the 10-substep RK4; ``solve_ivp`` is called once per period with the command held
   and the state carried over, and its right-hand side is a Python function calling
   :func:`sim_node.plant.rhs_vector` (the numba-compiled ``rhs`` packed into an array).
   The fastest matching method is then timed over the same periods.

The last line printed is one JSON object with every figure; the figures go to
``results/plant.json`` (``--result NAME``, ``--no-result``; ehfdi/results.py).
"""

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import scipy
from bench_plant_report import (
    ERROR_SCALES,
    FULL_SCALE,
    SEED,
    STATE_NAMES,
    TARGET_REALTIME_FACTOR,
    Figures,
    IvpComparison,
    IvpTrial,
    Mat,
    Rk4Accuracy,
    Vec,
    print_table,
    result_json,
    table_rows,
)
from scipy.integrate import solve_ivp

from ehfdi.results import Figure, add_result_options, result_name, write_result
from sim_node.params import load_plant
from sim_node.plant import N_STATES, integrate_period, rhs_vector
from sim_node.simulator import Simulator

AMPLITUDE_M = 0.05
OMEGA_RAD_PER_S = math.pi
KP_PER_M = 40.0
KV_S_PER_M = 2.9

DEFAULT_METHODS = ("RK45", "DOP853", "LSODA")
RTOL_START_EXP = -3
RTOL_END_EXP = -13  # scipy floors rtol at 100 * eps ~ 2.2e-14


@dataclass(frozen=True, slots=True)
class Recording:
    """Inputs of every period over the comparison horizon, and the start state."""

    y0: Vec
    params: Vec
    period_s: float
    u: Vec
    f: Vec
    states: Mat  # Simulator's true state (first 5 components) after each period


def desired(t: float) -> tuple[float, float]:
    """Reference position [m] and velocity [m/s] at t."""
    return (
        AMPLITUDE_M * math.sin(OMEGA_RAD_PER_S * t),
        AMPLITUDE_M * OMEGA_RAD_PER_S * math.cos(OMEGA_RAD_PER_S * t),
    )


def command(t: float, x_meas: float) -> float:
    """Proportional loop with velocity feedforward, saturated to [-1, 1]."""
    x_d, v_d = desired(t)
    return min(max(KP_PER_M * (x_d - x_meas) + KV_S_PER_M * v_d, -1.0), 1.0)


def periods_for(seconds: float, period_s: float) -> int:
    return max(1, round(seconds / period_s))


def run_simulator(n_periods: int) -> float:
    """Drive a fresh healthy Simulator for n periods; return the wall time [s]."""
    sim = Simulator(load_plant(), SEED)
    dt = sim.period_s
    t0 = time.perf_counter()
    for k in range(n_periods):
        reading = sim.measure()
        sim.step(command(k * dt, reading.position_m))
    return time.perf_counter() - t0


def record(n_periods: int) -> Recording:
    """Untimed run (also the numba warm-up) recording u_k, f_k and the true states."""
    sim = Simulator(load_plant(), SEED)
    dt = sim.period_s
    s0 = sim.state
    y0 = np.array([s0.position_m, s0.velocity_m_per_s, s0.p1_pa, s0.p2_pa, s0.spool, 0.0])
    params = np.array(sim.params, dtype=np.float64)
    u = np.empty(n_periods)
    f = np.empty(n_periods)
    states = np.empty((n_periods, 5))
    for k in range(n_periods):
        reading = sim.measure()
        u_k = command(k * dt, reading.position_m)
        f[k] = sim.disturbance_n()
        sim.step(u_k)
        u[k] = sim.last_command
        s = sim.state
        states[k] = (s.position_m, s.velocity_m_per_s, s.p1_pa, s.p2_pa, s.spool)
    return Recording(y0, params, dt, u, f, states)


def replay_rk4(rec: Recording, substeps: int) -> tuple[Mat, float]:
    """RK4 with ``substeps`` per period over the recording: states after each period, wall."""
    y = rec.y0.copy()
    out = np.empty((rec.u.size, N_STATES))
    u_list = rec.u.tolist()
    f_list = rec.f.tolist()
    p, dt = rec.params, rec.period_s
    t0 = time.perf_counter()
    for k in range(rec.u.size):
        integrate_period(y, u_list[k], f_list[k], p, dt, substeps)
        out[k] = y
    return out, time.perf_counter() - t0


def _ivp_rhs(t: float, y: Vec, u: float, f: float, p: Vec) -> Vec:
    out: Vec = rhs_vector(y, u, f, p)
    return out


def replay_ivp(rec: Recording, method: str, rtol: float) -> tuple[Mat, float, int, bool]:
    """solve_ivp once per period (ZOH, state carried over): states, wall, nfev, success."""
    y = rec.y0.copy()
    out = np.empty((rec.u.size, N_STATES))
    atol = rtol * FULL_SCALE
    u_list = rec.u.tolist()
    f_list = rec.f.tolist()
    p, dt = rec.params, rec.period_s
    nfev = 0
    ok = True
    t0 = time.perf_counter()
    for k in range(rec.u.size):
        sol: Any = solve_ivp(
            _ivp_rhs, (0.0, dt), y, method=method, rtol=rtol, atol=atol,
            args=(u_list[k], f_list[k], p),
        )
        ok = ok and bool(sol.success)
        nfev += int(sol.nfev)
        y = sol.y[:, -1]
        out[k] = y
    return out, time.perf_counter() - t0, nfev, ok


def scaled_errors(traj: Mat, ref: Mat) -> tuple[float, float, Vec]:
    """(max over whole trajectory, max over final state, per-state max), in ERROR_SCALES."""
    e = np.abs(traj - ref) / ERROR_SCALES
    per_state: Vec = e.max(axis=0)
    return float(e.max()), float(e[-1].max()), per_state


def rtol_grid() -> list[float]:
    return [10.0**e for e in range(RTOL_START_EXP, RTOL_END_EXP - 1, -1)]


def search_tolerance(rec: Recording, ref: Mat, method: str, target: float) -> list[IvpTrial]:
    """Step rtol down the decade grid until error <= target (or the grid ends)."""
    trials: list[IvpTrial] = []
    for rtol in rtol_grid():
        traj, wall, nfev, ok = replay_ivp(rec, method, rtol)
        err, final_err, _ = scaled_errors(traj, ref)
        trials.append(IvpTrial(method, rtol, err, final_err, wall, nfev / rec.u.size, ok))
        print(f"  {method:6s} rtol={rtol:7.0e}  error={err:10.3e}  final={final_err:10.3e}  "
              f"nfev/period={nfev / rec.u.size:7.1f}  wall={wall:7.3f} s", flush=True)
        if ok and err <= target:
            break
    return trials


def rhs_call_cost_us(rec: Recording, n: int = 20000) -> float:
    """Mean wall time of one Python call of the ivp right-hand side [us]."""
    y, u, f, p = rec.y0, float(rec.u[0]), float(rec.f[0]), rec.params
    _ivp_rhs(0.0, y, u, f, p)
    t0 = time.perf_counter()
    for _ in range(n):
        _ivp_rhs(0.0, y, u, f, p)
    return (time.perf_counter() - t0) / n * 1e6


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=(
            "Benchmark the servovalve/cylinder plant: Simulator realtime factor at the "
            "0.1 ms RK4 step, and scipy solve_ivp at matched accuracy. Prints a table and, "
            "as the last line, one JSON object."
        )
    )
    ap.add_argument("--seconds", type=float, default=20.0,
                    help="simulated seconds per timed Simulator run (default 20)")
    ap.add_argument("--repeats", type=int, default=5,
                    help="timed Simulator runs; the median is reported (default 5)")
    ap.add_argument("--ivp-seconds", type=float, default=2.0,
                    help="horizon of the recorded command sequence for the accuracy "
                         "comparison and solve_ivp timing (default 2)")
    ap.add_argument("--ref-substeps", type=int, default=100,
                    help="RK4 substeps per period of the reference trajectory (default 100)")
    ap.add_argument("--ivp-repeats", type=int, default=3,
                    help="timed solve_ivp runs at the matched tolerance; median (default 3)")
    ap.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS),
                    help="solve_ivp methods to try (default: RK45 DOP853 LSODA)")
    add_result_options(ap, "plant")
    args = ap.parse_args(argv)
    if args.seconds <= 0 or args.ivp_seconds <= 0:
        ap.error("--seconds and --ivp-seconds must be positive")
    if args.repeats < 1 or args.ivp_repeats < 1 or args.ref_substeps < 1:
        ap.error("--repeats, --ivp-repeats and --ref-substeps must be >= 1")
    return args


def print_environment(period_s: float, substeps: int) -> None:
    """The plant's step and the versions of everything timed."""
    print(f"plant: period {period_s * 1e3:g} ms, RK4 {substeps} substeps "
          f"(h = {period_s / substeps * 1e3:g} ms); python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}, "
          f"{os.cpu_count()} CPUs", flush=True)


def time_simulator_runs(n_sim: int, sim_seconds: float, repeats: int) -> list[float]:
    """Section 1: the realtime factor of each timed Simulator run."""
    print(f"\n[1] Simulator, {sim_seconds:g} simulated s x {repeats} runs", flush=True)
    runs: list[float] = []
    for i in range(repeats):
        wall = run_simulator(n_sim)
        runs.append(sim_seconds / wall)
        print(f"  run {i + 1}: wall {wall:.3f} s, realtime factor {runs[-1]:.2f}x", flush=True)
    return runs


def measure_rk4_accuracy(rec: Recording, substeps: int, ref_substeps: int, n_ivp: int,
                         ivp_seconds: float) -> Rk4Accuracy:
    """Section 2a: the reference trajectory and the error of the plant's RK4 against it."""
    print(f"\n[2] accuracy on the recorded sequence ({ivp_seconds:g} simulated s, "
          f"{n_ivp} periods, ZOH u and f)", flush=True)
    rk4_traj, rk4_wall = replay_rk4(rec, substeps)
    replay_exact = bool(np.array_equal(rk4_traj[:, :5], rec.states))
    ref, _ = replay_rk4(rec, ref_substeps)
    ref2, _ = replay_rk4(rec, 2 * ref_substeps)
    ref_self_err, _, _ = scaled_errors(ref, ref2)
    rk4_err, rk4_final_err, rk4_per_state = scaled_errors(rk4_traj, ref)
    rk4_replay_rtf = ivp_seconds / rk4_wall
    print("  error scales: " + ", ".join(
        f"{n}={s:g}" for n, s in zip(STATE_NAMES, ERROR_SCALES, strict=True)))
    print(f"  replayed RK4({substeps}) equals the Simulator's states bit for bit: "
          f"{replay_exact}")
    print(f"  reference RK4({ref_substeps}) vs RK4({2 * ref_substeps}): "
          f"{ref_self_err:.3e}")
    print(f"  RK4({substeps}) error vs reference: {rk4_err:.3e} (final state "
          f"{rk4_final_err:.3e}); per state: " + ", ".join(
              f"{n}={e:.2e}" for n, e in zip(STATE_NAMES, rk4_per_state, strict=True)))
    return Rk4Accuracy(ref, replay_exact, ref_self_err, rk4_err, rk4_final_err, rk4_per_state,
                       rk4_replay_rtf)


def search_methods(rec: Recording, ref: Mat, methods: Sequence[str],
                   target: float) -> dict[str, list[IvpTrial]]:
    """Section 2b: the tolerance search of every solve_ivp method."""
    print(f"  rhs for solve_ivp: Python function calling sim_node.plant.rhs_vector "
          f"(numba rhs), {rhs_call_cost_us(rec):.2f} us per call; "
          f"atol_i = rtol * full scale ({', '.join(f'{s:g}' for s in FULL_SCALE)})",
          flush=True)
    searches: dict[str, list[IvpTrial]] = {}
    for method in methods:
        searches[method] = search_tolerance(rec, ref, method, target)
    return searches


def time_matched_methods(rec: Recording, matched: dict[str, IvpTrial], ivp_repeats: int,
                         ivp_seconds: float) -> dict[str, float]:
    """Section 2c: the realtime factor of every matching method at its tolerance."""
    timed: dict[str, float] = {}
    for method, trial in matched.items():
        walls = [replay_ivp(rec, method, trial.rtol)[1] for _ in range(ivp_repeats)]
        timed[method] = ivp_seconds / statistics.median(walls)
        print(f"  timed {method} at rtol={trial.rtol:.0e}: median wall "
              f"{statistics.median(walls):.3f} s over {ivp_repeats} runs -> "
              f"{timed[method]:.3f}x realtime", flush=True)
    return timed


def compare_solve_ivp(rec: Recording, rk4: Rk4Accuracy, methods: Sequence[str], ivp_repeats: int,
                      ivp_seconds: float) -> IvpComparison:
    """Sections 2b and 2c: match each method's accuracy to the RK4's, time it, pick the fastest."""
    searches = search_methods(rec, rk4.ref, methods, rk4.error)
    matched = {m: t[-1] for m, t in searches.items()
               if t and t[-1].ok and t[-1].error <= rk4.error}
    timed = time_matched_methods(rec, matched, ivp_repeats, ivp_seconds)
    best = max(timed, key=lambda m: timed[m]) if timed else None
    best_trial = matched[best] if best is not None else None
    ivp_rtf = timed[best] if best is not None else None
    return IvpComparison(searches, matched, timed, best, best_trial, ivp_rtf)


SOURCES = ["sim_node", "config/plant.yaml", "scripts/bench_plant_report.py"]


def figures(out: dict[str, Any]) -> list[Figure]:
    rtf = out["plant_realtime_factor_median"]
    return [
        Figure("plant_realtime_factor", f"plant + sensors (Simulator), realtime factor, median of "
               f"{out['repeats']}", round(rtf, 2), "x", f">= {TARGET_REALTIME_FACTOR:g}x",
               rtf >= TARGET_REALTIME_FACTOR),
        Figure("rk4_error", f"RK4 ({out['rk4_substeps']} substeps) error against the reference, "
               "in sensor counts", out["rk4_error"], "scaled"),
        Figure("rk4_replay_matches_simulator", "the replayed RK4 equals the Simulator bit for bit",
               out["rk4_replay_matches_simulator"], ""),
        Figure("solve_ivp_method", "fastest solve_ivp method at matched accuracy",
               out["solve_ivp_method"], ""),
        Figure("solve_ivp_realtime_factor", "that solve_ivp method, realtime factor",
               out["solve_ivp_realtime_factor"], "x"),
        Figure("speed_ratio_rk4_over_solve_ivp", "speed ratio Simulator RK4 / solve_ivp",
               out["speed_ratio_rk4_over_solve_ivp"], ""),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    t_script = time.perf_counter()
    cfg = load_plant()
    dt = cfg.timing.period_s
    substeps = cfg.timing.substeps
    n_sim = periods_for(args.seconds, dt)
    n_ivp = periods_for(args.ivp_seconds, dt)
    sim_seconds = n_sim * dt
    ivp_seconds = n_ivp * dt
    print_environment(dt, substeps)

    # --- warm-up (numba compile / cache load) and recording, untimed
    rec = record(n_ivp)
    run_simulator(min(n_sim, 200))

    # --- 1. Simulator (plant + sensors) realtime factor
    runs = time_simulator_runs(n_sim, sim_seconds, args.repeats)
    rtf_median = statistics.median(runs)

    # --- 2. RK4 error on the recorded sequence, then solve_ivp at matched accuracy
    rk4 = measure_rk4_accuracy(rec, substeps, args.ref_substeps, n_ivp, ivp_seconds)
    ivp = compare_solve_ivp(rec, rk4, args.methods, args.ivp_repeats, ivp_seconds)
    ivp_rtf = ivp.realtime_factor
    ratio = rtf_median / ivp_rtf if ivp_rtf else None
    ratio_replay = rk4.replay_realtime_factor / ivp_rtf if ivp_rtf else None

    # --- 3. table and JSON
    total_wall = time.perf_counter() - t_script
    fig = Figures(dt, substeps, sim_seconds, ivp_seconds, runs, rtf_median, rk4, ivp, ratio,
                  ratio_replay, total_wall)
    print_table(table_rows(args, fig))
    out = result_json(args, fig)
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_plant.py", sources=SOURCES,
                     data={"seconds": args.seconds, **out})
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
