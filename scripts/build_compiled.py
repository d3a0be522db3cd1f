#!/usr/bin/env python
"""Build the compiled per-sample path: the modules of ``dbc.compiled.MODULES`` compiled with
mypyc (C extensions beside their sources, one shared library ``dbc/compiled_path__mypyc``),
then the sources' digest recorded in ``dbc/compiled.sha256`` (docs/performance.md, "The
compiled path"). Needs mypy (the dev extra) and a C compiler with the Python headers.

Usage: ``python scripts/build_compiled.py [--if-stale] [--clean]``. ``--if-stale`` builds
only when the recorded digest differs from the sources' (what ``scripts/bootstrap.sh``
runs); ``--clean`` removes the extensions and the digest (the interpreter runs them).
Prints the build time; exit code 1 when the build failed (the extensions are then removed:
a partial build never runs).
"""

import argparse
import contextlib
import importlib.machinery
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ["EHFDI_INTERPRETED"] = "1"  # (this process imports dbc: never the old build)

from dbc import compiled  # noqa: E402


def clean() -> None:
    """Every extension module in the packages (they have no others: a module dropped from
    MODULES loses its old one too) and the digest."""
    compiled.DIGEST_FILE.unlink(missing_ok=True)
    for package in ("dbc", "service", "sim_node"):
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            for p in (ROOT / package).rglob(f"*{suffix}"):
                p.unlink()


@contextlib.contextmanager
def _redirected(out: IO[str]) -> Iterator[None]:
    """This process's stdout and stderr, and its compilers', into ``out``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        os.dup2(out.fileno(), 1)
        os.dup2(out.fileno(), 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def build() -> None:
    from mypyc.build import mypycify
    from setuptools import Distribution  # type: ignore[import-untyped]

    paths = [str(compiled.source_path(m).relative_to(ROOT)) for m in compiled.MODULES]
    os.chdir(ROOT)  # (mypyc names the modules by their paths from here)
    with tempfile.TemporaryDirectory(prefix="ehfdi-mypyc-") as tmp:
        extensions = mypycify(paths, opt_level="3", group_name=compiled.GROUP,
                              target_dir=str(Path(tmp) / "c"))
        dist = Distribution({"name": "ehfdi-compiled-path", "ext_modules": extensions})
        dist.script_args = ["build_ext", "--inplace", "--build-temp", str(Path(tmp) / "o"),
                            "--build-lib", str(Path(tmp) / "lib")]
        dist.parse_command_line()
        dist.run_commands()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--if-stale", action="store_true",
                    help="build only when the sources changed since the last build")
    ap.add_argument("--clean", action="store_true", help="remove the build")
    args = ap.parse_args(argv)
    if args.clean:
        clean()
        print("build_compiled: removed; the per-sample path runs interpreted")
        return 0
    digest = compiled.sources_digest()
    built = all(compiled.extension_of(m) is not None for m in compiled.MODULES)
    if args.if_stale and built and compiled.built_digest() == digest:
        return 0
    start = time.perf_counter()
    print(f"build_compiled: compiling {len(compiled.MODULES)} modules with mypyc "
          "(a minute or two)", flush=True)
    clean()
    log = Path(tempfile.gettempdir()) / "ehfdi-build-compiled.log"
    try:
        with log.open("w") as out, _redirected(out):
            build()
    except (Exception, SystemExit) as exc:  # (setuptools reports a failed compile by exiting)
        clean()
        tail = "".join(log.read_text().splitlines(keepends=True)[-25:])
        print(f"{tail}build_compiled: failed ({exc}; the log: {log}); the per-sample path "
              "runs interpreted", file=sys.stderr)
        return 1
    compiled.DIGEST_FILE.write_text(digest + "\n")
    print(f"build_compiled: built in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
