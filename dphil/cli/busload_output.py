"""What both forms of ``dphil busload`` (a log, a live bus) write besides the table: the
--json report (a file or stdout) and the warning about frames far out of time order."""

from __future__ import annotations

import sys
from typing import Any

from dphil.busload.report import to_json
from dphil.jsonio import write_text


def warn_late(data: dict[str, Any], margin: int | None) -> None:
    """Say so when frames came too far out of time order for exact windows (live only: a
    log is read again when that happens)."""
    late = data.get("late_frames", 0)
    if late:
        print(
            f"warning: {late} frame(s) arrived more than {margin} frames out of time order: "
            "counted in frames, bits, loads and the timeline, not in inter-arrival times or peak "
            "windows",
            file=sys.stderr,
        )


def write_json_report(target: str | None, data: dict[str, Any]) -> None:
    """``--json``: nothing (None), stdout ("-") or the file ``target``."""
    if target is None:
        return
    if target == "-":
        sys.stdout.write(to_json(data) + "\n")
        return
    write_text(target, to_json(data))
