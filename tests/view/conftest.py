"""Browser tests: pytest-playwright driving Debian's chromium (never a downloaded browser), offline."""

from __future__ import annotations

import os
import re
import shutil
import time
from collections.abc import Iterator

import pytest

from tests.service.procs import Proc, free_endpoint, processes

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-headless-shell", "/usr/lib/chromium/chromium")
# the last two stop chromium's look-ups of accounts.google.com and update.googleapis.com (no network here)
OFFLINE_FLAGS = ["--disable-gpu", "--disable-quic", "--gaia-url=http://127.0.0.1:9",
                 "--component-updater=url-source=http://127.0.0.1:9"]


def chromium_path() -> str | None:
    named = os.environ.get("KINECTD_CHROMIUM")
    for candidate in ((named,) if named else ()) + CHROMIUM_CANDIDATES:
        if candidate and shutil.which(candidate):
            return candidate
    return None


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args: dict) -> dict:
    path = chromium_path()
    if path is None:
        message = "no chromium: apt-get install --no-install-recommends chromium (or set KINECTD_CHROMIUM)"
        if os.environ.get("CI"):
            pytest.fail(message)  # in CI the viewer must be proven, not skipped
        pytest.skip(message)
    return {**browser_type_launch_args, "executable_path": path, "args": OFFLINE_FLAGS}


class Stack:
    """serve (emulated Kinect) + kinectd view as subprocesses on loopback; the viewer's URL once it listens."""

    def __init__(self, started: list[Proc], scene: str, *serve_extra: str) -> None:
        self.started, self.scene, self.serve_extra = started, scene, serve_extra
        self.endpoint = free_endpoint()
        self.serve = self.start_serve()
        self.view = Proc("view", "--port", "0", "--connect", self.endpoint, "--wait", "60")
        started.append(self.view)
        self.url = wait_for_line(self.view, r"open (http://\S+)")

    def start_serve(self) -> Proc:
        proc = Proc("serve", "--device", f"emu://{self.scene}", "--ir", "--listen", self.endpoint,
                    "--status-every", "1", *self.serve_extra)
        self.started.append(proc)
        return proc

    def start(self, *args: str) -> Proc:
        proc = Proc(*args, "--connect", self.endpoint)
        self.started.append(proc)
        return proc


def wait_for_line(proc: Proc, pattern: str, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    regex = re.compile(pattern)
    while time.monotonic() < deadline:
        for line in list(proc.lines):
            found = regex.search(line)
            if found:
                return found.group(1)
        if proc.popen.poll() is not None:
            break
        time.sleep(0.1)
    raise AssertionError(f"no line matching {pattern!r} from {' '.join(proc.args)}:\n{proc.output}")


@pytest.fixture
def stack() -> Iterator[Stack]:
    with processes() as started:
        yield Stack(started, "walk")
