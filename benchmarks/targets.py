"""The benchmarks' targets as checks: one verdict line per target, and the exit status.

Every benchmark with a target ends with :func:`exit_status` over its check lines
(``- PASS: ...``, ``- FAIL: ...`` or ``- SKIP: ...``, made by :func:`check_line`):

- a failed target prints ``TARGET FAILED: ...`` on stderr and makes the status 1;
- a target whose size the run did not measure prints ``TARGET NOT MEASURED: ...`` on stderr: it
  does not fail (a quick run with small ``--sizes`` is still a check of what it measured), but it
  is never silent;
- otherwise the status is 0.
"""

from __future__ import annotations

import sys

__all__ = ["check_line", "exit_status"]


def check_line(text: str, ok: bool | None) -> str:
    """``- PASS: text``, ``- FAIL: text``, or ``- SKIP: text`` when ``ok`` is None (not measured)."""
    return f"- {'SKIP' if ok is None else ('PASS' if ok else 'FAIL')}: {text}"


def exit_status(check_lines: list[str], file=None) -> int:
    """1 if a check line failed, else 0; ``TARGET FAILED:`` and ``TARGET NOT MEASURED:`` lines on
    ``file`` (stderr) for the failed and the unmeasured targets."""
    file = sys.stderr if file is None else file
    failed = 0
    for line in check_lines:
        if line.startswith("- FAIL: "):
            failed += 1
            print(f"TARGET FAILED: {line.removeprefix('- FAIL: ')}", file=file)
        elif line.startswith("- SKIP: "):
            print(f"TARGET NOT MEASURED: {line.removeprefix('- SKIP: ')}", file=file)
    return 1 if failed else 0
