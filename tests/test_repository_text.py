"""The repository's text: no tracker references outside the changelog, and the commands
the README and docs/cli.md show are ones the real CLI accepts."""

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: a reference to the tracker by number: the word, optional "#", a number
TRACKER_REFERENCE = re.compile(r"\bissues?\s*#?\d+", re.IGNORECASE)

#: the one file that may name tracker items: the history
ALLOWED = {"CHANGELOG.md"}


def _tracked_files() -> list[str]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    done = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    if done.returncode != 0:
        pytest.skip("not a git checkout: " + done.stderr.decode(errors="replace").strip())
    return [p for p in done.stdout.decode().split("\0") if p]


def tracker_references(text: str) -> list[tuple[int, str]]:
    """(line number, the reference) of every tracker reference in ``text``, also one broken
    broken across lines (the word at a line's end, the number at the next one's start)."""
    return [(text.count("\n", 0, m.start()) + 1, " ".join(m.group().split()))
            for m in TRACKER_REFERENCE.finditer(text)]


def test_the_pattern_finds_tracker_references() -> None:
    word = "issue"  # built here, so that this file holds no reference itself
    sample = (f"measured before {word}\n15 and not again\nsee {word.title()} #3\n"
              f"{word}s 4 and 5\nthe {word}'s goal\n{word} tracker\nmis{word} 7\n")
    assert tracker_references(sample) == [
        (1, f"{word} 15"), (3, f"{word.title()} #3"), (4, f"{word}s 4")]
    assert TRACKER_REFERENCE.search(f"fixed in {word}#12")
    assert not TRACKER_REFERENCE.search(f"t{word} 12")


def test_no_tracker_references_outside_the_changelog() -> None:
    found = []
    for name in _tracked_files():
        if name in ALLOWED:
            continue
        path = ROOT / name
        if not path.is_file():  # deleted in the work tree, or a submodule
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # binary
            continue
        text = data.decode("utf-8", errors="replace")
        found += [f"{name}:{n}: {line}" for n, line in tracker_references(text)]
    assert not found, "tracker references outside CHANGELOG.md:\n" + "\n".join(found)


def _shown_commands(doc: Path) -> list[list[str]]:
    """The ``ehfdi ...`` lines of the document's ``sh`` blocks, as argument lists."""
    commands, in_block = [], False
    for line in doc.read_text().splitlines():
        if line.startswith("```"):
            in_block = line.strip() == "```sh" and not in_block
            continue
        words = line.strip()
        if in_block and words.startswith("ehfdi "):
            argv = shlex.split(words, comments=True)[1:]
            commands.append([a for a in argv if a != "&"])
    return commands


@pytest.mark.parametrize("doc", ["README.md", "docs/cli.md"])
def test_the_documented_commands_parse(doc: str) -> None:
    from ehfdi.cli.main import build_parser

    commands = _shown_commands(ROOT / doc)
    assert commands, f"no ehfdi commands found in {doc}"
    for argv in commands:
        try:
            build_parser(argv).parse_args(argv)
        except SystemExit as exc:
            pytest.fail(f"{doc}: `ehfdi {shlex.join(argv)}` does not parse ({exc})")
