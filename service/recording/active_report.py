"""The report's panel of the active standstill tests (``ehfdi report``): one column per test
of a log's ``/service/active_test`` records, its window [started - 0.5 s, ended + 0.5 s]
of the rod position, the chamber pressures P1 and P2 and the valve command, the test's
span shaded, its verdict in the column's title. ``service/recording/report.py`` calls it for
every log that has such records."""

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

#: seconds shown before a test's start and after its end
MARGIN_S = 0.5
#: tests drawn per figure (a log with more: the first ones, the caption says how many)
MAX_TESTS = 6


def window(test: Mapping[str, Any]) -> tuple[float, float]:
    """The time window a test's column shows."""
    return float(test["started_s"]) - MARGIN_S, float(test["ended_s"]) + MARGIN_S


def title(test: Mapping[str, Any]) -> str:
    """A test's verdict in a line or two: its kind, the fault it was run for, its outcome,
    the fault it decided on and the confidence."""
    verdict = test["verdict"]
    outcome = test["outcome"]
    decided = f" -> {verdict}" if verdict != "NONE" or outcome == "NOT_CONFIRMED" else ""
    return (f"{test['kind']} for {test['suspected']}\n{outcome}{decided}, "
            f"confidence {float(test['confidence']):.2f}")


def summary(tests: Sequence[Mapping[str, Any]]) -> str:
    """The report table's line: each test's kind, outcome and start."""
    if not tests:
        return "none"
    return "; ".join(f"{t['kind']} {t['outcome']} at {float(t['started_s']):.3f} s"
                     for t in tests)


def draw(tests: Sequence[Mapping[str, Any]], s: Mapping[str, Array], name: str,
         out: Path) -> None:
    """The figure of ``tests`` (at most MAX_TESTS) over the per-sample series ``s`` (the
    report's: ``t``, ``x`` position [m], ``p1``, ``p2`` [Pa], ``u``) of log ``name``."""
    import matplotlib.pyplot as plt

    shown = list(tests[:MAX_TESTS])
    t = s["t"]
    fig, axes = plt.subplots(3, len(shown), figsize=(3.6 * len(shown) + 1.5, 7.5),
                             squeeze=False, layout="constrained")
    for j, test in enumerate(shown):
        t0, t1 = window(test)
        sel = (t >= t0) & (t <= t1)
        tt = t[sel]
        col = axes[:, j]
        col[0].plot(tt, s["x"][sel] * 1e3, color="tab:blue", lw=1.0, label="position")
        col[1].plot(tt, s["p1"][sel] / 1e6, color="tab:red", lw=1.0, label="P1")
        col[1].plot(tt, s["p2"][sel] / 1e6, color="tab:purple", lw=1.0, label="P2")
        col[2].plot(tt, s["u"][sel], color="tab:green", lw=1.0, label="command u")
        for ax in col:
            ax.axvspan(float(test["started_s"]), float(test["ended_s"]), color="tab:orange",
                       alpha=0.15, lw=0, label="test")
            requested = float(test["requested_s"])
            if t0 <= requested < float(test["started_s"]):
                ax.axvline(requested, color="k", ls=":", lw=1.0, label="requested")
            ax.set_xlim(t0, t1)
            ax.grid(alpha=0.3)
        col[0].set_title(title(test), fontsize=9)
        col[2].set_xlabel("time [s]")
        motion = float(test["motion_m"])
        if math.isfinite(motion):
            col[0].text(0.02, 0.04, f"motion {motion * 1e3:.3g} mm",
                        transform=col[0].transAxes, fontsize=8)
    axes[0, 0].set_ylabel("position [mm]")
    axes[1, 0].set_ylabel("pressure [MPa]")
    axes[2, 0].set_ylabel("valve command [-]")
    for ax in axes[:, 0]:
        ax.legend(loc="upper right", fontsize=7)
    more = f" (the first {MAX_TESTS} of {len(tests)})" if len(tests) > MAX_TESTS else ""
    fig.suptitle(f"Active standstill tests of {name}{more}", fontsize=11)
    fig.savefig(out, dpi=100)
    plt.close(fig)
