//! Repairs pieces that clustering cut apart or glued together, where the rules can judge the
//! result. A scan gap, worn paint or a thin neck can cut an arrow's shaft from its head;
//! clustering then gives two pieces and neither alone matches a rule (the shaft is a bar too
//! short for a line, the head a blob too short for an arrow): two unclassified pieces that
//! nearly touch, and whose union the rule program reads as an arrow, become one piece. The
//! other way round, a lane line whose end touches an arrow's head makes one piece too long for
//! any rule: the straight band of points along the track at one offset is peeled off when the
//! rules then read it as a lane line and the rest as some marking. The rules, not Rust, still
//! decide what everything is: the repairs only offer them the parts.
use super::{ClassMeta, Piece, PieceContext, RuleEngine, context, piece};
use crate::features::registry::idx;
use crate::model::MarkingClass;

/// Largest clear gap between the points of two pieces of one arrow (m): the neck of a turn
/// arrow or a scan gap, as wide as the reach by which a broken-off fragment still belongs to
/// its arrow (`ARROW_FRAGMENT_REACH`).
pub const REJOIN_REACH: f64 = 0.5;

/// Pieces with fewer points are left alone: too few to be half of an arrow, and every stray
/// speck near a mark would otherwise be offered to the rules.
const MIN_PART_POINTS: usize = 5;

/// Joins pairs of unclassified neighbouring pieces whose union the rules classify as an arrow
/// (closest pairs first, each piece in one join at most). When anything was joined, the
/// neighbourhood features of every piece are refreshed and all pieces are classified again, so
/// the result is what classifying the joined set gives. Returns the number of joins.
pub fn rejoin_broken_arrows(ctx: &PieceContext<'_>, pieces: &mut Vec<Piece>, rules: &dyn RuleEngine) -> usize {
    let metas: Vec<ClassMeta> = (0..rules.class_count()).map(|c| rules.class_meta(c)).collect();
    let open: Vec<usize> = (0..pieces.len())
        .filter(|&i| {
            let p = &pieces[i];
            p.decision.is_none() && p.members.len() >= MIN_PART_POINTS && p.features.get(idx::SPARSE_LINE) != 1.0
        })
        .collect();
    let mut pairs = near_pairs(ctx, pieces, &open);
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut used = vec![false; pieces.len()];
    let mut joins: Vec<(usize, usize, Piece)> = Vec::new();
    for (_, a, b) in pairs {
        if used[a] || used[b] {
            continue;
        }
        let mut members = [pieces[a].members.as_slice(), pieces[b].members.as_slice()].concat();
        members.sort_unstable();
        let mut joined = piece(ctx, pieces[a].cluster.min(pieces[b].cluster), members);
        context::fill_replacement_features(pieces, &[a, b], &mut joined, &super::is_crossing(&metas));
        let is_arrow = rules.decide(&joined.features).is_some_and(|(c, _)| metas[c].output == MarkingClass::Arrow);
        if is_arrow {
            used[a] = true;
            used[b] = true;
            joins.push((a, b, joined));
        }
    }
    if joins.is_empty() {
        return 0;
    }
    let n = joins.len();
    // The union takes the first part's place; the second part goes.
    let mut second = vec![false; pieces.len()];
    for (a, b, joined) in joins {
        pieces[a] = joined;
        second[b] = true;
    }
    super::drop_and_reclassify(pieces, &second, rules);
    n
}

/// Width of the band of offsets a peeled line occupies (m): a 15 cm edge line with a voxel of
/// spread on each side.
const PEEL_BAND: f64 = 0.25;
/// Offset histogram bin for finding that band (m).
const PEEL_BIN: f64 = 0.05;
/// A peeled line spans at least this along the track (m), and holds this many points.
const PEEL_MIN_SPAN: f64 = 2.0;
const PEEL_MIN_POINTS: usize = 15;
/// Pieces shorter than this are not split into a line and a marking: no room for both (m).
const PEEL_MIN_LENGTH: f64 = 4.0;
/// A line holding at least this share of the piece's points is peeled whatever the rest is
/// (and from pieces down to `PEEL_MIN_SPAN` long): the piece was the line with a remnant on it
/// (a crossing line's fragment, strays), no marking beside a line.
const PEEL_LINE_SHARE: f64 = 0.75;
/// ... on a piece at least this far from the ground off the road (`edge_distance`, m; the rule
/// files' kerb clearance for text and arrows).
const PEEL_KERB_CLEARANCE: f64 = 0.1;

