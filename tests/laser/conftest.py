"""Fixtures for the laser tests: emulators on pty pairs, always closed after the test."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from laser_driver.emulator import LaserEmulator


@pytest.fixture
def make_emu() -> Iterator:
    """Factory of laser emulators that are all closed after the test."""
    made: list[LaserEmulator] = []

    def make(*args, **kwargs) -> LaserEmulator:
        emu = LaserEmulator(*args, **kwargs)
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.close()


@pytest.fixture
def emu(make_emu) -> LaserEmulator:
    return make_emu("laser_room", seed=3)
