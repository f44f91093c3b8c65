//! The feature registry. Every feature a rule may name is declared here once, with its physical
//! dimension (for unit checking), its physical range (for `rules check` interval analysis) and
//! its documentation (rendered by `rules doc` and `roadcode features`).
//!
//! Values are stored in SI base units: metres, square metres, degrees for angles (the one
//! exception, because every standard states angles in degrees), points per square metre.
//! Colour features (hue in degrees, saturation and yellowness as plain ratios) are computed from
//! the cloud's RGB when it has one and are unknown (NaN) otherwise; `rgb_present` says which.
use serde::Serialize;

/// Physical dimension of a feature; rule literals must carry a compatible unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Dim {
    /// metres (literals: m, cm, mm)
    Length,
    /// square metres (literals: m², m2, cm²)
    Area,
    /// degrees (literals: deg, °, rad)
    Angle,
    /// a pure number (literals: no unit, or %)
    Ratio,
    /// a count of things (no unit)
    Count,
    /// points per square metre (literal unit: pts/m², /m2)
    Density,
    /// raw sensor intensity (no unit)
    Intensity,
}

/// Which object a feature describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// computed per cluster by the `features` stage
    Cluster,
    /// computed per linked chain of collinear lane-line pieces (NaN for clusters in no chain)
    Chain,
    /// computed from the neighbouring pieces, after every piece's own features and before
    /// classification (usable in class predicates)
    Neighbours,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct FeatureDef {
    pub name: &'static str,
    pub dim: Dim,
    pub scope: Scope,
    /// Physically possible range (inclusive), for interval analysis of thresholds.
    pub min: f64,
    pub max: f64,
    pub doc: &'static str,
}

macro_rules! features {
    ($( $id:ident = $name:literal, $dim:ident, $scope:ident, $min:expr, $max:expr, $doc:literal; )*) => {
        /// Index constants into `FeatureVector::values`.
        #[allow(non_upper_case_globals)]
        pub mod idx {
            features!(@idx 0usize, $($id,)*);
        }
        pub const FEATURES: &[FeatureDef] = &[
            $( FeatureDef { name: $name, dim: Dim::$dim, scope: Scope::$scope, min: $min, max: $max, doc: $doc }, )*
        ];
    };
    (@idx $n:expr, $id:ident, $($rest:ident,)*) => {
        pub const $id: usize = $n;
        features!(@idx $n + 1usize, $($rest,)*);
    };
    (@idx $n:expr,) => {};
}

