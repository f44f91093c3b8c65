//! The on-disk stage cache: results of the heavy stages (ground, cluster) per tile, keyed by a
//! hash of everything they depend on (input content, trajectory, tiling, the options of every
//! stage up to them, the tool version). A re-run with other rules, or other assembly options,
//! finds them and skips the point work. Entries are written atomically; a corrupt or
//! foreign entry is treated as a miss, never as data.
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"RCCACHE1";
/// Revision of the cached stages' algorithms (part of every key).
const CACHE_REVISION: &str = "ground1-cluster17-raised";

pub struct Cache {
    dir: Option<PathBuf>,
}

impl Cache {
    /// A cache in `dir` (created on first write); `None` disables caching.
    pub fn new(dir: Option<PathBuf>) -> Self {
        Cache { dir }
    }

    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    /// Stable key from parts.
    pub fn key(parts: &[&str]) -> String {
        let mut h = blake3::Hasher::new();
        h.update(env!("CARGO_PKG_VERSION").as_bytes());
        // Bumped whenever a cached stage changes what it computes, so stale entries miss.
        h.update(CACHE_REVISION.as_bytes());
        for p in parts {
            h.update(&(p.len() as u64).to_le_bytes());
            h.update(p.as_bytes());
        }
        h.finalize().to_hex()[..32].to_string()
    }

    fn path(&self, stage: &str, key: &str) -> Option<PathBuf> {
        self.dir.as_ref().map(|d| d.join(format!("{stage}-{key}.bin")))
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
        let p = dir.path().join("ground-k1.bin");
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&p, bytes).unwrap();
        assert!(c.get("ground", "k1").is_none());
        assert!(c.get("ground", "missing").is_none());
    }
}
