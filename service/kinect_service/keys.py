"""The key expressions of one Kinect's service (fixed by DESIGN.md). ``<dev>`` is the device serial."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ALIVE_PATTERN", "Keys", "serial_from_alive"]

ALIVE_PATTERN = "kinect/*/alive"
CONTROL_VERBS = ("tilt", "led", "mode", "codec")


@dataclass(frozen=True)
class Keys:
    serial: str

    def __post_init__(self) -> None:
        if not self.serial or any(c in self.serial for c in "/*?#$ "):
            raise ValueError(f"a device serial usable in a key expression is needed, got {self.serial!r}")

    @property
    def prefix(self) -> str:
        return f"kinect/{self.serial}"

    @property
    def depth(self) -> str:
        return f"{self.prefix}/depth"

    @property
    def ir(self) -> str:
        return f"{self.prefix}/ir"

    def stream(self, name: str) -> str:
        return f"{self.prefix}/{name}"

    @property
    def work_depth(self) -> str:
        return f"{self.prefix}/work/depth"

    @property
    def calibration(self) -> str:
        return f"{self.prefix}/calibration"

    @property
    def status(self) -> str:
        return f"{self.prefix}/status"

    def control(self, verb: str) -> str:
        return f"{self.prefix}/control/{verb}"

    @property
    def alive(self) -> str:
        return f"{self.prefix}/alive"

    def results(self, group: str) -> str:
        return f"{self.prefix}/{group}"

    def worker_alive(self, group: str, worker_id: str) -> str:
        return f"{self.prefix}/workers/{group}/{worker_id}"

    @property
    def workers_alive(self) -> str:
        return f"{self.prefix}/workers/**"

    def worker_status(self, group: str, worker_id: str) -> str:
        return f"{self.prefix}/workers/{group}/{worker_id}/status"

    @property
    def tracks(self) -> str:
        return f"{self.prefix}/tracks"

    @property
    def target(self) -> str:
        return f"{self.prefix}/target"

    @property
    def tracker_select(self) -> str:
        return f"{self.prefix}/tracker/select"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"


def serial_from_alive(key: str) -> str:
    """``kinect/<dev>/alive`` → ``<dev>``."""
    parts = str(key).split("/")
    if len(parts) != 3 or parts[0] != "kinect" or parts[2] != "alive":
        raise ValueError(f"not a service liveliness key: {key!r}")
    return parts[1]