/// Splits, out of every unclassified piece, the densest band of points at one offset from the
/// track (the two densest bands are tried; each first only where it runs on beyond the rest of
/// the piece, then whole), when the rules then read that line as a lane line and the rest as a
/// marking, or the line holds most of the piece (`PEEL_LINE_SHARE`). Then refreshes the neighbourhood features and classifies every
/// piece again. Returns the number of pieces split.
pub fn peel_touching_lines(ctx: &PieceContext<'_>, pieces: &mut Vec<Piece>, rules: &dyn RuleEngine) -> usize {
    use rayon::prelude::*;
    let Some(track) = ctx.track else {
        return 0;
    };
    let metas: Vec<ClassMeta> = (0..rules.class_count()).map(|c| rules.class_meta(c)).collect();
    let output = |p: &Piece| rules.decide(&p.features).map(|(c, _)| metas[c].output);
    let splits: Vec<(usize, Piece, Piece)> = (0..pieces.len())
        .into_par_iter()
        .filter(|&i| {
            let p = &pieces[i];
            p.decision.is_none()
                && p.members.len() >= 2 * PEEL_MIN_POINTS
                && p.features.get(idx::LENGTH) >= PEEL_MIN_SPAN
                && p.features.get(idx::SPARSE_LINE) != 1.0
        })
        .filter_map(|i| {
            let p = &pieces[i];
            let coords: Vec<[f64; 2]> = p
                .members
                .iter()
                .map(|&m| {
                    let c = track.project_cloud_point(&ctx.cloud.xyz[m as usize], ctx.cloud.origin);
                    [c.station, c.offset]
                })
                .collect();
            // Per band, first the line only where it runs beyond the stations of the marking
            // (the points off the band: alongside it, the band's points may be the marking's
            // own), then the whole band (a line along a marking's edge takes its strip).
            let tries = densest_bands(&coords, 2).into_iter().flat_map(|b| [(b, true), (b, false)]);
            for ((lo, hi), beyond_only) in tries {
                let off_band = |k: usize| coords[k][1] < lo || coords[k][1] >= hi;
                let (s0, s1) = (0..coords.len())
                    .filter(|k| off_band(*k))
                    .fold((f64::MAX, f64::MIN), |(a, b), k| (a.min(coords[k][0]), b.max(coords[k][0])));
                let on_line = |k: usize| !off_band(k) && (!beyond_only || coords[k][0] < s0 || coords[k][0] > s1);
                let band: Vec<u32> = (0..coords.len()).filter(|k| on_line(*k)).map(|k| p.members[k]).collect();
                let rest: Vec<u32> = (0..coords.len()).filter(|k| !on_line(*k)).map(|k| p.members[k]).collect();
                let span = {
                    let st = (0..coords.len()).filter(|k| on_line(*k)).map(|k| coords[k][0]);
                    st.clone().fold(f64::MIN, f64::max) - st.fold(f64::MAX, f64::min)
                };
                if band.len() < PEEL_MIN_POINTS || rest.len() < MIN_PART_POINTS || span < PEEL_MIN_SPAN {
                    continue;
                }
                let band_len = band.len();
                let mut line = piece(ctx, p.cluster, band);
                let mut other = piece(ctx, p.cluster, rest);
                context::fill_replacement_features(pieces, &[i], &mut line, &super::is_crossing(&metas));
                context::fill_replacement_features(pieces, &[i], &mut other, &super::is_crossing(&metas));
                // ... but not on a piece reaching onto the ground the kerb left off the road: there
                // a bright band is a kerb lip or a sidewalk's edge as often as a line.
                let mostly_line = band_len as f64 >= PEEL_LINE_SHARE * p.members.len() as f64
                    && !(p.features.get(idx::EDGE_DISTANCE) < PEEL_KERB_CLEARANCE);
                let line_and_marking = p.features.get(idx::LENGTH) >= PEEL_MIN_LENGTH && output(&other).is_some();
                if output(&line) == Some(MarkingClass::LaneLine) && (mostly_line || line_and_marking) {
                    return Some((i, line, other));
                }
            }
            None
        })
        .collect();
    if splits.is_empty() {
        return 0;
    }
    let n = splits.len();
    for (i, line, other) in splits {
        pieces[i] = other;
        pieces.push(line);
    }
    super::reclassify(pieces, rules);
    n
}

