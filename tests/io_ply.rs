//! PLY input: ascii and both binary byte orders built here, our writer's round trip, the real
//! NPM3D Lille street crop (read from the data folder, `../shared/data` or `$ROADCODE_DATA`; no
//! licence to redistribute it, so never copied into the repo) through the library and through
//! `roadcode step`, and bad files through the binary (exit 2, one line).
mod common;

use roadcode::io::{ply, read_cloud, write_cloud};
use roadcode::model::PointCloud;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roadcode"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// The Lille crop for the calling test, `None` (test left out) only when the data folder is
/// missing and `ROADCODE_ALLOW_MISSING_DATA=1` (`tests/common/data.rs`).
fn lille() -> Option<PathBuf> {
    common::data::require("npm3d-lille-street-small/Lille_street_small.ply")
}

/// A binary little-endian xyz PLY shaped like the Lille crop's (CloudCompare) header: two
/// comment lines, so the vertex element is declared on header line 5; `n` float points.
fn cloudcompare_like(n: usize) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment Author: this test\nobj_info Generated here\n\
         element vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    for i in 0..n {
        let f = i as f32;
        for v in [0.01 * (f % 2500.0), 0.015 * (f / 2500.0).floor(), 0.001 * (f % 97.0)] {
            out.extend(v.to_le_bytes());
        }
    }
    out
}

/// A projected-coordinate cloud with intensity and colour (8-bit colours, what PLY uchar holds).
fn sample() -> PointCloud {
    let mut c = PointCloud::with_origin([651_000.0, 6_862_000.0, 30.0]);
    for i in 0..500u32 {
        let f = i as f64 * 0.0137;
        let rgb = [(i % 256) as u16 * 257, ((i * 3) % 256) as u16 * 257, 65_535];
        c.push_world_rgb([651_000.5 + f, 6_862_000.25 - f, 30.0 + 0.002 * i as f64], (i * 131) as u16, None, 1, rgb);
    }
    c
}

/// The sample as a hand-written PLY: `float64` coordinates (absolute), intensity as a `uint16`
/// and `uint8` colour, in the given format.
fn encode(c: &PointCloud, format: &str) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat {format} 1.0\ncomment test\nelement vertex {}\nproperty float64 x\nproperty float64 y\n\
         property float64 z\nproperty uint16 intensity\nproperty uint8 red\nproperty uint8 green\nproperty uint8 blue\n\
         element face 0\nproperty list uchar int vertex_indices\nend_header\n",
        c.len()
    )
    .into_bytes();
    let rgb = c.rgb.as_ref().unwrap();
    for i in 0..c.len() {
        let p = c.world(i);
        let col = rgb[i].map(|v| (v / 257) as u8);
        match format {
            "ascii" => out.extend(
                format!("{} {} {} {} {} {} {}\n", p[0], p[1], p[2], c.intensity[i], col[0], col[1], col[2]).bytes(),
            ),
            "binary_little_endian" => {
                p.iter().for_each(|v| out.extend(v.to_le_bytes()));
                out.extend(c.intensity[i].to_le_bytes());
                out.extend(col);
            }
            _ => {
                p.iter().for_each(|v| out.extend(v.to_be_bytes()));
                out.extend(c.intensity[i].to_be_bytes());
                out.extend(col);
            }
        }
    }
    out
}

#[test]
fn ascii_and_both_byte_orders_read_the_same_points() {
    let dir = tempfile::tempdir().unwrap();
    let c = sample();
    for format in ["ascii", "binary_little_endian", "binary_big_endian"] {
        let p = dir.path().join(format!("{format}.ply"));
        std::fs::write(&p, encode(&c, format)).unwrap();
        let back = read_cloud(&p).unwrap();
        assert_eq!(back.len(), c.len(), "{format}");
        // The first point floored is the origin, as the sample's own origin is.
        assert_eq!(back.origin, c.origin, "{format}");
        assert_eq!(back.xyz, c.xyz, "{format}");
        assert_eq!(back.intensity, c.intensity, "{format}");
        assert_eq!(back.rgb, c.rgb, "{format}");
        assert!(back.crs.is_none());
    }
}

#[test]
fn writer_round_trips_through_read_cloud_and_keeps_the_ground_class() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = sample();
    c.classification.iter_mut().step_by(3).for_each(|k| *k = 2);
    let p = dir.path().join("out.ply");
    write_cloud(&p, &c).unwrap();
    let back = read_cloud(&p).unwrap();
    assert_eq!((back.origin, &back.xyz, &back.intensity), (c.origin, &c.xyz, &c.intensity));
    assert_eq!(back.classification, c.classification);
    assert_eq!(back.rgb, c.rgb);
    // No temporary file left beside it.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    // Colourless clouds write no colour properties and read back without a colour column.
    let mut plain = PointCloud::with_origin([0.0; 3]);
    plain.push_world([1.0, 2.0, 3.0], 7, None, 1);
    write_cloud(&p, &plain).unwrap();
    let text = std::fs::read(&p).unwrap();
    assert!(!String::from_utf8_lossy(&text[..300.min(text.len())]).contains("red"));
    assert!(read_cloud(&p).unwrap().rgb.is_none());
}

