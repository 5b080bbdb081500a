"""What the command-line tools share."""

from __future__ import annotations

import argparse
from typing import NoReturn

__all__ = ["OneLineParser", "names_list"]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (``error: ... (see --help)``) and exit code 2.

    argparse's own ``error()`` prints the whole usage first; the project's standard is one line, no traceback.
    Subcommand parsers made with ``add_subparsers()`` inherit the class.
    """

    def __init__(self, *args, description: str | None = None, **kwargs) -> None:
        # The descriptions come from module docstrings: their reST ``literals`` read as plain text in --help.
        super().__init__(*args, description=description.replace("``", "") if description else description, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {message} (see --help)\n")


def names_list(parser: argparse.ArgumentParser, flag: str, text: str, example: str) -> list[str]:
    """The names of a comma-separated option (``--subjects S1,S2``), stripped; a usage error (exit 2) for a list
    that names nothing, holds an empty name (``S1,,S2`` is a typo, not two names) or names one twice.

    Args:
        parser: The parser whose ``error()`` reports the problem.
        flag: The option's name, for the message.
        text: The option's value.
        example: A valid value, shown in the message.
    """
    names = [name.strip() for name in text.split(",")]
    if not any(names):  # "", "," and the like
        parser.error(f"{flag} {text!r} names nothing: give comma-separated names, e.g. {example}")
    if "" in names:
        parser.error(f"{flag} {text!r} has an empty name: give comma-separated names, e.g. {example}")
    if len(set(names)) < len(names):
        parser.error(f"{flag} {text!r} names one twice")
    return names
