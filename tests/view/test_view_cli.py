"""kinectd view without a browser: waiting for a service, giving up, stopping on a signal."""

from __future__ import annotations

import time

from tests.service.procs import Proc, free_endpoint, processes


def test_view_gives_up_with_a_clear_message_when_no_service_appears():
    with processes() as started:
        view = Proc("view", "--port", "0", "--connect", free_endpoint(), "--wait", "2")
        started.append(view)
        assert view.popen.wait(30) == 1
        time.sleep(0.2)
        assert "kinectd view: no zenoh service answers at tcp/127.0.0.1:" in view.output


def test_view_stops_at_once_on_sigint_while_it_waits_for_a_service():
    with processes() as started:
        view = Proc("view", "--port", "0", "--connect", free_endpoint())
        started.append(view)
        deadline = time.monotonic() + 30
        while "looking for a service" not in view.output and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        sent = time.monotonic()
        assert view.interrupt(timeout=10) == 130
        assert time.monotonic() - sent < 5.0  # measured ~0.5 s: the wait is cut short, not run out
        assert "Traceback" not in view.output
