"""What the command-line tools share."""

from __future__ import annotations

import argparse
from typing import NoReturn

__all__ = ["OneLineParser"]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (``error: ... (see --help)``) and exit code 2.

    argparse's own ``error()`` prints the whole usage first; the project's standard is one line, no traceback.
    Subcommand parsers made with ``add_subparsers()`` inherit the class.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {message} (see --help)\n")
