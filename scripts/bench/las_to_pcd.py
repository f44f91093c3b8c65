#!/usr/bin/env python3
"""Convert a LAS/LAZ cloud into a binary PCD (x y z intensity, float32) in file order.

Coordinates are written relative to an integer origin (floor of the minimum corner) because
float32 cannot hold projected coordinates to the millimetre; the origin goes into a
`# roadcode origin X Y Z` comment that PCL and Open3D ignore and roadcode applies. Point order is
kept, so `truth_classes.bin` (one byte per point of the scene cloud) indexes this file too.
"""
import sys

import laspy
import numpy as np


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: las_to_pcd.py IN.las|laz OUT.pcd")
    src, dst = sys.argv[1], sys.argv[2]
    las = laspy.read(src)
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    origin = np.floor(xyz.min(axis=0))
    rec = np.empty(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "<f4")])
    local = xyz - origin
    rec["x"], rec["y"], rec["z"] = local[:, 0], local[:, 1], local[:, 2]
    rec["i"] = np.asarray(las.intensity, dtype=np.float32)
    n = len(rec)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        f"# roadcode origin {origin[0]:.0f} {origin[1]:.0f} {origin[2]:.0f}\n"
        "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    tmp = dst + ".tmp"
    with open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
    import os

    os.replace(tmp, dst)
    print(f"{src}: {n} points -> {dst} (origin {origin.tolist()})")


if __name__ == "__main__":
    main()
