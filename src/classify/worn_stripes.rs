//! Worn crossing stripes: in a row of stripes (a zebra's or a ladder's bars, painted one row
//! period apart) one stripe worn down to a few tens of percent above the asphalt comes back from
//! the intensity split as nothing, though it is still there: an empty slot between two found
//! stripes two periods apart, whose returns, all of them, are brighter than those of the gaps
//! beside it. As the worn-dash search does along a line, the test is over every return of the
//! slot's box against the gaps' (a z-score and a contrast); the rules then read the new piece
//! like any other.

/// A found stripe (or a slot): plan centre, unit long axis, half length and half width (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bar {
    pub centre: [f64; 2],
    pub axis: [f64; 2],
    pub half_length: f64,
    pub half_width: f64,
}

impl Bar {
    fn local(&self, p: [f64; 2]) -> (f64, f64) {
        let d = [p[0] - self.centre[0], p[1] - self.centre[1]];
        (d[0] * self.axis[0] + d[1] * self.axis[1], -d[0] * self.axis[1] + d[1] * self.axis[0])
    }
    /// Whether `p` lies in the box shrunk by `margin` on each side.
    pub fn contains(&self, p: [f64; 2], margin: f64) -> bool {
        let (u, v) = self.local(p);
        u.abs() <= self.half_length - margin && v.abs() <= self.half_width - margin
    }
}

/// Stripes of one row are parallel within this (cos of 12°, as the rows of `ladder_bars`).
const PARALLEL_COS: f64 = 0.978;
/// ... their lengths within this factor ...
const LENGTH_RATIO: f64 = 1.5;
/// ... and overlap along their axis by at least half the shorter.
const OVERLAP: f64 = 0.5;
/// Two stripes stand two periods apart when their spacing is within this share of 2 periods.
const PERIOD_TOLERANCE: f64 = 0.125;
/// The boxes tested leave this much of their edge out (m): the stripes' and gaps' edges blur.
const EDGE_MARGIN: f64 = 0.05;

/// Empty slots: for every two stripes of one row standing two periods apart with no stripe
/// between them (the period: the smaller of the two's spacings to their nearest neighbour in the
/// row), the box midway between them, and the two gap boxes beside it (each half a period from
/// the slot, as wide as the gap between stripes).
pub fn empty_slots(bars: &[Bar]) -> Vec<(Bar, [Bar; 2])> {
    // Per bar, its row neighbours: (index, signed spacing across its axis).
    let neighbours: Vec<Vec<(usize, f64)>> = bars
        .iter()
        .map(|a| {
            bars.iter()
                .enumerate()
                .filter(|(_, b)| *b != a)
                .filter_map(|(j, b)| {
                    let cos = (a.axis[0] * b.axis[0] + a.axis[1] * b.axis[1]).abs();
                    let ratio = a.half_length.max(b.half_length) / a.half_length.min(b.half_length).max(1e-6);
                    let (u, v) = a.local(b.centre);
                    let overlap = a.half_length + b.half_length - u.abs();
                    (cos >= PARALLEL_COS
                        && ratio <= LENGTH_RATIO
                        && overlap >= OVERLAP * 2.0 * a.half_length.min(b.half_length))
                    .then_some((j, v))
                })
                .collect()
        })
        .collect();
    let period = |i: usize| neighbours[i].iter().map(|n| n.1.abs()).fold(f64::INFINITY, f64::min);
    let mut out = Vec::new();
    for (i, a) in bars.iter().enumerate() {
        for &(j, v) in &neighbours[i] {
            if j <= i {
                continue;
            }
            let b = &bars[j];
            let p = period(i).min(period(j));
            if !p.is_finite() || (v.abs() - 2.0 * p).abs() > PERIOD_TOLERANCE * 2.0 * p {
                continue;
            }
            // No stripe between them.
            if neighbours[i].iter().any(|&(_, w)| w.signum() == v.signum() && w.abs() < 1.5 * p) {
                continue;
            }
            let half_width = a.half_width.min(b.half_width);
            let gap_half = 0.5 * (0.5 * v.abs() - 2.0 * half_width);
            if gap_half <= EDGE_MARGIN + 0.02 {
                continue;
            }
            let mut axis = b.axis;
            if axis[0] * a.axis[0] + axis[1] * a.axis[1] < 0.0 {
                axis = [-axis[0], -axis[1]];
            }
            let n = (axis[0] + a.axis[0]).hypot(axis[1] + a.axis[1]);
            let axis = [(axis[0] + a.axis[0]) / n, (axis[1] + a.axis[1]) / n];
            let at =
                |t: f64| [a.centre[0] + t * (b.centre[0] - a.centre[0]), a.centre[1] + t * (b.centre[1] - a.centre[1])];
            let half_length = a.half_length.min(b.half_length);
            let slot = Bar { centre: at(0.5), axis, half_length, half_width };
            let gap = |t: f64| Bar { centre: at(t), axis, half_length, half_width: gap_half };
            out.push((slot, [gap(0.25), gap(0.75)]));
        }
    }
    out
}

