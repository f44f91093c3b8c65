//! Reads truth and prediction GeoJSON FeatureCollections into [`EvalFeature`]s.
//!
//! Truth comes from the scene generator (`class`, `style`, `color`, `width`) or from an HD map
//! converted to GeoJSON (the Argoverse 2 files: lane boundaries with `av2_type`/`lane_mark_type`
//! such as `SOLID_WHITE`, crossings with class `crosswalk`). Map-specific meanings are mapped
//! explicitly, and a crossing *area* is only accepted when the caller asked for area scoring.
use super::geometry::{P2, polygon_centerline};
use super::{AREA_CLASS, EvalFeature, EvalGeometry, EvalOptions};
use crate::error::{Error, Result};
use crate::model::feature::MarkingClass;
use serde_json::Value;
use std::path::Path;

/// Which file a collection is: truth accepts map vocabularies, predictions only roadcode classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Truth,
    Prediction,
}

/// A parsed collection: its features, its `crs` member (normalised text) and what was skipped.
#[derive(Debug, Clone)]
pub struct Collection {
    pub features: Vec<EvalFeature>,
    pub crs: Option<String>,
    /// Features deliberately left out (e.g. map boundaries of type `NONE`: not painted).
    pub skipped: usize,
    /// Truth the survey observed too little of to score (`min_truth_points`,
    /// `min_scanned_fraction`): real markings, so predictions on them are neither right nor wrong.
    pub unscored: Vec<EvalFeature>,
    /// Per entry of `features`: the centre line of a lane line given as its painted polygon
    /// (its `centerline` property, else derived from the outline when scored); `None` otherwise.
    pub centerlines: Vec<Option<Vec<Vec<P2>>>>,
    /// Likewise per entry of `unscored`.
    pub unscored_centerlines: Vec<Option<Vec<Vec<P2>>>>,
    /// Truth flagged `difficult: true` (in `unscored`: don't-care).
    pub difficult: usize,
    /// Per entry of `unscored`: flagged `difficult` (else observed too little by the options).
    pub unscored_difficult: Vec<bool>,
    /// The collection-level foreign member `eval_region` (Polygon or MultiPolygon): only what
    /// lies inside is scored.
    pub eval_region: Option<Vec<Vec<Vec<P2>>>>,
    /// Per entry of `features`: the `confidence` property of a prediction (`None` when absent,
    /// and always for truth).
    pub confidences: Vec<Option<f64>>,
}

pub fn read_collection(path: &Path, role: Role, opts: &EvalOptions) -> Result<Collection> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_collection(&text, path, role, opts)
}

pub fn parse_collection(text: &str, path: &Path, role: Role, opts: &EvalOptions) -> Result<Collection> {
    let root: Value = serde_json::from_str(text)
        .map_err(|e| Error::input(path, format!("line {}, column {}", e.line(), e.column()), e.to_string()))?;
    let kind = root.get("type").and_then(Value::as_str);
    if kind != Some("FeatureCollection") {
        return Err(Error::input(path, "type", format!("expected a GeoJSON FeatureCollection, found {kind:?}")));
    }
    let crs = match root.get("crs") {
        None | Some(Value::Null) => None,
        Some(v) => Some(normalise_crs(v).ok_or_else(|| Error::input(path, "crs", "unreadable `crs` member"))?),
    };
    let list = root
        .get("features")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::input(path, "features", "missing `features` array"))?;
    let eval_region = match root.get("eval_region") {
        None | Some(Value::Null) => None,
        Some(g) => match parse_geometry(g).map_err(|m| Error::input(path, "eval_region", m))? {
            EvalGeometry::Polygons(p) => Some(p),
            EvalGeometry::Lines(_) => {
                return Err(Error::input(path, "eval_region", "must be a Polygon or MultiPolygon"));
            }
        },
    };
    let mut features = Vec::with_capacity(list.len());
    let mut centerlines = Vec::with_capacity(list.len());
    let mut confidences = Vec::with_capacity(list.len());
    let mut skipped = 0;
    let mut difficult = 0;
    let mut unscored = Vec::new();
    let mut unscored_centerlines = Vec::new();
    let mut unscored_difficult = Vec::new();
    for (index, f) in list.iter().enumerate() {
        match parse_feature(f, index, role, opts).map_err(|msg| Error::input(path, format!("feature {index}"), msg))? {
            Some(p) if p.scored == Scored::Yes => {
                features.push(p.feature);
                centerlines.push(p.centerline);
                confidences.push(p.confidence);
            }
            Some(p) => {
                difficult += usize::from(p.difficult);
                unscored.push(p.feature);
                unscored_difficult.push(p.difficult);
                unscored_centerlines.push(p.centerline);
            }
            None => skipped += 1,
        }
    }
    Ok(Collection {
        features,
        crs,
        skipped,
        unscored,
        centerlines,
        unscored_centerlines,
        difficult,
        unscored_difficult,
        eval_region,
        confidences,
    })
}

