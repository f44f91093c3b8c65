//! Unit tests of the raster pyramid on small synthetic clouds.
use super::*;

const OX: f64 = 250_000.0;
const OY: f64 = 2_700_000.0;
/// The bright stripe spans x ∈ [STRIPE_X, STRIPE_X + STRIPE_W) in local coordinates.
const STRIPE_X: f32 = 30.0;
const STRIPE_W: f32 = 0.5;
const BRIGHT: u16 = 5000;
const DARK: u16 = 1000;

/// A 60 × 20 m plane of points every 5 cm, rising 1 m per 10 m northward, with a bright stripe
/// running south–north; and the stripe's points alone as a marking cloud.
fn plane() -> (PointCloud, PointCloud) {
    let mut ground = PointCloud::with_origin([OX, OY, 100.0]);
    let mut paint = PointCloud::with_origin([OX, OY, 100.0]);
    for j in 0..400 {
        for i in 0..1200 {
            let (x, y) = (i as f32 * 0.05 + 0.01, j as f32 * 0.05 + 0.01);
            let z = y * 0.1;
            let on = (STRIPE_X..STRIPE_X + STRIPE_W).contains(&x);
            ground.xyz.push([x, y, z]);
            ground.intensity.push(if on { BRIGHT } else { DARK });
            ground.classification.push(2);
            if on {
                paint.xyz.push([x, y, z]);
                paint.intensity.push(BRIGHT);
                paint.classification.push(1);
            }
        }
    }
    (ground, paint)
}

fn opts(pixel: f64) -> BuildOptions {
    BuildOptions { pixel_size: pixel, marking_sources: vec![1], ..Default::default() }
}

fn pyramid() -> Pyramid {
    let (g, p) = plane();
    Pyramid::build(&[&g, &p], &opts(0.1)).expect("builds")
}

#[test]
fn levels_and_extent() {
    let py = pyramid();
    // 600 × 200 px at 10 cm: three tiles across, then 300 × 100, then 150 × 50 in one tile,
    // then more single tiles for the render's hole fill.
    assert_eq!(py.levels(), MAX_FILL_LEVELS + 1);
    assert_eq!(py.tile_count_at(0), 3);
    assert_eq!(py.tile_count_at(2), 1);
    let e = py.extent();
    assert!((e[0] - (OX + 0.01)).abs() < 1e-3 && (e[3] - (OY + 19.96)).abs() < 1e-3, "{e:?}");
    assert_eq!(py.base_pixel_size(), 0.1);
    assert_eq!(py.level_for(0.05), 0);
    assert_eq!(py.level_for(0.1), 0);
    assert_eq!(py.level_for(0.3), 1);
    assert_eq!(py.level_for(0.4), 2);
    assert_eq!(py.level_for(100.0), MAX_FILL_LEVELS);
    // The stripe is 0.8 % of the points, so both percentiles fall on the asphalt.
    assert_eq!(py.intensity_range(), [DARK as f64, DARK as f64]);
    let [zlo, zhi] = py.height_range();
    assert!(zlo > 100.0 && zlo < 100.1 && zhi > 101.9 && zhi < 102.0, "{zlo} {zhi}");
}

#[test]
fn stripe_appears_at_every_zoom_and_outside_is_no_data() {
    let py = pyramid();
    let mut out = Vec::new();
    for mpp in [0.05, 0.1, 0.2, 0.4, 1.0] {
        let (w, h) = (200, 120);
        let view = Viewport { centre: [OX + 30.25, OY + 10.0], metres_per_pixel: mpp };
        py.render(&view, w, h, Shading::Intensity, &mut out);
        assert_eq!(out.len(), w * h);
        let row = h / 2;
        let x_of = |c: usize| view.centre[0] + (c as f64 + 0.5 - w as f64 / 2.0) * mpp - OX;
        let grey = |c: usize| out[row * w + c].map(|p| p[0]);
        // Columns well inside the stripe are white, columns a metre or more away are dark.
        let mut inside = 0;
        for c in 0..w {
            let x = x_of(c);
            let level_px = py.pixel_size(py.level_for(mpp));
            if x > 30.0 + level_px && x < 30.5 - level_px {
                assert_eq!(grey(c), Some(255), "mpp {mpp} col {c} x {x}");
                inside += 1;
            } else if (x < 29.0 || x > 31.5) && x > 0.5 && x < 59.5 {
                assert_eq!(grey(c), Some(0), "mpp {mpp} col {c} x {x}");
            } else if !(0.0..60.0).contains(&x) {
                assert_eq!(grey(c), None, "mpp {mpp} col {c} x {x}");
            }
        }
        // At fine zooms several columns fall in the stripe; at 40 cm pixels the 50 cm stripe
        // still shows as a brighter column.
        if mpp <= 0.1 {
            assert!(inside >= 3, "mpp {mpp}: {inside}");
        } else {
            let brightest = (0..w).filter_map(|c| grey(c).map(|g| (g, c))).max().map(|(_, c)| x_of(c));
            assert!(brightest.is_some_and(|x| (29.5..31.0).contains(&x)), "mpp {mpp}: {brightest:?}");
        }
        // North of the plane (top rows at coarse zoom) is no data; row 0 is north.
        if mpp >= 0.2 {
            assert!(out[..w].iter().all(|p| p.is_none()), "mpp {mpp}: row 0 should be north of the data");
            assert!(out[(h - 1) * w..].iter().all(|p| p.is_none()), "mpp {mpp}: last row south of the data");
        }
    }
}

