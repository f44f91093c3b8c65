//! A point cloud in structure-of-arrays form. Coordinates are `f32` relative to a projected
//! `origin` (`f64`): that keeps millimetre precision over tens of kilometres while halving memory,
//! and kd-trees and SIMD-friendly loops work on plain `[f32; 3]`.
//!
//! Optional columns (time, label, colour) are empty or `None` when the source has none, so a
//! cloud without colour costs no memory for it; every operation that selects, filters, extends
//! or reorders points keeps them in step with `xyz`.
use super::Crs;

/// ASPRS classification codes used by roadcode (LAS 1.4 R15, Table 17) and its user classes.
pub mod class {
    pub const UNCLASSIFIED: u8 = 1;
    pub const GROUND: u8 = 2;
    pub const ROAD_SURFACE: u8 = 11;
    /// First user-definable class; marking classes are `MARKING_BASE + MarkingClass::index()`.
    pub const MARKING_BASE: u8 = 64;
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Projected coordinates of the local frame's origin; `xyz` are offsets from it.
    pub origin: [f64; 3],
    pub xyz: Vec<[f32; 3]>,
    pub intensity: Vec<u16>,
    /// GPS time per point, or empty when the source had none.
    pub gps_time: Vec<f64>,
    /// ASPRS classification per point (always the same length as `xyz`).
    pub classification: Vec<u8>,
    /// Optional per-point label (cluster id after the `cluster` stage); empty when unset.
    pub label: Vec<u32>,
    /// Per-point colour (LAS convention: 16 bits per channel, red, green, blue), or `None` when
    /// the source had no colour. `Option` rather than an empty `Vec` so "no colour" is explicit
    /// and no allocation is made for colourless surveys.
    pub rgb: Option<Vec<[u16; 3]>>,
    pub crs: Option<Crs>,
}

impl PointCloud {
    pub fn with_origin(origin: [f64; 3]) -> Self {
        PointCloud { origin, ..Default::default() }
    }
    pub fn len(&self) -> usize {
        self.xyz.len()
    }
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
    pub fn has_time(&self) -> bool {
        !self.gps_time.is_empty()
    }
    /// Whether every point carries a colour.
    pub fn has_rgb(&self) -> bool {
        self.rgb.as_ref().is_some_and(|c| c.len() == self.xyz.len())
    }
    /// Appends one point given in projected (absolute) coordinates. A coloured cloud must get
    /// the point's colour pushed onto `rgb` by the caller (see [`PointCloud::push_world_rgb`]).
    pub fn push_world(&mut self, p: [f64; 3], intensity: u16, time: Option<f64>, class: u8) {
        self.xyz.push([(p[0] - self.origin[0]) as f32, (p[1] - self.origin[1]) as f32, (p[2] - self.origin[2]) as f32]);
        self.intensity.push(intensity);
        if let Some(t) = time {
            self.gps_time.push(t);
        }
        self.classification.push(class);
    }
    /// Appends one coloured point; starts the colour column when the cloud was empty.
    pub fn push_world_rgb(&mut self, p: [f64; 3], intensity: u16, time: Option<f64>, class: u8, rgb: [u16; 3]) {
        if self.is_empty() && self.rgb.is_none() {
            self.rgb = Some(Vec::new());
        }
        self.push_world(p, intensity, time, class);
        if let Some(c) = self.rgb.as_mut() {
            c.push(rgb);
        }
    }
    /// Absolute projected coordinates of point `i`.
    pub fn world(&self, i: usize) -> [f64; 3] {
        let p = self.xyz[i];
        [self.origin[0] + p[0] as f64, self.origin[1] + p[1] as f64, self.origin[2] + p[2] as f64]
    }
    /// The points `members` projected onto the plan (z = 0), for planar neighbour searches.
    pub fn plan_points(&self, members: &[u32]) -> Vec<[f32; 3]> {
        members
            .iter()
            .map(|&i| {
                let p = self.xyz[i as usize];
                [p[0], p[1], 0.0]
            })
            .collect()
    }

