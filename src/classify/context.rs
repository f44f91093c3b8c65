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
/// reads it) from one list of the bar-like pieces.
pub fn fill_neighbour_features(pieces: &mut [Piece]) {
    let bars: Vec<(usize, Bar)> = pieces.iter().enumerate().filter_map(|(i, p)| bar(p).map(|b| (i, b))).collect();
    let plain: Vec<Bar> = bars.iter().map(|(_, b)| *b).collect();
    let sizes = ladder_sizes(&plain);
    let gaps = crossing_gaps(&plain, &sizes);
    for p in pieces.iter_mut() {
        p.features.set(idx::LADDER_BARS, 1.0);
        p.features.set(idx::CROSSING_GAP, f64::NAN);
    }
    for (k, (i, _)) in bars.iter().enumerate() {
        pieces[*i].features.set(idx::LADDER_BARS, sizes[k]);
        pieces[*i].features.set(idx::CROSSING_GAP, gaps[k]);
    }
}

/// Sets the neighbourhood features of `joined`, a piece that would replace the pieces `replaced`
/// of `pieces`, as [`fill_neighbour_features`] would set them on the set after the replacement.
pub fn fill_replacement_features(pieces: &[Piece], replaced: &[usize], joined: &mut Piece) {
    joined.features.set(idx::LADDER_BARS, 1.0);
    joined.features.set(idx::CROSSING_GAP, f64::NAN);
    let Some(own) = bar(joined) else {
        return; // no bar: the defaults hold whatever its neighbours
    };
    let mut plain: Vec<Bar> =
        pieces.iter().enumerate().filter(|(i, _)| !replaced.contains(i)).filter_map(|(_, p)| bar(p)).collect();
    plain.push(own);
    let sizes = ladder_sizes(&plain);
    let gaps = crossing_gaps(&plain, &sizes);
    joined.features.set(idx::LADDER_BARS, sizes[plain.len() - 1]);
    joined.features.set(idx::CROSSING_GAP, gaps[plain.len() - 1]);
}

/// The `ladder_bars` of every bar: the number of bars in the row of side-by-side parallel bars
/// it belongs to (rows are joined transitively), 1 for a bar alone (and, in the features, for a
/// piece that is no bar). Deterministic: depends only on the bars' geometry, not on their order.
fn ladder_sizes(bars: &[Bar]) -> Vec<f64> {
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
    let mut size = vec![0usize; bars.len()];
    for i in 0..bars.len() {
        let r = union_find_root(&mut parent, i);
        size[r] += 1;
    }
    (0..bars.len()).map(|i| size[union_find_root(&mut parent, i)] as f64).collect()
}

/// Bars at right angles: headings 90° apart within this (degrees).
const PERPENDICULAR_DEG: f64 = 12.0;
/// Largest clear gap searched for `crossing_gap` (m): beyond Art. 170's 3 m, with room for an
/// enlarged setback.
const CROSSING_GAP_MAX: f64 = 6.0;

/// The `crossing_gap` of every bar: the clear gap from it to the nearest end of a crossing's
/// bar (a bar in a row of at least two, by `ladder`, the bars' [`ladder_sizes`]) that stands at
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
