#!/usr/bin/env python
"""Render ``docs/results.md`` (and the README's headline table) from ``results/*.json``.

Every benchmark and evaluation script writes its figures into a result file
(ehfdi/results.py); this script turns all of them into one page, a section per file and a
row per figure, and the figures marked ``headline`` into the table between the README's
markers ``<!-- results:headline -->`` and ``<!-- /results:headline -->`` (a README without
the markers is left as it is).

Usage: ``python scripts/results.py`` (write both), ``python scripts/results.py --check``
(exit 1, naming the file, when what is committed differs from what would be rendered).
"""

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ehfdi.results import RESULTS_DIR, read_result, result_files  # noqa: E402

DOC = ROOT / "docs" / "results.md"
README = ROOT / "README.md"
HEADLINE_START = "<!-- results:headline -->"
HEADLINE_END = "<!-- /results:headline -->"
STALE_COMMITS = 25
"""The most commits that may have touched a result file's script or sources since the
commit it was measured at (tests/test_results_files.py; the reason is in HEADER)."""

HEADER = f"""# Measured results

<!-- rendered by scripts/results.py from results/*.json: edit those, not this page -->

Every figure on this page comes from a result file in `results/`, written by the script
that measured it; nothing here is typed by hand. A file records the commit it was measured
at (and whether the working tree had changes), the UTC date, the script, the source paths
whose code the figures measure, whether the per-sample path ran compiled or interpreted
(`mode`), and a machine-speed probe: the time of a loop of 10 million additions in the
interpreter, so that a slower figure on a slower machine is not taken for a regression.

To refresh a figure, run its script and render again:

```
python scripts/bench_replay.py        # or any script named in a section below
python scripts/results.py             # rewrites this page and the README's headline table
python scripts/results.py --check     # exit 1 if this page or the README block is out of date
```

The campaigns write theirs with `ehfdi campaign ... --result NAME`. Files measured before
the result files existed were converted: their commit and date are those of the commit that
added them, and they carry no probe.

**Staleness.** tests/test_results_files.py fails when more than {STALE_COMMITS} commits have
touched a file's script or sources since the commit it was measured at (merges not
counted: the commits they bring in are). The sources are
the paths whose code the figures measure, not the whole tree, so the count is of changes
to that code; in this repository such paths take 15 to 30 commits on a busy day. Fewer
than 25 and a day of small fixes and renames would force a 45-minute campaign again; many
more and a figure would outlive a redesign of what it measures. A stale file is measured
again, or its figures removed.
"""


def fmt_value(value: Any) -> str:
    """A figure's value for the page: 4 significant digits, yes/no, '-' for none."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value) or math.isinf(value):
            return str(value)
        if 1e3 <= abs(value) < 1e12:
            return f"{value:.0f}"
        return f"{value:.4g}"
    return str(value).replace("|", "\\|")


def fmt_met(met: bool | None) -> str:
    return "-" if met is None else ("yes" if met else "**no**")


def probe_text(result: dict[str, Any]) -> str:
    machine = result.get("machine")
    if not machine:
        return str(result.get("machine_note") or "not taken")
    return (f"10M additions in {machine['probe_10M_additions_s']:.3f} s, {machine['cpus']} CPUs, "
            f"Python {machine['python']} ({machine['machine']})")


def anchor(name: str) -> str:
    """The section's anchor as GitHub renders a heading that is the bare name."""
    return "".join(c for c in name.lower() if c.isalnum() or c in "-_ ").replace(" ", "-")


def section(document: dict[str, Any]) -> str:
    r = document["result"]
    data = document.get("data") or {}
    commit = r["commit"][:10] if r["commit"] else "none"
    lines = [
        f"## {r['name']}",
        "",
        f"- script: `{r['script']}`",
        f"- measured at commit `{commit}`{' (with uncommitted changes)' if r['dirty'] else ''}"
        f", {r['date']}",
        f"- mode: {data.get('mode', 'not recorded')}",
        f"- machine: {probe_text(r)}",
        f"- sources: {', '.join(f'`{s}`' for s in r['sources'])}",
        "",
        "| figure | value | unit | goal | met |",
        "|---|---|---|---|---|",
    ]
    for f in document["figures"]:
        lines.append(f"| {fmt_value(f['label'])} | {fmt_value(f['value'])} | {f['unit'] or ''} | "
                     f"{fmt_value(f['goal']) if f['goal'] is not None else ''} | {fmt_met(f['met'])} |")
    return "\n".join(lines) + "\n"


def load_all(results_dir: Path = RESULTS_DIR) -> list[dict[str, Any]]:
    return [read_result(path) for path in result_files(results_dir)]


def render_doc(documents: Sequence[dict[str, Any]]) -> str:
    parts = [HEADER]
    parts.append("## Contents\n\n" + "\n".join(
        f"- [{d['result']['name']}](#{anchor(d['result']['name'])}): "
        f"{len(d['figures'])} figures, `{d['result']['script']}`" for d in documents) + "\n")
    parts += [section(d) for d in documents]
    return "\n".join(parts)


def render_headline(documents: Sequence[dict[str, Any]]) -> str:
    """The README's block between the markers (markers excluded)."""
    rows = ["| figure | value | goal | met | measured |", "|---|---|---|---|---|"]
    for d in documents:
        r = d["result"]
        for f in d["figures"]:
            if not f.get("headline"):
                continue
            value = fmt_value(f["value"]) + (f" {f['unit']}" if f["unit"] else "")
            rows.append(f"| {fmt_value(f['label'])} | {value} | "
                        f"{fmt_value(f['goal']) if f['goal'] is not None else ''} | "
                        f"{fmt_met(f['met'])} | [{r['name']}, {r['date'][:10]}]"
                        f"(docs/results.md#{anchor(r['name'])}) |")
    return "\n" + "\n".join(rows) + "\n"


def with_headline(readme: str, block: str) -> str:
    """``readme`` with its headline block replaced (unchanged without both markers)."""
    start, end = readme.find(HEADLINE_START), readme.find(HEADLINE_END)
    if start < 0 or end < start:
        return readme
    return readme[:start + len(HEADLINE_START)] + block + readme[end:]


def rendered(results_dir: Path = RESULTS_DIR, doc: Path = DOC,
             readme: Path = README) -> dict[Path, str]:
    """What each rendered file should hold."""
    documents = load_all(results_dir)
    out = {doc: render_doc(documents)}
    if readme.exists():
        out[readme] = with_headline(readme.read_text(), render_headline(documents))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if a rendered file differs from what is on disk")
    args = ap.parse_args(argv)
    stale = []
    for path, text in rendered().items():
        current = path.read_text() if path.exists() else None
        if current == text:
            continue
        if args.check:
            stale.append(path)
        else:
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT)}")
    for path in stale:
        print(f"{path.relative_to(ROOT)} is out of date: run python scripts/results.py",
              file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
