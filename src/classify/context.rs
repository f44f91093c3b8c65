//! Neighbourhood features: what a piece's neighbours say about it, computed after every piece's
//! own features and before classification, so rules may use them in class predicates. A ladder
//! crosswalk's bar and a stop line have the same size and fill; what tells them apart is that
//! the bar stands in a row of parallel bars and the stop line stands alone.
use super::Piece;
use crate::features::registry::idx;
use crate::util::union_find_root;

/// Pieces wider than this are not bars (arrows, glyphs, merged areas).
const BAR_WIDTH_MAX: f64 = 1.0;
/// Bars are elongated: L/W at least this.
const BAR_ASPECT_MIN: f64 = 2.5;
/// Two bars of one row are parallel within this angle (degrees).
const PARALLEL_DEG: f64 = 12.0;
/// Clear gap between two side-by-side bars (normal separation minus half their widths), m:
/// above touching (one bar cut in two) and below a missed bar or two.
const GAP_MIN: f64 = 0.1;
const GAP_MAX: f64 = 2.0;
/// Side by side: their extents along the common axis overlap by at least this share of the
/// shorter bar, and their lengths (and widths: a lane line's dash beside an arrow is no row)
/// differ by at most a factor of two.
const OVERLAP_MIN: f64 = 0.5;
const LENGTH_RATIO_MAX: f64 = 2.0;

/// Plan-view description of a bar-like piece.
#[derive(Clone, Copy)]
struct Bar {
    centre: [f64; 2],
    axis: [f64; 2],
    length: f64,
    width: f64,
    heading: f64,
}

fn bar(p: &Piece) -> Option<Bar> {
    let f = &p.features;
    let (length, width) = (f.get(idx::LENGTH), f.get(idx::WIDTH));
    (width <= BAR_WIDTH_MAX && f.get(idx::ASPECT) >= BAR_ASPECT_MIN).then_some(Bar {
        centre: [p.shape.centroid[0], p.shape.centroid[1]],
        axis: p.shape.axis,
        length,
        width,
        heading: f.get(idx::HEADING),
    })
}

fn side_by_side(a: &Bar, b: &Bar) -> bool {
    let dh = (a.heading - b.heading).rem_euclid(180.0);
    if dh.min(180.0 - dh) > PARALLEL_DEG {
        return false;
    }
    let (long, short) = if a.length >= b.length { (a.length, b.length) } else { (b.length, a.length) };
    if long > LENGTH_RATIO_MAX * short || a.width.max(b.width) > LENGTH_RATIO_MAX * a.width.min(b.width) {
        return false;
    }
    let d = [b.centre[0] - a.centre[0], b.centre[1] - a.centre[1]];
    let along = d[0] * a.axis[0] + d[1] * a.axis[1];
    let across = (d[1] * a.axis[0] - d[0] * a.axis[1]).abs();
    let overlap = (a.length + b.length) / 2.0 - along.abs();
    let gap = across - (a.width + b.width) / 2.0;
    overlap >= OVERLAP_MIN * short && (GAP_MIN..=GAP_MAX).contains(&gap)
}

/// Sets the neighbourhood features of every piece (`ladder_bars`, then `crossing_gap`, which
/// reads it) from one list of the bar-like pieces. `in_crossing` depends on the pieces' classes
/// and is unknown (NaN) until [`fill_crossing_slots`] sets it.
pub fn fill_neighbour_features(pieces: &mut [Piece]) {
    let bars: Vec<(usize, Bar)> = pieces.iter().enumerate().filter_map(|(i, p)| bar(p).map(|b| (i, b))).collect();
    let plain: Vec<Bar> = bars.iter().map(|(_, b)| *b).collect();
    let sizes = sizes_of(&ladder_roots(&plain));
    let gaps = crossing_gaps(&plain, &sizes);
    for p in pieces.iter_mut() {
        p.features.set(idx::LADDER_BARS, 1.0);
        p.features.set(idx::CROSSING_GAP, f64::NAN);
        p.features.set(idx::IN_CROSSING, f64::NAN);
    }
    for (k, (i, _)) in bars.iter().enumerate() {
        pieces[*i].features.set(idx::LADDER_BARS, sizes[k]);
        pieces[*i].features.set(idx::CROSSING_GAP, gaps[k]);
    }
}

