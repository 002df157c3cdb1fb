"""USB descriptors and strings of every emulated device (reference §1.1-1.2), per model.

Descriptor objects carry the fields pyusb's core copies (plus ``bus``/``address``/``port_*``/
``speed`` on device descriptors and ``extra_descriptors`` everywhere, usb-transport.md §6) and can
serialise themselves for standard GET_DESCRIPTOR requests.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, replace

from .constants import (
    AUDIO_EP_IN,
    AUDIO_EP_OUT,
    BCD_1414,
    BCD_1473,
    BCD_K4W,
    EP_DEPTH,
    EP_VIDEO,
    PID_AUDIO,
    PID_CAMERA,
    PID_GENERIC_HUB,
    PID_HUB_1473,
    PID_K4W_AUDIO,
    PID_K4W_AUDIO_FIRMWARE,
    PID_K4W_CAMERA,
    PID_MOTOR,
    VID_GENERIC_HUB,
    VID_MICROSOFT,
    WMAXPACKET_CAMERA,
)

ISO, BULK, INTERRUPT = 0x01, 0x02, 0x03
SPEED_HIGH = 3  # libusb_speed LIBUSB_SPEED_HIGH


@dataclass(frozen=True)
class EndpointDescriptor:
    bEndpointAddress: int
    bmAttributes: int
    wMaxPacketSize: int
    bInterval: int
    bLength: int = 7
    bDescriptorType: int = 5
    bRefresh: int = 0
    bSynchAddress: int = 0
    extra_descriptors: bytes = b""

    def pack(self) -> bytes:
        return struct.pack("<BBBBHB", 7, 5, self.bEndpointAddress, self.bmAttributes, self.wMaxPacketSize,
                           self.bInterval)


@dataclass(frozen=True)
class InterfaceDescriptor:
    bInterfaceNumber: int
    bAlternateSetting: int
    bInterfaceClass: int
    bInterfaceSubClass: int
    bInterfaceProtocol: int
    endpoints: tuple[EndpointDescriptor, ...] = ()
    iInterface: int = 0
    bLength: int = 9
    bDescriptorType: int = 4
    extra_descriptors: bytes = b""

    @property
    def bNumEndpoints(self) -> int:
        return len(self.endpoints)

    def pack(self) -> bytes:
        head = struct.pack("<BBBBBBBBB", 9, 4, self.bInterfaceNumber, self.bAlternateSetting, self.bNumEndpoints,
                           self.bInterfaceClass, self.bInterfaceSubClass, self.bInterfaceProtocol, self.iInterface)
        return head + b"".join(e.pack() for e in self.endpoints)


@dataclass(frozen=True)
class ConfigurationDescriptor:
    """One configuration; ``interfaces[i]`` lists interface i's alternate settings in order."""

    interfaces: tuple[tuple[InterfaceDescriptor, ...], ...]
    bmAttributes: int
    bMaxPower: int  # units of 2 mA
    bConfigurationValue: int = 1
    iConfiguration: int = 0
    bLength: int = 9
    bDescriptorType: int = 2
    extra_descriptors: bytes = b""

    @property
    def bNumInterfaces(self) -> int:
        return len(self.interfaces)

    @property
    def wTotalLength(self) -> int:
        return len(self.pack())

    def pack(self) -> bytes:
        body = b"".join(alt.pack() for alts in self.interfaces for alt in alts)
        head = struct.pack("<BBHBBBBB", 9, 2, 9 + len(body), self.bNumInterfaces, self.bConfigurationValue,
                           self.iConfiguration, self.bmAttributes, self.bMaxPower)
        return head + body


@dataclass(frozen=True)
class DeviceSpec:
    """Everything about a device model that does not change while it is plugged."""

    role: str  # "hub" | "camera" | "motor" | "audio"
    idVendor: int
    idProduct: int
    bcdDevice: int
    configuration: ConfigurationDescriptor
    strings: dict[int, str] = field(default_factory=dict)
    iManufacturer: int = 0
    iProduct: int = 0
    iSerialNumber: int = 0
    bDeviceClass: int = 0
    bDeviceSubClass: int = 0
    bDeviceProtocol: int = 0
    bMaxPacketSize0: int = 64
    bcdUSB: int = 0x0200

    def device_descriptor(self, bus: int, address: int, port: int, ports: tuple[int, ...]) -> DeviceDescriptor:
        return DeviceDescriptor(
            bcdUSB=self.bcdUSB, bDeviceClass=self.bDeviceClass, bDeviceSubClass=self.bDeviceSubClass,
            bDeviceProtocol=self.bDeviceProtocol, bMaxPacketSize0=self.bMaxPacketSize0,
            idVendor=self.idVendor, idProduct=self.idProduct, bcdDevice=self.bcdDevice,
            iManufacturer=self.iManufacturer, iProduct=self.iProduct, iSerialNumber=self.iSerialNumber,
            bNumConfigurations=1, bus=bus, address=address, port_number=port, port_numbers=ports,
            speed=SPEED_HIGH)

    def with_serial(self, serial: str) -> DeviceSpec:
        strings = dict(self.strings)
        strings[self.iSerialNumber] = serial
        return replace(self, strings=strings)


