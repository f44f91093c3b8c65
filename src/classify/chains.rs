//! Lane-line chains: pieces linked along the track (a chain is one painted line: the dashes of
//! a dashed line, or the pieces of a solid one), their dash / gap statistics (chain features
//! of the registry), the runs that become published features, and centre lines that follow the
//! line's curve in the track frame.
use super::{AssembleOptions, Piece};
use crate::features::registry::idx;
use crate::model::{PointCloud, TrackIndex};

/// Along-track description of one lane-line piece.
#[derive(Debug, Clone, Copy)]
struct Span {
    s0: f64,
    s1: f64,
    d0: f64,
    d1: f64,
}

fn span(p: &Piece) -> Span {
    let (s0, s1) = p.shape.station;
    // Pieces are at most a few metres long, so the centroid offset stands for both ends.
    Span { s0, s1, d0: p.shape.offset, d1: p.shape.offset }
}

/// Links the lane-line pieces `lane` into chains (lists of piece indices in station order).
/// Without a trajectory every piece is its own chain.
pub fn link(pieces: &[Piece], lane: &[usize], track: Option<&TrackIndex>, opts: &AssembleOptions) -> Vec<Vec<usize>> {
    if track.is_none() {
        return lane.iter().map(|i| vec![*i]).collect();
    }
    // A line across the track (a side road's) is its own chain: chains run along the track.
    let (lane, across): (Vec<usize>, Vec<usize>) = lane.iter().partition(|&&i| !runs_across(&pieces[i]));
    let spans: Vec<Span> = lane.iter().map(|&i| span(&pieces[i])).collect();
    let mut order: Vec<usize> = (0..lane.len()).collect();
    order.sort_by(|a, b| spans[*a].s0.total_cmp(&spans[*b].s0).then(a.cmp(b)));
    let mut succ: Vec<Option<usize>> = vec![None; lane.len()];
    let mut pred: Vec<Option<usize>> = vec![None; lane.len()];
    // Greedy in station order: each piece takes the best free predecessor that ends before it.
    for (pos, &j) in order.iter().enumerate() {
        let sj = spans[j];
        let mut best: Option<(f64, usize)> = None;
        for &i in order[..pos].iter().rev() {
            let si = spans[i];
            if sj.s0 - si.s0 > opts.link_max_gap + 50.0 {
                break;
            }
            if succ[i].is_some() {
                continue;
            }
            let gap = sj.s0 - si.s1;
            if gap < -0.5 || gap > opts.link_max_gap {
                continue;
            }
            let lateral = (sj.d0 - si.d1).abs();
            let tol = opts.link_lateral + 0.02 * gap.max(0.0);
            if lateral > tol {
                continue;
            }
            let score = lateral + 0.005 * gap.max(0.0);
            if best.is_none_or(|b| score < b.0) {
                best = Some((score, i));
            }
        }
        if let Some((_, i)) = best {
            succ[i] = Some(j);
            pred[j] = Some(i);
        }
    }
    let mut chains = Vec::new();
    for &start in &order {
        if pred[start].is_some() {
            continue;
        }
        let mut chain = vec![lane[start]];
        let mut cur = start;
        while let Some(n) = succ[cur] {
            chain.push(lane[n]);
            cur = n;
        }
        chains.push(chain);
    }
    chains.extend(across.into_iter().map(|i| vec![i]));
    chains
}

/// Angle to the track from which a lane-line piece runs across it (degrees).
const ACROSS_DEG: f64 = 45.0;

/// Whether a lane-line piece runs across the track (a side road's line) rather than along it.
fn runs_across(p: &Piece) -> bool {
    p.features.get(idx::ANGLE_TO_TRACK) >= ACROSS_DEG
}

/// Consecutive pieces whose gap is at most `merge_gap` form one run (one published feature).
pub fn runs(pieces: &[Piece], chain: &[usize], merge_gap: f64) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = Vec::new();
    for &i in chain {
        let start_new = match out.last() {
            None => true,
            Some(run) => {
                let prev = &pieces[*run.last().unwrap()];
                let gap = pieces[i].shape.station.0 - prev.shape.station.1;
                !(gap <= merge_gap) // NaN stations (no track) never merge
            }
        };
        if start_new {
            out.push(vec![i]);
        } else {
            out.last_mut().unwrap().push(i);
        }
    }
    out
}

/// Half-width of the along-chain window over which dash statistics are taken (m): four
/// modules of the longest common dash pattern (Art. 182: 4 m dash + 6 m gap).
pub const STYLE_WINDOW: f64 = 40.0;

