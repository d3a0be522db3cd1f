"""The repository stands alone: no file cites a design document kept outside it, and every
repository path cited in README.md and docs/*.md exists."""

import re
import subprocess
from pathlib import Path

import pytest
from support import REPO

THIS = Path(__file__).resolve()

#: Names of design documents that live outside the repository, and paths leading out of it.
#: (Spelled in pieces, so that this file names none of them itself.)
_DOCS = ("REFERENCE" "_PLANT", "ALGORITHMS" ".md", "ARCHITECTURE" ".md", "PROTOCOL" "-NOTES",
         "CIA" "408", "VCAN" ".md")
_SHARED = "sha" "red"
OUTSIDE = re.compile(
    "|".join(re.escape(d) for d in _DOCS)
    + rf"|\.\./{_SHARED}\b|\b{_SHARED}/(?:design|seed|hooks)\b|/work/{_SHARED}\b")

#: A repository path: a file with its extension under one of the package or data folders,
#: a script by name, or a folder ending in "/".
CITED = re.compile(
    r"(?<![\w./-])("
    r"(?:tests|docs|config|service|sim_node|dbc)/[\w/.<>*-]*?\.(?:py|md|yaml|dbc)"
    r"|scripts/[\w<>*-]+(?:\.[\w<>*-]+)*"
    r"|(?:tests|docs|config|service|sim_node|dbc|scripts)/(?:[\w.-]+/)+"
    r")(?![\w/<>*-])")
#: Placeholders, not paths: config/scenarios/<id>.yaml, scripts/NAME, config/scenarios/*.yaml.
PLACEHOLDER = re.compile(r"[<>*]|\.\.\.|(?:^|/)[A-Z_]+(?:\.\w+)?$")


def repository_files() -> list[Path]:
    """Tracked files plus new ones not ignored (so that uncommitted additions count too)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             cwd=REPO, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        pytest.skip(f"not a git work tree ({e})")
    paths = [REPO / p for p in out.decode().split("\0") if p]
    return sorted({p for p in paths if p.is_file() and p.resolve() != THIS})


def text_of(path: Path) -> str | None:
    """The file's text, or None for a binary file."""
    data = path.read_bytes()
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def outside_mentions(text: str) -> list[tuple[int, str]]:
    return [(i, m.group(0)) for i, line in enumerate(text.splitlines(), 1)
            for m in OUTSIDE.finditer(line)]


def cited_paths(text: str) -> list[tuple[int, str]]:
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        for m in CITED.finditer(line):
            p = m.group(1)
            if not PLACEHOLDER.search(p.rstrip("/")):
                out.append((i, p))
    return out


def test_no_file_cites_a_document_outside_the_repository() -> None:
    bad = []
    files = repository_files()
    assert any(p.name == "README.md" for p in files)
    for path in files:
        text = text_of(path)
        if text is None:
            continue
        bad += [f"{path.relative_to(REPO)}:{i}: {hit}" for i, hit in outside_mentions(text)]
    assert not bad, "citations of documents outside the repository:\n" + "\n".join(bad)


def test_paths_cited_in_readme_and_docs_exist() -> None:
    docs = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    missing, seen = [], 0
    for doc in docs:
        for i, p in cited_paths(doc.read_text(encoding="utf-8")):
            seen += 1
            if not (REPO / p).exists():
                missing.append(f"{doc.relative_to(REPO)}:{i}: {p}")
    assert seen > 50, seen  # the scanner finds the citations at all
    assert not missing, "cited paths that do not exist:\n" + "\n".join(missing)


def test_the_scanners_flag_what_they_should() -> None:
    plant, algorithms, sh = _DOCS[0], _DOCS[1], _SHARED
    sample = (f"see {plant}.md and ../../{sh}/design/{algorithms}\n"
              "fine: docs/reference_plant.md, the CiA 408 profile, a shared bus\n")
    assert outside_mentions(sample) == [(1, plant), (1, f"../{sh}"), (1, algorithms)]
    assert outside_mentions(f"cd /work/{sh}/seed; ls {sh}/design") == [(1, f"/work/{sh}"),
                                                                        (1, f"{sh}/design")]
    cites = cited_paths("`tests/test_arc.py` checks it; config/scenarios/<id>.yaml, scripts/NAME,\n"
                        "scripts/demo, (docs/fdi.md), service/fdi/ and config/scenarios/*.yaml.\n"
                        "Run scripts/bus_load.py.\n")
    assert [p for _, p in cites] == ["tests/test_arc.py", "scripts/demo", "docs/fdi.md", "service/fdi/",
                                     "scripts/bus_load.py"]
