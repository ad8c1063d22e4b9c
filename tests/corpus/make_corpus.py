#!/usr/bin/env python3
"""Write the malformed-input corpus of tests/engine/corpus.rs (run from the repository root; the files
are committed, this script says how each was made). Every file is small; the decompression
bombs inflate past the 64 MiB input limit that tests/engine/corpus.rs sets."""
import gzip
import io
import os
import struct
import zipfile

import numpy as np

OUT = os.path.dirname(os.path.abspath(__file__))
BVH_HEAD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
"""
ROW = "0 90 0 0 0 0 0 0 0\n"


def w(name, data):
    mode = "wb" if isinstance(data, bytes) else "w"
    with open(os.path.join(OUT, name), mode) as f:
        f.write(data)


# BVH
w("bvh_frames_zero.bvh", BVH_HEAD + "Frames: 0\nFrame Time: 0.01\n")
w("bvh_frames_huge.bvh", BVH_HEAD + "Frames: 1000000000\nFrame Time: 0.01\n" + ROW * 3)
w("bvh_frame_time_huge.bvh", BVH_HEAD + "Frames: 2\nFrame Time: 1000000\n" + ROW * 2)
w("bvh_channels_overflow.bvh", BVH_HEAD.replace("CHANNELS 3 Zrotation", "CHANNELS 18446744073709551615 Zrotation")
  + "Frames: 1\nFrame Time: 0.01\n" + ROW)
w("bvh_short_row.bvh", BVH_HEAD + "Frames: 2\nFrame Time: 0.01\n" + ROW + "0 90 0\n")
w("bvh_nan.bvh", BVH_HEAD + "Frames: 1\nFrame Time: 0.01\n" + ROW.replace("90", "nan"))
w("bvh_bomb.bvh.gz", gzip.compress(b"HIERARCHY\n" + b" " * (80 << 20), 9))


# PCD
def pcd_head(points, data, fields="x y z", size="4 4 4", typ="F F F", count="1 1 1", width=None):
    return (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {typ}\nCOUNT {count}\n"
            f"WIDTH {points if width is None else width}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n")


w("pcd_ascii_short_line.pcd", pcd_head(2, "ascii") + "1 2 3\n4 5\n")
w("pcd_points_huge.pcd", pcd_head(10**12, "binary").encode() + struct.pack("<3f", 1, 2, 3))
w("pcd_lzf_size_huge.pcd", pcd_head(3, "binary_compressed").encode() + struct.pack("<II", 4, 0xFFFFFFFF) + b"\x03abcd")
w("pcd_undercount.pcd", pcd_head(2, "binary").encode() + struct.pack("<9f", *range(9)))
w("pcd_size_garbage.pcd", pcd_head(1, "ascii", size="4 x 4") + "1 2 3\n")
w("pcd_width_mismatch.pcd", pcd_head(2, "ascii", width=5) + "1 2 3\n4 5 6\n")
w("pcd_nan_points.pcd", pcd_head(3, "ascii") + "1 2 3\nnan nan nan\n4 5 6\n")


# npy / npz
def npy_bytes(shape_text, payload=b"", descr="<f4", fortran="False"):
    h = f"{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape_text}, }}"
    h += " " * ((64 - (10 + len(h) + 1) % 64) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(h)) + h.encode() + payload


w("npy_shape_wraps.npy", npy_bytes("(4611686018427387904, 22, 3)", b"\0" * 264))
w("npy_shape_huge.npy", npy_bytes("(1000000000, 22, 3)", b"\0" * 264))
w("npy_fortran.npy", npy_bytes("(1, 22, 3)", b"\0" * 264, fortran="True"))
w("npy_inf.npy", npy_bytes("(1, 22, 3)", struct.pack("<f", float("inf")) + b"\0" * 260))
w("npy_header_len_huge.npy", b"\x93NUMPY\x02\x00" + struct.pack("<I", 0xFFFFFFF0) + b"{'descr'")


def npz(name, arrays):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in arrays.items():
            z.writestr(k + ".npy", v)
    w(name, buf.getvalue())


good = np.zeros((3, 22, 3), np.float32)
npz("npz_fps_tiny.npz", {"joints": npy_bytes("(3, 22, 3)", good.tobytes()),
                         "fps": npy_bytes("()", struct.pack("<d", 1e-9), descr="<f8")})
npz("npz_mask_shape.npz", {"joints": npy_bytes("(3, 22, 3)", good.tobytes()),
                           "mask": npy_bytes("(2, 22)", np.ones((2, 22), np.float32).tobytes())})
npz("npz_bomb.npz", {"joints": npy_bytes("(1000000, 22, 3)", b"\0" * (264 * 1000000))})

# PLY / OBJ
PLY = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n" \
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
w("ply_element_junk.ply", "ply\nformat ascii 1.0\nelement junk 1000000000000000000\nend_header\n")
w("ply_count_huge.ply", PLY.replace("element vertex 3", "element vertex 1000000000000") + "0 0 0\n")
w("ply_negative_index.ply", PLY + "0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n")
w("ply_huge_extent.ply", PLY + "0 0 0\n1e30 0 0\n0 1e30 0\n3 0 1 2\n")
w("ply_no_z.ply", PLY.replace("property float z\n", "") + "0 0\n1 0\n0 1\n3 0 1 2\n")
w("obj_nan_vertex.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
w("obj_zero_index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
print("corpus written to", OUT)
