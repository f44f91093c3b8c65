#!/usr/bin/env python3
"""Peer timings and ground-filter accuracy for scripts/bench.sh.

Subcommands (each prints one JSON object on stdout):
  o3d-voxel IN.pcd EDGE           Open3D voxel_down_sample
  o3d-sor IN.pcd K STD            Open3D remove_statistical_outlier
  o3d-dbscan IN.pcd EPS MIN       Open3D cluster_dbscan
  csf IN.pcd RES RIGID THRESH OUT.labels
                                  CSF (the authors' code, PyPI cloth-simulation-filter);
                                  writes one byte per input point: 1 ground, 0 not
  accuracy TRUTH.bin PRED [IN.pcd]
                                  type I / II error of a ground labelling against the scene
                                  truth (u8 per point: 2 or >= 64 ground, else not). PRED is a
                                  .labels file (bytes, 1 = ground) or a LAS/LAZ whose class 2 (or
                                  11) is ground; with IN.pcd the LAS point order is checked
                                  against the input.
  orient IN.pcd ALIGNED.pcd DIAG.pcd
                                  up to 500 m x 60 m of IN around its middle, along its principal axis, written
                                  once axis-aligned and once turned by 45 degrees (same points,
                                  a 14x larger bounding box): isolates bounding-box effects.
Only the library call is timed: file reading and array conversion are outside the clock.
"""
import json
import sys
import time

import numpy as np


def read_pcd(path):
    """Binary PCD with float32 fields (what las_to_pcd.py and roadcode write)."""
    with open(path, "rb") as f:
        fields, size, count, n = None, None, None, None
        while True:
            line = f.readline().decode("ascii").strip()
            if line.startswith("#") or not line:
                continue
            key, *vals = line.split()
            if key == "FIELDS":
                fields = vals
            elif key == "SIZE":
                size = [int(v) for v in vals]
            elif key == "TYPE":
                if any(t != "F" for t in vals) or any(s != 4 for s in size):
                    sys.exit(f"{path}: only float32 fields are supported")
            elif key == "POINTS":
                n = int(vals[0])
            elif key == "DATA":
                if vals[0] != "binary":
                    sys.exit(f"{path}: DATA {vals[0]} unsupported (binary only)")
                break
        data = np.frombuffer(f.read(n * 4 * len(fields)), dtype="<f4").reshape(n, len(fields))
    cols = [fields.index(a) for a in ("x", "y", "z")]
    return np.ascontiguousarray(data[:, cols], dtype=np.float64)


def o3d_cloud(path):
    import open3d as o3d

    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(read_pcd(path))
    return o3d, pc


def emit(**kw):
    print(json.dumps(kw))


