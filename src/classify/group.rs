//! Parts of one marking: a class whose rule says `group within D max L x W` (a Chinese glyph,
//! TW-MOTC Art. 150/177) has pieces that clustering cut apart, one per stroke, because the
//! strokes stand a few decimetres apart. After classification, pieces of such a class whose
//! footprints lie within `D` of each other join into one piece, transitively and closest pair
//! first, as long as the group's oriented box fits `L × W`. Whether the parts of a class are one
//! marking is a fact of the standard, so it is written in the rule file, not here: Italian
//! letters (it-cds, Art. 148) stand as close but are each a marking of their own, and that file's
//! `group` box holds one letter (a worn letter's pieces), never two.
//!
//! The union's features are computed from all its points (as any piece's), and the rule program
//! classifies it again: the group is kept only when the union comes out as the same class (its
//! confidence is the re-check's), else its members stay as they were. So a published piece's
//! record in `clusters.json` is classified back to its class by `rules diff` / `rules explain`,
//! like every other piece. When anything was joined, the neighbourhood features are refreshed and
//! every piece is classified again (as the repairs of `rejoin` do), so the result is what the
//! rules say about the grouped set. One pass: pieces that only the refresh makes of a grouping
//! class are not grouped.
use super::{Piece, PieceContext, RuleEngine, context, piece};
use crate::rules::GroupSpec;
use crate::util::union_find_root;

/// Joins the pieces of every class with a `group` clause (see the module doc). Returns the
/// number of groups formed (each replaces two or more pieces).
pub fn group_parts(ctx: &PieceContext<'_>, pieces: &mut Vec<Piece>, rules: &dyn RuleEngine) -> usize {
    let specs: Vec<Option<GroupSpec>> = (0..rules.class_count()).map(|c| rules.group(c)).collect();
    let metas: Vec<super::ClassMeta> = (0..rules.class_count()).map(|c| rules.class_meta(c)).collect();
    if specs.iter().all(Option::is_none) {
        return 0;
    }
    // (members in piece order, the joined piece) per accepted group
    let mut accepted: Vec<(Vec<usize>, Piece)> = Vec::new();
    for (class, spec) in specs.iter().enumerate() {
        let Some(spec) = spec else { continue };
        let of_class: Vec<usize> =
            (0..pieces.len()).filter(|&i| pieces[i].decision.is_some_and(|(c, _)| c == class)).collect();
        for members in groups_of(ctx, pieces, &of_class, spec) {
            let mut points: Vec<u32> = members.iter().flat_map(|&i| pieces[i].members.iter().copied()).collect();
            points.sort_unstable();
            points.dedup();
            let cluster = members.iter().map(|&i| pieces[i].cluster).min().expect("a group has members");
            let mut joined = piece(ctx, cluster, points);
            context::fill_replacement_features(pieces, &members, &mut joined, &super::is_crossing(&metas));
            joined.decision = rules.decide(&joined.features);
            if joined.decision.is_some_and(|(c, _)| c == class) {
                accepted.push((members, joined));
            }
        }
    }
    if accepted.is_empty() {
        return 0;
    }
    let n = accepted.len();
    // The union takes its first member's place; the other members go.
    let mut gone = vec![false; pieces.len()];
    for (members, joined) in accepted {
        pieces[members[0]] = joined;
        for &i in &members[1..] {
            gone[i] = true;
        }
    }
    super::drop_and_reclassify(pieces, &gone, rules);
    n
}

