#!/usr/bin/env python3
"""Median and range tables (Markdown) from the raw CSVs scripts/bench.sh writes; also summary.json."""
import csv
import json
import os
import statistics
import sys


def rows(path):
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def med_range(values, fmt):
    vals = sorted(float(v) for v in values if v not in ("", None))
    if not vals:
        return "-", None
    m = statistics.median(vals)
    text = fmt.format(m) if len(vals) == 1 else f"{fmt.format(m)} ({fmt.format(vals[0])}–{fmt.format(vals[-1])})"
    return text, {"median": m, "min": vals[0], "max": vals[-1], "n": len(vals)}


def main():
    out = sys.argv[1]
    summary = {}
    e2e = rows(os.path.join(out, "e2e.csv"))
    if e2e:
        print("### End to end (`roadcode run`, tw-default profile)\n")
        print("| scene | points | run | wall s | M points/s (wall) | CPU s (user+sys) | CPU use % | M points/s bound on 2 idle cores | peak RSS MiB | ground cache | cluster cache | load before | runs |")
        print("|---|---:|---|---:|---:|---:|---:|---:|---:|---|---|---:|---:|")
        keys = []
        for r in e2e:
            if (r["size"], r["mode"]) not in keys:
                keys.append((r["size"], r["mode"]))
        for size, mode in keys:
            g = [r for r in e2e if r["size"] == size and r["mode"] == mode]
            wall, sw = med_range([r["wall_s"] for r in g], "{:.1f}")
            pps, sp = med_range([float(r["points_per_s_wall"]) / 1e6 for r in g], "{:.2f}")
            rss, sr = med_range([float(r["max_rss_kib"]) / 1024 for r in g], "{:.0f}")
            cpu, scpu = med_range([float(r["user_s"]) + float(r["sys_s"]) for r in g], "{:.1f}")
            pct, _ = med_range([r["cpu_pct"] for r in g], "{:.0f}")
            # Upper bound: the CPU work spread perfectly over both cores, nobody else running.
            bound, sb = med_range([int(r["points"]) / ((float(r["user_s"]) + float(r["sys_s"])) / 2) / 1e6 for r in g], "{:.2f}")
            load, _ = med_range([r["load1_before"] for r in g], "{:.1f}")
            gc = f'{g[-1]["ground_hits"]} hit / {g[-1]["ground_misses"]} miss'
            cc = f'{g[-1]["cluster_hits"]} hit / {g[-1]["cluster_misses"]} miss'
            print(f"| {size} | {int(g[0]['points']):,} | {mode} | {wall} | {pps} | {cpu} | {pct} | {bound} | {rss} | {gc} | {cc} | {load} | {len(g)} |")
            summary[f"e2e/{size}/{mode}"] = {"wall_s": sw, "mpps": sp, "cpu_s": scpu, "mpps_bound": sb, "rss_mib": sr}
        print()
        # Where the time goes: per-stage seconds of the cold runs, from the copied report.json files.
        import glob

        sizes = list(dict.fromkeys(r["size"] for r in e2e))
        per = {}
        for size in sizes:
            for f in glob.glob(os.path.join(out, "e2e", f"report_{size}_*_cold.json")):
                for stage in json.load(open(f))["stages"]:
                    per.setdefault(stage["name"], {}).setdefault(size, []).append(stage["seconds"])
        print("Per-stage seconds of the cold runs (median, summed over tiles; `tiling` is reading and")
        print("decompressing the LAZ into tiles, `classified_cloud` writing the classified LAZ):\n")
        print("| stage | " + " | ".join(sizes) + " |")
        print("|---|" + "---:|" * len(sizes))
        order = sorted(per, key=lambda n: -statistics.median(per[n].get(sizes[-1], [0])))
        for name in order:
            cells = [med_range(per[name].get(size, []), "{:.2f}")[0] for size in sizes]
            print(f"| {name} | " + " | ".join(cells) + " |")
        print()
    st = rows(os.path.join(out, "stages.csv"))
    if st:
        print("### Stages vs peers (same input file)\n")
        print("| stage | input | tool | points in | points out | clusters | compute s | wall s (incl. I/O, start-up) | CPU s (user+sys, whole process) | peak RSS MiB | load before | runs |")
        print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        keys = []
        for r in st:
            if (r["op"], r["input"], r["tool"]) not in keys:
                keys.append((r["op"], r["input"], r["tool"]))
        for op, inp, tool in keys:
            g = [r for r in st if (r["op"], r["input"], r["tool"]) == (op, inp, tool)]
            comp, sc = med_range([r["compute_s"] for r in g], "{:.2f}")
            wall, sw = med_range([r["wall_s"] for r in g], "{:.2f}")
            rss, _ = med_range([float(r["max_rss_kib"]) / 1024 for r in g], "{:.0f}")
            # Older stages.csv files have no CPU column.
            cpu, scpu = med_range([r.get("cpu_s") for r in g], "{:.2f}")
            load, _ = med_range([r["load1_before"] for r in g], "{:.1f}")
            pin = g[-1]["points_in"]
            pout = g[-1]["points_out"]
            fmt = lambda v: f"{int(float(v)):,}" if v else "-"
            print(f"| {op} | {inp} | {tool} | {fmt(pin)} | {fmt(pout)} | {g[-1]['clusters'] or '-'} | {comp} | {wall} | {cpu} | {rss} | {load} | {len(g)} |")
            summary[f"stage/{op}/{inp}/{tool}"] = {"compute_s": sc, "wall_s": sw, "cpu_s": scpu}
        print()
    acc = rows(os.path.join(out, "ground_accuracy.csv"))
    if acc:
        print("### Ground filter accuracy against the scene truth\n")
        print("| tool | truth ground | truth non-ground | type I (ground rejected) | type II (non-ground accepted) | total error | kappa |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for tool in dict.fromkeys(r["tool"] for r in acc):
            r = [a for a in acc if a["tool"] == tool][-1]
            print(f"| {tool} | {int(r['truth_ground']):,} | {int(r['truth_non_ground']):,} | {100*float(r['type1_error']):.2f} % | "
                  f"{100*float(r['type2_error']):.2f} % | {100*float(r['total_error']):.2f} % | {float(r['kappa']):.4f} |")
        print()
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)


if __name__ == "__main__":
    main()
