"""The result files in ``results/`` and the page rendered from them.

(a) Every file has the envelope (ehfdi/results.py) and every figure its key, label, value
    and unit.
(b) docs/results.md (and the README's headline block, when the README has the markers) is
    exactly what ``scripts/results.py`` renders now: no figure on the page lacks a result
    file, and nobody edits the page by hand.
(c) Staleness: for each file, at most ``STALE_COMMITS`` (25) commits may have touched its
    script or sources since the commit it was measured at (``git rev-list --count
    --no-merges COMMIT..HEAD -- PATHS``: a merge is not counted, the commits it brings
    are). The sources name the code the figures measure, so the count
    is of changes to that code; those paths take 15 to 30 commits on a busy day here, so
    25 lets a figure outlive a day of small fixes and renames but not a redesign. A stale
    file is measured again (its script), or its figures removed. Needs the git history
    (a full clone); skipped only where the directory is not a git checkout.
"""

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy
import pytest

from ehfdi.results import FIGURE_FIELDS, RESULTS_DIR, read_result, result_files

ROOT = Path(__file__).resolve().parents[1]
FILES = result_files(RESULTS_DIR)
NAME = re.compile(r"^[a-z0-9_]+$")


def _render_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("results_render", ROOT / "scripts" / "results.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("results_render", module)
    spec.loader.exec_module(module)
    return module


def _git(*arguments: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", *arguments], cwd=ROOT, capture_output=True, text=True,
                          check=False)


def test_there_are_result_files() -> None:
    assert FILES, f"no result file in {RESULTS_DIR}"


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_envelope_and_figures(path: Path) -> None:
    document = read_result(path)  # raises on a missing envelope field or figure field
    result = document["result"]
    assert result["name"] == path.stem and NAME.match(path.stem)
    assert (ROOT / result["script"]).is_file(), f"{path.name}: no script {result['script']}"
    for source in result["sources"]:
        assert (ROOT / source).exists(), f"{path.name}: no source {source}"
    assert re.fullmatch(r"[0-9a-f]{40}", result["commit"]), f"{path.name}: no commit"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", result["date"])
    assert result["machine"] is not None or result.get("machine_note"), (
        f"{path.name}: no machine probe and no note saying why")
    assert "mode" in document.get("data", {}), f"{path.name}: data has no mode"
    assert document["figures"], f"{path.name}: no figure"
    keys = [f["key"] for f in document["figures"]]
    assert len(keys) == len(set(keys)), f"{path.name}: duplicate figure keys"
    for figure in document["figures"]:
        assert figure.keys() >= FIGURE_FIELDS
        assert figure["key"] and figure["label"], f"{path.name}: figure without key or label"
        assert isinstance(figure["unit"], str)
        assert figure["met"] in (True, False, None)


def test_a_file_without_the_envelope_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"wall_s": 1.0, "summary": {}}))
    with pytest.raises(ValueError, match="not a result file"):
        read_result(bad)
    bad.write_text(json.dumps({"result": {"name": "bad"}, "figures": []}))
    with pytest.raises(ValueError, match="lacks"):
        read_result(bad)


def test_rendered_page_is_committed() -> None:
    render = _render_module()
    for path, text in render.rendered().items():
        assert path.exists() and path.read_text() == text, (
            f"{path.relative_to(ROOT)} is not what scripts/results.py renders: run it")


def test_headline_figures_exist_and_link_to_their_sections() -> None:
    render = _render_module()
    documents = render.load_all()
    block = render.render_headline(documents)
    headline = [f for d in documents for f in d["figures"] if f.get("headline")]
    assert headline, "no figure is marked headline"
    assert block.count("](docs/results.md#") == len(headline)
    page = render.render_doc(documents)
    for d in documents:
        assert f"\n## {d['result']['name']}\n" in page


def test_readme_block_is_replaced_only_between_markers() -> None:
    render = _render_module()
    plain = "# title\n\ntext\n"
    assert render.with_headline(plain, "\nrows\n") == plain
    marked = f"a\n{render.HEADLINE_START}\nold\n{render.HEADLINE_END}\nb\n"
    assert render.with_headline(marked, "\nnew\n") == (
        f"a\n{render.HEADLINE_START}\nnew\n{render.HEADLINE_END}\nb\n")


def _commits_since(result: dict[str, Any]) -> int:
    counted = _git("rev-list", "--count", "--no-merges", f"{result['commit']}..HEAD", "--",
                   result["script"], *result["sources"])
    assert counted.returncode == 0, (
        f"{result['name']}: commit {result['commit'][:10]} is not in this history "
        f"(a shallow clone needs the full history: git fetch --unshallow): {counted.stderr}")
    return int(counted.stdout)


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_result_is_not_stale(path: Path) -> None:
    if _git("rev-parse", "--is-inside-work-tree").stdout.strip() != "true":
        pytest.skip("not a git checkout: the staleness of a result file is counted in commits")
    render = _render_module()
    result = read_result(path)["result"]
    count = _commits_since(result)
    assert count <= render.STALE_COMMITS, (
        f"{path.name} is stale: {count} commits touched {result['script']} or its sources "
        f"since {result['commit'][:10]} (at most {render.STALE_COMMITS}); measure it again "
        f"with {result['script']} or remove its figures")


def test_write_result_writes_the_envelope(tmp_path: Path) -> None:
    from ehfdi.results import Figure, write_result

    path = write_result("probe_check", [Figure("speed", "speed of a thing", 1.5, "x", ">= 1x",
                                               True, headline=True)],
                        script="scripts/results.py", sources=["ehfdi/results.py"],
                        data={"numpy_value": numpy.float64(2.5)},
                        results_dir=tmp_path)
    document = read_result(path)
    result = document["result"]
    assert result["name"] == "probe_check" and result["machine"]["probe_10M_additions_s"] > 0
    assert document["data"]["numpy_value"] == 2.5
    assert document["data"]["mode"].split(" ")[0] in ("compiled", "interpreted")
    assert document["figures"][0]["headline"] is True


def test_campaign_figures_are_the_summary_s() -> None:
    from ehfdi.campaign.commissioned import commissioned_figures

    document = read_result(RESULTS_DIR / "active_tests_campaign.json")
    summary = document["data"]["summary"]
    figures = {f.key: f for f in commissioned_figures(summary)}
    shipped = summary["supply_measured"]["adaptive/on_detection"]
    key = "supply_measured.adaptive/on_detection"
    assert figures[f"{key}.false_alarms_per_hour"].value == shipped["false_alarms_per_hour"]
    assert figures[f"{key}.harmful_runs"].value == shipped["harmful_runs"]
    assert figures[f"{key}.limit_cycles"].met == (shipped["limit_cycles"] == 0)
    assert sum(f.headline for f in figures.values()) == 3


def test_the_staleness_count_sees_changes() -> None:
    """The check is not blind: measured at the first commit, the service would be stale."""
    if _git("rev-parse", "--is-inside-work-tree").stdout.strip() != "true":
        pytest.skip("not a git checkout: the staleness of a result file is counted in commits")
    first = _git("rev-list", "--max-parents=0", "HEAD").stdout.split()[0]
    render = _render_module()
    old = {"name": "first", "commit": first, "script": "service", "sources": ["dbc"]}
    assert _commits_since(old) > render.STALE_COMMITS
    assert _commits_since({**old, "commit": _git("rev-parse", "HEAD").stdout.strip()}) == 0