/// The groups of two or more among the pieces `of_class` (indices into `pieces`), each in
/// ascending index order, groups ordered by their first member: pairs whose footprints lie
/// within `spec.within` are joined closest first (ties by index, so the result depends only on
/// the pieces), and a join that would take the group's box past `spec`'s size is skipped. The
/// box is the smallest rectangle around the members' points: the members' own boxes, each
/// along its stroke, stick out past the glyph at their corners.
fn groups_of(ctx: &PieceContext<'_>, pieces: &[Piece], of_class: &[usize], spec: &GroupSpec) -> Vec<Vec<usize>> {
    let boxes: Vec<[[f64; 2]; 4]> = of_class.iter().map(|&i| pieces[i].shape.corners).collect();
    let reach = |b: &[[f64; 2]; 4]| {
        let c = centre(b);
        b.iter().map(|p| (p[0] - c[0]).hypot(p[1] - c[1])).fold(0.0, f64::max)
    };
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for a in 0..boxes.len() {
        for b in a + 1..boxes.len() {
            // Boxes whose circumcircles are farther apart than the distance cannot be near.
            let (ca, cb) = (centre(&boxes[a]), centre(&boxes[b]));
            if (ca[0] - cb[0]).hypot(ca[1] - cb[1]) - reach(&boxes[a]) - reach(&boxes[b]) > spec.within {
                continue;
            }
            let d = box_distance(&boxes[a], &boxes[b]);
            if d <= spec.within {
                pairs.push((d, a, b));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut parent: Vec<usize> = (0..boxes.len()).collect();
    // Hull of the points of every group, kept at its root.
    let mut corners: Vec<Vec<[f64; 2]>> = of_class
        .iter()
        .map(|&i| {
            let pts = pieces[i].members.iter().map(|&m| {
                let q = ctx.cloud.xyz[m as usize];
                [q[0] as f64, q[1] as f64]
            });
            convex_hull(pts.collect())
        })
        .collect();
    for (_, a, b) in pairs {
        let (ra, rb) = (union_find_root(&mut parent, a), union_find_root(&mut parent, b));
        if ra == rb {
            continue;
        }
        let mut all = [corners[ra].as_slice(), corners[rb].as_slice()].concat();
        all = convex_hull(all);
        if !fits(&all, spec.max_length, spec.max_width) {
            continue;
        }
        let (root, other) = (ra.min(rb), ra.max(rb));
        parent[other] = root;
        corners[root] = all;
        corners[other].clear();
    }
    let mut by_root: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for k in 0..boxes.len() {
        let r = union_find_root(&mut parent, k);
        by_root.entry(r).or_default().push(of_class[k]);
    }
    let mut groups: Vec<Vec<usize>> = by_root.into_values().filter(|g| g.len() >= 2).collect();
    groups.sort();
    groups
}

fn centre(b: &[[f64; 2]; 4]) -> [f64; 2] {
    [(b[0][0] + b[1][0] + b[2][0] + b[3][0]) / 4.0, (b[0][1] + b[1][1] + b[2][1] + b[3][1]) / 4.0]
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether `p` lies in the convex quadrilateral `q` (either winding; on the border counts).
fn inside(q: &[[f64; 2]; 4], p: [f64; 2]) -> bool {
    let s: Vec<f64> = (0..4).map(|i| cross(q[i], q[(i + 1) % 4], p)).collect();
    s.iter().all(|v| *v >= 0.0) || s.iter().all(|v| *v <= 0.0)
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

fn segment_segment(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> f64 {
    let (d1, d2) = (cross(a, b, c), cross(a, b, d));
    let (d3, d4) = (cross(c, d, a), cross(c, d, b));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0; // proper crossing
    }
    point_segment(a, c, d).min(point_segment(b, c, d)).min(point_segment(c, a, b)).min(point_segment(d, a, b))
}

/// Clear distance between two oriented boxes (0 when they touch or overlap).
fn box_distance(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    if a.iter().any(|p| inside(b, *p)) || b.iter().any(|p| inside(a, *p)) {
        return 0.0;
    }
    let mut d = f64::INFINITY;
    for i in 0..4 {
        for j in 0..4 {
            d = d.min(segment_segment(a[i], a[(i + 1) % 4], b[j], b[(j + 1) % 4]));
        }
    }
    d
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, without collinear points.
fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop(); // the last point starts the other chain
    }
    hull
}

/// Whether the points fit a `length × width` box in some orientation: the sides of every
/// hull edge's bounding rectangle are tried (the smallest enclosing rectangle has a side on a
/// hull edge).
fn fits(hull: &[[f64; 2]], length: f64, width: f64) -> bool {
    if hull.len() < 2 {
        return true;
    }
    (0..hull.len()).any(|i| {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let n = (b[0] - a[0]).hypot(b[1] - a[1]);
        if n == 0.0 {
            return false;
        }
        let u = [(b[0] - a[0]) / n, (b[1] - a[1]) / n];
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in hull {
            let (s, t) = (p[0] * u[0] + p[1] * u[1], -p[0] * u[1] + p[1] * u[0]);
            (u0, u1, v0, v1) = (u0.min(s), u1.max(s), v0.min(t), v1.max(t));
        }
        let (l, w) = ((u1 - u0).max(v1 - v0), (u1 - u0).min(v1 - v0));
        l <= length && w <= width
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::tests::context;
    use crate::features::registry::idx;
    use crate::model::PointCloud;
    use crate::rules::RuleSet;

    /// Points on a 2 cm grid over rectangles `(x0, y0, x1, y1)`, as paint returns.
    fn cloud_of(rects: &[(f64, f64, f64, f64)]) -> PointCloud {
        let mut c = PointCloud::with_origin([0.0; 3]);
        for &(x0, y0, x1, y1) in rects {
            let (nx, ny) = (((x1 - x0) / 0.02).round() as usize, ((y1 - y0) / 0.02).round() as usize);
            for i in 0..=nx {
                for j in 0..=ny {
                    c.push_world([x0 + i as f64 * 0.02, y0 + j as f64 * 0.02, 0.0], 100, None, 2);
                }
            }
        }
        c
    }

    /// A text class that groups (as tw-motc's) or not (as it-cds's), and a bar class that
    /// takes long thin pieces first.
    fn rules(group: bool) -> RuleSet {
        let g = if group { "group within 0.35 m max 2.7 m x 1.7 m" } else { "" };
        RuleSet::compile_str(
            "t.rules",
            &format!(
                "standard \"T\"\nclass stop_line {{ when length > 3 m and aspect > 8 }}\n\
                 class text {{ when length in 0.3 m .. 3 m and width >= 0.2 m\n  {g}\n}}\n"
            ),
        )
        .unwrap()
    }

    /// One piece per rectangle, each a cluster of its own, classified.
    fn pieces_of(ctx: &PieceContext<'_>, rects: &[(f64, f64, f64, f64)], rules: &RuleSet) -> Vec<Piece> {
        let mut start = 0u32;
        let mut out = Vec::new();
        for (k, &(x0, y0, x1, y1)) in rects.iter().enumerate() {
            let n = ((((x1 - x0) / 0.02).round() as u32) + 1) * ((((y1 - y0) / 0.02).round() as u32) + 1);
            out.push(piece(ctx, k as u32, (start..start + n).collect()));
            start += n;
        }
        context::fill_neighbour_features(&mut out);
        super::super::classify_pieces(&mut out, rules);
        out
    }

    /// Three strokes of one glyph (0.5-1.1 m long, 0.4-0.6 m wide, 0.1-0.3 m apart, as the
    /// Karlsruhe 停), placed at `x`.
    fn glyph(x: f64, y: f64) -> Vec<(f64, f64, f64, f64)> {
        vec![(x, y, x + 0.5, y + 1.1), (x + 0.7, y + 0.1, x + 1.1, y + 0.9), (x + 1.3, y, x + 1.8, y + 0.6)]
    }

    #[test]
    fn three_strokes_of_a_glyph_become_one_text_and_two_glyphs_3_m_apart_stay_two() {
        // Two glyphs side by side in two lanes, 3 m apart.
        let rects: Vec<_> = glyph(0.0, 0.0).into_iter().chain(glyph(0.0, 3.0)).collect();
        let c = cloud_of(&rects);
        let ctx = context(&c);
        let r = rules(true);
        let text = r.class_index("text").unwrap();
        let mut pieces = pieces_of(&ctx, &rects, &r);
        assert_eq!(pieces.iter().filter(|p| p.decision.is_some_and(|d| d.0 == text)).count(), 6);
        assert_eq!(group_parts(&ctx, &mut pieces, &r), 2);
        assert_eq!(pieces.len(), 2);
        for (p, y0) in pieces.iter().zip([0.0, 3.0]) {
            assert_eq!(p.decision.map(|d| d.0), Some(text));
            // The union's features: the glyph's box (1.8 m x 1.1 m; the features' box follows
            // the points' principal axis, a little askew on a glyph), from all its points.
            let (l, w) = (p.features.get(idx::LENGTH), p.features.get(idx::WIDTH));
            assert!((1.75..2.1).contains(&l) && (1.05..1.4).contains(&w), "{l} x {w}");
            assert!((p.shape.centroid[1] - y0 - 0.5).abs() < 0.2, "{:?}", p.shape.centroid);
            assert_eq!(p.members.len(), p.members.iter().collect::<std::collections::BTreeSet<_>>().len());
        }
        assert_eq!(pieces.iter().map(|p| p.members.len()).sum::<usize>(), c.len());
        // Deterministic: the same input gives the same pieces in the same order.
        let mut again = pieces_of(&ctx, &rects, &r);
        group_parts(&ctx, &mut again, &r);
        let key = |v: &[Piece]| v.iter().map(|p| (p.cluster, p.members.clone())).collect::<Vec<_>>();
        assert_eq!(key(&pieces), key(&again));
    }

    #[test]
    fn without_a_group_clause_the_strokes_stay_apart() {
        let rects = glyph(0.0, 0.0);
        let c = cloud_of(&rects);
        let ctx = context(&c);
        let r = rules(false);
        let mut pieces = pieces_of(&ctx, &rects, &r);
        assert_eq!(group_parts(&ctx, &mut pieces, &r), 0);
        assert_eq!(pieces.len(), 3);
    }

    #[test]
    fn a_group_never_grows_past_its_box() {
        // Five strokes in a row along x, 0.2 m apart: 0.5 m each, 3.3 m in all; the box takes
        // at most 2.7 m, so the row is cut into groups that fit.
        let rects: Vec<_> = (0..5).map(|k| (k as f64 * 0.7, 0.0, k as f64 * 0.7 + 0.5, 1.0)).collect();
        let c = cloud_of(&rects);
        let ctx = context(&c);
        let r = rules(true);
        let mut pieces = pieces_of(&ctx, &rects, &r);
        group_parts(&ctx, &mut pieces, &r);
        assert_eq!(pieces.len(), 2, "a group of four strokes (2.6 m) and the fifth alone");
        for p in &pieces {
            assert!(p.features.get(idx::LENGTH) <= 2.7 + 0.05, "{}", p.features.get(idx::LENGTH));
        }
    }

    #[test]
    fn a_union_the_rules_read_as_another_class_is_not_kept() {
        // Two strokes end to end, 0.2 m apart: their union is a 4.2 m thin bar, which the rules
        // read as a stop line, not text; the box allows it (max 4.5 m), the re-check does not.
        let r = RuleSet::compile_str(
            "t.rules",
            "standard \"T\"\nclass stop_line { when length > 3 m and aspect > 8 }\n\
             class text { when length in 0.3 m .. 3 m and width >= 0.2 m\n  group within 0.35 m max 4.5 m x 1 m\n}\n",
        )
        .unwrap();
        let rects = vec![(0.0, 0.0, 2.0, 0.3), (2.2, 0.0, 4.2, 0.3)];
        let c = cloud_of(&rects);
        let ctx = context(&c);
        let mut pieces = pieces_of(&ctx, &rects, &r);
        assert_eq!(pieces.iter().filter(|p| p.decision.is_some()).count(), 2);
        assert_eq!(group_parts(&ctx, &mut pieces, &r), 0);
        assert_eq!(pieces.len(), 2);
    }

    #[test]
    fn footprint_distance_and_box_fit() {
        let sq = |x: f64, y: f64| [[x, y], [x + 1.0, y], [x + 1.0, y + 1.0], [x, y + 1.0]];
        assert_eq!(box_distance(&sq(0.0, 0.0), &sq(0.5, 0.5)), 0.0);
        assert!((box_distance(&sq(0.0, 0.0), &sq(1.3, 0.0)) - 0.3).abs() < 1e-12);
        assert!((box_distance(&sq(0.0, 0.0), &sq(1.3, 1.4)) - 0.5).abs() < 1e-12);
        let hull = convex_hull([sq(0.0, 0.0), sq(1.5, 0.0)].concat());
        assert_eq!(hull.len(), 4);
        assert!(fits(&hull, 2.5, 1.0));
        assert!(!fits(&hull, 2.4, 1.0));
        // A rotated box fits in its own orientation.
        let (c, s) = (0.6f64, 0.8f64);
        let rot: Vec<[f64; 2]> = hull.iter().map(|p| [p[0] * c - p[1] * s, p[0] * s + p[1] * c]).collect();
        assert!(fits(&convex_hull(rot), 2.5 + 1e-9, 1.0 + 1e-9));
    }
}
