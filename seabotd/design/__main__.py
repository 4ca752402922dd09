"""`python -m seabotd.design [...]` runs `seabotd design`;
`python -m seabotd.design mission check MISSION.toml [...]` runs `seabotd mission check`."""

from __future__ import annotations

import sys

from seabotd.design.cli import design_main, mission_check_main


def main(argv: list[str]) -> int:
    if argv[:2] == ["mission", "check"]:
        return mission_check_main(argv[2:])
    return design_main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