/// Up to `count` disjoint offset bands `[lo, hi)` of width `PEEL_BAND` holding the most points
/// of `coords` (`[station, offset]`), densest first.
fn densest_bands(coords: &[[f64; 2]], count: usize) -> Vec<(f64, f64)> {
    let lo = coords.iter().map(|c| c[1]).fold(f64::MAX, f64::min);
    let bins = ((coords.iter().map(|c| c[1]).fold(f64::MIN, f64::max) - lo) / PEEL_BIN) as usize + 1;
    let mut hist = vec![0usize; bins];
    for c in coords {
        hist[(((c[1] - lo) / PEEL_BIN) as usize).min(bins - 1)] += 1;
    }
    let width = ((PEEL_BAND / PEEL_BIN).round() as usize).max(1);
    let mut taken = vec![false; bins];
    let mut out = Vec::new();
    for _ in 0..count {
        let best = (0..bins.saturating_sub(width - 1))
            .filter(|&b| !taken[b..b + width].iter().any(|t| *t))
            .max_by_key(|&b| (hist[b..b + width].iter().sum::<usize>(), std::cmp::Reverse(b)));
        let Some(b) = best else { break };
        taken[b..b + width].iter_mut().for_each(|t| *t = true);
        out.push((lo + b as f64 * PEEL_BIN, lo + (b + width) as f64 * PEEL_BIN));
    }
    out
}

/// Pairs `(gap, a, b)`, `a < b`, of pieces in `open` whose points come within `REJOIN_REACH`
/// of each other; `gap` is the smallest plan distance between their points (m).
fn near_pairs(ctx: &PieceContext<'_>, pieces: &[Piece], open: &[usize]) -> Vec<(f64, usize, usize)> {
    // Plan bounds of every open piece, from its box corners, swept along x.
    let bounds: Vec<[f64; 4]> = open
        .iter()
        .map(|&i| {
            let c = &pieces[i].shape.corners;
            let xs = c.iter().map(|p| p[0]);
            let ys = c.iter().map(|p| p[1]);
            [
                xs.clone().fold(f64::MAX, f64::min),
                xs.fold(f64::MIN, f64::max),
                ys.clone().fold(f64::MAX, f64::min),
                ys.fold(f64::MIN, f64::max),
            ]
        })
        .collect();
    let mut by_x: Vec<usize> = (0..open.len()).collect();
    by_x.sort_by(|a, b| bounds[*a][0].total_cmp(&bounds[*b][0]).then(a.cmp(b)));
    let mut out = Vec::new();
    for (k, &u) in by_x.iter().enumerate() {
        for &v in &by_x[k + 1..] {
            if bounds[v][0] > bounds[u][1] + REJOIN_REACH {
                break;
            }
            if bounds[v][2] > bounds[u][3] + REJOIN_REACH || bounds[u][2] > bounds[v][3] + REJOIN_REACH {
                continue;
            }
            let (a, b) = (open[u].min(open[v]), open[u].max(open[v]));
            let gap = point_gap(ctx, &pieces[a].members, &pieces[b].members);
            if gap <= REJOIN_REACH {
                out.push((gap, a, b));
            }
        }
    }
    out
}

