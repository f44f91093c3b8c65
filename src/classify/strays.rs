//! Stray returns beside a line: the top of the asphalt's intensity distribution lies just above
//! the paint threshold (1 % of the asphalt returns in a far range band), and where the
//! clustering tolerance grows with the scan's spacing (far from the track, between scan lines)
//! such a return 20-30 cm beside a line joins the line's cluster. Four of them make a 12 cm dash
//! a 55 cm wide, one-third-filled box that no line rule takes (an arrow rule did). A piece's own
//! paint is brighter than its asphalt by the piece's contrast; its stray returns are barely
//! brighter than the asphalt, and lie beside the band its bright returns occupy. Those are
//! returned to the loose points before the piece's features are computed.
use super::PieceContext;

/// Fewest members for the test: below it a piece's median says little of its paint.
const MIN_MEMBERS: usize = 10;
/// Fewest bright members the line's band is taken from.
const MIN_BRIGHT: usize = 5;
/// A piece whose median contrast (to its band's asphalt) is below this has no bright core to
/// tell its strays from (worn paint): it is left alone.
const MIN_MEDIAN_CONTRAST: f64 = 1.5;
/// A member is dim when its contrast is below the piece's median contrast to this power, in
/// ratio space 60 % of the way from the asphalt (1) to the piece's median: a return of the
/// paint's edge (half of its footprint on asphalt) reads about halfway, asphalt's tail far lower.
const DIM_POWER: f64 = 0.6;
/// The bright members' band across their axis, widened on each side by this (m): a voxel of
/// spread and a beam footprint's bleed over the paint's edge.
const BAND_MARGIN: f64 = 0.05;
/// Only line-like cores are trimmed: bright members within this width (m), a bar of a crossing
/// or a stop line at most; arrows and glyphs are left as clustered.
const MAX_CORE_WIDTH: f64 = 0.8;
/// ... and this many times longer than wide.
const MIN_CORE_ASPECT: f64 = 3.0;
/// A stray stands alone: no other member within this (m), the clustering's base tolerance
/// (two voxel steps). Dim returns with neighbours are paint of a mark's other part (a glyph's
/// crossing stroke), which joined at the base tolerance and not through the wider one far out.
const ALONE_WITHIN: f64 = 0.10;
/// Strays are few: when more than this share of a piece's members would go, they are a
/// structure of the mark (its dimmer half), and nothing goes.
const MAX_STRAY_SHARE: f64 = 0.1;

/// `members` without the dim returns lying beside the band of the piece's bright returns (see
/// the module doc); unchanged when the piece has no bright line-like core or no intensity model.
pub fn trim_lateral_strays(ctx: &PieceContext<'_>, members: Vec<u32>) -> Vec<u32> {
    let (Some(model), n) = (ctx.model, members.len()) else { return members };
    if n < MIN_MEMBERS {
        return members;
    }
    let cloud = ctx.cloud;
    let pts = cloud.plan_points(&members);
    let (cx, cy) = centroid(&pts);
    let background = match ctx.track {
        Some(t) => {
            let (o, to) = (cloud.origin, t.origin());
            let c = t.project_local([cx + o[0] - to[0], cy + o[1] - to[1]]);
            model.background_at(c.offset.abs())
        }
        None => model.background_at(0.0),
    };
    if !(background > 0.0) {
        return members;
    }
    let mut intensities: Vec<u16> = members.iter().map(|&i| cloud.intensity[i as usize]).collect();
    intensities.sort_unstable();
    let median = intensities[n / 2] as f64;
    let median_contrast = median / background;
    if median_contrast < MIN_MEDIAN_CONTRAST {
        return members;
    }
    let dim_below = background * median_contrast.powf(DIM_POWER);
    let bright: Vec<usize> = (0..n).filter(|&k| cloud.intensity[members[k] as usize] as f64 >= dim_below).collect();
    if bright.len() < MIN_BRIGHT || 2 * bright.len() < n {
        return members;
    }
    let core: Vec<[f32; 3]> = bright.iter().map(|&k| pts[k]).collect();
    let (bx, by) = centroid(&core);
    let (along, across) = principal_axes(&core, bx, by);
    let project = |p: &[f32; 3], axis: [f64; 2]| (p[0] as f64 - bx) * axis[0] + (p[1] as f64 - by) * axis[1];
    let range = |axis: [f64; 2]| {
        core.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            let v = project(p, axis);
            (lo.min(v), hi.max(v))
        })
    };
    let (vlo, vhi) = range(across);
    let (ulo, uhi) = range(along);
    let width = vhi - vlo;
    if width > MAX_CORE_WIDTH || (uhi - ulo) < MIN_CORE_ASPECT * width.max(BAND_MARGIN) {
        return members;
    }
    let is_bright = {
        let mut b = vec![false; n];
        bright.iter().for_each(|&k| b[k] = true);
        b
    };
    let beside: Vec<usize> = (0..n)
        .filter(|&k| !is_bright[k] && !(vlo - BAND_MARGIN..=vhi + BAND_MARGIN).contains(&project(&pts[k], across)))
        .collect();
    if beside.is_empty() || beside.len() as f64 > MAX_STRAY_SHARE * n as f64 {
        return members;
    }
    let alone = |k: usize| {
        let p = pts[k];
        (0..n).all(|j| {
            j == k || ((pts[j][0] - p[0]).powi(2) + (pts[j][1] - p[1]).powi(2)) as f64 > ALONE_WITHIN * ALONE_WITHIN
        })
    };
    let mut stray = vec![false; n];
    let mut any = false;
    for k in beside {
        if alone(k) {
            stray[k] = true;
            any = true;
        }
    }
    if !any {
        return members;
    }
    (0..n).filter(|&k| !stray[k]).map(|k| members[k]).collect()
}

