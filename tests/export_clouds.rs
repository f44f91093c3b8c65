//! Cloud outputs: the classified LAS/LAZ with its Classification Lookup VLR, and PCD v0.7
//! (our binary files round-trip with their georeference; foreign ascii/binary layouts read;
//! bad files are errors naming the file and the place).
use roadcode::export::las::{class_table, read_class_lookup, write_classified};
use roadcode::io::{self, pcd};
use roadcode::model::cloud::class;
use roadcode::model::{Crs, MarkingClass, PointCloud};
use std::path::Path;

/// A strip of road: ground, road surface and one run of points per marking class.
fn classified_cloud(n: usize) -> PointCloud {
    let mut c = PointCloud::with_origin([302_000.0, 2_770_000.0, 10.0]);
    c.crs = Some(Crs::from_epsg(3826));
    let classes: Vec<u8> = [class::GROUND, class::ROAD_SURFACE]
        .into_iter()
        .chain(MarkingClass::ALL.iter().map(|m| m.las_class()))
        .collect();
    for i in 0..n {
        let f = i as f64 * 0.0137;
        c.push_world(
            [302_000.0 + f % 50.0, 2_770_000.0 + f, 10.0 + (i % 97) as f64 * 0.001],
            (i * 131 % 65_536) as u16,
            Some(1000.0 + i as f64 * 1e-4),
            classes[i % classes.len()],
        );
    }
    c
}

#[test]
fn classified_las_and_laz_keep_classes_and_the_lookup() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = classified_cloud(5000);
    let table = class_table();
    for name in ["classified.las", "classified.laz"] {
        let p = dir.path().join(name);
        write_classified(&p, &cloud, &table).unwrap();
        let lookup = read_class_lookup(&p).unwrap();
        let expected: Vec<(u8, String)> = table.iter().map(|(c, d)| (*c, d.to_string())).collect();
        assert_eq!(lookup, expected, "{name}");
        for m in MarkingClass::ALL {
            assert!(lookup.contains(&(m.las_class(), m.as_str().to_string())), "{name}: {m:?} not described");
            assert!(m.las_class() >= 64);
        }
        let back = io::las::read(&p).unwrap();
        assert_eq!(back.classification, cloud.classification, "{name}: classes changed");
        assert_eq!(back.len(), cloud.len());
        let info = io::las::info(&p).unwrap();
        assert_eq!((info.version.as_str(), info.point_format), ("1.4", 6), "{name}");
        assert_eq!(info.crs.and_then(|c| c.epsg), Some(3826));

        // Same cloud, same bytes.
        let again = dir.path().join(format!("again-{name}"));
        write_classified(&again, &cloud, &table).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&again).unwrap(), "{name} is not byte-stable");
    }
    // A file without a lookup reads as an empty table.
    let plain = dir.path().join("plain.las");
    io::las::write(&plain, &cloud).unwrap();
    assert!(read_class_lookup(&plain).unwrap().is_empty());
}

#[test]
fn a_bad_lookup_is_an_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.las");
    let e = write_classified(&p, &classified_cloud(10), &[(64, "a far too long description")]).unwrap_err().to_string();
    assert!(e.contains("c.las") && e.contains("class 64"), "{e}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn pcd_binary_round_trip_across_batches_is_exact_and_byte_stable() {
    let dir = tempfile::tempdir().unwrap();
    // More points than one encode/decode batch (2^20), so batch seams are exercised.
    let cloud = classified_cloud(1_100_003);
    let (a, b) = (dir.path().join("a.pcd"), dir.path().join("b.pcd"));
    io::write_cloud(&a, &cloud).unwrap();
    pcd::write(&b, &cloud).unwrap();
    let bytes = std::fs::read(&a).unwrap();
    assert_eq!(bytes, std::fs::read(&b).unwrap());
    let back = io::read_cloud(&a).unwrap();
    assert_eq!(back.origin, cloud.origin);
    assert_eq!(back.xyz, cloud.xyz, "offsets must survive bit for bit");
    assert_eq!(back.intensity, cloud.intensity);
    assert_eq!(back.crs.as_ref().and_then(|c| c.epsg), Some(3826));
    assert_eq!(back.classification.len(), back.len());
    let header_len = bytes.windows(12).position(|w| w == b"DATA binary\n").unwrap() + 12;
    assert_eq!(bytes.len() - header_len, cloud.len() * 16);

    // Truncating the data is an error naming the file and the first incomplete point.
    std::fs::write(&a, &bytes[..header_len + 16 * 1000 + 7]).unwrap();
    let e = pcd::read(&a).unwrap_err().to_string();
    assert!(e.contains("a.pcd") && e.contains("point 1001") && e.contains("truncated"), "{e}");
}

