"""The subcommands' help: their ``Examples:`` epilog, and the formatter that prints it as
written.

argparse's default formatter rewraps every text into one paragraph (the examples would
run into each other); ``RawDescriptionHelpFormatter`` keeps every text as written (a
description given as one long string would stay one long line). :class:`HelpFormatter`
keeps a text with line breaks as written (a module docstring used as description, the
examples) and wraps a text without any, as the default does.
"""

import argparse

EXAMPLES_TITLE = "Examples:"


def examples(*lines: str) -> str:
    """The ``Examples:`` epilog: one invocation per line, a ``# comment`` after it if it
    needs one. ``tests/ehfdi/test_cli_help.py`` parses every one of them."""
    return "\n".join([EXAMPLES_TITLE, *(f"  {line}" for line in lines)])


def example_lines(epilog: str | None) -> list[str]:
    """The invocations of an :func:`examples` epilog (their comments cut off)."""
    if not epilog or EXAMPLES_TITLE not in epilog:
        return []
    text = epilog.split(EXAMPLES_TITLE, 1)[1]
    return [line.split("  #", 1)[0].strip() for line in text.splitlines() if line.strip()]


class HelpFormatter(argparse.HelpFormatter):
    """Texts with line breaks as written, texts without wrapped (see the module doc)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" not in text.strip():
            return super()._fill_text(text, width, indent)
        return "".join(indent + line for line in text.splitlines(keepends=True))