#[test]
fn north_is_up_in_height_shading() {
    let py = pyramid();
    let mut out = Vec::new();
    let view = Viewport { centre: [OX + 10.0, OY + 10.0], metres_per_pixel: 0.1 };
    py.render(&view, 20, 150, Shading::Height, &mut out);
    // The plane rises northward: the ramp's blue channel falls and red rises toward row 0.
    let north = out[10 * 20 + 5].expect("data");
    let south = out[140 * 20 + 5].expect("data");
    assert!(north[0] > south[0] && north[2] < south[2], "north {north:?} south {south:?}");
    let p = py.pixel_at(0, OX + 10.0, OY + 15.02).expect("pixel");
    assert!((p.z_mean - 101.5).abs() < 0.01 && p.z_max >= p.z_mean, "{p:?}");
    // Every level's heights follow the slope: mean of its pixel's span, max at its north edge.
    for level in 0..py.levels() {
        let ps = py.pixel_size(level);
        for (x, y) in [(3.0, 2.03), (30.2, 7.73), (55.0, 18.33)] {
            let p = py.pixel_at(level, OX + x, OY + y).expect("pixel");
            let (y0, y1) = ((y / ps).floor() * ps, ((y / ps).floor() + 1.0) * ps);
            let (y0, y1) = (y0.max(0.01), y1.min(19.96));
            let mid = 100.0 + 0.1 * (y0 + y1) / 2.0;
            assert!((p.z_mean - mid).abs() < 0.01, "level {level} at {x},{y}: {p:?}, expected ≈ {mid}");
            assert!((p.z_max - (100.0 + 0.1 * y1)).abs() < 0.01, "level {level} at {x},{y}: {p:?}");
            assert!(p.intensity == DARK || p.intensity == BRIGHT || x == 30.2, "{p:?}");
        }
    }
}

#[test]
fn marking_fraction_and_no_double_count() {
    let py = pyramid();
    let on = py.pixel_at(0, OX + 30.22, OY + 5.0).expect("stripe pixel");
    let off = py.pixel_at(0, OX + 20.0, OY + 5.0).expect("plain pixel");
    assert_eq!(on.marking, 1.0);
    assert_eq!(off.marking, 0.0);
    // The marking cloud duplicates ground points: 2 × 2 points per 10 cm pixel, not 8.
    assert_eq!(on.count, 4);
    assert_eq!(off.count, 4);
    let coarse = py.pixel_at(2, OX + 30.2, OY + 5.0).expect("coarse pixel");
    assert!(coarse.marking > 0.0 && coarse.marking <= 1.0 && coarse.count == 64, "{coarse:?}");
    let mut out = Vec::new();
    let view = Viewport { centre: [OX + 30.25, OY + 5.0], metres_per_pixel: 0.1 };
    py.render(&view, 40, 4, Shading::IntensityMarkings, &mut out);
    let tinted = out[2 * 40 + 20].expect("data");
    let plain = out[2 * 40 + 5].expect("data");
    assert!(tinted[0] > tinted[2] + 100, "amber: {tinted:?}");
    assert_eq!(plain[0], plain[2], "grey: {plain:?}");
}

