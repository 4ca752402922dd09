"""The command line's parser: argparse, with a usage error as one line."""

from __future__ import annotations

import argparse
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` whose usage errors are one line on stderr, exit 2:
    ``seabotd: error: <what is wrong> (usage: <prog> --help)``, as every other error of
    seabotd (argparse's own prints its usage block first). Subparsers inherit it."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"seabotd: error: {message} (usage: {self.prog} --help)\n")
