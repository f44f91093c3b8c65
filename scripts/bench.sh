#!/usr/bin/env bash
# Performance benchmark behind docs/performance.md: end-to-end `roadcode run` throughput and peak
# memory on 5 M / 20 M / 50 M-point highway scenes, and the ground / voxel / outliers / cluster
# stages side by side with PCL 1.13's command-line tools, Open3D and the CSF authors' code.
#
# Not part of the test command or CI: it needs minutes to hours and a quiet machine.
#
# Usage: scripts/bench.sh [e2e] [stages] [orient] [summary]      (default: all four)
# Environment:
#   BENCH_DATA     scenes and run folders (default /tmp/roadcode-bench; ~1.5 GB)
#   BENCH_REPEATS  repetitions of every measurement (default 3)
#   BENCH_SIZES    "label:length_m ..." highway scenes (default "5m:850 20m:3400 50m:8500")
#   BENCH_STAGE    label of the scene the stage comparison uses (default 5m)
#   BENCH_OUT      results folder (default $CARGO_TARGET_DIR/bench)
#   CARGO_TARGET_DIR  cargo's build folder (default target/): the binary is taken from its release/
# Raw results: $BENCH_OUT/{machine.json,e2e.csv,stages.csv,ground_accuracy.csv,summary.md}
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"
DATA=${BENCH_DATA:-/tmp/roadcode-bench}
# The binary lives where cargo builds it: honour CARGO_TARGET_DIR (relative paths are relative
# to the crate, as cargo reads them).
TARGET=${CARGO_TARGET_DIR:-$ROOT/target}
case $TARGET in /*) ;; *) TARGET=$ROOT/$TARGET ;; esac
OUT=${BENCH_OUT:-$TARGET/bench}
REPEATS=${BENCH_REPEATS:-3}
SIZES=${BENCH_SIZES:-"5m:850 20m:3400 50m:8500"}
STAGE=${BENCH_STAGE:-5m}
PHASES=${*:-e2e stages orient summary}
BIN=$TARGET/release/roadcode
HELP=$ROOT/scripts/bench
PROFILE=$ROOT/profiles/tw-default.toml
TIME=/usr/bin/time
mkdir -p "$OUT" "$DATA"

log() { printf '[bench %s] %s\n' "$(date +%H:%M:%S)" "$*" >&2; }
load1() { cut -d' ' -f1 /proc/loadavg; }

# --- peers and tools (installed only when missing) ----------------------------------------------
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
need_apt=()
[ -x "$TIME" ] || need_apt+=(time)
command -v pcl_voxel_grid >/dev/null || need_apt+=(pcl-tools)
if [ ${#need_apt[@]} -gt 0 ]; then
    log "apt-get install ${need_apt[*]}"
    $SUDO apt-get update -qq && $SUDO apt-get install -y -qq "${need_apt[@]}"
fi
if ! python3 -c "import open3d, CSF, laspy, lazrs, numpy" 2>/dev/null; then
    log "pip install open3d cloth-simulation-filter laspy lazrs numpy"
    python3 -m pip install -q open3d cloth-simulation-filter laspy lazrs numpy
fi

log "cargo build --release"
cargo build --release -q

# --- machine ------------------------------------------------------------------------------------
python3 - "$OUT/machine.json" <<'PY'
import json, os, platform, subprocess, sys
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
mem = next(int(l.split()[1]) for l in open("/proc/meminfo") if l.startswith("MemTotal"))
osr = dict(l.rstrip().split("=", 1) for l in open("/etc/os-release") if "=" in l)
ver = lambda c: subprocess.run(c, shell=True, capture_output=True, text=True).stdout.strip()
info = {
    "nproc": os.cpu_count(), "cpu": cpu, "mem_gib": round(mem / 2**20, 1),
    "os": osr.get("PRETTY_NAME", "?").strip('"'), "kernel": platform.release(),
    "python": platform.python_version(), "rustc": ver("rustc --version"),
    "pcl": ver("dpkg-query -W -f '${Version}' pcl-tools"),
    "open3d": ver("python3 -c 'import open3d; print(open3d.__version__)'"),
    "csf": ver("python3 -m pip show cloth-simulation-filter 2>/dev/null | sed -n 's/^Version: //p'"),
    "commit": ver("git rev-parse HEAD"),
}
json.dump(info, open(sys.argv[1], "w"), indent=2)
print(json.dumps(info))
PY

# --- scenes (generated once, reused) -----------------------------------------------------------
for spec in $SIZES; do
    label=${spec%%:*}; length=${spec##*:}
    dir=$DATA/hw$label
    if [ ! -s "$dir/cloud.laz" ] || [ ! -s "$dir/truth_classes.bin" ]; then
        log "scene highway $label (length $length m)"
        "$BIN" scene --preset highway --seed 1 --length "$length" --out "$dir"
    fi
done

# --- end to end ---------------------------------------------------------------------------------
run_e2e() {
    local csv=$OUT/e2e.csv
    [ -s "$csv" ] || echo "size,points,rep,mode,wall_s,report_s,points_per_s_report,points_per_s_wall,max_rss_kib,user_s,sys_s,cpu_pct,ground_hits,ground_misses,cluster_hits,cluster_misses,features,load1_before" >"$csv"
    mkdir -p "$OUT/e2e"
    for spec in $SIZES; do
        label=${spec%%:*}; dir=$DATA/hw$label
        for rep in $(seq 1 "$REPEATS"); do
            for mode in cold warm; do
                local run=$DATA/run_$label
                # cold: fresh output folder, so the stage cache (OUT/cache) starts empty;
                # warm: the same folder again, ground and cluster come from the cache.
                [ "$mode" = cold ] && rm -rf "$run"
                local l1; l1=$(load1)
                log "run $label rep $rep $mode (load $l1)"
                $TIME -f "%e %M %U %S %P" -o "$OUT/e2e/time.txt" \
                    "$BIN" run --cloud "$dir/cloud.laz" --trajectory "$dir/trajectory.csv" \
                    --out "$run" --profile "$PROFILE" -q
                cp "$run/report.json" "$OUT/e2e/report_${label}_${rep}_${mode}.json"
                python3 - "$run/report.json" "$OUT/e2e/time.txt" "$label" "$rep" "$mode" "$l1" >>"$csv" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
wall, rss, user, sys_s, cpu = open(sys.argv[2]).read().split()
st = {s["name"]: s for s in r["stages"]}
g, c = st.get("ground", {}), st.get("cluster", {})
n = r["cloud"]["points"]
print(",".join(str(v) for v in [
    sys.argv[3], n, sys.argv[4], sys.argv[5], wall, f'{r["seconds"]:.3f}',
    f'{r["points_per_second"]:.0f}', f"{n / float(wall):.0f}", rss, user, sys_s, cpu.rstrip("%"),
    g.get("cache_hits", 0), g.get("cache_misses", 0), c.get("cache_hits", 0), c.get("cache_misses", 0),
    r["features"], sys.argv[6]]))
PY
            done
        done
    done
}

# --- stages vs peers ----------------------------------------------------------------------------
# One timed command: appends a row to stages.csv. $1 op, $2 tool, $3 input label, $4 rep,
# then the command. The compute-only seconds come from the tool itself (roadcode's JSON
# "seconds", PCL's "Computing [done, X ms", the Python peers' timed call).
STAGES_CSV=$OUT/stages.csv
timed() {
    local op=$1 tool=$2 input=$3 rep=$4; shift 4
    local logf=$OUT/stages/${op}_${tool}_${input}_${rep}.log l1; l1=$(load1)
    $TIME -f "%e %M %U %S" -o "$OUT/stages/time.txt" "$@" >"$logf" 2>&1
    python3 - "$logf" "$OUT/stages/time.txt" "$op" "$tool" "$input" "$rep" "$l1" >>"$STAGES_CSV" <<'PY'
import json, re, sys
text = open(sys.argv[1]).read()
wall, rss, user, sys_s = open(sys.argv[2]).read().split()
op, tool = sys.argv[3], sys.argv[4]
compute = pin = pout = clusters = ""
if tool == "roadcode":
    j = json.loads(text[text.index("{"):])
    compute, pin, pout = j["seconds"], j["report"]["points_in"], j["report"]["points_out"]
    clusters = next((int(v) for name, v in j["report"].get("figures", []) if name == "clusters"), "")
elif tool == "pcl":
    # PCL prints "[done, X ms : N points" for loading, computing and saving, in that order
    # (cluster extraction: "[done, X ms : N clusters]" for the computation).
    done = re.findall(r"\[done, ([\d.]+) ms : (\d+) (points|clusters)", text)
    pin = done[0][1] if done else ""
    comp = next((d for d in done if d[2] == "clusters"), done[1] if len(done) > 1 else None)
    if comp:
        compute = float(comp[0]) / 1000
        if comp[2] == "clusters":
            clusters = comp[1]
        else:
            pout = comp[1]
else:
    j = json.loads(text.strip().splitlines()[-1])
    compute, pin, pout, clusters = j["seconds"], j["points_in"], j["points_out"], j.get("clusters", "")
print(f"{op},{tool},{sys.argv[5]},{sys.argv[6]},{pin},{pout},{clusters},{compute},{wall},{rss},{float(user) + float(sys_s):.2f},{sys.argv[7]}")
PY
}

run_stages() {
    local dir=$DATA/hw$STAGE work=$DATA/stages_$STAGE
    mkdir -p "$work" "$OUT/stages"
    [ -s "$STAGES_CSV" ] || echo "op,tool,input,rep,points_in,points_out,clusters,compute_s,wall_s,max_rss_kib,cpu_s,load1_before" >"$STAGES_CSV"
    # Common inputs, the same files for every tool: the raw scene cloud as PCD (file order, so
    # the truth classes index it), its 5 cm voxel centroids (input of outliers and cluster), and
    # a paint-only cloud as the pipeline clusters it (ground -> voxel -> intensity, Otsu per band).
    [ -s "$work/raw.pcd" ] || python3 "$HELP/las_to_pcd.py" "$dir/cloud.laz" "$work/raw.pcd"
    [ -s "$work/vox.pcd" ] || "$BIN" step voxel -i "$work/raw.pcd" -o "$work/vox.pcd" --set edge=0.05 -q
    if [ ! -s "$work/paint.pcd" ]; then
        "$BIN" step ground -i "$work/raw.pcd" -o "$work/ground_all.las" -q
        "$BIN" step voxel -i "$work/ground_all.las" -o "$work/ground_vox.las" --set edge=0.05 -q
        "$BIN" step intensity -i "$work/ground_vox.las" -o "$work/paint.pcd" --trajectory "$dir/trajectory.csv" -q
    fi
    local acc=$OUT/ground_accuracy.csv
    echo "tool,rep,truth_ground,truth_non_ground,type1_error,type2_error,total_error,kappa" >"$acc"
    for rep in $(seq 1 "$REPEATS"); do
        log "stages rep $rep (load $(load1))"
        # voxel, 0.05 m
        timed voxel roadcode raw "$rep" "$BIN" step voxel -i "$work/raw.pcd" -o "$work/out_rc.pcd" --set edge=0.05 --format json
        timed voxel pcl raw "$rep" pcl_voxel_grid "$work/raw.pcd" "$work/out_pcl.pcd" -leaf 0.05,0.05,0.05
        timed voxel open3d raw "$rep" python3 "$HELP/peers.py" o3d-voxel "$work/raw.pcd" 0.05
        # statistical outlier removal, k = 8, 2.0 sigma, on the voxel centroids
        timed outliers roadcode vox "$rep" "$BIN" step outliers -i "$work/vox.pcd" -o "$work/out_rc.pcd" --set k=8 --set std_mult=2.0 --format json
        timed outliers pcl vox "$rep" pcl_outlier_removal "$work/vox.pcd" "$work/out_pcl.pcd" -method statistical -mean_k 8 -std_dev_mul 2.0
        timed outliers open3d vox "$rep" python3 "$HELP/peers.py" o3d-sor "$work/vox.pcd" 8 2.0
        # Euclidean clustering, 0.10 m, >= 10 points (no size cap), on paint and on all centroids
        for input in paint vox; do
            timed cluster roadcode "$input" "$rep" "$BIN" step cluster -i "$work/$input.pcd" -o "$work/out_rc.pcd" \
                --set tolerance=0.1 --set min_points=10 --set max_points=100000000 --format json
            rm -rf "$work/pclc" && mkdir -p "$work/pclc"
            timed cluster pcl "$input" "$rep" pcl_cluster_extraction "$work/$input.pcd" "$work/pclc/c.pcd" -tolerance 0.1 -min 10 -max 100000000
            timed cluster open3d "$input" "$rep" python3 "$HELP/peers.py" o3d-dbscan "$work/$input.pcd" 0.1 10
        done
        # ground: CSF, 0.5 m cloth, rigidness 3, 0.25 m threshold, on the raw cloud
        timed ground roadcode raw "$rep" "$BIN" step ground -i "$work/raw.pcd" -o "$work/ground_rc.las" \
            --set cloth_resolution=0.5 --set rigidness=3 --set class_threshold=0.25 --format json
        timed ground csf raw "$rep" python3 "$HELP/peers.py" csf "$work/raw.pcd" 0.5 3 0.25 "$work/ground_csf.labels"
        for tool in roadcode csf; do
            local pred=$work/ground_csf.labels
            [ $tool = roadcode ] && pred=$work/ground_rc.las
            python3 "$HELP/peers.py" accuracy "$dir/truth_classes.bin" "$pred" "$work/raw.pcd" | python3 -c "
import json, sys; j = json.load(sys.stdin)
print(','.join(str(v) for v in ['$tool', $rep, j['truth_ground'], j['truth_non_ground'], j['type1_error'], j['type2_error'], j['total_error'], j['kappa']]))" >>"$acc"
        done
    done
}

# --- orientation: same points, axis-aligned vs diagonal bounding box -----------------------------
run_orient() {
    local work=$DATA/stages_$STAGE
    [ -s "$work/vox.pcd" ] || run_stages
    mkdir -p "$OUT/stages"
    for src in vox paint; do
        python3 "$HELP/peers.py" orient "$work/$src.pcd" "$work/${src}_aligned.pcd" "$work/${src}_diag.pcd"
    done
    for rep in $(seq 1 "$REPEATS"); do
        log "orientation rep $rep (load $(load1))"
        for o in aligned diag; do
            timed outliers roadcode "vox_$o" "$rep" "$BIN" step outliers -i "$work/vox_$o.pcd" -o "$work/out_rc.pcd" --set k=8 --set std_mult=2.0 --format json
            timed outliers pcl "vox_$o" "$rep" pcl_outlier_removal "$work/vox_$o.pcd" "$work/out_pcl.pcd" -method statistical -mean_k 8 -std_dev_mul 2.0
            timed cluster roadcode "paint_$o" "$rep" "$BIN" step cluster -i "$work/paint_$o.pcd" -o "$work/out_rc.pcd" \
                --set tolerance=0.1 --set min_points=10 --set max_points=100000000 --format json
            rm -rf "$work/pclc" && mkdir -p "$work/pclc"
            timed cluster pcl "paint_$o" "$rep" pcl_cluster_extraction "$work/paint_$o.pcd" "$work/pclc/c.pcd" -tolerance 0.1 -min 10 -max 100000000
        done
    done
}

for phase in $PHASES; do
    case $phase in
        e2e) run_e2e ;;
        stages) run_stages ;;
        orient) run_orient ;;
        summary) python3 "$HELP/summarize.py" "$OUT" | tee "$OUT/summary.md" ;;
        *) echo "unknown phase $phase (e2e, stages, orient, summary)" >&2; exit 2 ;;
    esac
done