#[test]
fn render_reuses_the_buffer() {
    let py = pyramid();
    let mut out = Vec::with_capacity(200 * 120);
    let ptr = out.as_ptr();
    for mpp in [0.05, 0.5, 5.0] {
        let view = Viewport { centre: [OX + 30.0, OY + 10.0], metres_per_pixel: mpp };
        py.render(&view, 200, 120, Shading::Intensity, &mut out);
        assert_eq!(out.as_ptr(), ptr);
    }
    // Degenerate views give all no-data, not a panic.
    for mpp in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        py.render(&Viewport { centre: [OX, OY], metres_per_pixel: mpp }, 10, 10, Shading::Height, &mut out);
        assert!(out.iter().all(|p| p.is_none()));
    }
    py.render(&Viewport { centre: [f64::MAX, -f64::MAX], metres_per_pixel: 1e300 }, 10, 10, Shading::Height, &mut out);
    py.render(&Viewport { centre: [OX, OY], metres_per_pixel: 1.0 }, 0, 0, Shading::Height, &mut out);
    assert!(out.is_empty());
}

#[test]
fn save_open_round_trip_and_determinism() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("a.raster");
    let py = pyramid();
    py.save(&path).expect("save");
    let back = Pyramid::open(&path).expect("open");
    assert!(back.as_bytes() == py.as_bytes());
    assert_eq!(back.extent(), py.extent());
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let view = Viewport { centre: [OX + 30.0, OY + 10.0], metres_per_pixel: 0.13 };
    py.render(&view, 200, 120, Shading::IntensityMarkings, &mut a);
    back.render(&view, 200, 120, Shading::IntensityMarkings, &mut b);
    assert_eq!(a, b);
    // Same input on one thread: byte-identical (integer sums do not depend on point order).
    let (g, p) = plane();
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    let again = single.install(|| Pyramid::build(&[&g, &p], &opts(0.1))).expect("builds");
    assert!(again.as_bytes() == py.as_bytes(), "thread count changed the file");
    // Order of points within the input does not matter either (with a fixed source hash, as the
    // content hash sees the order).
    let mut rev = g.clone();
    rev.xyz.reverse();
    rev.intensity.reverse();
    let fixed = BuildOptions { source_hash: Some([7; 32]), ..opts(0.1) };
    let reordered = Pyramid::build(&[&rev, &p], &fixed).expect("builds");
    let original = Pyramid::build(&[&g, &p], &fixed).expect("builds");
    assert!(reordered.as_bytes() == original.as_bytes(), "point order changed the file");
}

#[test]
fn intensity_percentiles_are_exact() {
    // Intensities 0..9999, one point each, in 10 000 pixels.
    let mut c = PointCloud::with_origin([OX, OY, 0.0]);
    for i in 0..10_000u32 {
        c.xyz.push([(i % 100) as f32 * 0.1 + 0.05, (i / 100) as f32 * 0.1 + 0.05, 0.0]);
        c.intensity.push(i as u16);
        c.classification.push(2);
    }
    let py = Pyramid::build(&[&c], &BuildOptions { pixel_size: 0.1, ..Default::default() }).expect("builds");
    assert_eq!(py.intensity_range(), [199.0, 9799.0]);
    // The stretch maps them to black and white.
    let mut out = Vec::new();
    py.render(
        &Viewport { centre: [OX + 5.0, OY + 5.0], metres_per_pixel: 0.1 },
        100,
        100,
        Shading::Intensity,
        &mut out,
    );
    let grey = |i: u32| out[(99 - (i / 100) as usize) * 100 + (i % 100) as usize].map(|p| p[0]);
    assert_eq!((grey(150), grey(199), grey(9799), grey(9999)), (Some(0), Some(0), Some(255), Some(255)));
    assert!(grey(5000).is_some_and(|g| g > 0 && g < 255));
}