#[test]
fn empty_cloud_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("e.pcd");
    pcd::write(&p, &PointCloud::with_origin([1.0, 2.0, 3.0])).unwrap();
    let back = pcd::read(&p).unwrap();
    assert!(back.is_empty());
    assert_eq!(back.origin, [1.0, 2.0, 3.0]);
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn pcd_ascii_with_foreign_layout_absolute_coordinates_and_invalid_points() {
    let dir = tempfile::tempdir().unwrap();
    let text = "# written by some other tool\n\
                VERSION .7\n\
                FIELDS intensity rgb x y z normal\n\
                SIZE 2 4 8 8 8 4\n\
                TYPE U F F F F F\n\
                COUNT 1 1 1 1 1 3\n\
                WIDTH 4\n\
                HEIGHT 1\n\
                VIEWPOINT 0 0 0 1 0 0 0\n\
                POINTS 4\n\
                DATA ascii\n\
                120 0 302000.125 2770000.5 10.25 0 0 1\n\
                300 0 302001.000 2770001.0 10.5 0 0 1\n\
                7 0 nan nan nan 0 0 1\n\
                65535 0 302002.5 2770003.25 11.0 0 0 1\n";
    let p = write(dir.path(), "foreign.pcd", text.as_bytes());
    let c = pcd::read(&p).unwrap();
    assert_eq!(c.len(), 3, "the NaN point (PCL's invalid marker) is dropped");
    assert_eq!(c.origin, [302_000.0, 2_770_000.0, 10.0]);
    assert_eq!(c.intensity, [120, 300, 65535]);
    let w = c.world(2);
    assert!(
        (w[0] - 302_002.5).abs() < 1e-6 && (w[1] - 2_770_003.25).abs() < 1e-6 && (w[2] - 11.0).abs() < 1e-6,
        "{w:?}"
    );
    assert!(c.crs.is_none(), "no CRS is guessed");
}

#[test]
fn pcd_binary_with_foreign_layout_and_normalised_intensity() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = b"VERSION 0.7\nFIELDS z y x extra intensity\nSIZE 4 4 4 1 4\nTYPE F F F U F\nCOUNT 1 1 1 2 1\n\
                      WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n"
        .to_vec();
    for (z, y, x, i) in [(1.5f32, 2.0f32, 3.0f32, 0.25f32), (4.0, 5.0, 6.0, 1.0)] {
        for v in [z, y, x] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(&[9, 9]);
        bytes.extend_from_slice(&i.to_le_bytes());
    }
    let p = write(dir.path(), "b.pcd", &bytes);
    let c = pcd::read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert_eq!(c.world(0), [3.0, 2.0, 1.5]);
    assert_eq!(c.world(1), [6.0, 5.0, 4.0]);
    assert_eq!(c.intensity, [16_384, 65_535], "intensities in [0, 1] are scaled to 16 bits");
}

#[test]
fn pcd_errors_name_file_and_place() {
    let dir = tempfile::tempdir().unwrap();
    let header = |fields: &str, data: &str| {
        format!(
            "VERSION 0.7\n{fields}\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA {data}\n"
        )
    };
    let cases: Vec<(String, Vec<&str>)> = vec![
        (header("FIELDS x y intensity", "ascii") + "1 2 3\n", vec!["header line 2", "no `z`"]),
        (header("FIELDS x y z", "binary_compressed"), vec!["header line 9", "binary_compressed", "not supported"]),
        (header("FIELDS x y z", "ascii") + "1 2\n", vec!["line 10 (point 1)", "expected 3 values"]),
        (header("FIELDS x y z", "ascii") + "1 2 abc\n", vec!["line 10", "`abc` is not a number"]),
        (header("FIELDS x y z", "ascii"), vec!["point 1", "truncated"]),
        (header("FIELDS x y z", "ascii") + "1 2 3\n4 5 6\n", vec!["line 11", "more data lines"]),
        (header("FIELDS x y z", "binary") + "abc", vec!["point 1", "truncated"]),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\n".to_string(), vec!["DATA"]),
        (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n".to_string(),
            vec!["header line 3", "SIZE has 2 entries"],
        ),
        ("x".repeat(70_000), vec!["header line 1", "longer than"]),
        ("ply\nformat ascii 1.0\n".to_string(), vec!["header line 1", "unknown header keyword"]),
        (
            "# roadcode origin 1 2 x EPSG:3826\n".to_string() + &header("FIELDS x y z", "ascii"),
            vec!["header line 1", "`x` is not a finite number"],
        ),
    ];
    for (k, (text, needles)) in cases.into_iter().enumerate() {
        let p = write(dir.path(), &format!("bad{k}.pcd"), text.as_bytes());
        let e = pcd::read(&p).unwrap_err().to_string();
        assert!(e.contains(&format!("bad{k}.pcd")), "case {k}: {e}");
        for n in needles {
            assert!(e.contains(n), "case {k}: `{n}` not in: {e}");
        }
    }
}