/// Coefficient of variation of a chain's gaps (`mean` their mean). From three gaps on it is the
/// robust one, 1.4826 MAD / median: a dash seen only in part (worn, half occluded) lengthens
/// the two gaps beside it, and with the plain CV those two would make a regular painted module
/// read as the irregular gaps of an occluded solid line. Below three gaps a median says nothing.
fn gap_variation(gaps: &[f64], mean: f64) -> f64 {
    if gaps.len() < 2 || mean <= 0.0 {
        return 0.0;
    }
    if gaps.len() < 3 {
        return (gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / gaps.len() as f64).sqrt() / mean;
    }
    let mut sorted = gaps.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = |v: &[f64]| {
        let n = v.len();
        if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
    };
    let m = median(&sorted);
    if m <= 0.0 {
        return 0.0;
    }
    let mut dev: Vec<f64> = sorted.iter().map(|g| (g - m).abs()).collect();
    dev.sort_by(f64::total_cmp);
    1.4826 * median(&dev) / m
}

/// Fills the chain-scope features of every piece in every chain.
pub fn fill_chain_features(pieces: &mut [Piece], chains: &[Vec<usize>], join_gap: f64) {
    // Dash statistics over the chain's contiguous runs (pieces closer than `join_gap` are one
    // dash broken by a scan gap).
    for chain in chains {
        let dashes = runs(pieces, chain, join_gap);
        let extent = |run: &Vec<usize>| (pieces[run[0]].shape.station.0, pieces[*run.last().unwrap()].shape.station.1);
        let spans: Vec<(f64, f64)> = dashes.iter().map(extent).collect();
        let chain_length = spans.last().unwrap().1 - spans[0].0;
        // The dash pattern is measured around each dash (within `STYLE_WINDOW`), not over the
        // whole chain: a dashed line that turns solid before a ramp or a junction is one chain
        // with two styles, and the longer part must not decide for the other.
        let mut first = 0usize;
        for (k, run) in dashes.iter().enumerate() {
            let (s0, s1) = spans[k];
            while spans[first].1 < s0 - STYLE_WINDOW {
                first += 1;
            }
            let mut last = k;
            while last + 1 < spans.len() && spans[last + 1].0 <= s1 + STYLE_WINDOW {
                last += 1;
            }
            let local = &spans[first..=last];
            let length = local.last().unwrap().1 - local[0].0;
            let painted: f64 = local.iter().map(|(a, b)| b - a).sum();
            let gaps: Vec<f64> = local.windows(2).map(|w| (w[1].0 - w[0].1).max(0.0)).collect();
            let gap_mean = if gaps.is_empty() { 0.0 } else { gaps.iter().sum::<f64>() / gaps.len() as f64 };
            let gap_cv = gap_variation(&gaps, gap_mean);
            for &i in run {
                let f = &mut pieces[i].features;
                f.set(idx::CHAIN_LENGTH, chain_length);
                f.set(idx::CHAIN_PIECES, dashes.len() as f64);
                f.set(idx::DASH_MEAN, painted / local.len() as f64);
                f.set(idx::GAP_MEAN, gap_mean);
                f.set(idx::GAP_CV, gap_cv);
                f.set(idx::PAINTED_FRACTION, if length > 0.0 { (painted / length).min(1.0) } else { 1.0 });
            }
        }
    }
    // Clear gap to the nearest parallel chain that runs beside it (station overlap).
    let chain_of: Vec<Option<usize>> = {
        let mut v = vec![None; pieces.len()];
        for (c, chain) in chains.iter().enumerate() {
            for &i in chain {
                v[i] = Some(c);
            }
        }
        v
    };
    let all: Vec<usize> = chains.iter().flatten().copied().collect();
    let mut by_station = all.clone();
    by_station.sort_by(|a, b| pieces[*a].shape.station.0.total_cmp(&pieces[*b].shape.station.0));
    // Per piece, not per chain: a long chain that runs beside another line for a while (where
    // lines converge at a ramp) is double only there.
    let mut gap_of_piece = vec![f64::NAN; pieces.len()];
    for &i in &all {
        let (a0, a1) = pieces[i].shape.station;
        for &j in &by_station {
            let (b0, b1) = pieces[j].shape.station;
            if b0 > a1 {
                break;
            }
            if chain_of[j] == chain_of[i] || b1 < a0 {
                continue;
            }
            let overlap = a1.min(b1) - a0.max(b0);
            if overlap < 0.5_f64.min(0.5 * (a1 - a0)) {
                continue;
            }
            let dd = (pieces[i].shape.offset - pieces[j].shape.offset).abs();
            let clear = dd - 0.5 * (pieces[i].features.get(idx::WIDTH) + pieces[j].features.get(idx::WIDTH));
            if dd < 1.0 && !(gap_of_piece[i] <= clear) {
                gap_of_piece[i] = clear.max(0.0);
            }
        }
    }
    for &i in &all {
        pieces[i].features.set(idx::PARALLEL_GAP, gap_of_piece[i]);
    }
}

