"""``ehfdi identify --report DIR``: report.md (fit quality per equation, confidence per
parameter, the written sets against the config's) and residuals.png (each equation's
residual over the logs)."""

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from service.commissioning.identify import Identified, Parameter, Valve
    from service.config import ServiceConfig

#: points per residual trace in the figure (every k-th sample; the envelope is kept by
#: plotting each stride's minimum and maximum)
MAX_POINTS = 4000
#: two-sided 95 % of a Gaussian estimate, for the confidence column
Z95 = 1.96


def write_report(out: Path, names: str, cfg: "ServiceConfig", result: "Identified",
                 valve: "Valve | str | None", kept: dict[str, str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    _residuals_fig(result, out / "residuals.png")
    lines = [f"# Identification of {names}", "",
             f"{result.duration_s:.1f} s of samples, {result.samples} used after each log's "
             f"warm-up, {result.rest_s:.1f} s at rest (the noise levels).", "",
             "## Fit quality per equation", "",
             "| equation | rows | explained | residual RMS | separation |", "|---|---|---|---|---|"]
    for name, f in result.fits.items():
        lines.append(f"| {name} | {f.rows} | {f.explained:.4f} | {np.sqrt(f.rss / f.rows):.3g} "
                     f"| {f.separation:.3g} |")
    lines += ["", "explained: the share of the filtered equation's left side (sum of squares) "
              "the fit accounts for; separation: the smallest eigenvalue of the regressors' "
              "Gram normalised to unit diagonal (1: orthogonal, 0: one regressor is a "
              "combination of the others). Residuals over time: residuals.png.", "",
              "## Parameters", "",
              "| parameter | estimate | sd | 95 % interval | excitation (needs) | written set "
              "| config set | estimate in config set |", "|---|---|---|---|---|---|---|---|"]
    params = list(result.parameters.values())
    if valve is not None and not isinstance(valve, str):
        params += [valve.natural_frequency_rad_per_s, valve.damping_ratio]
    for p in params:
        lines.append(_row(p, cfg, kept))
    lines += ["", "Written sets: the estimate +- max(3 sd, 10 %), the flow gain's widened by "
              "half the lands' difference (docs/commissioning.md). The flow gains per land are "
              "reported only: the service models one gain, their mean."]
    if isinstance(valve, str):
        lines += ["", f"Valve dynamics not identified: {valve}."]
    elif valve is not None:
        lines += ["", f"Valve: spool {valve.delay_cycles} cycle(s) behind its setpoint, static "
                  f"gain {valve.static_gain:.4f}, one-step residual RMS "
                  f"{valve.residual_rms:.3g} of the stroke."]
    if result.position_noise_std_m is not None and result.pressure_noise_std_pa is not None:
        r = cfg.realism
        lines += ["", "## Sensor noise at rest", "",
                  f"- position: {result.position_noise_std_m:.3g} m (config "
                  f"{r.position_noise_std_m:.3g} m)",
                  f"- pressure: {result.pressure_noise_std_pa:.3g} Pa (config "
                  f"{r.pressure_noise_std_pa:.3g} Pa)"]
    if kept:
        lines += ["", "## Kept from the config", ""]
        lines += [f"- {k}: {why}" for k, why in kept.items()]
    (out / "report.md").write_text("\n".join(lines) + "\n")


def _row(p: "Parameter", cfg: "ServiceConfig", kept: dict[str, str]) -> str:
    section = cfg.model if hasattr(cfg.model, p.key) else cfg.realism
    current = getattr(section, p.key, None)
    conf = f"[{p.value - Z95 * p.sd:.4g}, {p.value + Z95 * p.sd:.4g}]"
    if not p.written:
        written = "(reported only)"
    elif p.key in kept:
        written = f"config's kept ({kept[p.key]})"
    else:
        lo, hi = p.bounds()
        written = f"[{lo:.4g}, {hi:.4g}]"
    if current is None:
        cur, inside = "-", "-"
    else:
        cur = f"[{current.min:.4g}, {current.max:.4g}]"
        inside = "yes" if current.min <= p.value <= current.max else "**no**"
    return (f"| {p.key} | {p.value:.4g} | {p.sd:.2g} | {conf} | {p.lambda_min:.3g} "
            f"({p.pe_min:.3g}) | {written} | {cur} | {inside} |")


def _residuals_fig(result: "Identified", path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traces = []
    for name in result.fits:
        t, r = result.residuals(name)
        labels = ("chamber 1 (F2)", "chamber 2 (F3)") if r.shape[1] == 2 else (name,)
        for j, label in enumerate(labels):
            traces.append((f"{name}: {label}" if r.shape[1] == 2 else name, t, r[:, j]))
    fig, axes = plt.subplots(len(traces), 1, figsize=(10, 2.2 * len(traces)),
                             layout="constrained")
    x = np.arange(0, 1)
    for ax, (label, t, r) in zip(np.atleast_1d(axes), traces, strict=True):
        x = np.arange(t.size)  # the logs one after the other: sample index
        stride = max(1, t.size // MAX_POINTS)
        n = t.size // stride * stride
        lo = r[:n].reshape(-1, stride).min(axis=1)
        hi = r[:n].reshape(-1, stride).max(axis=1)
        ax.fill_between(x[:n:stride], lo, hi, color="tab:blue", lw=0)
        ax.set_ylabel("residual")
        ax.set_title(f"{label}: RMS {np.sqrt(np.mean(r ** 2)):.3g}", fontsize=9)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel(f"sample (the logs one after the other, {x.size} "
                                       "samples after the warm-ups)")
    fig.savefig(path, dpi=90)
    plt.close(fig)
