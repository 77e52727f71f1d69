"""The fuzz suite's session summary: examples run per boundary (tests/fuzz/_fuzz.py)."""

from __future__ import annotations

import json
import os

from tests.fuzz._fuzz import EXAMPLES, PROFILE


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:  # noqa: ARG001
    if not EXAMPLES:
        return
    tr = terminalreporter
    tr.write_sep("-", f"fuzz examples per boundary (profile {PROFILE})")
    for name, n in sorted(EXAMPLES.items()):
        tr.write_line(f"{name:<28} {n:>8}")
    out = os.environ.get("T3P_FUZZ_COUNTS")
    if out:
        with open(out, "w", encoding="utf-8") as f:
            json.dump({"profile": PROFILE, "examples": dict(EXAMPLES)}, f, indent=1)
