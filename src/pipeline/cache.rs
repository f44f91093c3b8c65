//! The on-disk stage cache: results of the heavy stages (ground, cluster) per tile, keyed by a
//! hash of everything they depend on (input content, trajectory, tiling, the options of every
//! stage up to them, the tool version) and by the stage's code version. A re-run with other
//! rules, or other assembly options, finds them and skips the point work. Entries are written
//! atomically; a corrupt or foreign entry is treated as a miss, never as data.
//!
//! The code version of a stage is a hash of the source files that decide what it computes,
//! taken at build time ([`code_version`], `build.rs`), chained in pipeline order: a binary
//! whose `ground` code differs misses the `ground` and `cluster` entries, one whose
//! `intensity` code differs only the `cluster` entries. Nothing to bump by hand.
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

#[path = "code_version.rs"]
pub mod code_version;

const MAGIC: &[u8; 8] = b"RCCACHE1";

include!(concat!(env!("OUT_DIR"), "/stage_versions.rs"));

/// This build's code version of a cached stage (`None` for a stage that is not cached).
pub fn stage_version(stage: &str) -> Option<&'static str> {
    STAGE_VERSIONS.iter().find(|(s, _)| *s == stage).map(|(_, v)| *v)
}

pub struct Cache {
    dir: Option<PathBuf>,
    /// Code version per cached stage (this build's, or a test's).
    versions: &'static [(&'static str, &'static str)],
}

impl Cache {
    /// A cache in `dir` (created on first write); `None` disables caching.
    pub fn new(dir: Option<PathBuf>) -> Self {
        Cache::with_versions(dir, STAGE_VERSIONS)
    }

    /// A cache whose entries carry the given code versions instead of this build's.
    pub fn with_versions(dir: Option<PathBuf>, versions: &'static [(&'static str, &'static str)]) -> Self {
        Cache { dir, versions }
    }

    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    /// Stable key from parts.
    pub fn key(parts: &[&str]) -> String {
        let mut h = blake3::Hasher::new();
        h.update(env!("CARGO_PKG_VERSION").as_bytes());
        for p in parts {
            h.update(&(p.len() as u64).to_le_bytes());
            h.update(p.as_bytes());
        }
        h.finalize().to_hex()[..32].to_string()
    }

    /// The entry's file: the key and the stage's code version (a stage without one never hits
    /// an entry of a stage with one).
    fn path(&self, stage: &str, key: &str) -> Option<PathBuf> {
        let version = self.versions.iter().find(|(s, _)| *s == stage).map_or("unversioned", |(_, v)| *v);
        debug_assert!(version != "unversioned", "stage `{stage}` has no code version (src/pipeline/code_version.rs)");
        let entry = Cache::key(&[key, stage, version]);
        self.dir.as_ref().map(|d| d.join(format!("{stage}-{entry}.bin")))
    }

    /// The cached payload, if present and intact.
    pub fn get(&self, stage: &str, key: &str) -> Option<Vec<u8>> {
        let p = self.path(stage, key)?;
        let bytes = std::fs::read(p).ok()?;
        if bytes.len() < 48 || &bytes[..8] != MAGIC {
            return None;
        }
        let (head, body) = bytes.split_at(40);
        if head[8..40] != blake3::hash(body).as_bytes()[..] {
            return None;
        }
        Some(body.to_vec())
    }

    pub fn put(&self, stage: &str, key: &str, payload: &[u8]) -> Result<()> {
        let Some(p) = self.path(stage, key) else {
            return Ok(());
        };
        let dir = p.parent().unwrap();
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let mut bytes = Vec::with_capacity(payload.len() + 40);
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(blake3::hash(payload).as_bytes());
        bytes.extend_from_slice(payload);
        crate::util::write_atomic(&p, &bytes)
    }
}

/// Little-endian encoder for cache payloads.
#[derive(Default)]
pub struct Enc(pub Vec<u8>);

