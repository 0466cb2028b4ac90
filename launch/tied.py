"""``python -m launch.tied PROGRAM [ARGS...]``: exec a program that is not Vantage's own (rerun's viewer
binary) tied to the launcher that started it, as every Vantage child is (launch.process.die_with_launcher:
it gets SIGTERM when the launcher ends, SIGKILL included); PR_SET_PDEATHSIG outlives the exec."""
from __future__ import annotations

import os
import sys

from launch.process import die_with_launcher


def main(argv: list[str]) -> None:
    die_with_launcher()
    os.execv(argv[0], argv)


if __name__ == "__main__":
    main(sys.argv[1:])
