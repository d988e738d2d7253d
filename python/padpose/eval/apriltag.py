"""AprilTag 3 through ctypes on Debian's libapriltag (``apt-get install libapriltag3``), for the
side-by-side benchmark: detect 36h11 tags in grey images, and the 36h11 bit pattern to render a tag.

Structures follow ``/usr/include/apriltag/apriltag.h`` of libapriltag 3.x (apriltag_family,
apriltag_detector's leading fields, apriltag_detection, zarray, image_u8).
"""
from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass

import numpy as np


class _Family(ctypes.Structure):
    _fields_ = [("ncodes", ctypes.c_uint32), ("codes", ctypes.POINTER(ctypes.c_uint64)),
                ("width_at_border", ctypes.c_int), ("total_width", ctypes.c_int), ("reversed_border", ctypes.c_bool),
                ("nbits", ctypes.c_uint32), ("bit_x", ctypes.POINTER(ctypes.c_uint32)),
                ("bit_y", ctypes.POINTER(ctypes.c_uint32)), ("h", ctypes.c_uint32), ("name", ctypes.c_char_p),
                ("impl", ctypes.c_void_p)]


class _DetectorHead(ctypes.Structure):
    # Only the leading, user-settable fields of struct apriltag_detector.
    _fields_ = [("nthreads", ctypes.c_int), ("quad_decimate", ctypes.c_float), ("quad_sigma", ctypes.c_float),
                ("refine_edges", ctypes.c_bool), ("decode_sharpening", ctypes.c_double), ("debug", ctypes.c_bool)]


class _Detection(ctypes.Structure):
    _fields_ = [("family", ctypes.POINTER(_Family)), ("id", ctypes.c_int), ("hamming", ctypes.c_int),
                ("decision_margin", ctypes.c_float), ("H", ctypes.c_void_p), ("c", ctypes.c_double * 2),
                ("p", (ctypes.c_double * 2) * 4)]


class _ZArray(ctypes.Structure):
    _fields_ = [("el_sz", ctypes.c_size_t), ("size", ctypes.c_int), ("alloc", ctypes.c_int), ("data", ctypes.c_void_p)]


class _ImageU8(ctypes.Structure):
    _fields_ = [("width", ctypes.c_int32), ("height", ctypes.c_int32), ("stride", ctypes.c_int32),
                ("buf", ctypes.POINTER(ctypes.c_uint8))]


_LIB = None


def load_library():
    """The libapriltag shared library, or ImportError naming the Debian package."""
    global _LIB
    if _LIB is not None:
        return _LIB
    names = ["libapriltag.so.3", ctypes.util.find_library("apriltag") or "libapriltag.so"]
    last = None
    for n in names:
        try:
            lib = ctypes.CDLL(n)
            break
        except OSError as exc:
            last = exc
    else:
        raise ImportError(f"libapriltag not found ({last}): sudo apt-get install libapriltag3")
    lib.tag36h11_create.restype = ctypes.POINTER(_Family)
    lib.tag36h11_destroy.argtypes = [ctypes.POINTER(_Family)]
    lib.apriltag_detector_create.restype = ctypes.POINTER(_DetectorHead)
    lib.apriltag_detector_add_family_bits.argtypes = [ctypes.POINTER(_DetectorHead), ctypes.POINTER(_Family), ctypes.c_int]
    lib.apriltag_detector_destroy.argtypes = [ctypes.POINTER(_DetectorHead)]
    lib.apriltag_detector_detect.restype = ctypes.POINTER(_ZArray)
    lib.apriltag_detector_detect.argtypes = [ctypes.POINTER(_DetectorHead), ctypes.POINTER(_ImageU8)]
    lib.apriltag_detections_destroy.argtypes = [ctypes.POINTER(_ZArray)]
    _LIB = lib
    return lib


def tag36h11_bits(tag_id=0):
    """The full 10 x 10 cell grid of a 36h11 tag (True = white): the white outer border, the black
    border, and the 6 x 6 data bits from the family's code and bit positions. Row 0 is the top."""
    lib = load_library()
    fam = lib.tag36h11_create()
    try:
        f = fam.contents
        if not 0 <= tag_id < f.ncodes:
            raise ValueError(f"tag36h11 has ids 0-{f.ncodes - 1}")
        code = int(f.codes[tag_id])
        total, wb, nbits = f.total_width, f.width_at_border, f.nbits
        border = (total - wb) // 2
        grid = np.ones((total, total), bool)          # white outside the black border
        grid[border:border + wb, border:border + wb] = False
        for i in range(nbits):
            bit = (code >> (nbits - 1 - i)) & 1       # the decoder reads the first bit as the most significant
            x, y = f.bit_x[i], f.bit_y[i]
            grid[border + y, border + x] = bool(bit)
        return grid, wb, total
    finally:
        lib.tag36h11_destroy(fam)


@dataclass
class TagDetection:
    id: int
    hamming: int
    decision_margin: float
    centre: tuple
    corners: np.ndarray  # 4 x 2, AprilTag's order (counter-clockwise from the bottom-left in tag coordinates)


class AprilTagDetector:
    """``AprilTagDetector(quad_decimate=2.0, nthreads=1).detect(grey)`` -> [TagDetection]."""

    def __init__(self, quad_decimate=2.0, quad_sigma=0.0, nthreads=1, refine_edges=True, decode_sharpening=0.25):
        lib = load_library()
        self._lib = lib
        self._fam = lib.tag36h11_create()
        self._td = lib.apriltag_detector_create()
        head = self._td.contents
        head.nthreads = int(nthreads)
        head.quad_decimate = float(quad_decimate)
        head.quad_sigma = float(quad_sigma)
        head.refine_edges = bool(refine_edges)
        head.decode_sharpening = float(decode_sharpening)
        lib.apriltag_detector_add_family_bits(self._td, self._fam, 2)

    def detect(self, grey):
        g = np.ascontiguousarray(grey, dtype=np.uint8)
        if g.ndim != 2:
            raise ValueError("AprilTagDetector.detect: needs a grey H x W uint8 image")
        im = _ImageU8(g.shape[1], g.shape[0], g.strides[0], g.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8)))
        za = self._lib.apriltag_detector_detect(self._td, ctypes.byref(im))
        out = []
        try:
            z = za.contents
            ptrs = ctypes.cast(z.data, ctypes.POINTER(ctypes.POINTER(_Detection)))
            for i in range(z.size):
                d = ptrs[i].contents
                corners = np.array([[d.p[k][0], d.p[k][1]] for k in range(4)])
                out.append(TagDetection(d.id, d.hamming, float(d.decision_margin), (d.c[0], d.c[1]), corners))
        finally:
            self._lib.apriltag_detections_destroy(za)
        return out

    def close(self):
        if self._td:
            self._lib.apriltag_detector_destroy(self._td)
            self._td = None
        if self._fam:
            self._lib.tag36h11_destroy(self._fam)
            self._fam = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass


__all__ = ["AprilTagDetector", "TagDetection", "tag36h11_bits", "load_library"]