/// `{"type":"name","properties":{"name":"EPSG:3826"}}`, URN forms and `{"type":"EPSG",...code}`
/// all reduce to `EPSG:3826`; any other name is kept verbatim.
fn normalise_crs(v: &Value) -> Option<String> {
    let name = v.get("properties").and_then(|p| p.get("name").or_else(|| p.get("code")))?;
    let name = match name {
        Value::String(s) => s.clone(),
        Value::Number(n) => format!("EPSG:{n}"),
        _ => return None,
    };
    let upper = name.to_ascii_uppercase();
    if let Some(pos) = upper.find("EPSG") {
        let digits: String = upper[pos + 4..]
            .trim_start_matches(|c: char| !c.is_ascii_digit())
            .chars()
            .take_while(char::is_ascii_digit)
            .collect();
        if !digits.is_empty() {
            return Some(format!("EPSG:{digits}"));
        }
    }
    Some(name)
}

/// Whether a parsed truth feature is scored (see [`Collection::unscored`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scored {
    Yes,
    No,
}

/// One parsed feature with what the evaluator needs beside it.
struct Parsed {
    feature: EvalFeature,
    scored: Scored,
    /// Flagged `difficult` (truth): don't-care.
    difficult: bool,
    /// Centre line of a lane line given as a polygon.
    centerline: Option<Vec<Vec<P2>>>,
    /// A prediction's `confidence` property.
    confidence: Option<f64>,
}