#[test]
fn lille_crop_reads_every_declared_vertex() {
    let Some(path) = lille() else { return };
    let head = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&head[..400]);
    let declared: usize = text
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|n| n.trim().parse().ok())
        .expect("the Lille header declares its vertices");
    assert_eq!(declared, 170_610);
    let cloud = read_cloud(&path).unwrap();
    assert_eq!(cloud.len(), declared);
    assert!(cloud.crs.is_none() && cloud.rgb.is_none());
    let (lo, hi) = cloud.bounds().unwrap();
    let extent: Vec<f32> = (0..3).map(|k| hi[k] - lo[k]).collect();
    // SOURCE.txt: about 25 m x 37 m x 13 m of street.
    assert!((20.0..30.0).contains(&extent[0]), "{extent:?}");
    assert!((32.0..42.0).contains(&extent[1]), "{extent:?}");
    assert!((8.0..18.0).contains(&extent[2]), "{extent:?}");
    let info = ply::info(&path).unwrap();
    assert_eq!(info.points, 170_610);
    assert_eq!(info.fields, ["float x", "float y", "float z"]);
    assert!(info.comments.iter().any(|c| c.contains("CloudCompare")));
}

#[test]
fn lille_ground_through_the_binary() {
    let Some(lille) = lille() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ground.las");
    let o = bin().args(["step", "ground", "--format", "json", "-i"]).arg(&lille).arg("-o").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let figures = v["report"]["figures"].as_array().unwrap();
    let ground = figures.iter().find(|f| f[0] == "ground_points").unwrap()[1].as_f64().unwrap();
    let share = ground / 170_610.0;
    // A street crop: road and pavements are a large share, facades and cars the rest.
    assert!((0.20..0.95).contains(&share), "ground share {share}");
    let back = read_cloud(&out).unwrap();
    assert_eq!(back.len(), 170_610);
    assert_eq!(back.classification.iter().filter(|c| **c == 2).count() as f64, ground);
    // `info` on the PLY prints its points and fields.
    let o = bin().arg("info").arg(&lille).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.contains("points 170610") && text.contains("float x"), "{text}");
}

fn assert_one_line_error(args: &[&std::ffi::OsStr], file: &Path, must_contain: &str) {
    let o = bin().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains(&file.display().to_string()), "{stderr}");
    assert!(stderr.contains(must_contain), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn bad_ply_files_exit_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    // 100,000 points (1.2 MB of body), cut at 1 MB below: the element line is named.
    let bytes = cloudcompare_like(100_000);
    let good = dir.path().join("good.ply");
    std::fs::write(&good, &bytes).unwrap();
    let out = dir.path().join("out.las");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated.ply", bytes[..1_000_000].to_vec(), "header line 5"),
        ("magic.ply", b"PLY\x00garbage".to_vec(), "header line 1"),
        ("format.ply", b"ply\nformat binary_pdp_endian 1.0\nend_header\n".to_vec(), "unknown format"),
        (
            "noz.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n".to_vec(),
            "`z`",
        ),
        (
            "nan.ply",
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n1 nan 3\n"
                .to_vec(),
            "vertex 2",
        ),
        (
            "short.ply",
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n10 20 30\n40 50\n"
                .to_vec(),
            "vertex 2",
        ),
    ];
    for (name, content, want) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, content).unwrap();
        assert_one_line_error(
            &["step".as_ref(), "ground".as_ref(), "-i".as_ref(), p.as_ref(), "-o".as_ref(), out.as_ref()],
            &p,
            want,
        );
        assert_one_line_error(&["info".as_ref(), p.as_ref()], &p, want);
    }
    assert!(!out.exists());
    // `run` reads a PLY whole: a missing trajectory is named, and a broken PLY is named (with
    // its place) whether the trajectory is a file or estimated from the cloud (`auto`).
    let p = good;
    let traj = dir.path().join("missing.csv");
    let run_out = dir.path().join("run");
    let run = |cloud: &Path, traj: &Path| -> Vec<std::ffi::OsString> {
        ["run", "--cloud"]
            .iter()
            .map(Into::into)
            .chain([cloud.into(), "--trajectory".into(), traj.into(), "--out".into(), run_out.as_os_str().into()])
            .collect()
    };
    let args = run(&p, &traj);
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    assert_one_line_error(&refs, &traj, "missing.csv");
    for (name, want) in [("truncated.ply", "header line 5"), ("magic.ply", "header line 1")] {
        let bad = dir.path().join(name);
        for t in [traj.as_path(), Path::new("auto")] {
            let args = run(&bad, t);
            let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
            assert_one_line_error(&refs, &bad, want);
        }
    }
    assert!(!run_out.join("report.json").exists());
}