/// Centre line of a run, in the cloud's local frame: mean lateral position per `step` of
/// station, with end vertices at the run's first and last painted station.
pub fn centre_line(
    pieces: &[Piece],
    run: &[usize],
    cloud: &PointCloud,
    track: Option<&TrackIndex>,
    step: f64,
) -> Vec<[f64; 3]> {
    let first = &pieces[run[0]];
    let (o, members) = (cloud.origin, run.iter().flat_map(|&i| pieces[i].members.iter().copied()));
    // (along, across, z) samples in a frame that straightens the line.
    // A line across the track is straightened in its own box frame, not the track's.
    let track = track.filter(|_| !(run.len() == 1 && runs_across(first)));
    let samples: Vec<(f64, f64, f64)> = match track {
        Some(t) => {
            let to = t.origin();
            members
                .map(|m| {
                    let p = cloud.xyz[m as usize];
                    let c = t.project_local([p[0] as f64 + o[0] - to[0], p[1] as f64 + o[1] - to[1]]);
                    (c.station, c.offset, p[2] as f64)
                })
                .collect()
        }
        None => {
            let (a, c) = (first.shape.axis, first.shape.centroid);
            members
                .map(|m| {
                    let p = cloud.xyz[m as usize];
                    let (dx, dy) = (p[0] as f64 - c[0], p[1] as f64 - c[1]);
                    (dx * a[0] + dy * a[1], -dx * a[1] + dy * a[0], p[2] as f64)
                })
                .collect()
        }
    };
    let smin = samples.iter().map(|s| s.0).fold(f64::MAX, f64::min);
    let smax = samples.iter().map(|s| s.0).fold(f64::MIN, f64::max);
    let nb = (((smax - smin) / step).ceil() as usize).max(1);
    let mut acc = vec![(0f64, 0f64, 0f64, 0usize); nb];
    for (s, d, z) in &samples {
        let b = (((s - smin) / step) as usize).min(nb - 1);
        acc[b].0 += s;
        acc[b].1 += d;
        acc[b].2 += z;
        acc[b].3 += 1;
    }
    let mut verts: Vec<(f64, f64, f64)> =
        acc.iter().filter(|a| a.3 > 0).map(|a| (a.0 / a.3 as f64, a.1 / a.3 as f64, a.2 / a.3 as f64)).collect();
    let (f0, l0) = (verts[0], *verts.last().unwrap());
    verts.insert(0, (smin, f0.1, f0.2));
    verts.push((smax, l0.1, l0.2));
    verts.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-6);
    if verts.len() < 2 {
        let v = verts[0];
        verts = vec![(v.0 - 0.01, v.1, v.2), (v.0 + 0.01, v.1, v.2)];
    }
    verts
        .into_iter()
        .map(|(s, d, z)| match track {
            Some(t) => {
                let (p, dir) = t.point_at(s);
                let to = t.origin();
                let (nx, ny) = (-dir.sin(), dir.cos());
                [p[0] + nx * d + to[0] - o[0], p[1] + ny * d + to[1] - o[1], z]
            }
            None => {
                let (a, c) = (first.shape.axis, first.shape.centroid);
                [c[0] + s * a[0] - d * a[1], c[1] + s * a[1] + d * a[0], z]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::gap_variation;

    #[test]
    fn one_partly_seen_dash_keeps_a_module_regular() {
        // Art. 182 module 4 m / 6 m; the fourth dash seen only 0.7 m of its 4 m, mid-slot.
        let gaps = [6.0, 6.0, 6.0, 7.6, 7.7, 6.0, 6.0];
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        assert!(gap_variation(&gaps, mean) < 0.05, "{}", gap_variation(&gaps, mean));
        // Occlusion gaps in a solid line are irregular whatever the statistic.
        let gaps = [0.5, 3.0, 1.0, 8.0, 0.3];
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        assert!(gap_variation(&gaps, mean) > 0.5);
        // Two gaps: the plain CV.
        assert!((gap_variation(&[2.0, 4.0], 3.0) - 1.0 / 3.0).abs() < 1e-12);
    }
}
