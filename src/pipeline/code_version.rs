//! Code versions of the cached stages: a hash of the source files whose code decides what a
//! cached stage computes, taken at build time (`build.rs` includes this file), so an entry
//! written by a binary whose stage code differs is a miss without anyone bumping a number.
//!
//! The versions chain: each cached stage's version covers the versions before it, since its
//! input is their output (a change to `ground` invalidates the `cluster` entries too, a change
//! to `intensity` only those). A source edit that changes nothing (a comment, layout) also
//! makes the next run cold once; that is the price of never serving a stale result.
//!
//! When a cached stage starts to use another module, list its file here: the unit test
//! `every_module_a_cached_stage_uses_is_hashed` fails until it is.

/// Source files (relative to the crate root; a folder means every `.rs` file in it) that every
/// cached stage depends on: the point model and track projection, the options, the grid, and
/// the code that reads the survey and cuts it into the tiles the stages see.
pub const COMMON: &[&str] = &[
    "src/pipeline/code_version.rs",
    "src/model",
    "src/steps/mod.rs",
    "src/steps/options.rs",
    "src/steps/grid.rs",
    "src/util.rs",
    "src/io/las.rs",
    "src/io/ply.rs",
    "src/pipeline/source.rs",
    "src/pipeline/tiles.rs",
];

/// The cached stages (the names `Cache::get`/`put` take), in pipeline order, with their own
/// source files. `cluster` is the cached unit of the point stages from `corridor` to `cluster`
/// (`run.rs` runs them, and encodes the unit's result).
pub const STAGES: &[(&str, &[&str])] = &[
    ("ground", &["src/steps/ground.rs"]),
    (
        "cluster",
        &[
            "src/steps/corridor.rs",
            "src/steps/voxel.rs",
            "src/steps/outliers.rs",
            "src/steps/kerb.rs",
            "src/steps/intensity.rs",
            "src/steps/cluster.rs",
            "src/pipeline/run.rs",
        ],
    ),
];

/// 64-bit FNV-1a over `bytes`, continuing from `h` (start: `FNV_OFFSET`). Not cryptographic:
/// it tells code versions apart, it does not guard against anyone.
pub fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// The version of every stage in `STAGES` from the files `files` (path, contents), as 16 hex
/// digits: the common files and each stage's own, chained in pipeline order. `files` must hold
/// every listed file, folders expanded (a missing one hashes as a marker, never silently as
/// nothing).
pub fn versions(files: &[(String, Vec<u8>)]) -> Vec<(&'static str, String)> {
    let digest = |h: u64, list: &[&str]| -> u64 {
        let mut h = h;
        for entry in list {
            let mut matched: Vec<&(String, Vec<u8>)> = files
                .iter()
                .filter(|(p, _)| {
                    p == entry
                        || (p.strip_prefix(entry).is_some_and(|rest| rest.starts_with('/')) && p.ends_with(".rs"))
                })
                .collect();
            matched.sort_by(|a, b| a.0.cmp(&b.0));
            if matched.is_empty() {
                h = fnv1a(h, b"missing:");
                h = fnv1a(h, entry.as_bytes());
            }
            for (path, body) in matched {
                h = fnv1a(h, path.as_bytes());
                h = fnv1a(h, &(body.len() as u64).to_le_bytes());
                h = fnv1a(h, body);
            }
        }
        h
    };
    let mut h = digest(FNV_OFFSET, COMMON);
    STAGES
        .iter()
        .map(|(stage, own)| {
            h = digest(fnv1a(h, stage.as_bytes()), own);
            (*stage, format!("{h:016x}"))
        })
        .collect()
}

/// Every file `versions` needs, read below `root`: the listed files, and the `.rs` files of
/// the listed folders (recursively), as (path relative to `root` with `/`, contents).
pub fn read_sources(root: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    fn walk(root: &std::path::Path, rel: &str, out: &mut Vec<(String, Vec<u8>)>) {
        let path = root.join(rel);
        if path.is_dir() {
            let mut entries: Vec<String> = std::fs::read_dir(&path)
                .map(|d| d.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect())
                .unwrap_or_default();
            entries.sort();
            for e in entries {
                walk(root, &format!("{rel}/{e}"), out);
            }
        } else if let Ok(body) = std::fs::read(&path) {
            if !out.iter().any(|(p, _)| p == rel) {
                out.push((rel.to_string(), body));
            }
        }
    }
    let mut out = Vec::new();
    for entry in COMMON.iter().chain(STAGES.iter().flat_map(|(_, own)| own.iter())) {
        walk(root, entry, &mut out);
    }
    out
}
