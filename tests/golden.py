"""Golden byte vectors, copied as data from ../shared/reference/kinect-v1-usb.md (§2.4, §4.3).

Both the driver's and the emulator's tests check them, so neither side can drift from the reference.
"""

# §2.4: write register 0x0006 := 0x0002 with tag 0x0007
WRITE_REGISTER_COMMAND = bytes.fromhex("474d0200030007000600 0200".replace(" ", ""))
WRITE_REGISTER_REPLY = bytes.fromhex("52420100030007000000")

# §4.3: (bits, pixels, packed bytes)
PACKING = [
    (11, [0, 1, 2, 3, 1024, 2047, 100, 1500], bytes.fromhex("00000401003801ffc325dc")),
    (11, [1, 2, 3, 4, 5, 6, 7, 8], bytes.fromhex("0020080180400a01803808")),
    (11, [2047] * 8, bytes.fromhex("ff" * 11)),
    (10, [1023, 0, 341, 682], bytes.fromhex("ffc00556aa")),
    (10, [1, 2, 3, 4], bytes.fromhex("0040200c04")),
]

# §3.4: (mode, packets per frame, payload per packet, last payload)
FRAME_LAYOUT = [("11bit", 242, 1748, 1132), ("10bit", 220, 1748, 1188), ("ir10", 205, 1908, 1168)]

# §5.2 illustration (libfreenect formula, const_shift 200, pixel 0.1052, ref 120, emitter 7.5): raw -> mm
RAW_TO_MM = [(500, 583), (700, 885), (800, 1194), (900, 1833), (1000, 3948)]
