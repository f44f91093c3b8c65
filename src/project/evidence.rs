//! Links each candidate to the run's cluster records (`clusters.json`): the clusters of the same
//! output class whose footprint centroid lies on the candidate, and the nearest one's feature
//! vector as the evidence the review side panel shows. A lane-line chain is many clusters; a
//! stop line is usually one.
use crate::model::{Candidate, Geometry};
use crate::pipeline::run::ClusterRecord;
use std::collections::BTreeMap;

/// A cluster counts as part of a candidate when its centroid is this close to the candidate's
/// line or inside/this close to its polygon (m): about half a marking width plus noise.
const ON_FEATURE_M: f64 = 0.35;
/// Clusters whose centroid is outside the candidate's box grown by this (m) are not measured.
const NEAR_BOX_M: f64 = 5.0;

/// The cluster ids on `candidate` (nearest first) and the evidence map: the nearest cluster's
/// finite features, overridden by the candidate's own measurements.
pub fn link(
    candidate: &Candidate,
    clusters: &[(&ClusterRecord, [f64; 2])],
    output_of: &BTreeMap<&str, &str>,
) -> (Vec<String>, BTreeMap<String, f64>) {
    let class = candidate.class.as_str();
    let same_class =
        |c: &ClusterRecord| c.class.as_deref().map(|n| output_of.get(n).copied().unwrap_or(n)) == Some(class);
    // Exact distances only for clusters near the candidate's box (surveys hold thousands of
    // clusters); the whole survey only when none is near.
    let e = super::geom::envelope(candidate.geometry.points());
    let near_box = |p: &[f64; 2]| {
        p[0] >= e[0] - NEAR_BOX_M && p[0] <= e[1] + NEAR_BOX_M && p[1] >= e[2] - NEAR_BOX_M && p[1] <= e[3] + NEAR_BOX_M
    };
    // The box test first: a few compares reject most clusters before the class-name lookup.
    let measure = |boxed: bool| -> Vec<(f64, &ClusterRecord)> {
        clusters
            .iter()
            .filter(|(c, centroid)| (!boxed || near_box(centroid)) && same_class(c))
            .map(|(c, centroid)| (distance(&candidate.geometry, *centroid), *c))
            .collect()
    };
    let mut near = measure(true);
    if near.is_empty() {
        near = measure(false);
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.id.cmp(&b.1.id)));
    let tolerance = ON_FEATURE_M.max(0.5 * candidate.width);
    let mut ids: Vec<String> = near.iter().filter(|(d, _)| *d <= tolerance).map(|(_, c)| c.id.clone()).collect();
    let mut evidence: BTreeMap<String, f64> = BTreeMap::new();
    if let Some((_, nearest)) = near.first() {
        if ids.is_empty() {
            // Nothing on the feature (a re-classified chain): still keep the nearest as its evidence.
            ids.push(nearest.id.clone());
        }
        evidence
            .extend(nearest.features.iter().filter_map(|(k, v)| v.filter(|v| v.is_finite()).map(|v| (k.clone(), v))));
    }
    for (k, v) in [
        ("length", candidate.length),
        ("width", candidate.width),
        ("aspect", candidate.aspect),
        ("heading_deg", candidate.heading_deg),
        ("points", candidate.points as f64),
        ("mean_intensity", candidate.mean_intensity),
    ] {
        if v.is_finite() {
            evidence.insert(k.to_string(), v);
        }
    }
    (ids, evidence)
}

/// The centroid of a closed footprint ring (mean of its distinct corners).
pub fn centroid(ring: &[[f64; 2]]) -> [f64; 2] {
    let pts = if ring.len() > 1 && ring.first() == ring.last() { &ring[..ring.len() - 1] } else { ring };
    if pts.is_empty() {
        return [f64::NAN; 2];
    }
    let n = pts.len() as f64;
    [pts.iter().map(|p| p[0]).sum::<f64>() / n, pts.iter().map(|p| p[1]).sum::<f64>() / n]
}

fn segment_distance(p: [f64; 2], a: [f64; 3], b: [f64; 3]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let (qx, qy) = (a[0] + t * dx - p[0], a[1] + t * dy - p[1]);
    (qx * qx + qy * qy).sqrt()
}

/// Distance from `p` to the line, or to the polygon (0 inside).
pub fn distance(g: &Geometry, p: [f64; 2]) -> f64 {
    let pts = g.points();
    if !p.iter().all(|v| v.is_finite()) || pts.is_empty() {
        return f64::INFINITY;
    }
    let edge = pts.windows(2).map(|w| segment_distance(p, w[0], w[1])).fold(f64::INFINITY, f64::min);
    let edge = if pts.len() == 1 { segment_distance(p, pts[0], pts[0]) } else { edge };
    match g {
        Geometry::LineString(_) => edge,
        Geometry::Polygon(ring) => {
            // Even-odd ray casting.
            let mut inside = false;
            for w in ring.windows(2) {
                let (a, b) = (w[0], w[1]);
                if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]) {
                    inside = !inside;
                }
            }
            if inside { 0.0 } else { edge }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances() {
        let sq = Geometry::Polygon(vec![
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [2.0, 2.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 0.0],
        ]);
        assert_eq!(distance(&sq, [1.0, 1.0]), 0.0);
        assert!((distance(&sq, [3.0, 1.0]) - 1.0).abs() < 1e-12);
        let line = Geometry::LineString(vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]);
        assert!((distance(&line, [5.0, 0.3]) - 0.3).abs() < 1e-12);
        assert_eq!(centroid(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [0.0, 0.0]]), [1.0, 1.0]);
    }
}
