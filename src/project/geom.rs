//! GeoPackage geometry blobs (OGC 12-128r18 §2.1.3): the `GP` header (version 0, little-endian,
//! XYZ envelope, the srs id) followed by ISO WKB. Only what the project stores is supported:
//! LineString Z, Polygon Z (one outer ring) and Point Z.
use crate::model::Geometry;

const WKB_POINT_Z: u32 = 1001;
const WKB_LINESTRING_Z: u32 = 1002;
const WKB_POLYGON_Z: u32 = 1003;
/// Flags: bit 0 little-endian, bits 1–3 envelope kind 2 (min/max x, y, z); not empty, standard type.
const FLAGS_LE_XYZ: u8 = 0b0000_0101;

/// The XYZ envelope of `points`: [min_x, max_x, min_y, max_y, min_z, max_z] (the header's order).
pub fn envelope(points: &[[f64; 3]]) -> [f64; 6] {
    let mut e = [f64::MAX, f64::MIN, f64::MAX, f64::MIN, f64::MAX, f64::MIN];
    for p in points {
        e[0] = e[0].min(p[0]);
        e[1] = e[1].max(p[0]);
        e[2] = e[2].min(p[1]);
        e[3] = e[3].max(p[1]);
        e[4] = e[4].min(p[2]);
        e[5] = e[5].max(p[2]);
    }
    e
}

fn header(out: &mut Vec<u8>, srs_id: i32, points: &[[f64; 3]]) {
    out.extend_from_slice(b"GP");
    out.push(0);
    out.push(FLAGS_LE_XYZ);
    out.extend_from_slice(&srs_id.to_le_bytes());
    for v in envelope(points) {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn push_points(out: &mut Vec<u8>, points: &[[f64; 3]]) {
    out.extend_from_slice(&(points.len() as u32).to_le_bytes());
    for p in points {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// The blob of a line or polygon.
pub fn encode(geometry: &Geometry, srs_id: i32) -> Vec<u8> {
    let points = geometry.points();
    let mut out = Vec::with_capacity(64 + points.len() * 24);
    header(&mut out, srs_id, points);
    out.push(1);
    match geometry {
        Geometry::LineString(p) => {
            out.extend_from_slice(&WKB_LINESTRING_Z.to_le_bytes());
            push_points(&mut out, p);
        }
        Geometry::Polygon(p) => {
            out.extend_from_slice(&WKB_POLYGON_Z.to_le_bytes());
            out.extend_from_slice(&1u32.to_le_bytes());
            push_points(&mut out, p);
        }
    }
    out
}

/// The blob of one point.
pub fn encode_point(p: [f64; 3], srs_id: i32) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + 48 + 29);
    header(&mut out, srs_id, &[p]);
    out.push(1);
    out.extend_from_slice(&WKB_POINT_Z.to_le_bytes());
    for v in p {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// A bounds-checked little/big-endian reader over the blob.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    little: bool,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self.pos.checked_add(n).filter(|e| *e <= self.bytes.len()).ok_or("truncated geometry blob")?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4)?.try_into().map_err(|_| "truncated geometry blob")?;
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }
    fn f64(&mut self) -> Result<f64, String> {
        let b: [u8; 8] = self.take(8)?.try_into().map_err(|_| "truncated geometry blob")?;
        Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }
    fn point(&mut self, layout: Layout) -> Result<[f64; 3], String> {
        let mut p = [self.f64()?, self.f64()?, 0.0];
        if layout.z {
            p[2] = self.f64()?;
        }
        if layout.m {
            self.f64()?; // M values are dropped
        }
        Ok(p)
    }
    fn points(&mut self, layout: Layout) -> Result<Vec<[f64; 3]>, String> {
        let n = self.u32()? as usize;
        // Refuse counts the blob cannot hold before allocating.
        let size = 8 * (2 + usize::from(layout.z) + usize::from(layout.m));
        if n.saturating_mul(size) > self.bytes.len() - self.pos {
            return Err(format!("geometry blob declares {n} points but is too short"));
        }
        (0..n).map(|_| self.point(layout)).collect()
    }
}

/// Which ordinates each WKB point carries besides x and y.
#[derive(Clone, Copy)]
struct Layout {
    z: bool,
    m: bool,
}

/// What a blob decodes to.
#[derive(Debug, Clone, PartialEq)]
pub enum Decoded {
    Point([f64; 3]),
    Shape(Geometry),
}

/// Decodes a blob written by us or another GeoPackage writer (2-D, Z, M or ZM; either byte order).
pub fn decode(blob: &[u8]) -> Result<Decoded, String> {
    if blob.len() < 8 || &blob[..2] != b"GP" {
        return Err("not a GeoPackage geometry blob (no `GP` magic)".into());
    }
    let flags = blob[3];
    if flags & 0b0001_0000 != 0 {
        return Err("empty geometry".into());
    }
    let envelope_doubles = match (flags >> 1) & 0b111 {
        0 => 0,
        1 => 4,
        2 | 3 => 6,
        4 => 8,
        k => return Err(format!("invalid envelope indicator {k}")),
    };
    let mut r = Reader { bytes: blob, pos: 8 + envelope_doubles * 8, little: true };
    if r.pos > blob.len() {
        return Err("truncated geometry blob".into());
    }
    r.little = r.u8()? == 1;
    let kind = r.u32()?;
    // ISO WKB: the thousands give Z (1), M (2), ZM (3); EWKB flag bits are accepted too.
    let (base, layout) = if kind & 0xC000_0000 != 0 {
        (kind & 0xffff, Layout { z: kind & 0x8000_0000 != 0, m: kind & 0x4000_0000 != 0 })
    } else {
        (kind % 1000, Layout { z: matches!(kind / 1000, 1 | 3), m: matches!(kind / 1000, 2 | 3) })
    };
    match base {
        1 => Ok(Decoded::Point(r.point(layout)?)),
        2 => Ok(Decoded::Shape(Geometry::LineString(r.points(layout)?))),
        3 => {
            let rings = r.u32()?;
            if rings != 1 {
                return Err(format!("polygons with {rings} rings are not supported (one outer ring)"));
            }
            Ok(Decoded::Shape(Geometry::Polygon(r.points(layout)?)))
        }
        k => Err(format!("unsupported WKB geometry type {k}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_polygon_round_trip() {
        let line = Geometry::LineString(vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]]);
        let blob = encode(&line, 3826);
        assert_eq!(&blob[..4], &[b'G', b'P', 0, 5]);
        assert_eq!(i32::from_le_bytes(blob[4..8].try_into().unwrap()), 3826);
        assert_eq!(decode(&blob).unwrap(), Decoded::Shape(line));
        let poly = Geometry::Polygon(vec![[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.0]]);
        assert_eq!(decode(&encode(&poly, -1)).unwrap(), Decoded::Shape(poly));
        assert_eq!(decode(&encode_point([1.0, 2.0, 3.0], 0)).unwrap(), Decoded::Point([1.0, 2.0, 3.0]));
    }

    #[test]
    fn bad_blobs_are_errors_not_panics() {
        let blob = encode(&Geometry::LineString(vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), 1);
        for n in 0..blob.len() {
            assert!(decode(&blob[..n]).is_err(), "{n}");
        }
        let mut huge = blob.clone();
        let at = 8 + 48 + 5;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode(&huge).is_err());
    }
}