features! {
    LENGTH = "length", Length, Cluster, 0.0, 1.0e4, "Long side L of the PCA oriented box of the cluster's plan-view projection (seed 000 eq. 5a).";
    WIDTH = "width", Length, Cluster, 0.0, 1.0e4, "Short side W of the PCA oriented box (seed 000 eq. 5b).";
    ASPECT = "aspect", Ratio, Cluster, 1.0, 1.0e6, "L / W of the oriented box (>= 1).";
    HEADING = "heading", Angle, Cluster, 0.0, 180.0, "Heading of the box's long axis, degrees clockwise from grid north, in [0, 180).";
    AREA = "area", Area, Cluster, 0.0, 1.0e8, "L x W, the oriented box area.";
    FILL = "fill_ratio", Ratio, Cluster, 0.0, 1.0, "Occupied 5 cm plan cells x cell area / box area: ~1 for bars, ~0.3-0.5 for arrows and glyphs.";
    ALONG = "along", Length, Cluster, 0.0, 1.0e4, "Extent of the cluster along the local direction of travel.";
    ACROSS = "across", Length, Cluster, 0.0, 1.0e4, "Extent of the cluster across the local direction of travel.";
    ANGLE_TO_TRACK = "angle_to_track", Angle, Cluster, 0.0, 90.0, "Angle between the box's long axis and the direction of travel, folded to [0, 90] degrees.";
    OFFSET = "lateral_offset", Length, Cluster, -1.0e4, 1.0e4, "Signed lateral offset of the centroid from the trajectory, left positive.";
    ABS_OFFSET = "abs_offset", Length, Cluster, 0.0, 1.0e4, "Unsigned lateral offset of the centroid from the trajectory (the scan range proxy).";
    STATION = "station", Length, Cluster, -1.0e4, 1.0e7, "Along-track station of the centroid.";
    MEAN_INTENSITY = "mean_intensity", Intensity, Cluster, 0.0, 65535.0, "Mean intensity of the cluster's points.";
    INTENSITY_STD = "intensity_std", Intensity, Cluster, 0.0, 65535.0, "Standard deviation of the cluster's intensity.";
    CONTRAST = "contrast", Ratio, Cluster, 0.0, 1.0e3, "Mean intensity divided by the mean intensity of the surrounding road surface in the same range band.";
    POINTS = "points", Count, Cluster, 0.0, 1.0e9, "Number of points in the cluster.";
    DENSITY = "density", Density, Cluster, 0.0, 1.0e7, "Points per square metre of occupied plan area.";
    STRIPES = "stripes", Count, Cluster, 0.0, 100.0, "Number of separate parallel stripes across the box (2 for a double line merged into one cluster).";
    PAINT_CONTRAST = "paint_contrast", Ratio, Cluster, 0.0, 1.0e3, "Mean intensity divided by the median intensity of all paint points in the same range band: ~1 for the band's dominant (white) paint, lower for yellow paint.";
    LINE_SPACING = "line_spacing", Length, Cluster, 0.0, 100.0, "Along-track spacing of the scan lines in this part of the survey: the resolution of along-track extents.";
    NARROW_FRACTION = "narrow_fraction", Ratio, Cluster, 0.0, 1.0, "Share of the box's length (slices along the long axis, at least two fill cells each) where the points span less than half the box width: ~0 for bars and rings, high for a thin stroke with a wide end (an arrow's shaft and head, a digit 1). Unknown when no slice has two points.";
    CORE_FILL = "core_fill", Ratio, Cluster, 0.0, 1.0, "Occupied share of the fill cells in the central third of the box (both directions): ~1 for a solid bar, 0 for a ring (the digit 0, an outlined glyph), in between for strokes through the centre.";
    HEIGHT_RANGE = "height_range", Length, Cluster, 0.0, 1.0e3, "Max minus min z of the cluster (flat paint: a few cm).";
    RGB_PRESENT = "rgb_present", Ratio, Cluster, 0.0, 1.0, "Fraction of the cluster's points that carry a colour (RGB not 0,0,0, which scanners write for points no camera saw); 0 when the cloud has no colour. The colour features below are unknown when it is 0.";
    HUE = "hue", Angle, Cluster, 0.0, 360.0, "HSV hue of the cluster's mean colour, degrees in [0, 360): red 0, yellow 60, green 120, blue 240. The hue of the mean colour is the chroma-weighted circular mean of the points' hues, so grey points barely move it and reds near 0/360 do not average to cyan. Unknown without colour or for a perfectly grey mean.";
    SATURATION = "saturation", Ratio, Cluster, 0.0, 1.0, "HSV saturation (max - min) / max of the cluster's mean colour: ~0-0.15 for white paint and asphalt, ~0.4-0.8 for yellow paint (write thresholds in %). Unknown without colour.";
    YELLOWNESS = "yellowness", Ratio, Cluster, -1.0, 1.0, "((R + G) / 2 - B) / max(R, G, B) of the mean colour: 1 for pure yellow, ~0 for white and grey, negative for bluish. Brightness-normalised, so exposure and range do not move it. Unknown without colour.";
    CHAIN_LENGTH = "chain_length", Length, Chain, 0.0, 1.0e6, "Length of the chain of collinear lane-line pieces this cluster belongs to, first to last end.";
    CHAIN_PIECES = "chain_pieces", Count, Chain, 0.0, 1.0e6, "Number of pieces in the chain.";
    DASH_MEAN = "dash_mean", Length, Chain, 0.0, 1.0e6, "Mean length of the chain's dashes within 40 m along the chain.";
    GAP_MEAN = "gap_mean", Length, Chain, 0.0, 1.0e6, "Mean gap between consecutive dashes of the chain within 40 m (0 when there is one).";
    GAP_CV = "gap_cv", Ratio, Chain, 0.0, 1.0e3, "Coefficient of variation of the gaps (around each dash, within the style window): low for painted dash patterns, high for occlusion gaps. With three gaps or more it is the robust one, 1.4826 MAD / median, so one dash seen only in part (worn, occluded) does not make a regular pattern look irregular.";
    PAINTED_FRACTION = "painted_fraction", Ratio, Chain, 0.0, 1.0, "Painted length / length of the chain within 40 m: ~0.4 for 4 m / 6 m dashes, ~1 for solid lines.";
    LADDER_BARS = "ladder_bars", Count, Neighbours, 1.0, 1.0e4, "Number of bars in the row of side-by-side parallel bars (within 12°, lengths and widths within a factor 2, overlapping by half the shorter, clear gaps 0.1-2 m) this piece belongs to; 1 for a bar alone (a stop line) or a piece that is no bar (width > 1 m or L/W < 2.5). A ladder crosswalk's bars form a row whatever their angle to the track.";
    IN_CROSSING = "in_crossing", Count, Neighbours, 0.0, 1.0e4, "Number of bars of the row of side-by-side bars (a crossing's stripes: `ladder_bars` of two or more) in one of whose stripe slots this piece lies; 0 in none. A bar of the row lies in its own slot. Another piece lies in a slot when its centre is within a quarter of the row's period (the median spacing of its bars' centres) of a stripe position (the row's positions, and one more at each end), it is no wider across the row than 1.5 times the row's median bar width, and it lies within the extent along them of the bars in its slot and the two beside it (0.25 m margin): a fragment of a worn or shadowed stripe, which Art. 145 / Art. 135 leave no other marking to be.";
    WORN_DASH = "worn_dash", Ratio, Cluster, 0.0, 1.0, "1 when the piece was found by the search for worn dashes beyond a lane line's end (its band brighter than the asphalt beside it over its whole length, though its returns fell below the paint threshold one by one), 0 otherwise. Its `contrast` and `paint_contrast` are a worn dash's: low whatever its colour.";
    SPARSE_LINE = "sparse_line", Ratio, Cluster, 0.0, 1.0, "1 when the piece's points were grouped by the along-track search for sparse lines (a line at grazing range, a point or two per metre, fewer than one per scan line: too sparse to cluster), 0 when by clustering. Its fill ratio and width then come from a handful of points.";
    CROSSING_GAP = "crossing_gap", Length, Neighbours, 0.0, 6.0, "Clear gap from this bar to the nearest end of a crossing's bar (in a row of two or more) standing at right angles to it and beside it along its length: the setback of a stop line from its crosswalk (Art. 170: 1-3 m). Unknown when none ends within 6 m, and for pieces that are no bar (width > 1 m or L/W < 2.5).";
    PARALLEL_GAP = "parallel_gap", Length, Chain, 0.0, 1.0e3, "Clear gap from this piece to the nearest parallel piece of another lane-line chain beside it (NaN when none within 1 m): 0.10 m for double lines.";
    TRIMMED_WIDTH = "trimmed_width", Length, Cluster, 0.0, 1.0e4, "Short side of the oriented box without the outermost 5 % of the points on each side across it (at least one point each side, with 20 points or more; `width` below 20): the paint's own width where one stray or bled-over return beside a sparsely sampled line widens the box.";
    BAR_WIDTH = "bar_width", Length, Cluster, 0.0, 1.0e4, "The paint's width estimated from the spread of its points across the box, as for points sampling a bar's width uniformly: the range without the outermost 5 % on each side, scaled by (n + 1) / (n - 1 - 2k) for the k points trimmed on each side (the expected range of n uniform points covers (n - 1) / (n + 1) of the width). Neither widened by a stray return beside the bar like `width`, nor narrowed by the trim like `trimmed_width`; on a bar across the track, where scan lines (not points) sample its width, `line_spacing` says how coarse it is. Unknown below 5 points.";
    EDGE_DISTANCE = "edge_distance", Length, Cluster, 0.0, 3.0, "Distance from the piece's point nearest the carriageway's edge to the ground the `kerb` stage left off the road (sidewalk, verge, island), on 0.25 m plan cells (0 for a piece that reaches onto it, 0.25 for one in the road cell beside it), measured up to 3 m: 3 for pieces farther away and wherever the kerb found no edge. Text and arrows stand in a lane, clear of the kerb; a piece touching it is a kerb lip or the bright edge of a sidewalk. Unknown when the chain has no `kerb` stage.";
    LIFT = "lift", Length, Cluster, -10.0, 10.0, "Median height of the piece's points above the road surface beside them: per point, the lowest of the lower-quartile heights of the ground returns in the 0.75 m square around it (0.25 m plan cells). Paint is millimetres thick and reads ~0 (within the scanner's noise); the returns of a kerb's face and top (6-15 cm) read several centimetres. Unknown with no ground returns around.";
    FOOTPRINT_Z = "footprint_z", Ratio, Cluster, -1.0e4, 1.0e4, "How far the road under the piece is brighter than the road around it, over all its returns: the mean log-intensity of every road-surface return (paint or not) in the 0.25 m plan cells the piece's points occupy, minus that of the ring of cells within 0.5 m around them, in standard errors (the ring's spread over the square root of the footprint's count). Paint, worn or not, reads several units and more (tens of returns each brighter on average); a clump of asphalt returns that only fell above the paint threshold (the asphalt's bright tail) reads about 0, since the patch's returns below the threshold pull its mean back. Unknown with fewer than 8 returns on either side.";
}

