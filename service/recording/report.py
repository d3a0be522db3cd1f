"""Report of ehfdi MCAP logs: figures like the seed paper's Fig. 3-6 and a Markdown summary.

:func:`write_report` reads the ``/service/sample``, ``/service/events`` and ``/service/bls``
topics of each log and writes into ``out_dir``:

* ``residuals.png``: P1/P2 and velocity residuals against their thresholds (first log);
* ``estimates.png``: ARC estimates against their projection bounds, batch-LS bulk modulus
  against the healthy set (first log);
* ``tracking.png``: measured minus reference position of every log (e.g. with and without
  accommodation);
* ``command.png``: valve command u and its nominal / fault-compensating parts (first log);
* ``active_tests.png`` (``active_tests_<n>.png`` for the n-th log), when a log has records of
  active standstill tests (``/service/active_test``): each test's window, position, P1, P2
  and the command, its verdict in the title (``service/recording/active_report.py``);
* ``report.md``: a table per log and each figure with its caption.

Fault onset (metadata ``fault_onset_s``) and detection (first ``detection`` event) are
marked in every figure. A service log has no true position, so the tracking error is the
measured position (after any sensor correction) minus the reference.
"""

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from dbc.catalogue import CATALOGUE
from dbc.messages import IsolatedFault
from service.model import THETA_NAMES
from service.recording import active_report
from service.recording.reader import Recovery, read_log
from service.recording.schemas import (
    PROFILE,
    TOPIC_ACTIVE_TEST,
    TOPIC_BLS,
    TOPIC_EVENTS,
    TOPIC_SAMPLE,
)
from service.recording.session import CONFIG_ATTACHMENT

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from service.config import ServiceConfig

Array = npt.NDArray[np.float64]
MAX_POINTS = 5000      # per plotted line
SETTLE_S = 2.0         # RMS window start when nothing was detected
CHANNELS = ("p1", "p2", "velocity")
_FIELDS: dict[str, tuple[str, ...]] = {
    "t": ("t_s",), "x": ("measurement", "position_m"), "r": ("reference", "position_m"),
    "p1": ("measurement", "p1_pa"), "p2": ("measurement", "p2_pa"),
    "u": ("u",), "u_n": ("u_n",), "u_r": ("u_r",),
    **{f"res_{c}": ("residuals", c, "residual") for c in CHANNELS},
    **{f"thr_{c}": ("residuals", c, "threshold") for c in CHANNELS},
    **{n: ("theta", n) for n in THETA_NAMES},
}
ONSET_STYLE: dict[str, Any] = {"color": "tab:red", "ls": "--", "lw": 2.0, "alpha": 0.8}
DETECT_STYLE: dict[str, Any] = {"color": "k", "ls": ":", "lw": 1.4}


@dataclass
class _Run:
    """What the report needs from one log."""

    path: Path
    meta: dict[str, str]
    cfg: "ServiceConfig"
    cfg_note: str                  # "" or why the bounds come from config/service.yaml
    recovery: Recovery
    s: dict[str, Array]       # per-sample series, keys of _FIELDS
    events: list[dict[str, Any]]
    bls_t: Array
    bls_beta: Array
    onset_s: float | None = None
    detection_s: float | None = None
    isolated: str = "NONE"
    isolation_s: float | None = None
    size: float | None = None
    accommodation_s: float | None = None
    rms_window: tuple[float, float] = (math.nan, math.nan)
    rms_mm: float = math.nan
    label: str = ""
    tests: list[dict[str, Any]] = field(default_factory=list)
    """The log's active standstill tests (``/service/active_test``), in order."""

    @property
    def error_mm(self) -> Array:
        err: Array = (self.s["x"] - self.s["r"]) * 1e3
        return err


def _load_config(log_attachments: dict[str, bytes], source: str) -> tuple["ServiceConfig", str]:
    import yaml

    from dbc.config_io import ConfigError, from_mapping
    from service.config import ServiceConfig, load_service_config

    text = log_attachments.get(CONFIG_ATTACHMENT)
    if text is not None:
        try:
            return from_mapping(ServiceConfig, yaml.safe_load(text.decode()),
                                source=f"{source}:{CONFIG_ATTACHMENT}"), ""
        except (ConfigError, yaml.YAMLError, UnicodeDecodeError) as exc:
            note = f"config attachment unusable ({exc}); bounds from config/service.yaml"
    else:
        note = "no config attachment; bounds from config/service.yaml"
    return load_service_config(), note