fn parse_feature(f: &Value, index: usize, role: Role, opts: &EvalOptions) -> Result<Option<Parsed>, String> {
    let props = match f.get("properties") {
        Some(Value::Object(m)) => m.clone(),
        None | Some(Value::Null) => serde_json::Map::new(),
        Some(_) => return Err("`properties` is not an object".into()),
    };
    let text_prop = |name: &str| -> Result<Option<String>, String> {
        match props.get(name) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(Value::Number(n)) => Ok(Some(n.to_string())),
            Some(_) => Err(format!("property `{name}` is not a string")),
        }
    };
    let id = text_prop("id")?.unwrap_or_else(|| index.to_string());
    let mut style = text_prop("style")?.map(|s| s.to_ascii_lowercase());
    let mut color = text_prop("color")?.map(|s| s.to_ascii_lowercase());
    let width = match props.get("width").or_else(|| props.get("width_m")) {
        None | Some(Value::Null) => None,
        Some(v) => Some(v.as_f64().filter(|w| w.is_finite()).ok_or("property `width` is not a number")?),
    };
    // Only for the reliability table: a prediction without a numeric one is left out of it
    // (and counted there), not rejected.
    let confidence = match role {
        Role::Truth => None,
        Role::Prediction => props.get("confidence").and_then(Value::as_f64).filter(|c| c.is_finite()),
    };
    // Benchmark truth: `difficult: true` (too few returns, mostly unobserved) is don't-care.
    let difficult = role == Role::Truth
        && match props.get("difficult") {
            None | Some(Value::Null) => false,
            Some(Value::Bool(b)) => *b,
            Some(_) => return Err("property `difficult` is not true or false".into()),
        };

    // Barely scanned (outside what the survey can show) or mostly unobserved (occluded, at the
    // edge of the swath): not scored, but still a marking.
    let few_points = opts.min_truth_points > 0.0
        && props.get("scanned_points").and_then(Value::as_f64).is_some_and(|n| n < opts.min_truth_points);
    let little_seen = opts.min_scanned_fraction > 0.0
        && props.get("scanned_fraction").and_then(Value::as_f64).is_some_and(|f| f < opts.min_scanned_fraction);
    let scored = if role == Role::Truth && (few_points || little_seen || difficult) { Scored::No } else { Scored::Yes };

    // Map vocabularies (Argoverse 2 `lane_mark_type`) give style and colour in one word.
    let mark_type = text_prop("lane_mark_type")?.or(text_prop("av2_type")?);
    if let Some(mt) = &mark_type {
        if mt == "NONE" {
            return Ok(None); // a virtual, unpainted boundary: nothing to detect
        }
        let (s, c) = map_mark_type(mt).ok_or_else(|| format!("unknown lane mark type `{mt}`"))?;
        if style.is_none() {
            style = Some(s.to_string());
        }
        if color.is_none() {
            color = c.map(str::to_string);
        }
    }

    let raw_class = match text_prop("class")? {
        Some(c) => c,
        None if mark_type.is_some() => "lane_line".to_string(),
        None => return Err("missing property `class`".into()),
    };
    let class = match (MarkingClass::parse(&raw_class), role) {
        (Some(c), _) => c.as_str().to_string(),
        (None, Role::Truth) if is_area_class(&raw_class) => {
            if !opts.crosswalk_areas {
                return Err(format!(
                    "class `{raw_class}` is a whole pedestrian crossing, not one painted bar; \
                     score it with the crosswalk-area option (coverage by predicted crosswalk_line bars)"
                ));
            }
            AREA_CLASS.to_string()
        }
        (None, _) => {
            let known: Vec<&str> = MarkingClass::ALL.iter().map(|c| c.as_str()).collect();
            let hint = crate::util::did_you_mean(&raw_class, &known)
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            return Err(format!("unknown class `{raw_class}`{hint}"));
        }
    };

    let geometry = parse_geometry(f.get("geometry").ok_or("missing `geometry`")?)?;
    let linear = class == MarkingClass::LaneLine.as_str();
    let mut centerline = None;
    match (&geometry, linear) {
        (EvalGeometry::Lines(_), true) | (EvalGeometry::Polygons(_), false) => {}
        (EvalGeometry::Lines(_), false) => {
            return Err(format!("class `{class}` needs a Polygon geometry, found a line"));
        }
        // A lane line given as its painted outline (each dash, each solid run): matched by that
        // outline, measured along its `centerline` property or, without one, a derived centre line.
        (EvalGeometry::Polygons(_), true) if role == Role::Prediction => {
            return Err("class `lane_line` needs a LineString centre line, found a polygon".into());
        }
        (EvalGeometry::Polygons(polys), true) => {
            centerline = Some(match props.get("centerline") {
                None | Some(Value::Null) => polys.iter().map(|rings| polygon_centerline(&rings[0])).collect(),
                Some(g) => match parse_geometry(g).map_err(|m| format!("property `centerline`: {m}"))? {
                    EvalGeometry::Lines(l) => l,
                    EvalGeometry::Polygons(_) => return Err("property `centerline` is not a LineString".into()),
                },
            });
        }
    }
    if !linear {
        style = None;
    }
    Ok(Some(Parsed {
        feature: EvalFeature { id, class, style, color, width, geometry },
        scored,
        difficult,
        centerline,
        confidence,
    }))
}

fn is_area_class(c: &str) -> bool {
    matches!(c, "crosswalk" | "pedestrian_crossing" | "crosswalk_area")
}