@dataclass(frozen=True)
class DeviceDescriptor:
    bcdUSB: int
    bDeviceClass: int
    bDeviceSubClass: int
    bDeviceProtocol: int
    bMaxPacketSize0: int
    idVendor: int
    idProduct: int
    bcdDevice: int
    iManufacturer: int
    iProduct: int
    iSerialNumber: int
    bNumConfigurations: int
    bus: int
    address: int
    port_number: int
    port_numbers: tuple[int, ...]
    speed: int
    bLength: int = 18
    bDescriptorType: int = 1

    def pack(self) -> bytes:
        return struct.pack("<BBHBBBBHHHBBBB", 18, 1, self.bcdUSB, self.bDeviceClass, self.bDeviceSubClass,
                           self.bDeviceProtocol, self.bMaxPacketSize0, self.idVendor, self.idProduct,
                           self.bcdDevice, self.iManufacturer, self.iProduct, self.iSerialNumber,
                           self.bNumConfigurations)


def _camera_interface(alt: int, max_packet: int) -> InterfaceDescriptor:
    return InterfaceDescriptor(0, alt, 0xFF, 0xFF, 0xFF, (
        EndpointDescriptor(EP_VIDEO, ISO, max_packet, 1),
        EndpointDescriptor(EP_DEPTH, ISO, max_packet, 1),
    ))


def camera_spec(model: str) -> DeviceSpec:
    """The camera. 1414/1473: PID 0x02AE, one alt setting. K4W: PID 0x02BF; alt 0 has the iso
    endpoints with wMaxPacketSize 0 (no bandwidth) and alt 1 the 0x0BC0 ones [alt 0 unverified]."""
    if model == "k4w":
        alts = (_camera_interface(0, 0), _camera_interface(1, WMAXPACKET_CAMERA))
        pid, bcd, product = PID_K4W_CAMERA, BCD_K4W, "Kinect for Windows Camera"  # product [unverified]
    else:
        alts = (_camera_interface(0, WMAXPACKET_CAMERA),)
        pid, bcd, product = PID_CAMERA, BCD_1414 if model == "1414" else BCD_1473, "Xbox NUI Camera"
    config = ConfigurationDescriptor((alts,), bmAttributes=0xC0, bMaxPower=8)
    return DeviceSpec("camera", VID_MICROSOFT, pid, bcd, config,
                      strings={1: product, 2: "Microsoft", 3: ""}, iManufacturer=2, iProduct=1, iSerialNumber=3)


def motor_spec() -> DeviceSpec:
    """The 1414's motor: vendor control requests only, no endpoints, no serial (§1.2)."""
    config = ConfigurationDescriptor(((InterfaceDescriptor(0, 0, 0xFF, 0x00, 0x00),),),
                                     bmAttributes=0xC0, bMaxPower=50)
    return DeviceSpec("motor", VID_MICROSOFT, PID_MOTOR, 0x0105, config,
                      strings={1: "Microsoft", 2: "Xbox NUI Motor"}, iManufacturer=1, iProduct=2)


def audio_spec(model: str, firmware: bool) -> DeviceSpec:
    """The audio device, as the bootloader (one interface: bulk OUT 0x01 / IN 0x81) or running the
    firmware (a second interface with the iso audio endpoints, §1.2) [interface layout, bcdDevice
    and strings unverified]."""
    control = InterfaceDescriptor(0, 0, 0xFF, 0x00, 0x00, (
        EndpointDescriptor(AUDIO_EP_OUT, BULK, 512, 0),
        EndpointDescriptor(AUDIO_EP_IN, BULK, 512, 0),
    ))
    interfaces: tuple[tuple[InterfaceDescriptor, ...], ...] = ((control,),)
    if firmware:
        streaming = (
            InterfaceDescriptor(1, 0, 0xFF, 0x00, 0x00),
            InterfaceDescriptor(1, 1, 0xFF, 0x00, 0x00, (
                EndpointDescriptor(0x82, ISO, 524, 1),
                EndpointDescriptor(0x02, ISO, 76, 1),
            )),
        )
        interfaces = ((control,), streaming)
    if model == "k4w":
        pid = PID_K4W_AUDIO_FIRMWARE if firmware else PID_K4W_AUDIO
        product = "Kinect for Windows Audio Array"  # [unverified]
    else:
        pid, product = PID_AUDIO, "Xbox NUI Audio"
    config = ConfigurationDescriptor(interfaces, bmAttributes=0x80, bMaxPower=250)
    return DeviceSpec("audio", VID_MICROSOFT, pid, 0x0100 if not firmware else 0x0101, config,
                      strings={1: "Microsoft", 2: product, 3: ""}, iManufacturer=1, iProduct=2, iSerialNumber=3)


def hub_spec(model: str) -> DeviceSpec:
    """The Kinect's internal hub. 1473/K4W: 045E:02C2 (§1.1). The 1414's hub IDs are not in the
    reference; a generic USB 2.0 hub (05E3:0608) stands in [unverified]."""
    interface = InterfaceDescriptor(0, 0, 0x09, 0x00, 0x00, (EndpointDescriptor(0x81, INTERRUPT, 1, 12),))
    config = ConfigurationDescriptor(((interface,),), bmAttributes=0xE0, bMaxPower=50)
    if model == "1414":
        vid, pid = VID_GENERIC_HUB, PID_GENERIC_HUB
    else:
        vid, pid = VID_MICROSOFT, PID_HUB_1473
    return DeviceSpec("hub", vid, pid, 0x0100, config, bDeviceClass=0x09, bDeviceProtocol=0x01)


def string_descriptor(text: str) -> bytes:
    data = text.encode("utf-16-le")
    return bytes((2 + len(data), 3)) + data


LANGID_DESCRIPTOR = bytes((4, 3, 0x09, 0x04))  # English (United States)
