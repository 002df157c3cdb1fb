"""Reading depth files: the real ones (against their READMEs' check values) and generated ones."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from codecframes import REAL

from depth_codecs import io as dio
from depth_codecs.errors import FrameFileError


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real frame not found: {path}")
    return path


def test_7scenes_check_values() -> None:
    mm = dio.read_depth_image(need(REAL / "7scenes_redkitchen_tsdf_fusion" / "frame-000150.depth.png"),
                              invalid=(0, 65535))
    assert mm.dtype == np.uint16 and mm.shape == (480, 640)
    assert round(100 * np.mean(mm == 0), 1) == 12.0 and mm.max() == 2857 and len(np.unique(mm)) == 249
    assert np.percentile(mm[mm > 0], [5, 50, 95]).round().tolist() == [1114, 1800, 2580]


def test_tum_scale_and_sun_rotation() -> None:
    raw = cv2.imread(str(need(REAL / "tum_rgbd_open3d_sample" / "TUM_depth.png")), cv2.IMREAD_UNCHANGED)
    mm = dio.read_depth_image(REAL / "tum_rgbd_open3d_sample" / "TUM_depth.png", units_per_m=5000)
    np.testing.assert_array_equal(mm, np.rint(raw / 5).astype(np.uint16))
    assert mm.max() == 9331 and round(100 * np.mean(mm == 0), 1) == 19.2
    sun = dio.read_depth_image(need(REAL / "sun_rgbd_open3d_sample" / "SUN_depth.png"), bit_rotation=3)
    assert sun.max() == 9870 and np.percentile(sun[sun > 0], 50).round() == 2723


def test_grabber_tiff() -> None:
    path = need(REAL / "pcl_grabber_sequence" / "frame_20121214T142255.814212_depth.tiff")
    mm = dio.read_depth_image(path)
    assert mm.shape == (480, 640) and len(np.unique(mm)) in range(312, 317)
    assert round(100 * np.mean(mm == 0), 1) in (11.6, 11.7)


def test_pcd_real_and_lzf_fallback_agrees() -> None:
    path = need(REAL / "pcl_person" / "person.pcd")
    z = dio.read_pcd(path)
    assert z.dtype == np.float32 and z.shape == (480, 640)
    assert round(100 * np.mean(np.isnan(z)), 0) == 21
    mm = dio.metres_to_mm(z)
    ok = mm > 0
    assert np.abs(z[ok] * 1000 - mm[ok]).max() <= 0.001 + 1e-3
    assert (mm[ok].min(), mm[ok].max(), len(np.unique(mm[ok]))) == (607, 3779, 408)
    data = path.read_bytes()
    body = data[data.index(b"DATA binary_compressed\n") + 23 :]
    csize, usize = struct.unpack_from("<II", body)
    ours = dio._lzf_decompress_py(body[8 : 8 + csize], usize)
    lzf = pytest.importorskip("lzf", reason="python-lzf (the pcd extra) not installed")
    assert ours == lzf.decompress(body[8 : 8 + csize], usize)


def test_lzf_overlapping_back_reference() -> None:
    # literal "ab", then a back-reference of length 7 at offset 2 (ctrl = (7-2)<<5 | 0, offset-1 = 1)
    data = bytes([1]) + b"ab" + bytes([(5 << 5) | 0, 1])
    assert dio._lzf_decompress_py(data, 9) == b"ababababa"
    with pytest.raises(FrameFileError, match="before the start"):
        dio._lzf_decompress_py(bytes([(5 << 5), 9]), 7)
    with pytest.raises(FrameFileError, match="expected 10"):
        dio._lzf_decompress_py(data, 10)


def _write_pcd(path: Path, z: np.ndarray, mode: str) -> None:
    h, w = z.shape
    x = np.arange(z.size, dtype=np.float32)
    header = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\n"
              f"HEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {z.size}\nDATA {mode}\n").encode()
    flat = z.ravel()
    if mode == "ascii":
        body = "\n".join(f"{a} {a} {b}" for a, b in zip(x.tolist(), flat.tolist())).encode()
    elif mode == "binary":
        body = np.stack([x, x, flat], axis=1).astype("<f4").tobytes()
    else:
        raw = np.concatenate([x, x, flat]).astype("<f4").tobytes()  # field-major
        lzf_literal = b"".join(bytes([len(c) - 1]) + c for c in (raw[i : i + 32] for i in range(0, len(raw), 32)))
        body = struct.pack("<II", len(lzf_literal), len(raw)) + lzf_literal
    path.write_bytes(header + body)


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_pcd_modes(tmp_path: Path, mode: str) -> None:
    z = np.linspace(0.5, 4.0, 6 * 8, dtype=np.float32).reshape(6, 8)
    z[1, 2] = np.nan
    path = tmp_path / f"{mode}.pcd"
    _write_pcd(path, z, mode)
    np.testing.assert_array_equal(dio.read_pcd(path), z)


def test_pcd_refusals(tmp_path: Path) -> None:
    path = tmp_path / "bad.pcd"
    path.write_bytes(b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 4\nHEIGHT 2\nDATA binary\n" + bytes(32))
    with pytest.raises(FrameFileError, match="no z field"):
        dio.read_pcd(path)
    path.write_bytes(b"FIELDS z\nSIZE 4\nTYPE F\nWIDTH 100\nHEIGHT 1\nDATA binary\n")
    with pytest.raises(FrameFileError, match="not an organized cloud"):
        dio.read_pcd(path)
    path.write_bytes(b"FIELDS z\nSIZE 4\nTYPE F\nWIDTH 4\nHEIGHT 2\nDATA binary\n" + bytes(8))
    with pytest.raises(FrameFileError, match="expected 32"):
        dio.read_pcd(path)
    path.write_bytes(b"no header")
    with pytest.raises(FrameFileError, match="DATA"):
        dio.read_pcd(path)


@pytest.mark.parametrize("order", ["big", "little"])
def test_pgm_disparity(tmp_path: Path, order: str) -> None:
    d = np.random.default_rng(0).integers(0, 2048, (4, 6)).astype(np.uint16)
    d[0, 0], d[0, 1] = 2047, 300  # 300 = 0x012C byte-swapped is 0x2C01 > 2047: auto can tell
    path = tmp_path / "d.pgm"
    path.write_bytes(b"P5\n# NYU raw depth\n6 4\n65535\n" + d.astype(">u2" if order == "big" else "<u2").tobytes())
    np.testing.assert_array_equal(dio.read_pgm(path), d)
    np.testing.assert_array_equal(dio.read_pgm(path, byteorder=order), d)
    path.write_bytes(b"P5 6 4 255\n" + bytes(24))
    with pytest.raises(FrameFileError, match="16-bit"):
        dio.read_pgm(path)
    path.write_bytes(b"P2 6 4 65535\n")
    with pytest.raises(FrameFileError, match="P5"):
        dio.read_pgm(path)


def test_png_and_tiff_scales(tmp_path: Path) -> None:
    mm = np.array([[0, 1000, 2500], [65535, 800, 1]], np.uint16)
    cv2.imwrite(str(tmp_path / "a.png"), mm)
    cv2.imwrite(str(tmp_path / "a.tiff"), mm)
    for name in ("a.png", "a.tiff"):
        np.testing.assert_array_equal(dio.read_depth_image(tmp_path / name, invalid=(0, 65535)),
                                      np.where(mm == 65535, 0, mm))
    rotated = ((mm.astype(np.uint32) << 3 | mm >> 13) & 0xFFFF).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "r.png"), rotated)
    np.testing.assert_array_equal(dio.read_depth_image(tmp_path / "r.png", bit_rotation=3), mm)
    cv2.imwrite(str(tmp_path / "c.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(FrameFileError, match="single-channel 16-bit"):
        dio.read_depth_image(tmp_path / "c.png")
    with pytest.raises(FrameFileError, match="cannot read"):
        dio.read_depth_image(tmp_path / "missing.png")
    with pytest.raises(FrameFileError, match="does not fit uint16"):
        dio.read_depth_image(tmp_path / "a.png", units_per_m=100)


def test_real_frames_walk(tmp_path: Path) -> None:
    mm = np.full((3, 4), 1200, np.uint16)
    (tmp_path / "set").mkdir()
    cv2.imwrite(str(tmp_path / "set" / "frame-000001.depth.png"), mm)
    cv2.imwrite(str(tmp_path / "set" / "frame-000001.color.png"), np.zeros((3, 4, 3), np.uint8))
    frames = list(dio.real_frames(tmp_path))
    assert [(f.dataset, f.path.name) for f in frames] == [("set", "frame-000001.depth.png")]
    np.testing.assert_array_equal(frames[0].mm, mm)