fn centroid(pts: &[[f32; 3]]) -> (f64, f64) {
    let n = pts.len().max(1) as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |(sx, sy), p| (sx + p[0] as f64, sy + p[1] as f64));
    (sx / n, sy / n)
}

/// Unit vectors along and across the principal direction of `pts` about (cx, cy).
fn principal_axes(pts: &[[f32; 3]], cx: f64, cy: f64) -> ([f64; 2], [f64; 2]) {
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (x, y) = (p[0] as f64 - cx, p[1] as f64 - cy);
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (s, c) = theta.sin_cos();
    ([c, s], [-s, c])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PointCloud;
    use crate::steps::intensity::{Band, IntensityModel};

    fn ctx<'a>(cloud: &'a PointCloud, model: &'a IntensityModel) -> PieceContext<'a> {
        PieceContext {
            cloud,
            track: None,
            model: Some(model),
            fill_cell: 0.1,
            line_spacing: f64::NAN,
            sparse_from: u32::MAX,
            edge: None,
            level: None,
            brightness: None,
        }
    }

    /// A 3 m dash, 12 cm wide, at 35° to the x axis: bright returns every 6 cm along it (a few
    /// dimmer, as paint reads), plus `strays` asphalt-tail returns 25 cm beside it.
    fn dash_with_strays(strays: &[(f64, f64, u16)]) -> PointCloud {
        let (s, c) = 35f64.to_radians().sin_cos();
        let mut cloud = PointCloud::with_origin([0.0; 3]);
        let mut put = |u: f64, v: f64, i: u16| cloud.push_world([u * c - v * s, u * s + v * c, 0.0], i, None, 0);
        for k in 0..50 {
            let u = -1.5 + 0.06 * k as f64;
            let v = 0.05 * ((k % 3) as f64 - 1.0);
            put(u, v, if k % 7 == 0 { 5_300 } else { 9_000 + 80 * (k % 11) as u16 });
        }
        for &(u, v, i) in strays {
            put(u, v, i);
        }
        cloud
    }

    fn model() -> IntensityModel {
        let band =
            Band { from_m: 0.0, to_m: 1.0, points: 1_000, background: 2_600.0, threshold: 4_400.0, paint: 9_000.0 };
        IntensityModel {
            otsu_threshold: 1.7,
            between_class_variance: 0.1,
            applied_threshold: 1.7,
            separability: 0.8,
            method: "otsu".into(),
            background_radius: 0.0,
            normalized: true,
            band_width: 0.0,
            bands: vec![band],
            raised_points: 0,
            worn_threshold: f64::NAN,
            worn_regions: 0,
            worn_points: 0,
        }
    }

    #[test]
    fn dim_returns_beside_a_dash_are_trimmed_and_its_own_dim_paint_kept() {
        let strays = [(-1.2, -0.27, 4_700), (-0.3, 0.26, 4_500), (1.1, -0.25, 5_000), (1.3, 0.28, 4_480)];
        let cloud = dash_with_strays(&strays);
        let model = model();
        let members: Vec<u32> = (0..cloud.xyz.len() as u32).collect();
        let kept = trim_lateral_strays(&ctx(&cloud, &model), members);
        assert_eq!(kept, (0..50).collect::<Vec<u32>>(), "the four strays go, every dash return stays");
    }

    #[test]
    fn bright_or_clumped_returns_beside_the_band_and_a_worn_piece_stay() {
        let model = model();
        // A bright return 25 cm out is paint (a wider mark's edge): not a stray.
        let cloud = dash_with_strays(&[(0.0, 0.25, 9_500)]);
        let members: Vec<u32> = (0..cloud.xyz.len() as u32).collect();
        assert_eq!(trim_lateral_strays(&ctx(&cloud, &model), members.clone()), members);
        // Dim returns beside the band with a neighbour are a mark's dimmer part (a glyph's
        // other stroke), not strays.
        let cloud = dash_with_strays(&[(0.5, 0.25, 4_600), (0.54, 0.27, 4_700)]);
        let members: Vec<u32> = (0..cloud.xyz.len() as u32).collect();
        assert_eq!(trim_lateral_strays(&ctx(&cloud, &model), members.clone()), members);
        // A worn piece (median contrast below 1.5) has no bright core: left as clustered.
        let mut worn = dash_with_strays(&[(0.0, 0.27, 3_000)]);
        worn.intensity.iter_mut().for_each(|i| *i = (*i / 3).max(3_000));
        let members: Vec<u32> = (0..worn.xyz.len() as u32).collect();
        assert_eq!(trim_lateral_strays(&ctx(&worn, &model), members.clone()), members);
    }
}
