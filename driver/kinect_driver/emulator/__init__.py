"""A Kinect v1 in software at the USB level (docs/emulator.md).

The emulator plugs in under pyusb as a backend, so ``usb.core.find``, descriptors, control, bulk and
(through ``backend.iso_lib``) isochronous streaming in a driver all run their real code. It is an
independent implementation of ``reference/kinect-v1-usb.md``: nothing here imports the driver.

    from kinect_driver.emulator import Emulator, Faults
    with Emulator(scene="pattern", seed=1, model="1414", pace="unpaced") as emu:
        dev = usb.core.find(idVendor=0x045E, idProduct=0x02AE, backend=emu.backend)
"""

from .controller import HostController
from .emulator import Emulator, frame_for
from .faults import Faults
from .history import SentFrame
from .packetizer import T0, frame_index, timestamp
from .scene import SceneError
from .scenes import BUILTIN_SCENES, Scene, SensorState, Truth, TruthObject
from .url import parse_url

__all__ = ["BUILTIN_SCENES", "T0", "Emulator", "Faults", "HostController", "Scene", "SceneError", "SensorState", "SentFrame", "Truth",
           "TruthObject", "frame_for", "frame_index", "parse_url", "timestamp"]
