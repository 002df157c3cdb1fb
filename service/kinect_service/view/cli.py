"""``kinectd view``: run the viewer until Ctrl-C / SIGTERM, printing its URL first."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys

from ..zenoh_setup import ZenohOptions, add_zenoh_arguments

__all__ = ["add_parser", "cmd_view"]


async def _serve(args: argparse.Namespace) -> int:
    from .server import Viewer

    viewer = Viewer(args.serial, ZenohOptions.from_args(args), bind=args.bind, port=args.port, wait=args.wait)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    print(f"kinectd view: looking for a service{' for ' + args.serial if args.serial else ''}…", file=sys.stderr, flush=True)
    starting = asyncio.create_task(viewer.start())
    stopping = asyncio.create_task(stop.wait())
    await asyncio.wait({starting, stopping}, return_when=asyncio.FIRST_COMPLETED)
    if not starting.done():  # Ctrl-C while waiting for the service
        viewer._stopping.set()
    try:
        url = await starting
    except ConnectionAbortedError:
        await viewer.stop()
        return 130
    except (ConnectionError, LookupError) as err:
        print(f"kinectd view: {err}", file=sys.stderr)
        await viewer.stop()
        return 1
    except OSError as err:  # the port is taken, or the address is not ours
        print(f"kinectd view: cannot listen on {args.bind}:{args.port}: {err}", file=sys.stderr)
        await viewer.stop()
        return 1
    print(f"kinectd view: open {url}  (Kinect {viewer.keys.serial}; Ctrl-C stops)", flush=True)
    await stopping
    await viewer.stop()
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    return asyncio.run(_serve(args))


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="a live page in the browser: depth/IR, clusters, tracks, target, status, controls")
    p.add_argument("--serial", metavar="S", help="the service's device serial (default: the only one)")
    p.add_argument("--port", type=int, default=8080, help="HTTP port (default 8080; 0 = any free port)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; 0.0.0.0 to reach it from a phone)")
    p.add_argument("--wait", type=float, default=None, metavar="S", help="give up if no service appears in S s")
    p.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(p)
    p.set_defaults(func=cmd_view)