impl Enc {
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.u64(v.len() as u64);
        self.0.extend_from_slice(v);
        self
    }
    pub fn u16s(&mut self, v: &[u16]) -> &mut Self {
        self.u64(v.len() as u64);
        v.iter().for_each(|x| self.0.extend_from_slice(&x.to_le_bytes()));
        self
    }
    pub fn u32s(&mut self, v: &[u32]) -> &mut Self {
        self.u64(v.len() as u64);
        v.iter().for_each(|x| self.0.extend_from_slice(&x.to_le_bytes()));
        self
    }
    pub fn u64s(&mut self, v: &[u64]) -> &mut Self {
        self.u64(v.len() as u64);
        v.iter().for_each(|x| self.0.extend_from_slice(&x.to_le_bytes()));
        self
    }
    pub fn xyz(&mut self, v: &[[f32; 3]]) -> &mut Self {
        self.u64(v.len() as u64);
        v.iter().flatten().for_each(|x| self.0.extend_from_slice(&x.to_le_bytes()));
        self
    }
}

/// Decoder matching `Enc`; every read is bounds-checked (a short payload is `None`).
pub struct Dec<'a> {
    b: &'a [u8],
}

impl<'a> Dec<'a> {
    pub fn new(b: &'a [u8]) -> Self {
        Dec { b }
    }
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if self.b.len() < n {
            return None;
        }
        let (h, t) = self.b.split_at(n);
        self.b = t;
        Some(h)
    }
    pub fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    pub fn f64(&mut self) -> Option<f64> {
        Some(f64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn len(&mut self, size: usize) -> Option<usize> {
        let n = self.u64()? as usize;
        (n.checked_mul(size)? <= self.b.len()).then_some(n)
    }
    pub fn bytes(&mut self) -> Option<Vec<u8>> {
        let n = self.len(1)?;
        Some(self.take(n)?.to_vec())
    }
    pub fn u16s(&mut self) -> Option<Vec<u16>> {
        let n = self.len(2)?;
        Some(self.take(n * 2)?.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect())
    }
    pub fn u32s(&mut self) -> Option<Vec<u32>> {
        let n = self.len(4)?;
        Some(self.take(n * 4)?.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn u64s(&mut self) -> Option<Vec<u64>> {
        let n = self.len(8)?;
        Some(self.take(n * 8)?.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn xyz(&mut self) -> Option<Vec<[f32; 3]>> {
        let n = self.len(12)?;
        Some(
            self.take(n * 12)?
                .chunks_exact(12)
                .map(|c| {
                    let f = |k: usize| f32::from_le_bytes(c[k * 4..k * 4 + 4].try_into().unwrap());
                    [f(0), f(1), f(2)]
                })
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn round_trip_and_corruption_is_a_miss() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::new(Some(dir.path().to_path_buf()));
        let mut e = Enc::default();
        e.u64(7).xyz(&[[1.0, 2.0, 3.0]]).u16s(&[5, 6]);
        c.put("ground", "k1", &e.0).unwrap();
        let got = c.get("ground", "k1").unwrap();
        let mut d = Dec::new(&got);
        assert_eq!(d.u64(), Some(7));
        assert_eq!(d.xyz(), Some(vec![[1.0, 2.0, 3.0]]));
        assert_eq!(d.u16s(), Some(vec![5, 6]));
        assert_eq!(d.u64(), None);
        let p = c.path("ground", "k1").unwrap();
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&p, bytes).unwrap();
        assert!(c.get("ground", "k1").is_none());
        assert!(c.get("ground", "missing").is_none());
    }

    #[test]
    fn another_code_version_misses_the_cache() {
        const OLD: &[(&str, &str)] = &[("ground", "g1"), ("cluster", "c1")];
        const NEW_CLUSTER: &[(&str, &str)] = &[("ground", "g1"), ("cluster", "c2")];
        let dir = tempfile::tempdir().unwrap();
        let old = Cache::with_versions(Some(dir.path().to_path_buf()), OLD);
        old.put("ground", "k", b"ground classes").unwrap();
        old.put("cluster", "k", b"cluster work").unwrap();
        assert_eq!(old.get("cluster", "k").as_deref(), Some(&b"cluster work"[..]));
        // Same options, other cluster code: the cluster entry misses, the ground entry hits.
        let new = Cache::with_versions(Some(dir.path().to_path_buf()), NEW_CLUSTER);
        assert!(new.get("cluster", "k").is_none());
        assert_eq!(new.get("ground", "k").as_deref(), Some(&b"ground classes"[..]));
        // This build's versions are neither, and name every cached stage.
        let this = Cache::new(Some(dir.path().to_path_buf()));
        assert!(this.get("ground", "k").is_none() && this.get("cluster", "k").is_none());
        for stage in ["ground", "cluster"] {
            assert_eq!(stage_version(stage).map(str::len), Some(16), "{stage}");
        }
    }

    fn sources() -> Vec<(String, Vec<u8>)> {
        code_version::read_sources(Path::new(env!("CARGO_MANIFEST_DIR")))
    }

    #[test]
    fn the_build_hashed_the_sources_as_they_are() {
        // build.rs and this test hash the same files the same way (a mismatch means the
        // binary is older than the checkout, or build.rs did not rerun on a change).
        let built: Vec<(&str, String)> = STAGE_VERSIONS.iter().map(|(s, v)| (*s, v.to_string())).collect();
        assert_eq!(code_version::versions(&sources()), built);
    }

    #[test]
    fn a_stage_change_invalidates_it_and_the_stages_after_it() {
        let files = sources();
        let base = code_version::versions(&files);
        let edit = |path: &str| {
            let mut f = files.clone();
            let body = &mut f.iter_mut().find(|(p, _)| p == path).unwrap_or_else(|| panic!("{path} not read")).1;
            body.extend_from_slice(b"\n// changed\n");
            code_version::versions(&f)
        };
        let ground = edit("src/steps/ground.rs");
        assert_ne!(ground[0], base[0]);
        assert_ne!(ground[1], base[1]);
        let intensity = edit("src/steps/intensity.rs");
        assert_eq!(intensity[0], base[0]);
        assert_ne!(intensity[1], base[1]);
        // A file of a listed folder counts, a file outside every list does not.
        assert_ne!(edit("src/model/trajectory.rs"), base);
        let mut f = files.clone();
        f.push(("src/classify/mod.rs".into(), b"anything".to_vec()));
        assert_eq!(code_version::versions(&f), base);
    }

    /// Module files a source file names through `crate::a::b` or `super::b` paths.
    fn used_modules(path: &str, body: &str) -> Vec<String> {
        let dir = path.rsplit_once('/').map_or("src", |(d, _)| d);
        let mut out = Vec::new();
        for (prefix, base) in [("crate::", "src".to_string()), ("super::", dir.to_string())] {
            for (at, _) in body.match_indices(prefix) {
                let rest = &body[at + prefix.len()..];
                let segs: Vec<&str> = rest
                    .split("::")
                    .map(|s| s.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).next().unwrap_or(""))
                    .take_while(|s| !s.is_empty() && s.chars().next().is_some_and(|c| c.is_ascii_lowercase()))
                    .collect();
                // The deepest prefix of the path that is a module file.
                let root = Path::new(env!("CARGO_MANIFEST_DIR"));
                let mut found = None;
                for k in 1..=segs.len() {
                    let p = format!("{base}/{}", segs[..k].join("/"));
                    for cand in [format!("{p}.rs"), format!("{p}/mod.rs")] {
                        if root.join(&cand).is_file() {
                            found = Some(cand);
                        }
                    }
                }
                out.extend(found);
            }
        }
        out
    }

    #[test]
    fn every_module_a_cached_stage_uses_is_hashed() {
        // Errors are reported, not computed with.
        const NOT_COMPUTING: &[&str] = &["src/error.rs", "src/lib.rs"];
        let files = sources();
        let listed = |p: &str, entries: &[&str]| {
            entries.iter().any(|e| p == *e || p.strip_prefix(e).is_some_and(|rest| rest.starts_with('/')))
        };
        for (k, (stage, own)) in code_version::STAGES.iter().enumerate() {
            // What this stage's version covers: the common files, its own and its upstream's.
            let covered: Vec<&str> = code_version::COMMON
                .iter()
                .chain(code_version::STAGES[..=k].iter().flat_map(|(_, o)| o.iter()))
                .copied()
                .collect();
            // run.rs orchestrates the whole run; its own imports are the outputs' business.
            for path in own.iter().filter(|p| !p.ends_with("/run.rs")) {
                let body = String::from_utf8_lossy(&files.iter().find(|(p, _)| p == path).unwrap().1).into_owned();
                // A file's unit tests compute nothing a run caches.
                let body = body.split("\n#[cfg(test)]\nmod tests").next().unwrap_or("").to_string();
                for m in used_modules(path, &body) {
                    assert!(
                        listed(&m, &covered) || NOT_COMPUTING.contains(&m.as_str()),
                        "{path} (cached stage `{stage}`) uses {m}: add it to src/pipeline/code_version.rs"
                    );
                }
            }
        }
    }
}