def _get(d: Any, keys: tuple[str, ...]) -> Any:
    for k in keys:
        d = d[k]
    return d


def _first(events: list[dict[str, Any]], kind: str) -> dict[str, Any] | None:
    return next((e for e in events if e["kind"] == kind), None)


def _load(path: Path) -> _Run:
    log = read_log(path, topics={TOPIC_SAMPLE, TOPIC_EVENTS, TOPIC_BLS, TOPIC_ACTIVE_TEST})
    samples = [m.data for m in log.messages(TOPIC_SAMPLE)]
    if not samples:
        why = f" ({log.recovery.error})" if log.recovery.error else ""
        raise ValueError(f"{path}: no {TOPIC_SAMPLE} messages, not an ehfdi service log{why}")
    try:
        s = {k: np.array([_get(d, keys) for d in samples], dtype=np.float64)
             for k, keys in _FIELDS.items()}
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: {TOPIC_SAMPLE} message without field {exc}") from exc
    bls = [m.data for m in log.messages(TOPIC_BLS)]
    cfg, note = _load_config(log.attachments, str(path))
    meta = log.metadata.get(PROFILE, {})
    run = _Run(path, meta, cfg, note, log.recovery, s, [m.data for m in log.messages(TOPIC_EVENTS)],
               np.array([b["t_s"] for b in bls], dtype=np.float64),
               np.array([b["estimates"]["bulk_modulus_pa"] for b in bls], dtype=np.float64))
    run.tests = [m.data for m in log.messages(TOPIC_ACTIVE_TEST)]
    try:
        run.onset_s = float(meta["fault_onset_s"])
    except (KeyError, ValueError):
        run.onset_s = None
    if (det := _first(run.events, "detection")) is not None:
        run.detection_s = float(det["t_s"])
    if (iso := _first(run.events, "isolation")) is not None:
        run.isolated, run.isolation_s, run.size = iso["detail"], float(iso["t_s"]), iso["value"]
    if (acc := _first(run.events, "accommodation_on")) is not None:
        run.accommodation_s = float(acc["t_s"])
    t = s["t"]
    start = run.detection_s + 1.0 if run.detection_s is not None else SETTLE_S
    run.rms_window = (start, float(t[-1]))
    e = run.error_mm[t >= start]
    run.rms_mm = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
    if not cfg.accommodation.enabled:
        state = "accommodation disabled"
    elif run.accommodation_s is not None:
        state = f"accommodation from {run.accommodation_s:.3f} s"
    else:
        state = "accommodation enabled, not engaged"
    run.label = f"{path.name}: {state}, RMS {_num(run.rms_mm, '.4f')} mm from {start:.3g} s"
    return run


def _thin(t: Array, y: Array, limit: int = MAX_POINTS) -> tuple[Array, Array]:
    """At most ~``limit`` points; keeps each bucket's min and max so spikes stay visible."""
    n = t.size
    k = -(-n // max(limit // 2, 1))
    if k <= 1:
        return t, y
    m = n // k * k
    yb = y[:m].reshape(-1, k)
    if not np.isfinite(yb).all():  # gaps (null values): plain stride
        idx = np.arange(0, n, k)
        return t[idx], y[idx]
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)
    base = np.arange(yb.shape[0]) * k
    idx = np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1) + base[:, None]
    idx = np.concatenate([idx.ravel(), np.arange(m, n)])
    return t[idx], y[idx]


def _plot(ax: "Axes", t: Array, y: Array, **kw: Any) -> None:
    ax.plot(*_thin(t, y), **kw)


def _mark(ax: "Axes", runs: Sequence[_Run], labels: bool = True) -> None:
    """Fault onset and detection lines (onset of the first log; each distinct detection)."""
    if runs[0].onset_s is not None:
        ax.axvline(runs[0].onset_s, **ONSET_STYLE,
                   label=f"fault onset {runs[0].onset_s:g} s" if labels else None)
    for det in sorted({r.detection_s for r in runs if r.detection_s is not None}):
        ax.axvline(det, **DETECT_STYLE, label=f"detection {det:.3f} s" if labels else None)


