"""The ``ehfdi`` command line's help and version: ``--help`` of the program and of every
subcommand imports none of the heavy libraries (it is printed at once), shows examples,
and every example parses; ``--version`` prints the distribution's version; the light
tables the parsers use match what they stand for."""

import argparse
import contextlib
import importlib.metadata
import io
import json
import os
import shlex
import subprocess
import sys
import tomllib

import pytest
from support import REPO

from ehfdi.cli import main as cli_main
from ehfdi.cli.choices import DEVICE_FAULTS, PROFILE_DESCRIPTIONS, PROFILE_NAMES
from ehfdi.cli.help import EXAMPLES_TITLE, example_lines
from ehfdi.cli.main import COMMANDS, build_parser, version

HEAVY = ("numpy", "numba", "can", "scipy", "dask", "distributed", "matplotlib", "mcap",
         "canopen", "cantools")

# In a fresh interpreter: `ehfdi --help` and `ehfdi SUB --help` for every subcommand through
# main() itself (which builds only the named subcommand's parser), then the heavy modules
# loaded by all of them together.
HELP_PROBE = """
import contextlib, io, json, sys
from ehfdi.cli.main import COMMANDS, main
helps, codes = {}, {}
for argv in [["--help"]] + [[name, "--help"] for name in COMMANDS]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            main(argv)
        except SystemExit as exc:
            codes[argv[0]] = exc.code
    helps[argv[0]] = out.getvalue()
heavy = sorted(m for m in sys.modules if m.split(".")[0] in HEAVY)
print(json.dumps({"helps": helps, "codes": codes, "heavy": heavy}))
"""


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def test_help_of_the_program_and_every_subcommand_imports_nothing_heavy() -> None:
    probe = f"HEAVY = {HEAVY!r}\n{HELP_PROBE}"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=_environment(), cwd=REPO, timeout=120, check=True)
    found = json.loads(done.stdout)
    assert found["heavy"] == [], found["heavy"]
    assert set(found["helps"]) == {"--help", *COMMANDS}
    for name, text in found["helps"].items():
        assert found["codes"][name] == 0, name
        assert f"\n{EXAMPLES_TITLE}\n  ehfdi " in text, f"no examples in the help of {name}"
        assert "usage: ehfdi" in text, name


def test_the_probe_sees_a_heavy_import() -> None:
    """The check above is not blind: a parser that imports numpy is caught."""
    probe = f"HEAVY = {HEAVY!r}\nimport numpy\n{HELP_PROBE}"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=_environment(), cwd=REPO, timeout=120, check=True)
    assert "numpy" in json.loads(done.stdout)["heavy"]


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _examples() -> list[tuple[str, str]]:
    parser = build_parser()
    found = [("ehfdi", line) for line in example_lines(parser.epilog)]
    for name, sub in _subparsers().items():
        found += [(name, line) for line in example_lines(sub.epilog)]
    return found


def test_every_subcommand_has_examples() -> None:
    per_command: dict[str, int] = {}
    for name, _ in _examples():
        per_command[name] = per_command.get(name, 0) + 1
    assert set(per_command) == {"ehfdi", *COMMANDS}


@pytest.mark.parametrize(("command", "line"), _examples())
def test_every_example_parses(command: str, line: str) -> None:
    argv = shlex.split(line)
    assert argv[0] == "ehfdi", line
    argv = argv[1:]
    parser = build_parser(argv)
    if "--help" in argv:
        with contextlib.redirect_stdout(io.StringIO()), pytest.raises(SystemExit) as exit_:
            parser.parse_args(argv)
        assert exit_.value.code == 0
        return
    args = parser.parse_args(argv)
    assert args.command in COMMANDS and callable(args.func)
    if command != "ehfdi":  # a subcommand's examples may show the command that comes before
        assert args.command in (command, "identify", "service"), line


def test_the_examples_parser_sees_a_wrong_example() -> None:
    argv = shlex.split("ehfdi demo --scenario")[1:]
    with contextlib.redirect_stderr(io.StringIO()), pytest.raises(SystemExit) as exit_:
        build_parser(argv).parse_args(argv)
    assert exit_.value.code == 2


def _pyproject_version() -> str:
    with (REPO / "pyproject.toml").open("rb") as f:
        return str(tomllib.load(f)["project"]["version"])


def test_version_prints_the_distributions_version_and_exits_0() -> None:
    done = subprocess.run([sys.executable, "-m", "ehfdi.cli.main", "--version"],
                          capture_output=True, text=True, env=_environment(), cwd=REPO,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"ehfdi {importlib.metadata.version('ehfdi')}\n"


def test_version_falls_back_to_pyproject_when_not_installed(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def not_installed(name: str) -> str:
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    assert version() == _pyproject_version()
    with contextlib.redirect_stdout(io.StringIO()) as out, pytest.raises(SystemExit) as exit_:
        cli_main.main(["--version"])
    assert exit_.value.code == 0 and out.getvalue() == f"ehfdi {_pyproject_version()}\n"


def test_the_light_choices_are_the_profiles() -> None:
    from ehfdi.profiles import PROFILES

    assert {name: p.description for name, p in PROFILES.items()} == PROFILE_DESCRIPTIONS
    assert list(PROFILE_DESCRIPTIONS) == list(PROFILES)
    assert tuple(sorted(PROFILES)) == PROFILE_NAMES
    faults = tuple(dict.fromkeys(f for p in PROFILES.values() for f in p.device_faults))
    assert faults == DEVICE_FAULTS