    /// A new cloud holding the points whose `keep` flag is set, in order.
    pub fn filtered(&self, keep: &[bool]) -> PointCloud {
        debug_assert_eq!(keep.len(), self.len());
        let kept: Vec<u32> = keep.iter().enumerate().filter(|(_, k)| **k).map(|(i, _)| i as u32).collect();
        self.select(&kept)
    }
    /// A new cloud holding the points `indices`, in that order. Columns are gathered in
    /// parallel (the stages filter millions of points per tile).
    pub fn select(&self, indices: &[u32]) -> PointCloud {
        use rayon::prelude::*;
        fn gather<T: Copy + Send + Sync>(column: &[T], indices: &[u32]) -> Vec<T> {
            indices.par_iter().with_min_len(1 << 14).map(|i| column[*i as usize]).collect()
        }
        PointCloud {
            origin: self.origin,
            crs: self.crs.clone(),
            xyz: gather(&self.xyz, indices),
            intensity: gather(&self.intensity, indices),
            gps_time: if self.has_time() { gather(&self.gps_time, indices) } else { Vec::new() },
            classification: gather(&self.classification, indices),
            label: if self.label.is_empty() { Vec::new() } else { gather(&self.label, indices) },
            rgb: self.rgb.as_deref().filter(|_| self.has_rgb()).map(|c| gather(c, indices)),
        }
    }

    /// Moves the local origin (re-expressing every offset) — used when merging tiles.
    pub fn rebase(&mut self, origin: [f64; 3]) {
        let d = [
            (self.origin[0] - origin[0]) as f32,
            (self.origin[1] - origin[1]) as f32,
            (self.origin[2] - origin[2]) as f32,
        ];
        for p in &mut self.xyz {
            p[0] += d[0];
            p[1] += d[1];
            p[2] += d[2];
        }
        self.origin = origin;
    }
    /// Appends `other` (rebased into this cloud's origin). Optional columns (time, label,
    /// colour) survive only when both clouds have them (or this one was empty).
    pub fn extend(&mut self, other: &PointCloud) {
        let d = [
            (other.origin[0] - self.origin[0]) as f32,
            (other.origin[1] - self.origin[1]) as f32,
            (other.origin[2] - self.origin[2]) as f32,
        ];
        let was_empty = self.is_empty();
        let keep_time = (was_empty || self.has_time()) && other.has_time();
        let keep_label = (was_empty || !self.label.is_empty()) && !other.label.is_empty();
        let keep_rgb = (was_empty || self.has_rgb()) && other.has_rgb();
        self.xyz.extend(other.xyz.iter().map(|p| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]));
        self.intensity.extend_from_slice(&other.intensity);
        self.classification.extend_from_slice(&other.classification);
        if keep_time {
            self.gps_time.extend_from_slice(&other.gps_time);
        } else {
            self.gps_time.clear();
        }
        if keep_label {
            self.label.extend_from_slice(&other.label);
        } else {
            self.label.clear();
        }
        match (keep_rgb, other.rgb.as_deref()) {
            (true, Some(c)) => self.rgb.get_or_insert_with(Vec::new).extend_from_slice(c),
            _ => self.rgb = None,
        }
    }
    /// Axis-aligned bounds of the local coordinates `(min, max)`, or `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.xyz.first()?;
        Some(self.xyz.iter().fold((first, first), |(mut lo, mut hi), p| {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
            (lo, hi)
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coloured(n: usize) -> PointCloud {
        let mut c = PointCloud::with_origin([0.0; 3]);
        for i in 0..n {
            c.push_world_rgb([i as f64, 0.0, 0.0], i as u16, None, 2, [i as u16, 2 * i as u16, 3 * i as u16]);
        }
        c
    }

    #[test]
    fn colour_follows_select_filter_and_extend() {
        let c = coloured(5);
        assert!(c.has_rgb());
        let s = c.select(&[4, 1]);
        assert_eq!(s.rgb, Some(vec![[4, 8, 12], [1, 2, 3]]));
        let f = c.filtered(&[true, false, true, false, false]);
        assert_eq!(f.rgb, Some(vec![[0, 0, 0], [2, 4, 6]]));
        let mut e = PointCloud::with_origin([0.0; 3]);
        e.extend(&c);
        e.extend(&s);
        assert!(e.has_rgb() && e.len() == 7);
        assert_eq!(e.rgb.as_ref().unwrap()[6], [1, 2, 3]);
        // Appending a colourless cloud drops the column rather than leaving it out of step.
        let mut plain = PointCloud::with_origin([0.0; 3]);
        plain.push_world([0.0; 3], 1, None, 2);
        e.extend(&plain);
        assert!(e.rgb.is_none() && e.len() == 8);
        // Colourless inputs allocate nothing.
        assert!(plain.select(&[0]).rgb.is_none() && plain.filtered(&[true]).rgb.is_none());
    }
}
