"""The ctypes side of isochronous streaming, checked against the real libusb (no device needed)."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from kinect_driver.iso import (
    IsoPacketDescriptor,
    Transfer,
    _acquire_loop,
    _release_loop,
    default_transfer_counts,
    load_async_lib,
)
from kinect_driver.usb import load_backend

HEADER_DIRS = [Path("/usr/include/libusb-1.0"), Path("/usr/local/include/libusb-1.0"), Path("/opt/homebrew/include/libusb-1.0")]

PROGRAM = r"""
#include <stdio.h>
#include <stddef.h>
#include <libusb.h>
#define F(s, f) printf(#s "." #f " %zu %zu\n", offsetof(struct s, f), sizeof(((struct s *)0)->f));
int main(void) {
    printf("libusb_transfer %zu\n", sizeof(struct libusb_transfer));
    printf("libusb_iso_packet_descriptor %zu\n", sizeof(struct libusb_iso_packet_descriptor));
    F(libusb_transfer, dev_handle) F(libusb_transfer, flags) F(libusb_transfer, endpoint) F(libusb_transfer, type)
    F(libusb_transfer, timeout) F(libusb_transfer, status) F(libusb_transfer, length) F(libusb_transfer, actual_length)
    F(libusb_transfer, callback) F(libusb_transfer, user_data) F(libusb_transfer, buffer) F(libusb_transfer, num_iso_packets)
    printf("libusb_transfer.iso_packet_desc %zu 0\n", offsetof(struct libusb_transfer, iso_packet_desc));
    F(libusb_iso_packet_descriptor, length) F(libusb_iso_packet_descriptor, actual_length) F(libusb_iso_packet_descriptor, status)
    return 0;
}
"""


def test_struct_layouts_match_libusb_h(tmp_path):
    header_dir = next((d for d in HEADER_DIRS if (d / "libusb.h").exists()), None)
    compiler = shutil.which("cc") or shutil.which("gcc")
    if header_dir is None or compiler is None:
        pytest.skip("libusb.h or a C compiler is missing (CI installs libusb-1.0-0-dev): layout not checked")
    source = tmp_path / "layout.c"
    source.write_text(PROGRAM)
    subprocess.run([compiler, f"-I{header_dir}", str(source), "-o", str(tmp_path / "layout")], check=True)
    lines = subprocess.run([str(tmp_path / "layout")], capture_output=True, text=True, check=True).stdout.split("\n")
    facts = {line.split()[0]: [int(x) for x in line.split()[1:]] for line in lines if line}
    assert ctypes.sizeof(IsoPacketDescriptor) == facts["libusb_iso_packet_descriptor"][0]
    # the C struct ends with a flexible array; ctypes' zero-length array sits at the same offset
    assert Transfer.iso_packet_desc.offset == facts["libusb_transfer.iso_packet_desc"][0]
    for struct, fields in ((Transfer, Transfer._fields_), (IsoPacketDescriptor, IsoPacketDescriptor._fields_)):
        cname = "libusb_transfer" if struct is Transfer else "libusb_iso_packet_descriptor"
        for name, _ in fields:
            if name == "iso_packet_desc":
                continue
            offset, size = facts[f"{cname}.{name}"]
            assert (getattr(struct, name).offset, getattr(struct, name).size) == (offset, size), name


def test_async_prototypes_load_from_the_real_library_and_the_event_thread_starts_and_stops():
    backend = load_backend()
    lib = load_async_lib(backend)
    for name in ("libusb_alloc_transfer", "libusb_free_transfer", "libusb_submit_transfer", "libusb_cancel_transfer",
                 "libusb_handle_events_timeout_completed", "libusb_interrupt_event_handler"):
        assert getattr(lib, name).argtypes is not None
    assert lib is load_async_lib(backend)  # one private CDLL per library
    assert lib is not backend.lib  # a CDLL of our own: pyusb's prototypes stay as pyusb set them
    address = lib.libusb_alloc_transfer(16)
    assert address
    transfer = Transfer.from_address(address)
    assert transfer.num_iso_packets in (0, 16)
    lib.libusb_free_transfer(address)
    loop = _acquire_loop(lib, backend.ctx)
    thread = loop._thread
    assert thread is not None and thread.is_alive()
    _release_loop(loop)
    thread.join(2.0)
    assert not thread.is_alive() and loop.error is None


def _in_fresh_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_without_a_system_libusb_the_wheel_is_used():
    result = _in_fresh_python(
        "from kinect_driver.usb import load_backend; import libusb_package\n"
        "b = load_backend(find_library=lambda name: None)\n"
        "print('libusb_package' in str(b.lib._name), b.lib._name)"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("True"), result.stdout


def test_without_any_libusb_the_error_names_the_debian_package():
    result = _in_fresh_python(
        "import kinect_driver as kd\n"
        "from kinect_driver.usb import load_backend\n"
        "try:\n    load_backend(find_library=lambda name: None, use_package=False)\n"
        "except kd.LibusbMissingError as e:\n    print(isinstance(e, ImportError), e)"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("True") and "libusb-1.0-0" in result.stdout


def test_transfer_counts_follow_libfreenect_per_os():
    assert default_transfer_counts("linux") == (16, 32)  # libfreenect: 16 x 16; see the docstring
    assert default_transfer_counts("win32") == (8, 32)
    assert default_transfer_counts("darwin") == (4, 128)
    for n, k in (default_transfer_counts(p) for p in ("linux", "win32", "darwin")):
        assert n * k <= 1000 and k % 8 == 0