def _zoom(run: _Run) -> tuple[float, float] | None:
    """Time window around fault onset and detection, or None without either."""
    marks = [x for x in (run.onset_s, run.detection_s) if x is not None]
    if not marks:
        return None
    return min(marks) - 0.1, max(marks) + (0.2 if len(marks) > 1 else 0.3)


def _fit_y(ax: "Axes", t: Array, ys: Sequence[Array], t0: float, t1: float) -> None:
    """y range covering ``ys`` within [t0, t1] (plus a margin)."""
    i = (t >= t0) & (t <= t1)
    if not i.any():
        return
    lo = min(float(np.nanmin(y[i])) for y in ys)
    hi = max(float(np.nanmax(y[i])) for y in ys)
    pad = 0.1 * (hi - lo) or 1e-9
    ax.set_ylim(lo - pad, hi + pad)


def _residuals_fig(run: _Run, out: Path) -> None:
    import matplotlib.pyplot as plt

    t = run.s["t"]
    zoom = _zoom(run)
    fig, axes = plt.subplots(3, 2 if zoom else 1, figsize=(11 if zoom else 9, 7.5), squeeze=False,
                             sharex="col", layout="constrained",
                             gridspec_kw={"width_ratios": [3, 1] if zoom else [1]})
    for row, ch, scale, unit in zip(axes, CHANNELS, (1e-6, 1e-6, 1.0), ("MPa", "MPa", "m/s"),
                                    strict=True):
        res, thr = run.s[f"res_{ch}"] * scale, run.s[f"thr_{ch}"] * scale
        for j, ax in enumerate(row):
            tt, th = _thin(t, thr)
            ax.fill_between(tt, -th, th, color="tab:green", alpha=0.25, lw=0, label="± threshold")
            _plot(ax, t, res, color="tab:blue", lw=0.8, label="residual")
            over = np.flatnonzero(np.abs(res) > thr)[::-(-t.size // MAX_POINTS)]
            ax.plot(t[over], res[over], "x", color="tab:red", ms=6, mew=1.5,
                    label="|residual| > threshold")
            _mark(ax, [run])
            ax.grid(alpha=0.3)
            if j == 0:  # start-up thresholds are much wider: fit the range after it
                _fit_y(ax, t, (res, thr, -thr), SETTLE_S, math.inf)
            elif zoom is not None:
                ax.set_xlim(*zoom)
                _fit_y(ax, t, (res, thr, -thr), *zoom)
        name = "velocity" if ch == "velocity" else ch.upper()
        row[0].set_ylabel(f"{name} residual [{unit}]")
        row[0].legend(loc="upper left", fontsize=8, ncols=2)
    axes[0, 0].set_title(f"Residuals vs adaptive thresholds: {run.path.name} "
                         f"(y range fitted to t ≥ {SETTLE_S:g} s)")
    if zoom:
        axes[0, 1].set_title("around onset / detection")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _estimates_fig(run: _Run, out: Path) -> None:
    import matplotlib.pyplot as plt

    from service.model import ScaledModel

    bounds = ScaledModel(run.cfg.model, run.cfg.arc.pressure_scale_pa).theta
    t = run.s["t"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True, layout="constrained")
    panels = ((axes[0], "θβ = βe/βn, θq [-]",
               (("theta_beta", "θβ (bulk modulus)"), ("theta_q", "θq (flow gain)"))),
              (axes[1], "θ1 [s²/m], θ2 [-]",
               (("theta1_mass", "θ1 (mass)"), ("theta2_force", "θ2 (lumped force)"))))
    for ax, ylabel, items in panels:
        for (name, text), color in zip(items, ("tab:blue", "tab:orange"), strict=True):
            i = THETA_NAMES.index(name)
            _plot(ax, t, run.s[name], color=color, lw=1.2, label=f"{text} estimate")
            ax.axhline(bounds.lower[i], color=color, ls="--", lw=0.9,
                       label=f"{text} bounds [{bounds.lower[i]:.3g}, {bounds.upper[i]:.3g}]")
            ax.axhline(bounds.upper[i], color=color, ls="--", lw=0.9)
        _mark(ax, [run])
        ax.set_ylabel(ylabel, fontsize=9)
        ax.legend(loc="best", fontsize=8, ncols=2)
        ax.grid(alpha=0.3)
    beta = run.cfg.model.bulk_modulus_pa
    ax = axes[2]
    ax.axhspan(beta.min / 1e6, beta.max / 1e6, color="tab:green", alpha=0.15,
               label=f"healthy set [{beta.min / 1e6:g}, {beta.max / 1e6:g}] MPa")
    ax.axhline(beta.nominal / 1e6, color="tab:green", lw=0.9, label=f"nominal {beta.nominal / 1e6:g} MPa")
    if run.bls_t.size:
        ax.step(run.bls_t, run.bls_beta / 1e6, where="post", color="tab:purple", lw=1.3,
                label="batch-LS estimate")
    _mark(ax, [run])
    ax.set_ylabel("bulk modulus βe [MPa]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    axes[0].set_title(f"Parameter estimates vs bounds: {run.path.name}")
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _tracking_fig(runs: Sequence[_Run], out: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 7), layout="constrained")
    t0 = min(r.rms_window[0] for r in runs)
    for run in runs:
        for ax in axes:
            _plot(ax, run.s["t"], run.error_mm, lw=0.9, label=run.label)
    for ax in axes:
        _mark(ax, runs)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("measured − reference [mm]")
        ax.grid(alpha=0.3)
    t1 = max(r.rms_window[1] for r in runs)
    axes[1].set_xlim(t0, t1)
    _fit_y(axes[1], np.concatenate([r.s["t"] for r in runs]),
           [np.concatenate([r.error_mm for r in runs])], t0, t1)
    axes[0].set_title("Tracking error" + (" with and without accommodation" if len(runs) > 1 else ""))
    axes[0].legend(loc="lower left", fontsize=8)
    axes[1].set_title(f"RMS window from {t0:.3g} s", fontsize=10)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _command_fig(run: _Run, out: Path) -> None:
    import matplotlib.pyplot as plt

    t = run.s["t"]
    fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    for key, text, color, style in (("u", "u (applied, saturated)", "tab:blue", (3.0, "-")),
                                    ("u_n", "u_n (nominal part)", "tab:orange", (1.0, "--")),
                                    ("u_r", "u_r (fault compensation)", "tab:green", (1.2, "-"))):
        _plot(ax, t, run.s[key], color=color, lw=style[0], ls=style[1], label=text)
    for lim in (-1.0, 1.0):
        ax.axhline(lim, color="grey", ls="-.", lw=0.8, label="saturation ±1" if lim > 0 else None)
    _mark(ax, [run])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("valve command [-] (±1 = full opening)")
    ax.set_title(f"Valve command: {run.path.name}")
    ax.legend(loc="upper left", fontsize=8, ncols=3)
    ax.grid(alpha=0.3)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _num(x: float | None, fmt: str = ".3f") -> str:
    return "-" if x is None or math.isnan(x) else format(x, fmt)


def size_text(fault: str, size: float | None) -> str:
    """A FAULT_ESTIMATE size in its fault's unit (dbc/catalogue.py)."""
    if size is None:
        return "-"
    return CATALOGUE[IsolatedFault.__members__.get(fault, IsolatedFault.UNKNOWN)].display(size)


def _table(run: _Run) -> list[str]:
    m = run.meta
    t = run.s["t"]
    acc = ("disabled" if not run.cfg.accommodation.enabled
           else f"{run.accommodation_s:.3f} s" if run.accommodation_s is not None else "not engaged")
    rec = run.recovery
    recovered = "100 % (complete)" if rec.complete else \
        f"{rec.fraction * 100:.1f} % (truncated: {rec.error or 'no footer'})"
    rows = [
        ("scenario", f"{m.get('scenario', '?')} (seed {m.get('seed', '?')}, {m.get('mode', '?')}, "
                     f"controller {m.get('controller', '?')})"),
        ("duration", f"{t[-1] - t[0] + (t[1] - t[0] if t.size > 1 else 0.0):.3f} s "
                     f"({t.size} samples)"),
        ("fault onset", f"{run.onset_s:g} s" if run.onset_s is not None else "none"),
        ("detection", f"{run.detection_s:.3f} s" if run.detection_s is not None else "none"),
        ("isolated as", f"{run.isolated} at {run.isolation_s:.3f} s" if run.isolation_s is not None
         else "none"),
        ("size", size_text(run.isolated, run.size)),
        ("accommodation start", acc),
        ("active tests", active_report.summary(run.tests)),
        (f"tracking RMS {run.rms_window[0]:.3g}-{run.rms_window[1]:.3g} s",
         f"{_num(run.rms_mm, '.4f')} mm"),
        ("recovered", recovered),
        ("software", m.get("software_version", "?")),
    ]
    out = [f"### `{run.path.name}`", "", "| | |", "|---|---|"]
    out += [f"| {k} | {v} |" for k, v in rows]
    if run.cfg_note:
        out += ["", f"Note: {run.cfg_note}."]
    return [*out, ""]


def _test_figures(runs: Sequence[_Run]) -> list[tuple[str, Callable[[Path], None], str]]:
    """The active tests' figure of every log that has tests."""
    out: list[tuple[str, Callable[[Path], None], str]] = []
    for n, run in enumerate(runs, 1):
        if not run.tests:
            continue
        name = "active_tests.png" if n == 1 else f"active_tests_{n}.png"
        draw = functools.partial(active_report.draw, run.tests, run.s, run.path.name)
        out.append((name, draw,
                    f"The active standstill tests of `{run.path.name}`: per test, from "
                    f"{active_report.MARGIN_S:g} s before its start to "
                    f"{active_report.MARGIN_S:g} s after its end, the rod position, the "
                    "chamber pressures and the valve command; shaded: the test, dotted: when "
                    "it was asked for; the title: its kind, the fault it was run for, its "
                    "outcome and verdict."))
    return out


def write_report(logs: list[Path], out_dir: Path) -> Path:
    """Figures and ``report.md`` of ``logs`` (1 or more) in ``out_dir``; returns report.md.

    Residuals, estimates and command come from the first log; tracking compares all.
    Raises OSError for an unreadable file, ValueError for a file that is no service log.
    """
    if not logs:
        raise ValueError("write_report: no logs given")
    import matplotlib

    matplotlib.use("Agg")
    runs = [_load(Path(p)) for p in logs]
    out_dir.mkdir(parents=True, exist_ok=True)
    first = runs[0]
    figures: tuple[tuple[str, Callable[[Path], None], str], ...] = (
        ("residuals.png", lambda p: _residuals_fig(first, p),
         f"P1, P2 and velocity residuals of `{first.path.name}` against their adaptive "
         "± thresholds (shaded), right: around onset and detection; red ×: residual outside "
         "its band. Red dashed: fault onset, black dotted: detection."),
        ("estimates.png", lambda p: _estimates_fig(first, p),
         f"ARC estimates of `{first.path.name}` (θβ, θq; θ1 mass, θ2 lumped force) against "
         "their projection bounds (dashed), and the batch-LS bulk modulus against its healthy "
         "set (shaded)."),
        ("tracking.png", lambda p: _tracking_fig(runs, p),
         "Tracking error as measured position (after any sensor correction) minus reference "
         "(the true position is not in a service log); legend: accommodation state and RMS "
         "from detection + 1 s to the end (bottom: that window)."),
        ("command.png", lambda p: _command_fig(first, p),
         f"Valve command of `{first.path.name}`: applied u (saturated at ±1), its nominal part "
         "u_n and the fault-compensating part u_r."),
    )
    lines = [f"# ehfdi report: {', '.join(dict.fromkeys(r.meta.get('scenario', '?') for r in runs))}",
             "", "Logs: " + ", ".join(f"`{r.path}`" for r in runs), ""]
    if len(runs) > 1 and all(not math.isnan(r.rms_mm) for r in runs):
        ratio = (f" (second / first: {runs[1].rms_mm / runs[0].rms_mm:.2f})"
                 if len(runs) == 2 and runs[0].rms_mm > 0 else "")
        lines += ["Tracking RMS (windows in the tables): "
                  + ", ".join(f"`{r.path.name}` {r.rms_mm:.4f} mm" for r in runs) + ratio + ".", ""]
    lines += ["## Summary", ""]
    for run in runs:
        lines += _table(run)
    lines += ["## Figures", ""]
    for name, draw, caption in (*figures, *_test_figures(runs)):
        draw(out_dir / name)
        lines += [f"![{name}]({name})", "", caption, ""]
    report = out_dir / "report.md"
    report.write_text("\n".join(lines))
    return report
