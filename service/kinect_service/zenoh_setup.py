"""Zenoh sessions as kinectd opens them: the service a peer listening on one endpoint, everyone else a
client of it, multicast scouting off, shared memory off, a short fragment-drop wait.

Why (``reference/zenoh.md``): a star of clients around the service needs no router and puts all traffic
through the service's access rules; shared memory can silently drop replies on a loaded host (zenoh
#2628); a DROP put of a fragmented frame may otherwise stall the publisher for 50 ms.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

__all__ = ["DEFAULT_ENDPOINT", "ZenohOptions", "add_zenoh_arguments", "open_client", "open_service"]

log = logging.getLogger(__name__)

#: not 7447, which zenohd and rmw_zenohd use
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7460"


@dataclass(frozen=True)
class ZenohOptions:
    """Where to listen or connect. ``listen`` replaces the default endpoint; ``config_file`` is a
    zenoh JSON5 configuration applied first, under kinectd's settings."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZenohOptions:
        return cls(tuple(args.listen or ()), tuple(args.connect or ()), args.zenoh_config)


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("zenoh")
    group.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help=f"endpoint to listen on (repeatable; replaces the default {DEFAULT_ENDPOINT})")
    group.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help=f"endpoint to connect to (repeatable; default {DEFAULT_ENDPOINT})")
    group.add_argument("--zenoh-config", metavar="FILE", help="a zenoh JSON5 config file (TLS, users, access rules)")


def _base(options: ZenohOptions) -> zenoh.Config:
    if options.config_file:
        path = Path(options.config_file)
        if not path.is_file():
            raise FileNotFoundError(f"zenoh config file {path} not found")
        return zenoh.Config.from_file(str(path))
    return zenoh.Config()


def _set(config: zenoh.Config, key: str, value: Any) -> None:
    config.insert_json5(key, json.dumps(value))


def _common(config: zenoh.Config, options: ZenohOptions) -> None:
    _set(config, "scouting/multicast/enabled", False)
    _set(config, "scouting/gossip/enabled", False)
    if not options.config_file:  # a user's config file decides these itself
        _set(config, "transport/shared_memory/enabled", False)
    _set(config, "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments", 2000)


def _endpoints(config: zenoh.Config, key: str) -> list[str]:
    """The endpoints a config file sets (zenoh's own per-mode defaults come back as a dict: not set)."""
    value = json.loads(config.get_json(key) or "null")
    return list(value) if isinstance(value, list) else []


def service_config(options: ZenohOptions) -> zenoh.Config:
    """``--listen`` wins; else the config file's listen endpoints; else the default one."""
    config = _base(options)
    file_listen = _endpoints(config, "listen/endpoints") if options.config_file else []
    _set(config, "mode", "peer")
    _set(config, "listen/endpoints", list(options.listen) or file_listen or [DEFAULT_ENDPOINT])
    if options.connect or not options.config_file:
        _set(config, "connect/endpoints", list(options.connect))
    _common(config, options)
    return config


def client_config(options: ZenohOptions) -> zenoh.Config:
    """``--connect`` wins; else the config file's connect endpoints; else the default one."""
    config = _base(options)
    file_connect = _endpoints(config, "connect/endpoints") if options.config_file else []
    _set(config, "mode", "client")
    _set(config, "connect/endpoints", list(options.connect) or file_connect or [DEFAULT_ENDPOINT])
    _set(config, "connect/timeout_ms", 1000)
    _set(config, "connect/exit_on_failure", True)
    _set(config, "listen/endpoints", [])
    # a hung or silently dead client is noticed by the service after 2 s instead of 10
    _set(config, "transport/link/tx/lease", 2000)
    _common(config, options)
    return config


def open_service(options: ZenohOptions) -> zenoh.Session:
    return zenoh.open(service_config(options))


def open_client(options: ZenohOptions, *, wait: float | None = None, what: str = "client",
                cancel: threading.Event | None = None) -> zenoh.Session:
    """A client session, retrying while the service is not there yet (until ``wait`` seconds; None: forever).

    Raises ConnectionError when ``wait`` passes, ConnectionAbortedError once ``cancel`` is set.
    """
    deadline = None if wait is None else time.monotonic() + wait
    endpoints = ", ".join(options.connect or (DEFAULT_ENDPOINT,))
    logged = False
    while True:
        try:
            return zenoh.open(client_config(options))
        except zenoh.ZError as err:
            if deadline is not None and time.monotonic() >= deadline:
                raise ConnectionError(f"{what}: no zenoh service answers at {endpoints} ({err})") from err
            if not logged:
                log.warning("%s: waiting for the service at %s", what, endpoints)
                logged = True
            if cancel is not None and cancel.wait(0.5):
                raise ConnectionAbortedError(f"{what}: stopped while waiting for the service") from err
            if cancel is None:
                time.sleep(0.5)