/// Argoverse 2 `lane_mark_type` → (style, colour). Combined types (a dashed and a solid line on one
/// boundary) are `double`: two painted lines.
pub fn map_mark_type(t: &str) -> Option<(&'static str, Option<&'static str>)> {
    let color = if t.ends_with("_WHITE") {
        Some("white")
    } else if t.ends_with("_YELLOW") {
        Some("yellow")
    } else if t.ends_with("_BLUE") {
        Some("blue")
    } else {
        None
    };
    let style = if t.starts_with("DOUBLE_") || t.starts_with("DASH_SOLID_") || t.starts_with("SOLID_DASH_") {
        "double"
    } else if t.starts_with("SOLID_") {
        "solid"
    } else if t.starts_with("DASHED_") {
        "dashed"
    } else {
        return None;
    };
    Some((style, color))
}

fn parse_geometry(g: &Value) -> Result<EvalGeometry, String> {
    let kind = g.get("type").and_then(Value::as_str).ok_or("geometry has no `type`")?;
    let coords = g.get("coordinates").ok_or("geometry has no `coordinates`")?;
    match kind {
        "LineString" => Ok(EvalGeometry::Lines(vec![line(coords, "coordinates")?])),
        "MultiLineString" => {
            let parts = array(coords, "coordinates")?;
            let lines = parts
                .iter()
                .enumerate()
                .map(|(i, l)| line(l, &format!("coordinates[{i}]")))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(EvalGeometry::Lines(lines))
        }
        "Polygon" => Ok(EvalGeometry::Polygons(vec![polygon(coords, "coordinates")?])),
        "MultiPolygon" => {
            let parts = array(coords, "coordinates")?;
            let polys = parts
                .iter()
                .enumerate()
                .map(|(i, p)| polygon(p, &format!("coordinates[{i}]")))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(EvalGeometry::Polygons(polys))
        }
        other => Err(format!("unsupported geometry type `{other}`")),
    }
}

fn array<'a>(v: &'a Value, place: &str) -> Result<&'a Vec<Value>, String> {
    v.as_array().ok_or_else(|| format!("geometry `{place}` is not an array"))
}

fn position(v: &Value, place: &str) -> Result<[f64; 2], String> {
    let a = array(v, place)?;
    if a.len() < 2 {
        return Err(format!("geometry `{place}` has fewer than 2 coordinates"));
    }
    let x = a[0].as_f64().filter(|x| x.is_finite());
    let y = a[1].as_f64().filter(|y| y.is_finite());
    match (x, y) {
        (Some(x), Some(y)) => Ok([x, y]),
        _ => Err(format!("geometry `{place}` is not a finite number pair")),
    }
}

fn line(v: &Value, place: &str) -> Result<Vec<[f64; 2]>, String> {
    let pts = array(v, place)?
        .iter()
        .enumerate()
        .map(|(i, p)| position(p, &format!("{place}[{i}]")))
        .collect::<Result<Vec<_>, _>>()?;
    if super::geometry::dedup_points(&pts).len() < 2 {
        return Err(format!("geometry `{place}`: a line needs at least 2 distinct points"));
    }
    Ok(pts)
}

fn polygon(v: &Value, place: &str) -> Result<Vec<Vec<[f64; 2]>>, String> {
    let rings = array(v, place)?;
    if rings.is_empty() {
        return Err(format!("geometry `{place}`: a polygon needs an outer ring"));
    }
    rings
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let ring_place = format!("{place}[{i}]");
            let pts = array(r, &ring_place)?
                .iter()
                .enumerate()
                .map(|(j, p)| position(p, &format!("{ring_place}[{j}]")))
                .collect::<Result<Vec<_>, _>>()?;
            let open = super::geometry::open_ring(&pts);
            if super::geometry::dedup_points(open).len() < 3 || super::geometry::ring_signed_area(open).abs() < 1e-12 {
                return Err(format!("geometry `{ring_place}`: a ring needs 3 or more points enclosing an area"));
            }
            Ok(open.to_vec())
        })
        .collect()
}