/// Sets `in_crossing` of every piece from the rows of the bars that `is_crossing` (a piece
/// classified as a crosswalk stripe) says are a crossing's stripes. Returns whether any value
/// changed (NaN to a number counts), i.e. whether classifying again may give other classes.
pub fn fill_crossing_slots(pieces: &mut [Piece], is_crossing: &dyn Fn(&Piece) -> bool) -> bool {
    let stripes: Vec<Bar> = pieces.iter().filter(|p| is_crossing(p)).filter_map(bar).collect();
    let rows = crossing_rows(&stripes, &ladder_roots(&stripes));
    let mut changed = false;
    for p in pieces.iter_mut() {
        let slot = slot_in_rows(&rows, p);
        let old = p.features.get(idx::IN_CROSSING);
        changed |= old != slot; // NaN != anything
        p.features.set(idx::IN_CROSSING, slot);
    }
    changed
}

/// Sets the neighbourhood features of `joined`, a piece that would replace the pieces `replaced`
/// of `pieces`, as [`fill_neighbour_features`] and [`fill_crossing_slots`] (with `is_crossing`,
/// over the other pieces' classes) would set them on the set after the replacement.
pub fn fill_replacement_features(
    pieces: &[Piece],
    replaced: &[usize],
    joined: &mut Piece,
    is_crossing: &dyn Fn(&Piece) -> bool,
) {
    let others = || pieces.iter().enumerate().filter(|(i, _)| !replaced.contains(i)).map(|(_, p)| p);
    let stripes: Vec<Bar> = others().filter(|p| is_crossing(p)).filter_map(bar).collect();
    joined.features.set(idx::IN_CROSSING, slot_in_rows(&crossing_rows(&stripes, &ladder_roots(&stripes)), joined));
    joined.features.set(idx::LADDER_BARS, 1.0);
    joined.features.set(idx::CROSSING_GAP, f64::NAN);
    let Some(own) = bar(joined) else {
        return; // no bar: the defaults hold whatever its neighbours
    };
    let mut plain: Vec<Bar> = others().filter_map(bar).collect();
    plain.push(own);
    let sizes = sizes_of(&ladder_roots(&plain));
    let gaps = crossing_gaps(&plain, &sizes);
    joined.features.set(idx::LADDER_BARS, sizes[plain.len() - 1]);
    joined.features.set(idx::CROSSING_GAP, gaps[plain.len() - 1]);
}

/// A row of two or more side-by-side bars (a crossing's stripes) as stripe slots: positions
/// across the row one period apart, over the bars' common extent along them.
struct Row {
    origin: [f64; 2],
    /// Along the bars, and across the row.
    u: [f64; 2],
    v: [f64; 2],
    /// Across-row position of the first bar's centre, the period (the median step, a step over
    /// a missing stripe counted as two), and the last slot's index.
    first: f64,
    period: f64,
    last_slot: i64,
    /// Per bar: its slot and its extent along the bars (from `origin`).
    bars: Vec<(i64, f64, f64)>,
    bar_width: f64,
    size: f64,
}

/// Share of a period a piece's centre may lie off a stripe position.
const SLOT_TOLERANCE: f64 = 0.25;
/// A piece in a slot is at most this many times the row's bar width across the row.
const SLOT_WIDTH_RATIO: f64 = 1.5;
/// Margin of the row's extent along its bars (m): a fragment's box reaches past the
/// bars' ends by its points' scatter.
const SLOT_ALONG_MARGIN: f64 = 0.25;