/// Number of features in the registry.
pub const N_FEATURES: usize = FEATURES.len();

/// Looks a feature up by name.
pub fn lookup(name: &str) -> Option<usize> {
    FEATURES.iter().position(|f| f.name == name)
}

/// The feature values of one cluster, indexed by the `idx` constants. Unknown values are NaN,
/// and every comparison with NaN is false, so a rule over a missing value does not fire.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FeatureVector {
    #[serde(serialize_with = "serialize_values")]
    pub values: [f64; N_FEATURES],
}

fn serialize_values<S: serde::Serializer>(v: &[f64; N_FEATURES], s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(N_FEATURES))?;
    for (def, val) in FEATURES.iter().zip(v) {
        m.serialize_entry(def.name, &if val.is_finite() { Some(*val) } else { None })?;
    }
    m.end()
}

impl Default for FeatureVector {
    fn default() -> Self {
        FeatureVector { values: [f64::NAN; N_FEATURES] }
    }
}

impl FeatureVector {
    pub fn get(&self, i: usize) -> f64 {
        self.values[i]
    }
    pub fn set(&mut self, i: usize, v: f64) {
        self.values[i] = v;
    }
    /// Parses `name=value,name=value` (values in the registry's base units), as used by
    /// `rules explain --features`.
    pub fn parse_assignments(text: &str) -> Result<Self, String> {
        let mut f = FeatureVector::default();
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part.split_once('=').ok_or_else(|| format!("`{part}` is not name=value"))?;
            let i = lookup(k.trim()).ok_or_else(|| format!("unknown feature `{}`", k.trim()))?;
            f.values[i] = v.trim().parse().map_err(|_| format!("`{}` is not a number", v.trim()))?;
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn registry_is_consistent() {
        assert_eq!(FEATURES[idx::WIDTH].name, "width");
        assert_eq!(lookup("parallel_gap"), Some(idx::PARALLEL_GAP));
        let mut names: Vec<_> = FEATURES.iter().map(|f| f.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), N_FEATURES, "duplicate feature name");
        for f in FEATURES {
            assert!(f.min < f.max, "{}", f.name);
        }
    }
}
