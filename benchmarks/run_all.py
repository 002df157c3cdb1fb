"""`make bench`: every benchmark of ``kinectd bench``, in order; each prints JSON lines of figures."""

from __future__ import annotations

import subprocess
import sys

from kinect_service.bench import NAMES, load

if __name__ == "__main__":
    failed = 0
    for name in NAMES:
        if load(name) is None:
            continue
        print(f"# kinectd bench {name}", file=sys.stderr, flush=True)
        failed |= subprocess.run([sys.executable, "-m", "kinect_service.cli", "bench", name, *sys.argv[1:]]).returncode
    sys.exit(failed)