fn crossing_rows(bars: &[Bar], roots: &[usize]) -> Vec<Row> {
    let mut by_root: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (i, r) in roots.iter().enumerate() {
        by_root.entry(*r).or_default().push(i);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
    };
    let mut rows = Vec::new();
    for members in by_root.into_values().filter(|m| m.len() >= 2) {
        // The longest bar's axis (ties by index) orients the row.
        let lead = *members
            .iter()
            .max_by(|a, b| bars[**a].length.total_cmp(&bars[**b].length).then(b.cmp(a)))
            .expect("a row has members");
        let (origin, u) = (bars[lead].centre, bars[lead].axis);
        let v = [-u[1], u[0]];
        let at = |c: [f64; 2], w: [f64; 2]| (c[0] - origin[0]) * w[0] + (c[1] - origin[1]) * w[1];
        let mut across: Vec<f64> = members.iter().map(|&i| at(bars[i].centre, v)).collect();
        across.sort_by(f64::total_cmp);
        // A missing stripe doubles a step: each step counts as the whole number of shortest
        // steps nearest to it (side-by-side bars stand a bar and a gap apart, never closer).
        let shortest = across.windows(2).map(|w| w[1] - w[0]).fold(f64::MAX, f64::min);
        let mut steps: Vec<f64> =
            across.windows(2).map(|w| (w[1] - w[0]) / ((w[1] - w[0]) / shortest).round().max(1.0)).collect();
        let period = median(&mut steps);
        if period <= 0.0 {
            continue;
        }
        let first = across[0];
        let last_slot = ((across[across.len() - 1] - first) / period).round() as i64;
        let slots: Vec<(i64, f64, f64)> = members
            .iter()
            .map(|&i| {
                let a = at(bars[i].centre, u);
                let k = ((at(bars[i].centre, v) - first) / period).round() as i64;
                (k, a - bars[i].length / 2.0, a + bars[i].length / 2.0)
            })
            .collect();
        let mut widths: Vec<f64> = members.iter().map(|&i| bars[i].width).collect();
        rows.push(Row {
            origin,
            u,
            v,
            first,
            period,
            last_slot,
            bars: slots,
            bar_width: median(&mut widths),
            size: members.len() as f64,
        });
    }
    rows
}

/// The size of the largest row in one of whose stripe slots `p` lies (see `in_crossing`), 0 in none.
fn slot_in_rows(rows: &[Row], p: &Piece) -> f64 {
    let (c, a, e) = (p.shape.centroid, p.shape.axis, p.shape.extent);
    // The piece's box corners, from its axis and extents.
    let corners: Vec<[f64; 2]> = [(e[0], e[2]), (e[1], e[2]), (e[1], e[3]), (e[0], e[3])]
        .iter()
        .map(|&(s, t)| [c[0] + s * a[0] - t * a[1], c[1] + s * a[1] + t * a[0]])
        .collect();
    let mut best = 0.0f64;
    for r in rows {
        let at = |q: [f64; 2], w: [f64; 2]| (q[0] - r.origin[0]) * w[0] + (q[1] - r.origin[1]) * w[1];
        let span = |w: [f64; 2]| {
            corners.iter().fold((f64::MAX, f64::MIN), |(lo, hi), q| (lo.min(at(*q, w)), hi.max(at(*q, w))))
        };
        let s = at([c[0], c[1]], r.v) - r.first;
        let k = (s / r.period).round();
        if (s - k * r.period).abs() > SLOT_TOLERANCE * r.period || k < -1.0 || k > (r.last_slot + 1) as f64 {
            continue;
        }
        // Across the row: a piece parallel to the stripes (within the rows' angle) is as wide
        // as its own box; its box's projection would add its length times the small angle.
        let parallel = (a[0] * r.u[1] - a[1] * r.u[0]).abs() <= PARALLEL_DEG.to_radians().sin();
        let across = if parallel {
            e[3] - e[2]
        } else {
            let (v0, v1) = span(r.v);
            v1 - v0
        };
        // Along the bars: within the extent of the slot's own bar and its neighbours (a skewed
        // crossing's stripes end progressively farther along).
        let k = k as i64;
        let along = r
            .bars
            .iter()
            .filter(|b| (b.0 - k).abs() <= 1)
            .fold((f64::MAX, f64::MIN), |(lo, hi), b| (lo.min(b.1), hi.max(b.2)));
        let (u0, u1) = span(r.u);
        if across <= SLOT_WIDTH_RATIO * r.bar_width
            && u0 >= along.0 - SLOT_ALONG_MARGIN
            && u1 <= along.1 + SLOT_ALONG_MARGIN
        {
            best = best.max(r.size);
        }
    }
    best
}