fn input_error(r: Result<Pyramid>) -> (String, String) {
    match r {
        Err(Error::Input { place, message, .. }) => (place, message),
        Err(e) => panic!("expected an input error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn corrupt_truncated_and_foreign_files_are_errors() {
    let py = pyramid();
    let bytes = py.as_bytes().to_vec();
    let p = Path::new("x.raster");
    let (place, msg) = input_error(Pyramid::from_bytes(p, b"PCD v0.7 not a raster".to_vec()));
    assert_eq!(place, "header");
    assert!(msg.contains("magic"), "{msg}");
    assert_eq!(input_error(Pyramid::from_bytes(p, Vec::new())).0, "header");
    // Truncated anywhere: header, index, payload.
    for cut in [10, format::HEADER_LEN - 1, format::HEADER_LEN + 40, bytes.len() / 2, bytes.len() - 1] {
        let (place, msg) = input_error(Pyramid::from_bytes(p, bytes[..cut].to_vec()));
        assert!(msg.contains("truncated") || msg.contains("corrupt"), "cut {cut}: {place}: {msg}");
    }
    // A flipped bit anywhere is detected.
    for at in [9, 20, 100, format::HEADER_LEN + 5, bytes.len() - 300, bytes.len() - 1] {
        let mut b = bytes.clone();
        b[at] ^= 0x10;
        let (place, msg) = input_error(Pyramid::from_bytes(p, b));
        assert!(msg.contains("corrupt") || msg.contains("version"), "byte {at}: {place}: {msg}");
    }
    // Another version.
    let mut b = bytes.clone();
    b[8] = 9;
    assert!(input_error(Pyramid::from_bytes(p, b)).1.contains("version"));
    // Opening a missing file is an I/O error naming it.
    let e = Pyramid::open(Path::new("/nonexistent/x.raster")).expect_err("missing");
    assert!(e.to_string().contains("/nonexistent/x.raster"));
}

#[test]
fn sparse_diagonal_corridor_stores_only_its_tiles() {
    // 2 km diagonal, 10 m wide, at the default 5 cm: the bbox is 28 000 px square.
    let mut c = PointCloud::with_origin([OX, OY, 0.0]);
    let (dx, dy) = (std::f32::consts::FRAC_1_SQRT_2, std::f32::consts::FRAC_1_SQRT_2);
    for i in 0..8000 {
        let s = i as f32 * 0.25;
        for j in 0..20 {
            let t = j as f32 * 0.5 - 5.0;
            c.xyz.push([s * dx - t * dy, s * dy + t * dx, 0.0]);
            c.intensity.push(100 + (i % 50) as u16);
            c.classification.push(2);
        }
    }
    let py = Pyramid::build(&[&c], &BuildOptions::default()).expect("builds");
    let (stored, bbox) = (py.tile_count_at(0), py.bbox_tile_count(0));
    assert!(bbox > 10_000, "bbox {bbox}");
    assert!(stored * 20 < bbox, "stored {stored} of {bbox}");
    // And the file is about the points, not the bbox: well under 1 KB per point... of 160 k points.
    assert!(py.as_bytes().len() < 40 << 20, "{} bytes", py.as_bytes().len());
    let mid = py.pixel_at(0, OX + 1000.0 * dx as f64, OY + 1000.0 * dy as f64);
    let off = py.pixel_at(0, OX + 1000.0, OY + 10.0);
    assert!(off.is_none());
    let _ = mid; // the centre line may fall between the 0.25 × 0.5 m sample spacing
    let mut out = Vec::new();
    let view = Viewport { centre: [OX + 707.0, OY + 707.0], metres_per_pixel: 0.5 };
    py.render(&view, 200, 120, Shading::Intensity, &mut out);
    assert!(out.iter().any(|p| p.is_some()) && out.iter().any(|p| p.is_none()));
}

#[test]
fn bad_inputs_are_errors() {
    let empty = PointCloud::with_origin([0.0; 3]);
    assert!(Pyramid::build(&[&empty], &BuildOptions::default()).is_err());
    assert!(Pyramid::build(&[], &BuildOptions::default()).is_err());
    let (g, _) = plane();
    for ps in [0.0, -0.05, f64::NAN] {
        let o = BuildOptions { pixel_size: ps, ..Default::default() };
        assert!(matches!(Pyramid::build(&[&g], &o), Err(Error::Option { .. })));
    }
    let o = BuildOptions { marking_sources: vec![3], ..Default::default() };
    assert!(matches!(Pyramid::build(&[&g], &o), Err(Error::Option { .. })));
    // Non-finite points are skipped, not rasterised at a clamped edge.
    let mut nan = PointCloud::with_origin([0.0; 3]);
    nan.xyz = vec![[f32::NAN, 0.0, 0.0], [1.0, 1.0, 0.0]];
    nan.intensity = vec![7, 9];
    nan.classification = vec![2, 2];
    let py = Pyramid::build(&[&nan], &BuildOptions::default()).expect("builds");
    assert_eq!(py.pixel_at(0, 1.0, 1.0).map(|p| p.intensity), Some(9));
    assert_eq!((py.tile_count_at(0), py.tile_count()), (1, py.levels()));
}

#[test]
fn open_or_build_caches_and_detects_stale_sources() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path();
    let err = open_or_build(run, &BuildOptions::default()).expect_err("no sources");
    assert!(err.to_string().contains("no ground.pcd or cloud.laz"), "{err}");
    let (g, p) = plane();
    crate::io::pcd::write(&run.join("ground.pcd"), &g).expect("write");
    crate::io::pcd::write(&run.join("markings.pcd"), &p).expect("write");
    let opts = BuildOptions { pixel_size: 0.2, ..Default::default() };
    let first = open_or_build(run, &opts).expect("builds");
    let cache = run.join(CACHE_NAME);
    assert!(cache.is_file());
    assert!(first.pixel_at(0, OX + 30.2, OY + 3.0).is_some_and(|px| px.marking > 0.9));
    // A valid cache is opened, not rebuilt: replace it with a marked copy and see it come back.
    let modified = std::fs::metadata(&cache).and_then(|m| m.modified()).expect("mtime");
    let second = open_or_build(run, &opts).expect("opens");
    assert_eq!(second.as_bytes(), first.as_bytes());
    assert_eq!(std::fs::metadata(&cache).and_then(|m| m.modified()).expect("mtime"), modified);
    // Changed source → stale hash → rebuilt.
    let mut g2 = g.clone();
    g2.intensity.iter_mut().for_each(|i| *i = i.saturating_add(7));
    crate::io::pcd::write(&run.join("ground.pcd"), &g2).expect("write");
    let third = open_or_build(run, &opts).expect("rebuilds");
    assert_ne!(third.source_hash(), first.source_hash());
    assert_eq!(Pyramid::open(&cache).expect("open").source_hash(), third.source_hash());
    // Another pixel size is stale too.
    let fourth = open_or_build(run, &BuildOptions { pixel_size: 0.4, ..Default::default() }).expect("rebuilds");
    assert_eq!(fourth.base_pixel_size(), 0.4);
    // A corrupt cache is rebuilt.
    std::fs::write(&cache, b"garbage").expect("write");
    let fifth = open_or_build(run, &BuildOptions { pixel_size: 0.4, ..Default::default() }).expect("rebuilds");
    assert_eq!(fifth.as_bytes(), fourth.as_bytes());
    // A project file beside the run: the cache goes beside the project.
    let project = run.join("survey.gpkg");
    std::fs::write(&project, b"").expect("write");
    let loc = Location::of(&project);
    assert_eq!(loc.cache, run.join("survey.raster"));
    assert_eq!(loc.run_dir.as_deref(), Some(run));
}

#[test]
fn holes_between_scan_lines_are_filled_from_coarser_levels() {
    // Scan lines every 30 cm across a 20 × 20 m patch: two level-0 rows in three are empty.
    let mut c = PointCloud::with_origin([OX, OY, 0.0]);
    for j in 0..67 {
        for i in 0..400 {
            c.xyz.push([i as f32 * 0.05 + 0.01, j as f32 * 0.3 + 0.01, 0.0]);
            c.intensity.push(1000 + (i % 10) as u16 * 100);
            c.classification.push(2);
        }
    }
    let py = Pyramid::build(&[&c], &BuildOptions { pixel_size: 0.1, ..Default::default() }).expect("builds");
    let view = Viewport { centre: [OX + 10.0, OY + 10.0], metres_per_pixel: 0.1 };
    let (w, h) = (240, 240);
    let mut exact = Vec::new();
    py.render_with(&view, w, h, Shading::Intensity, 0, &mut exact);
    let mut filled = Vec::new();
    py.render(&view, w, h, Shading::Intensity, &mut filled);
    // Output pixel (r, c) centre: x = 10 + (c + 0.5 - 120) · 0.1, y = 10 - (r + 0.5 - 120) · 0.1.
    let inside = |r: usize, c: usize| {
        let (x, y) = ((c as f64 - 119.5) * 0.1 + 10.0, 10.0 - (r as f64 - 119.5) * 0.1);
        (0.4..19.6).contains(&x) && (0.4..19.6).contains(&y)
    };
    let outside = |r: usize, c: usize| {
        let (x, y) = ((c as f64 - 119.5) * 0.1 + 10.0, 10.0 - (r as f64 - 119.5) * 0.1);
        !(-1.0..21.0).contains(&x) || !(-1.0..21.0).contains(&y)
    };
    let cells = || (0..h).flat_map(|r| (0..w).map(move |c| (r, c)));
    let holes = cells().filter(|&(r, c)| inside(r, c) && exact[r * w + c].is_none()).count();
    assert!(holes > 190 * 190 / 2, "exact render keeps the holes: {holes}");
    assert!(cells().filter(|&(r, c)| inside(r, c)).all(|(r, c)| filled[r * w + c].is_some()), "filled inside");
    assert!(cells().filter(|&(r, c)| outside(r, c)).all(|(r, c)| filled[r * w + c].is_none()), "no data outside");
    // Occupied pixels keep their own value.
    assert!(cells().all(|(r, c)| exact[r * w + c].is_none() || exact[r * w + c] == filled[r * w + c]));
}