/// Least z-score of the slot's mean log-intensity over the gaps' (the worn-dash search's).
pub const MIN_Z: f64 = 6.0;
/// Least contrast of the slot's median intensity over the gaps' (the worn-dash search's).
pub const MIN_CONTRAST: f64 = 1.2;
/// Fewest returns on each side for a verdict.
const MIN_RETURNS: usize = 20;

/// Whether the slot holds a worn stripe, from the log-intensities of the returns in it and in
/// its gaps.
pub fn is_worn_stripe(slot: &[f64], gaps: &[f64]) -> bool {
    if slot.len() < MIN_RETURNS || gaps.len() < MIN_RETURNS {
        return false;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (ms, mg) = (mean(slot), mean(gaps));
    let var = gaps.iter().map(|x| (x - mg).powi(2)).sum::<f64>() / (gaps.len() - 1) as f64;
    let median = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    let z = (ms - mg) / (var / slot.len() as f64).sqrt();
    z >= MIN_Z && (median(slot) - median(gaps)).exp() >= MIN_CONTRAST
}

/// Applies [`EDGE_MARGIN`] for callers gathering the returns of a box.
pub fn in_box(b: &Bar, p: [f64; 2]) -> bool {
    b.contains(p, EDGE_MARGIN)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stripe(y: f64) -> Bar {
        Bar { centre: [0.0, y], axis: [1.0, 0.0], half_length: 2.0, half_width: 0.25 }
    }

    #[test]
    fn the_slot_between_two_stripes_two_periods_apart_is_found_and_no_other() {
        // Stripes every metre, the one at y = 3 missing.
        let bars: Vec<Bar> = [0.0, 1.0, 2.0, 4.0, 5.0].iter().map(|&y| stripe(y)).collect();
        let slots = empty_slots(&bars);
        assert_eq!(slots.len(), 1, "{slots:?}");
        let (slot, gaps) = slots[0];
        assert!((slot.centre[1] - 3.0).abs() < 1e-9);
        assert!((gaps[0].centre[1] - 2.5).abs() < 1e-9 && (gaps[1].centre[1] - 3.5).abs() < 1e-9);
        assert!((gaps[0].half_width - 0.25).abs() < 1e-9);
        // Two stripes alone, two metres apart: no period to tell a slot by.
        assert!(empty_slots(&[stripe(0.0), stripe(2.0)]).is_empty());
    }

    #[test]
    fn a_worn_stripe_is_brighter_than_its_gaps_and_bare_asphalt_is_not() {
        let noise = |k: usize| ((k * 7919) % 101) as f64 / 100.0 * 0.6 - 0.3;
        let gaps: Vec<f64> = (0..200).map(|k| 8.0 + noise(k)).collect();
        let worn: Vec<f64> = (0..200).map(|k| 8.0 + 0.3 + noise(k + 3)).collect();
        let bare: Vec<f64> = (0..200).map(|k| 8.0 + noise(k + 3)).collect();
        assert!(is_worn_stripe(&worn, &gaps));
        assert!(!is_worn_stripe(&bare, &gaps));
    }
}