fn sizes_of(roots: &[usize]) -> Vec<f64> {
    let mut size = vec![0usize; roots.len()];
    for r in roots {
        size[*r] += 1;
    }
    roots.iter().map(|r| size[*r] as f64).collect()
}

/// The row (union-find root) of every bar: rows of side-by-side parallel bars, joined
/// transitively; `ladder_bars` is its row's size, 1 for a bar alone (and, in the features, for
/// a piece that is no bar). Deterministic: depends only on the bars' geometry, not on their
/// order.
fn ladder_roots(bars: &[Bar]) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..bars.len()).collect();
    let mut by_x: Vec<usize> = (0..bars.len()).collect();
    by_x.sort_by(|a, b| bars[*a].centre[0].total_cmp(&bars[*b].centre[0]).then(a.cmp(b)));
    let reach = |b: &Bar| b.length + b.width + GAP_MAX;
    for (k, &i) in by_x.iter().enumerate() {
        let a = bars[i];
        for &j in &by_x[k + 1..] {
            let b = bars[j];
            if b.centre[0] - a.centre[0] > reach(&a).max(reach(&b)) {
                break;
            }
            if side_by_side(&a, &b) || side_by_side(&b, &a) {
                let (ri, rj) = (union_find_root(&mut parent, i), union_find_root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    (0..bars.len()).map(|i| union_find_root(&mut parent, i)).collect()
}

/// Bars at right angles: headings 90° apart within this (degrees).
const PERPENDICULAR_DEG: f64 = 12.0;
/// Largest clear gap searched for `crossing_gap` (m): beyond Art. 170's 3 m, with room for an
/// enlarged setback.
const CROSSING_GAP_MAX: f64 = 6.0;

/// The `crossing_gap` of every bar: the clear gap from it to the nearest end of a crossing's
/// bar (a bar in a row of at least two, by `ladder`, the sizes of the bars' [`ladder_roots`]) that stands at
/// right angles to it and beside it along its length — the setback of a stop line from the
/// crosswalk it serves (Art. 170: 1-3 m). NaN when no such bar ends within
/// `CROSSING_GAP_MAX` (pieces that are no bar get NaN too).
fn crossing_gaps(bars: &[Bar], ladder: &[f64]) -> Vec<f64> {
    let row_bars: Vec<Bar> = bars.iter().zip(ladder).filter(|(_, l)| **l >= 2.0).map(|(b, _)| *b).collect();
    bars.iter()
        .map(|a| {
            let mut best = f64::NAN;
            for b in &row_bars {
                let dh = (a.heading - b.heading).rem_euclid(180.0);
                if (dh - 90.0).abs() > PERPENDICULAR_DEG {
                    continue;
                }
                let d = [b.centre[0] - a.centre[0], b.centre[1] - a.centre[1]];
                let along = d[0] * a.axis[0] + d[1] * a.axis[1];
                if along.abs() > (a.length + b.width) / 2.0 {
                    continue;
                }
                let across = (d[1] * a.axis[0] - d[0] * a.axis[1]).abs();
                let gap = across - b.length / 2.0 - a.width / 2.0;
                if gap >= 0.0 && gap <= CROSSING_GAP_MAX && !(gap >= best) {
                    best = gap;
                }
            }
            best
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureVector;
    use crate::features::compute::Shape;

    /// A bar piece centred at (x, y) whose long axis points along `heading` (deg from north).
    fn bar_piece(x: f64, y: f64, length: f64, width: f64, heading: f64) -> Piece {
        let mut features = FeatureVector::default();
        features.set(idx::LENGTH, length);
        features.set(idx::WIDTH, width);
        features.set(idx::ASPECT, length / width);
        features.set(idx::HEADING, heading);
        let a = (90.0 - heading).to_radians();
        let shape = Shape {
            centroid: [x, y, 0.0],
            axis: [a.cos(), a.sin()],
            extent: [-length / 2.0, length / 2.0, -width / 2.0, width / 2.0],
            corners: [[0.0; 2]; 4],
            station: (f64::NAN, f64::NAN),
            offset: f64::NAN,
            stripe_split: None,
            split_by_offset: false,
        };
        Piece { cluster: 0, features, shape, members: vec![0], decision: None }
    }

    #[test]
    fn a_fragment_of_a_worn_stripe_lies_in_its_slot_of_the_row() {
        // A zebra of stripes 4 m long and 0.5 m wide running north, one every metre (x = 0..5),
        // the one at x = 2 worn to a 0.8 m x 0.4 m fragment and the one at x = 5 (beyond the
        // last stripe seen) to a 1.2 m fragment. The stripes are classified (decision 0).
        let mut pieces: Vec<Piece> = [0.0, 1.0, 3.0, 4.0].iter().map(|&x| bar_piece(x, 0.0, 4.0, 0.5, 0.0)).collect();
        pieces.push(bar_piece(2.05, 0.9, 0.8, 0.4, 0.0)); // 4: in slot 2
        pieces.push(bar_piece(5.0, -1.0, 1.2, 0.45, 0.0)); // 5: one slot past the end
        pieces.push(bar_piece(2.5, 0.0, 0.6, 0.3, 30.0)); // 6: in the gap between two slots
        pieces.push(bar_piece(1.0, 3.0, 0.8, 0.4, 0.0)); // 7: in a slot, beyond the stripes' ends
        pieces.push(bar_piece(7.0, 0.0, 0.8, 0.4, 0.0)); // 8: three slots past the end
        pieces.push(bar_piece(2.0, 0.0, 1.0, 1.2, 0.0)); // 9: in slot 2, but wider than a stripe
        for p in &mut pieces[..4] {
            p.decision = Some((0, 0.9));
        }
        let stripe = |p: &Piece| p.decision.is_some();
        fill_neighbour_features(&mut pieces);
        assert!(pieces.iter().all(|p| p.features.get(idx::IN_CROSSING).is_nan()), "unknown before classification");
        assert!(fill_crossing_slots(&mut pieces, &stripe));
        let slot: Vec<f64> = pieces.iter().map(|p| p.features.get(idx::IN_CROSSING)).collect();
        assert_eq!(slot, [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(!fill_crossing_slots(&mut pieces, &stripe), "nothing changed");
        // A piece replacing others is placed against the rest of the row.
        let mut joined = bar_piece(2.0, -0.5, 1.5, 0.45, 0.0);
        fill_replacement_features(&pieces, &[4], &mut joined, &stripe);
        assert_eq!(joined.features.get(idx::IN_CROSSING), 4.0);
        // The same row of bars unclassified (letters of a word side by side, STOP) is no
        // crossing: only stripes the rules called crosswalk lines make slots.
        for p in &mut pieces {
            p.decision = None;
        }
        fill_crossing_slots(&mut pieces, &stripe);
        assert!(pieces.iter().all(|p| p.features.get(idx::IN_CROSSING) == 0.0));
    }

    #[test]
    fn a_stop_line_before_a_crossing_knows_its_setback() {
        // A row of five 3 m bars running north (x = 0..4 m, y = -1.5..1.5), and a 4 m stop line
        // running east 2 m clear of their south ends (centre line y = -3.7, 0.4 m wide).
        let mut pieces: Vec<Piece> = (0..5).map(|k| bar_piece(k as f64, 0.0, 3.0, 0.4, 0.0)).collect();
        pieces.push(bar_piece(2.0, -3.7, 4.0, 0.4, 90.0));
        // A lane line parallel to the bars, beside the row: no crossing at right angles to it.
        pieces.push(bar_piece(8.0, 0.0, 4.0, 0.12, 0.0));
        fill_neighbour_features(&mut pieces);
        let gap = pieces[5].features.get(idx::CROSSING_GAP);
        assert!((gap - 2.0).abs() < 1e-9, "setback {gap}");
        assert!(pieces[6].features.get(idx::CROSSING_GAP).is_nan());
        // Moved 10 m east, the stop line has no crossing beside it along its length.
        let mut far: Vec<Piece> = (0..5).map(|k| bar_piece(k as f64, 0.0, 3.0, 0.4, 0.0)).collect();
        far.push(bar_piece(12.0, -3.7, 4.0, 0.4, 90.0));
        fill_neighbour_features(&mut far);
        assert!(far[5].features.get(idx::CROSSING_GAP).is_nan());
    }

    fn ladder(pieces: &mut [Piece]) -> Vec<f64> {
        fill_neighbour_features(pieces);
        pieces.iter().map(|p| p.features.get(idx::LADDER_BARS)).collect()
    }

    #[test]
    fn a_row_of_bars_is_one_ladder_whatever_its_heading() {
        // Five 3 m x 0.4 m bars running north, 1.0 m apart east-west (Art. 185 gaps 0.6 m),
        // then the same row turned by 37°.
        for heading in [0.0, 37.0] {
            let a = (90.0 - heading as f64).to_radians();
            let normal = [a.sin(), -a.cos()];
            let mut row: Vec<Piece> =
                (0..5).map(|k| bar_piece(normal[0] * k as f64, normal[1] * k as f64, 3.0, 0.4, heading)).collect();
            assert_eq!(ladder(&mut row), vec![5.0; 5], "heading {heading}");
        }
    }

    #[test]
    fn lone_collinear_and_unlike_pieces_stay_alone() {
        let mut pieces = vec![
            bar_piece(0.0, 0.0, 7.0, 0.4, 90.0),  // a stop line
            bar_piece(0.0, 5.0, 3.0, 0.4, 0.0),   // a bar at right angles, 5 m away
            bar_piece(0.0, 20.0, 4.0, 0.12, 0.0), // two dashes of one lane line, end to end
            bar_piece(0.0, 30.0, 4.0, 0.12, 0.0),
            bar_piece(10.0, 0.0, 2.0, 1.5, 0.0), // no bar (L/W < 2.5)
            bar_piece(11.0, 0.0, 2.0, 1.5, 0.0),
            bar_piece(20.0, 0.0, 6.0, 0.4, 0.0), // side by side, but 6 m vs 2 m long
            bar_piece(21.0, 0.0, 2.0, 0.4, 0.0),
        ];
        assert_eq!(ladder(&mut pieces), vec![1.0; 8]);
        // Touching halves of one bar (no clear gap) are no row either.
        let mut halves = vec![bar_piece(0.0, 0.0, 3.0, 0.4, 0.0), bar_piece(0.45, 0.0, 3.0, 0.4, 0.0)];
        assert_eq!(ladder(&mut halves), vec![1.0, 1.0]);
        // ... but with a 0.6 m gap they are a row of two.
        let mut pair = vec![bar_piece(0.0, 0.0, 3.0, 0.4, 0.0), bar_piece(1.0, 0.0, 3.0, 0.4, 0.0)];
        assert_eq!(ladder(&mut pair), vec![2.0, 2.0]);
    }
}
