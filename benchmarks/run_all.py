"""`make bench`: run every benchmark script; each prints JSON lines of figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["bench_driver.py"]

if __name__ == "__main__":
    failed = 0
    for script in SCRIPTS:
        print(f"# {script}", file=sys.stderr, flush=True)
        failed |= subprocess.run([sys.executable, str(HERE / script), *sys.argv[1:]]).returncode
    sys.exit(failed)
