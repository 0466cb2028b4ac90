"""A viewer failure is one warning, never a crash: the run carries on without its picture."""
from __future__ import annotations

import logging

log = logging.getLogger("viewer.recording")


def warn(error: BaseException) -> None:
    first_line = (str(error).strip().splitlines() or [""])[0]
    log.warning("rerun viewer disabled: %s: %s", type(error).__name__, first_line)
