"""Fixtures for the base tests: an emulated base and the driver's bus on a virtual channel of their own."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import can
import pytest
from base_driver.emulator import BaseEmulator

_counter = itertools.count()


@pytest.fixture
def channel(request) -> str:
    """A virtual CAN channel no other test (or parallel worker) uses."""
    return f"{request.node.name}-{os.getpid()}-{next(_counter)}"


@pytest.fixture
def make_emu(channel) -> Iterator:
    made: list[BaseEmulator] = []

    def make(**kwargs) -> BaseEmulator:
        emu = BaseEmulator(channel=kwargs.pop("channel", channel), **kwargs)
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.close()


@pytest.fixture
def bus(channel) -> Iterator[can.BusABC]:
    with can.Bus(interface="virtual", channel=channel) as bus:
        yield bus


def geometry(emu: BaseEmulator) -> dict:
    return {"wheel_radius_m": emu.wheel_radius_m, "track_m": emu.track_m}