def main():
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "o3d-voxel":
        o3d, pc = o3d_cloud(args[0])
        t = time.perf_counter()
        out = pc.voxel_down_sample(float(args[1]))
        emit(tool="open3d", op="voxel", seconds=time.perf_counter() - t, points_in=len(pc.points), points_out=len(out.points))
    elif cmd == "o3d-sor":
        o3d, pc = o3d_cloud(args[0])
        t = time.perf_counter()
        out, kept = pc.remove_statistical_outlier(nb_neighbors=int(args[1]), std_ratio=float(args[2]))
        emit(tool="open3d", op="outliers", seconds=time.perf_counter() - t, points_in=len(pc.points), points_out=len(kept))
    elif cmd == "o3d-dbscan":
        o3d, pc = o3d_cloud(args[0])
        t = time.perf_counter()
        labels = np.asarray(pc.cluster_dbscan(eps=float(args[1]), min_points=int(args[2]), print_progress=False))
        secs = time.perf_counter() - t
        clusters = int(labels.max()) + 1 if len(labels) else 0
        emit(tool="open3d", op="cluster", seconds=secs, points_in=len(pc.points), points_out=int((labels >= 0).sum()), clusters=clusters)
    elif cmd == "csf":
        import CSF

        xyz = read_pcd(args[0])
        t = time.perf_counter()
        csf = CSF.CSF()
        csf.params.bSloopSmooth = False
        csf.params.cloth_resolution = float(args[1])
        csf.params.rigidness = int(args[2])
        csf.params.class_threshold = float(args[3])
        csf.params.time_step = 0.65
        csf.params.interations = 500
        csf.setPointCloud(xyz)
        ground, non_ground = CSF.VecInt(), CSF.VecInt()
        csf.do_filtering(ground, non_ground, exportCloth=False)
        secs = time.perf_counter() - t
        labels = np.zeros(len(xyz), dtype=np.uint8)
        labels[np.asarray(ground, dtype=np.int64)] = 1
        labels.tofile(args[4])
        emit(tool="csf", op="ground", seconds=secs, points_in=len(xyz), points_out=int(labels.sum()))
    elif cmd == "accuracy":
        truth = np.fromfile(args[0], dtype=np.uint8)
        pred_path = args[1]
        if pred_path.endswith((".las", ".laz")):
            import laspy

            las = laspy.read(pred_path)
            cls = np.asarray(las.classification)
            pred = (cls == 2) | (cls == 11)
            if len(args) > 2:
                ref = read_pcd(args[2])
                if len(ref) != len(las.x):
                    sys.exit(f"{pred_path}: {len(las.x)} points, input has {len(ref)}")
                # Compare in the local frame: both sides are the same points, maybe reordered.
                dx = np.abs(np.asarray(las.x) - las.x.min() - (ref[:, 0] - ref[:, 0].min())).max()
                if dx > 0.01:
                    sys.exit(f"{pred_path}: point order differs from the input (max |dx| {dx:.3f} m)")
        else:
            pred = np.fromfile(pred_path, dtype=np.uint8) == 1
        if len(pred) != len(truth):
            sys.exit(f"{pred_path}: {len(pred)} labels, truth has {len(truth)}")
        is_ground = (truth == 2) | (truth >= 64)
        ng = int(is_ground.sum())
        nn = int((~is_ground).sum())
        type1 = int((is_ground & ~pred).sum())  # ground rejected
        type2 = int((~is_ground & pred).sum())  # objects/noise accepted as ground
        emit(
            pred=pred_path,
            truth_ground=ng,
            truth_non_ground=nn,
            type1_error=type1 / ng if ng else None,
            type2_error=type2 / nn if nn else None,
            total_error=(type1 + type2) / len(truth),
            kappa=kappa(is_ground, pred),
        )
    elif cmd == "orient":
        xyz = read_pcd(args[0])
        c = xyz[:, :2] - xyz[:, :2].mean(axis=0)
        axis = np.linalg.eigh(np.cov(c.T))[1][:, -1]
        r = c @ np.array([[axis[0], axis[1]], [-axis[1], axis[0]]]).T
        r -= r.min(axis=0)
        mid = r[:, 0].max() / 2  # up to 500 m around the middle of the survey
        keep = np.abs(r[:, 0] - mid) < 250
        s = np.column_stack([r[keep], xyz[keep, 2]])
        s[:, 0] -= s[:, 0].min()
        s = s[np.abs(s[:, 1] - np.median(s[:, 1])) < 30]
        s[:, 1] -= s[:, 1].min()
        t = s.copy()
        cs = np.cos(np.pi / 4)
        t[:, 0], t[:, 1] = cs * (s[:, 0] - s[:, 1]), cs * (s[:, 0] + s[:, 1])
        t[:, :2] -= t[:, :2].min(axis=0)
        for path, pts in ((args[1], s), (args[2], t)):
            write_pcd(path, pts)
        emit(points=len(s), aligned_bbox=np.ptp(s[:, :2], axis=0).round(1).tolist(), diag_bbox=np.ptp(t[:, :2], axis=0).round(1).tolist())
    else:
        sys.exit(f"unknown subcommand {cmd}")


def write_pcd(path, xyz):
    rec = np.column_stack([xyz, np.zeros(len(xyz))]).astype("<f4")
    n = len(rec)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\n"
        f"TYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii") + rec.tobytes())


def kappa(truth, pred):
    n = len(truth)
    a = (truth & pred).sum()
    d = (~truth & ~pred).sum()
    po = (a + d) / n
    pe = (truth.sum() * pred.sum() + (~truth).sum() * (~pred).sum()) / (n * n)
    return float((po - pe) / (1 - pe)) if pe < 1 else None


if __name__ == "__main__":
    main()
