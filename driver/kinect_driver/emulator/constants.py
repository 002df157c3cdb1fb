"""Numbers the emulator is built from, written from `reference/kinect-v1-usb.md` and libusb's headers.

Kept apart from the driver's own tables on purpose: the emulator is a second, independent reading of
the reference, so a misread constant on either side shows up as a disagreement in the tests.
"""

from __future__ import annotations

import errno

VID_MICROSOFT = 0x045E

# §1.1 product IDs.
PID_CAMERA = 0x02AE
PID_K4W_CAMERA = 0x02BF
PID_MOTOR = 0x02B0
PID_AUDIO = 0x02AD
PID_K4W_AUDIO = 0x02BE
PID_K4W_AUDIO_FIRMWARE = 0x02C3
PID_HUB_1473 = 0x02C2

# The 1414's internal hub is not described by the reference: a generic USB 2.0 hub stands in
# [unverified] (Genesys Logic's common 05e3:0608).
VID_GENERIC_HUB = 0x05E3
PID_GENERIC_HUB = 0x0608

BCD_1414 = 0x010B
# The 1473's camera bcdDevice is only known to differ from 0x010B [unverified value].
BCD_1473 = 0x0110
# The K4W camera's bcdDevice is not established either [unverified value].
BCD_K4W = 0x0100

MODELS = ("1414", "1473", "k4w")

# libusb return codes (libusb.h) and the errno pyusb's libusb1 backend pairs with each.
LIBUSB_ERROR_IO = -1
LIBUSB_ERROR_INVALID_PARAM = -2
LIBUSB_ERROR_ACCESS = -3
LIBUSB_ERROR_NO_DEVICE = -4
LIBUSB_ERROR_NOT_FOUND = -5
LIBUSB_ERROR_BUSY = -6
LIBUSB_ERROR_TIMEOUT = -7
LIBUSB_ERROR_OVERFLOW = -8
LIBUSB_ERROR_PIPE = -9
LIBUSB_ERROR_NOT_SUPPORTED = -12

LIBUSB_ERRORS = {
    LIBUSB_ERROR_IO: ("Input/output error", errno.EIO),
    LIBUSB_ERROR_INVALID_PARAM: ("Invalid parameter", errno.EINVAL),
    LIBUSB_ERROR_ACCESS: ("Access denied (insufficient permissions)", errno.EACCES),
    LIBUSB_ERROR_NO_DEVICE: ("No such device (it may have been disconnected)", errno.ENODEV),
    LIBUSB_ERROR_NOT_FOUND: ("Entity not found", errno.ENOENT),
    LIBUSB_ERROR_BUSY: ("Resource busy", errno.EBUSY),
    LIBUSB_ERROR_TIMEOUT: ("Operation timed out", errno.ETIMEDOUT),
    LIBUSB_ERROR_OVERFLOW: ("Overflow", errno.EOVERFLOW),
    LIBUSB_ERROR_PIPE: ("Pipe error", errno.EPIPE),
    LIBUSB_ERROR_NOT_SUPPORTED: ("Operation not supported or unimplemented on this platform", errno.ENOSYS),
}

# libusb transfer status codes.
TRANSFER_COMPLETED = 0
TRANSFER_ERROR = 1
TRANSFER_CANCELLED = 3
TRANSFER_NO_DEVICE = 5
TRANSFER_OVERFLOW = 6
TRANSFER_TYPE_ISOCHRONOUS = 1

# USB high speed: 8000 microframes per second; the camera's iso endpoints carry 2 x 960 bytes each.
MICROFRAMES_PER_S = 8000
ISO_MAX_PACKET = 1920
WMAXPACKET_CAMERA = 0x0BC0

# §2 camera command protocol.
CMD_MAGIC = b"GM"
REPLY_MAGIC = b"RB"
REPLY_POLL_LENGTH = 512
OP_GET_PARAM = 0x02
OP_SET_PARAM = 0x03
OP_GET_FIXED_PARAMS = 0x04
OP_ALGORITHM_PARAMS = 0x16
OP_CMOS = 0x95
PARAM_REGISTRATION = 0x40
PARAM_PADDING = 0x41
PARAM_DEPTH_INFO = 0x00

# PrimeSense status words (OpenNI XnHostProtocol.h); 0 = ACK.
ACK = 0
NACK_UNKNOWN_ERROR = 1
NACK_INVALID_COMMAND = 2
NACK_BAD_PACKET_SIZE = 4
NACK_BAD_PARAMS = 5
NACK_BAD_COMMAND_SIZE = 12
NACK_NOT_READY = 13

# §2.6 registers.
REG_VIDEO_MODE = 0x05
REG_DEPTH_MODE = 0x06
REG_IMAGE_FORMAT = 0x0C
REG_IMAGE_RESOLUTION = 0x0D
REG_IMAGE_FPS = 0x0E
REG_DEPTH_FORMAT = 0x12
REG_DEPTH_RESOLUTION = 0x13
REG_DEPTH_FPS = 0x14
REG_IR_BRIGHTNESS = 0x15
REG_DEPTH_MIRROR = 0x17
REG_IR_FORMAT = 0x19
REG_IR_RESOLUTION = 0x1A
REG_IR_FPS = 0x1B
REG_IMAGE_MIRROR = 0x47
REG_IR_MIRROR = 0x48
REG_PROJECTOR_CYCLE = 0x105
REG_NEAR_MODE = 0x2EF

# §3 iso streams: endpoint, flag base, payload per full packet.
EP_VIDEO = 0x81
EP_DEPTH = 0x82
FLAG_DEPTH = 0x70
FLAG_VIDEO = 0x80
SOF, MOF, EOF = 1, 2, 5
HEADER_BYTE4 = 0x42  # observed in early captures; meaning unknown (§3.2)
HEADER_SIZE = 12
DEPTH_PAYLOAD = 1748
VIDEO_PAYLOAD = 1908

# §8: 60 MHz device clock, 30 frames per second.
TICKS_PER_FRAME = 2_000_000

# §1.6 / §6.3 audio bootloader and firmware protocol.
AUDIO_CMD_MAGIC = 0x06022009
AUDIO_STATUS_MAGIC = 0x0A6FE000
FIRMWARE_MAGIC = 0xCA77F00D
FIRMWARE_BASE = 0x00080000
AUDIO_EP_OUT = 0x01
AUDIO_EP_IN = 0x81
BOOT_GET_VERSION = 0x00
BOOT_WRITE_BLOCK = 0x03
BOOT_EXECUTE = 0x04
BOOT_PAGE_MAX = 0x4000
AUDIO_CMD_LED = 0x10
AUDIO_CMD_TILT = 0x803B
AUDIO_CMD_STATE = 0x8032
AUDIO_STATE_SIZE = 0x68

# §6.1 motor requests.
MOTOR_SET_TILT = 0x31
MOTOR_SET_LED = 0x06
MOTOR_GET_STATE = 0x32
MOTOR_READINESS = 0x10
COUNTS_PER_G = 819