/// Smallest plan distance between a point of `a` and a point of `b` (m).
fn point_gap(ctx: &PieceContext<'_>, a: &[u32], b: &[u32]) -> f64 {
    let xyz = &ctx.cloud.xyz;
    let mut best = f32::INFINITY;
    for &i in a {
        let p = xyz[i as usize];
        for &j in b {
            let q = xyz[j as usize];
            best = best.min((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2));
        }
    }
    (best as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureVector;
    use crate::model::PointCloud;

    /// Reads a union of shaft and head as an arrow (long, and wide somewhere), nothing else.
    struct ArrowOnly;
    impl RuleEngine for ArrowOnly {
        fn standard(&self) -> String {
            "TEST".into()
        }
        fn class_count(&self) -> usize {
            1
        }
        fn class_meta(&self, _: usize) -> ClassMeta {
            ClassMeta { name: "arrow".into(), output: MarkingClass::Arrow, layer: "arrows".into(), rule_id: "a".into() }
        }
        fn decide(&self, f: &FeatureVector) -> Option<(usize, f64)> {
            (f.get(idx::LENGTH) > 4.0 && f.get(idx::WIDTH) > 0.6).then_some((0, 0.9))
        }
        fn attributes(&self, _: usize, _: &FeatureVector) -> Vec<(String, String)> {
            Vec::new()
        }
    }

    /// A 3.5 x 0.2 m shaft along x from 0, and a 1.2 x 1.0 m head beyond a clear gap `gap`.
    fn shaft_and_head(gap: f64) -> (PointCloud, Vec<u32>, Vec<u32>) {
        let mut c = PointCloud::default();
        let mut push = |x: f64, y: f64| {
            c.xyz.push([x as f32, y as f32, 0.0]);
            c.intensity.push(1000);
            c.classification.push(crate::model::cloud::class::ROAD_SURFACE);
        };
        let (mut shaft, mut head) = (Vec::new(), Vec::new());
        let mut n = 0u32;
        for i in 0..70 {
            for j in 0..4 {
                push(i as f64 * 0.05, j as f64 * 0.05 - 0.075);
                shaft.push(n);
                n += 1;
            }
        }
        let x0 = 3.45 + gap;
        for i in 0..24 {
            for j in 0..20 {
                push(x0 + i as f64 * 0.05, j as f64 * 0.05 - 0.475);
                head.push(n);
                n += 1;
            }
        }
        (c, shaft, head)
    }

    fn rejoined(gap: f64) -> Vec<Piece> {
        let (cloud, shaft, head) = shaft_and_head(gap);
        let ctx = PieceContext {
            cloud: &cloud,
            track: None,
            model: None,
            fill_cell: 0.05,
            line_spacing: f64::NAN,
            sparse_from: u32::MAX,
            edge: None,
            level: None,
            brightness: None,
        };
        let mut pieces = vec![piece(&ctx, 0, shaft), piece(&ctx, 1, head)];
        context::fill_neighbour_features(&mut pieces);
        super::super::classify_pieces(&mut pieces, &ArrowOnly);
        assert!(pieces.iter().all(|p| p.decision.is_none()), "neither part alone is an arrow");
        rejoin_broken_arrows(&ctx, &mut pieces, &ArrowOnly);
        pieces
    }

    /// Lane line: long and thin; marking: short and wide; nothing else (not the glued union).
    struct LineOrBlob;
    impl RuleEngine for LineOrBlob {
        fn standard(&self) -> String {
            "TEST".into()
        }
        fn class_count(&self) -> usize {
            2
        }
        fn class_meta(&self, c: usize) -> ClassMeta {
            let output = if c == 0 { MarkingClass::Arrow } else { MarkingClass::LaneLine };
            ClassMeta { name: format!("{output:?}"), output, layer: "x".into(), rule_id: c.to_string() }
        }
        fn decide(&self, f: &FeatureVector) -> Option<(usize, f64)> {
            let (l, w) = (f.get(idx::LENGTH), f.get(idx::WIDTH));
            if l > 2.0 && w < 0.3 {
                Some((1, 0.9))
            } else if l < 2.0 && w > 0.8 {
                Some((0, 0.9))
            } else {
                None
            }
        }
        fn attributes(&self, _: usize, _: &FeatureVector) -> Vec<(String, String)> {
            Vec::new()
        }
    }

    #[test]
    fn a_line_touching_a_marking_is_peeled_off_along_the_track() {
        // Track along +x. A 1.5 x 1 m blob at y 2-3 and a 15 cm line at y 2.85-3.0 from its edge
        // to x = 6 m: one piece, which no rule takes.
        let mut cloud = PointCloud::default();
        let (mut line, mut all) = (Vec::new(), Vec::new());
        let mut push = |x: f64, y: f64, is_line: bool| {
            let n = cloud.xyz.len() as u32;
            cloud.xyz.push([x as f32, y as f32, 0.0]);
            cloud.intensity.push(1000);
            all.push(n);
            if is_line {
                line.push(n);
            }
        };
        for i in 0..30 {
            for j in 0..21 {
                push(i as f64 * 0.05, 2.0 + j as f64 * 0.05, false);
            }
        }
        for i in 30..120 {
            for j in 0..3 {
                push(i as f64 * 0.05, 2.875 + j as f64 * 0.05, true);
            }
        }
        let traj = crate::model::Trajectory::straight_east([-10.0, 0.0], 10, 5.0);
        let track = crate::model::TrackIndex::new(&traj, [0.0; 3], 30.0);
        let ctx = PieceContext {
            cloud: &cloud,
            track: Some(&track),
            model: None,
            fill_cell: 0.05,
            line_spacing: f64::NAN,
            sparse_from: u32::MAX,
            edge: None,
            level: None,
            brightness: None,
        };
        let mut pieces = vec![piece(&ctx, 0, all)];
        context::fill_neighbour_features(&mut pieces);
        super::super::classify_pieces(&mut pieces, &LineOrBlob);
        assert!(pieces[0].decision.is_none(), "the glued piece matches no rule");
        assert_eq!(peel_touching_lines(&ctx, &mut pieces, &LineOrBlob), 1);
        assert_eq!(pieces.len(), 2);
        let lane = pieces.iter().find(|p| p.decision.map(|d| d.0) == Some(1)).expect("a lane line");
        // The band beyond the blob is the line, exactly.
        assert_eq!(lane.members, line);
        assert!(pieces.iter().any(|p| p.decision.map(|d| d.0) == Some(0)), "the rest is the marking");
        // A classified piece is left alone.
        assert_eq!(peel_touching_lines(&ctx, &mut pieces, &LineOrBlob), 0);
    }

    /// A 3 m x 15 cm line along the track (60 x 3 points) with `remnant` points of a thin line
    /// running off its edge at 60 degrees (a side road's dash touching it): one piece, which no rule
    /// takes.
    fn line_with_remnant(remnant: usize) -> (Vec<Piece>, usize) {
        let mut cloud = PointCloud::default();
        let mut push = |x: f64, y: f64| {
            cloud.xyz.push([x as f32, y as f32, 0.0]);
            cloud.intensity.push(1000);
        };
        for i in 0..60 {
            for j in 0..3 {
                push(i as f64 * 0.05, 2.0 + j as f64 * 0.05);
            }
        }
        for k in 0..remnant {
            let t = k as f64 / remnant as f64 * 0.6;
            push(1.5 + t * 0.5, 2.2 + t * 0.866);
        }
        let traj = crate::model::Trajectory::straight_east([-10.0, 0.0], 10, 5.0);
        let track = crate::model::TrackIndex::new(&traj, [0.0; 3], 30.0);
        let ctx = PieceContext {
            cloud: &cloud,
            track: Some(&track),
            model: None,
            fill_cell: 0.05,
            line_spacing: f64::NAN,
            sparse_from: u32::MAX,
            edge: None,
            level: None,
            brightness: None,
        };
        let mut pieces = vec![piece(&ctx, 0, (0..cloud.xyz.len() as u32).collect())];
        context::fill_neighbour_features(&mut pieces);
        super::super::classify_pieces(&mut pieces, &LineOrBlob);
        assert!(pieces[0].decision.is_none(), "the glued piece matches no rule");
        let n = peel_touching_lines(&ctx, &mut pieces, &LineOrBlob);
        (pieces, n)
    }

    #[test]
    fn a_short_line_with_a_remnant_on_it_is_peeled_and_a_line_beside_as_much_again_is_not() {
        // 180 line points and 20 of the crossing line: the line holds 90 % of the piece.
        let (pieces, n) = line_with_remnant(20);
        assert_eq!(n, 1);
        let lane = pieces.iter().find(|p| p.decision.map(|d| d.0) == Some(1)).expect("a lane line");
        // the line's points (the first 180; those beside the remnant may stay with it: the line is
        // first taken where it runs beyond the rest), and of the crossing line only what lies on
        // the band
        assert!((0..180).filter(|m| lane.members.contains(m)).count() >= 160, "{:?}", lane.members);
        assert!(lane.members.len() < 190, "{}", lane.members.len());
        let rest = pieces.iter().find(|p| p.decision.is_none()).expect("the remnant stays unread");
        assert_eq!(rest.members.len() + lane.members.len(), 200);
        // 180 and 90 (67 %): a 3 m piece is no line with a remnant, nor room for a line and a marking.
        let (pieces, n) = line_with_remnant(90);
        assert_eq!(n, 0);
        assert_eq!(pieces.len(), 1);
    }

    #[test]
    fn an_arrow_cut_at_its_neck_is_one_arrow_again_and_parts_farther_apart_are_not() {
        let near = rejoined(0.3);
        assert_eq!(near.len(), 1);
        assert_eq!(near[0].members.len(), 70 * 4 + 24 * 20);
        assert_eq!(near[0].decision.map(|d| d.0), Some(0));
        let far = rejoined(0.8);
        assert_eq!(far.len(), 2);
        assert!(far.iter().all(|p| p.decision.is_none()));
    }
}
