"""Run every benchmark (`bench_*.py` beside this file) in turn, each in its own process so peak
memory and thread settings do not leak between them. `make bench` calls this.

    python benchmarks/run_all.py [NAME ...]   # e.g. evaluation baselines
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# Run only when named: training trains for half an hour (`make bench-train`), calibration simulates
# and scores eleven sequences per sensor (`make bench-calibration`, about 40 minutes), load loads
# the machine on purpose (minutes), long_runs runs 4000 frames and a long training (half an hour).
ON_REQUEST = {"training", "calibration", "load", "long_runs"}


def main(names: list[str]) -> int:
    scripts = sorted(HERE.glob("bench_*.py"))
    if names:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in names]
    else:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") not in ON_REQUEST]
    failed = []
    for script in scripts:
        print(f"=== {script.name}", flush=True)
        if subprocess.run([sys.executable, str(script)], cwd=HERE).returncode:
            failed.append(script.name)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
