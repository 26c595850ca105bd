"""The bad-input corpus (issue 19): how many cases it holds, whether they pass, and how long it takes.

Runs the corpus' four test files of the fast suite (bad media and numbers, the text properties,
damaged databases, signals and paths) with pytest in a fresh process, as ``make test`` runs them, and
prints one JSON object: cases passed / failed per file and the wall time (acceptance: under 2 minutes).

    .venv/bin/python benchmarks/bad_inputs.py
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ("tests/test_bad_inputs.py", "tests/test_text_properties.py", "tests/test_damaged_store.py",
          "tests/test_signals_paths.py")  # fmt: skip


def main() -> None:
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "pytest", "-v", "-rN", "-p", "no:cacheprovider", *CORPUS],
                         cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    seconds = time.perf_counter() - t0
    per_file: dict[str, dict[str, int]] = {f: {"passed": 0, "failed": 0, "skipped": 0} for f in CORPUS}
    for line in run.stdout.splitlines():
        m = re.match(r"(tests/[^:]+\.py)::.* (PASSED|FAILED|SKIPPED|ERROR)", line)
        if m and m.group(1) in per_file:
            key = {"PASSED": "passed", "SKIPPED": "skipped"}.get(m.group(2), "failed")
            per_file[m.group(1)][key] += 1
    total = {k: sum(f[k] for f in per_file.values()) for k in ("passed", "failed", "skipped")}
    print(json.dumps({"benchmark": "bad_inputs", "files": per_file, "total": total,
                      "wall_seconds": round(seconds, 1), "pytest_exit_code": run.returncode,
                      "accept": {"all_pass": run.returncode == 0 and total["failed"] == 0,
                                 "under_2_minutes": seconds < 120}}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
