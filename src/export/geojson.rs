//! `features.geojson`: a FeatureCollection with one Feature per candidate, in the survey's projected
//! coordinates, with the (GeoJSON 2008) top-level `crs` member naming the EPSG code — RFC 7946
//! dropped `crs` and assumes WGS 84, but HD-map users need the projected frame and GDAL/QGIS honour
//! the member. Output is byte-stable: structs serialise in declaration order, every number is
//! rounded to `DECIMALS` places, and each feature sits on its own line (diff-friendly).
//!
//! `read_candidates` is the inverse, used by `rules diff`, review and `eval`; it is strict (every
//! property the writer writes is required) and names the file, the feature index and the field.
use super::{ReviewFields, candidate_place, round_fixed, validate};
use crate::error::{Error, Result};
use crate::model::{Candidate, Crs, Geometry, MarkingClass};
use serde::Serialize;
use serde_json::{Map, Value};
use std::path::Path;

/// Prefix of the OGC URN that names an EPSG CRS in the `crs` member.
const EPSG_URN: &str = "urn:ogc:def:crs:EPSG::";

#[derive(Serialize)]
struct NamedCrs {
    #[serde(rename = "type")]
    kind: &'static str,
    properties: CrsName,
}

#[derive(Serialize)]
struct CrsName {
    name: String,
}

#[derive(Serialize)]
struct FeatureOut<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    properties: PropertiesOut<'a>,
    geometry: GeometryOut,
}

/// Property order here is the order in the file.
#[derive(Serialize)]
struct PropertiesOut<'a> {
    /// Exports of a reviewed project only: the project feature id and review status.
    #[serde(skip_serializing_if = "Option::is_none")]
    fid: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    status: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    subtype: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lane: Option<&'a str>,
    id: &'a str,
    class: &'static str,
    layer: &'a str,
    confidence: f64,
    rule: &'a str,
    standard: &'a str,
    length: f64,
    width: f64,
    aspect: f64,
    heading_deg: f64,
    points: u64,
    mean_intensity: f64,
    station: f64,
    offset: f64,
    /// Lane lines only: written (possibly `null` = unknown) for them, absent for other classes.
    #[serde(skip_serializing_if = "Option::is_none")]
    style: Option<Option<&'a str>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    color: Option<Option<&'a str>>,
}

#[derive(Serialize)]
#[serde(tag = "type", content = "coordinates")]
enum GeometryOut {
    LineString(Vec<[f64; 3]>),
    Polygon(Vec<Vec<[f64; 3]>>),
}

fn rounded_points(points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    points.iter().map(|p| p.map(round_fixed)).collect()
}

fn feature_out<'a>(candidate: &'a Candidate, review: Option<&'a ReviewFields>) -> FeatureOut<'a> {
    let linear = candidate.class.is_linear() || candidate.style.is_some() || candidate.color.is_some();
    let geometry = match &candidate.geometry {
        Geometry::LineString(p) => GeometryOut::LineString(rounded_points(p)),
        Geometry::Polygon(p) => GeometryOut::Polygon(vec![rounded_points(p)]),
    };
    FeatureOut {
        kind: "Feature",
        properties: PropertiesOut {
            fid: review.map(|r| r.fid),
            status: review.map(|r| r.status.as_str()),
            subtype: review.map(|r| r.subtype.as_str()).filter(|v| !v.is_empty()),
            lane: review.map(|r| r.lane.as_str()).filter(|v| !v.is_empty()),
            id: &candidate.id,
            class: candidate.class.as_str(),
            layer: &candidate.layer,
            confidence: round_fixed(candidate.confidence),
            rule: &candidate.rule,
            standard: &candidate.standard,
            length: round_fixed(candidate.length),
            width: round_fixed(candidate.width),
            aspect: round_fixed(candidate.aspect),
            heading_deg: round_fixed(candidate.heading_deg),
            points: candidate.points,
            mean_intensity: round_fixed(candidate.mean_intensity),
            station: round_fixed(candidate.station),
            offset: round_fixed(candidate.offset),
            style: linear.then_some(candidate.style.as_deref()),
            color: linear.then_some(candidate.color.as_deref()),
        },
        geometry,
    }
}

/// Writes `candidates` (in the given order) as a FeatureCollection, atomically. `crs` without an
/// EPSG code gives no `crs` member (GeoJSON can only name a CRS, not embed WKT).
pub fn write(path: &Path, candidates: &[Candidate], crs: Option<&Crs>) -> Result<()> {
    for (i, c) in candidates.iter().enumerate() {
        validate(c).map_err(|m| Error::input(path, candidate_place(i, c), m))?;
    }
    let items: Vec<(&Candidate, Option<&ReviewFields>)> = candidates.iter().map(|c| (c, None)).collect();
    let bytes = items_to_bytes(&items, crs).map_err(|e| Error::input(path, "serialising", e.to_string()))?;
    crate::util::write_atomic(path, &bytes)
}

/// `write` for a reviewed map: each feature's properties start with its `fid` and `status`.
pub fn write_reviewed(path: &Path, features: &[(Candidate, ReviewFields)], crs: Option<&Crs>) -> Result<()> {
    for (i, (c, _)) in features.iter().enumerate() {
        validate(c).map_err(|m| Error::input(path, candidate_place(i, c), m))?;
    }
    let items: Vec<(&Candidate, Option<&ReviewFields>)> = features.iter().map(|(c, r)| (c, Some(r))).collect();
    let bytes = items_to_bytes(&items, crs).map_err(|e| Error::input(path, "serialising", e.to_string()))?;
    crate::util::write_atomic(path, &bytes)
}

/// The exact bytes `write` puts in the file (candidates must already be valid).
#[cfg(test)]
fn to_bytes(candidates: &[Candidate], crs: Option<&Crs>) -> serde_json::Result<Vec<u8>> {
    let items: Vec<(&Candidate, Option<&ReviewFields>)> = candidates.iter().map(|c| (c, None)).collect();
    items_to_bytes(&items, crs)
}

fn items_to_bytes(
    candidates: &[(&Candidate, Option<&ReviewFields>)],
    crs: Option<&Crs>,
) -> serde_json::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(512 + candidates.len() * 700);
    out.extend_from_slice(br#"{"type":"FeatureCollection","#);
    if let Some(code) = crs.and_then(|c| c.epsg) {
        out.extend_from_slice(br#""crs":"#);
        let named = NamedCrs { kind: "name", properties: CrsName { name: format!("{EPSG_URN}{code}") } };
        serde_json::to_writer(&mut out, &named)?;
        out.push(b',');
    }
    out.extend_from_slice(br#""features":["#);
    for (i, (c, r)) in candidates.iter().enumerate() {
        out.extend_from_slice(if i == 0 { b"\n" } else { b",\n" });
        serde_json::to_writer(&mut out, &feature_out(c, *r))?;
    }
    out.extend_from_slice(b"\n]}\n");
    Ok(out)
}

/// What a features file holds: the candidates and the CRS its `crs` member names.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureFile {
    pub candidates: Vec<Candidate>,
    pub crs: Option<Crs>,
}

/// Reads the candidates of a file written by `write` (or any FeatureCollection with the same
/// properties).
pub fn read_candidates(path: &Path) -> Result<Vec<Candidate>> {
    Ok(read(path)?.candidates)
}

/// Reads candidates and the declared CRS.
pub fn read(path: &Path) -> Result<FeatureFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let root: Value = serde_json::from_slice(&bytes).map_err(|e| {
        Error::input(path, format!("line {} column {}", e.line(), e.column()), format!("not valid JSON: {e}"))
    })?;
    let top = root.as_object().ok_or_else(|| Error::input(path, "top level", "expected a JSON object"))?;
    match top.get("type").and_then(Value::as_str) {
        Some("FeatureCollection") => {}
        other => {
            return Err(Error::input(
                path,
                "`type`",
                format!("expected \"FeatureCollection\", found {}", describe(other)),
            ));
        }
    }
    let crs = match top.get("crs") {
        None | Some(Value::Null) => None,
        Some(v) => Some(parse_crs(v).map_err(|m| Error::input(path, "`crs`", m))?),
    };
    let features = top
        .get("features")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::input(path, "`features`", "expected an array of features"))?;
    let candidates = features
        .iter()
        .enumerate()
        .map(|(i, f)| {
            parse_feature(f).map_err(|(field, message)| {
                let id = f.pointer("/properties/id").and_then(Value::as_str);
                let place = match (id, field.is_empty()) {
                    (Some(id), false) => format!("features[{i}] (`{id}`), {field}"),
                    (None, false) => format!("features[{i}], {field}"),
                    (Some(id), true) => format!("features[{i}] (`{id}`)"),
                    (None, true) => format!("features[{i}]"),
                };
                Error::input(path, place, message)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(FeatureFile { candidates, crs })
}

fn describe(v: Option<&str>) -> String {
    v.map_or_else(|| "nothing".to_string(), |s| format!("\"{s}\""))
}

fn parse_crs(v: &Value) -> std::result::Result<Crs, String> {
    let name = v
        .pointer("/properties/name")
        .and_then(Value::as_str)
        .ok_or("expected {\"type\":\"name\",\"properties\":{\"name\":\"urn:ogc:def:crs:EPSG::NNNN\"}}")?;
    let digits = name
        .strip_prefix(EPSG_URN)
        .or_else(|| name.strip_prefix("EPSG:"))
        .or_else(|| name.strip_prefix("urn:ogc:def:crs:EPSG:")) // the older URN form with an empty version
        .ok_or_else(|| format!("`{name}` does not name an EPSG CRS"))?;
    let code: u32 =
        digits.trim_start_matches(':').parse().map_err(|_| format!("`{name}`: `{digits}` is not an EPSG code"))?;
    Ok(Crs::from_epsg(code))
}

type FieldError = (String, String);

fn field_err(field: impl Into<String>, message: impl Into<String>) -> FieldError {
    (field.into(), message.into())
}

fn parse_feature(f: &Value) -> std::result::Result<Candidate, FieldError> {
    let obj = f.as_object().ok_or_else(|| field_err("", "expected a Feature object"))?;
    if obj.get("type").and_then(Value::as_str) != Some("Feature") {
        return Err(field_err("`type`", "expected \"Feature\""));
    }
    let props = obj
        .get("properties")
        .and_then(Value::as_object)
        .ok_or_else(|| field_err("`properties`", "expected an object"))?;
    let geometry = parse_geometry(obj.get("geometry"))?;
    let class_name = string(props, "class")?;
    let class = MarkingClass::parse(&class_name).ok_or_else(|| {
        let names: Vec<&str> = MarkingClass::ALL.iter().map(|c| c.as_str()).collect();
        let hint = crate::util::did_you_mean(&class_name, &names)
            .map(|s| format!(" (did you mean `{s}`?)"))
            .unwrap_or_default();
        field_err("property `class`", format!("unknown class `{class_name}`{hint}; known: {}", names.join(", ")))
    })?;
    Ok(Candidate {
        id: string(props, "id")?,
        class,
        layer: string(props, "layer")?,
        confidence: number(props, "confidence")?,
        rule: string(props, "rule")?,
        standard: string(props, "standard")?,
        length: number(props, "length")?,
        width: number(props, "width")?,
        aspect: number(props, "aspect")?,
        heading_deg: number(props, "heading_deg")?,
        points: count(props, "points")?,
        mean_intensity: number(props, "mean_intensity")?,
        style: optional_string(props, "style")?,
        color: optional_string(props, "color")?,
        geometry,
        station: number(props, "station")?,
        offset: number(props, "offset")?,
    })
}

fn property<'a>(props: &'a Map<String, Value>, name: &str) -> std::result::Result<&'a Value, FieldError> {
    props.get(name).ok_or_else(|| field_err(format!("property `{name}`"), "missing"))
}

fn string(props: &Map<String, Value>, name: &str) -> std::result::Result<String, FieldError> {
    match property(props, name)? {
        Value::String(s) => Ok(s.clone()),
        other => Err(field_err(format!("property `{name}`"), format!("expected a string, found {other}"))),
    }
}

fn optional_string(props: &Map<String, Value>, name: &str) -> std::result::Result<Option<String>, FieldError> {
    match props.get(name) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::String(s)) => Ok(Some(s.clone())),
        Some(other) => {
            Err(field_err(format!("property `{name}`"), format!("expected a string or null, found {other}")))
        }
    }
}

fn number(props: &Map<String, Value>, name: &str) -> std::result::Result<f64, FieldError> {
    property(props, name)?
        .as_f64()
        .ok_or_else(|| field_err(format!("property `{name}`"), format!("expected a number, found {}", props[name])))
}

fn count(props: &Map<String, Value>, name: &str) -> std::result::Result<u64, FieldError> {
    let v = property(props, name)?;
    v.as_u64()
        .ok_or_else(|| field_err(format!("property `{name}`"), format!("expected a non-negative integer, found {v}")))
}

fn parse_geometry(g: Option<&Value>) -> std::result::Result<Geometry, FieldError> {
    let g = g.and_then(Value::as_object).ok_or_else(|| field_err("`geometry`", "expected a geometry object"))?;
    let kind = g.get("type").and_then(Value::as_str).unwrap_or("");
    let coords = g.get("coordinates").ok_or_else(|| field_err("`geometry.coordinates`", "missing"))?;
    match kind {
        "LineString" => {
            let line = positions(coords, "geometry.coordinates")?;
            if line.len() < 2 {
                return Err(field_err(
                    "`geometry.coordinates`",
                    format!("a LineString needs at least 2 positions, found {}", line.len()),
                ));
            }
            Ok(Geometry::LineString(line))
        }
        "Polygon" => {
            let rings =
                coords.as_array().ok_or_else(|| field_err("`geometry.coordinates`", "expected an array of rings"))?;
            match rings.len() {
                0 => Err(field_err("`geometry.coordinates`", "a Polygon needs an outer ring")),
                1 => {
                    let ring = positions(&rings[0], "geometry.coordinates[0]")?;
                    if ring.len() < 4 || ring.first() != ring.last() {
                        return Err(field_err(
                            "`geometry.coordinates[0]`",
                            "the outer ring must be closed and have at least 4 positions",
                        ));
                    }
                    Ok(Geometry::Polygon(ring))
                }
                n => Err(field_err(
                    "`geometry.coordinates`",
                    format!("polygons with holes are not supported ({n} rings)"),
                )),
            }
        }
        other => {
            Err(field_err("`geometry.type`", format!("expected \"LineString\" or \"Polygon\", found \"{other}\"")))
        }
    }
}

/// An array of 2-D or 3-D positions (a missing z reads as 0, as GeoJSON allows 2-D positions).
fn positions(v: &Value, field: &str) -> std::result::Result<Vec<[f64; 3]>, FieldError> {
    let arr = v.as_array().ok_or_else(|| field_err(format!("`{field}`"), "expected an array of positions"))?;
    arr.iter()
        .enumerate()
        .map(|(k, p)| {
            let bad =
                || field_err(format!("`{field}[{k}]`"), format!("expected [x, y] or [x, y, z] numbers, found {p}"));
            let nums = p.as_array().ok_or_else(bad)?;
            if !(2..=3).contains(&nums.len()) {
                return Err(bad());
            }
            let mut out = [0.0; 3];
            for (slot, n) in out.iter_mut().zip(nums) {
                *slot = n.as_f64().ok_or_else(bad)?;
            }
            Ok(out)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lane(id: &str) -> Candidate {
        Candidate {
            id: id.to_string(),
            class: MarkingClass::LaneLine,
            layer: "lane_lines".into(),
            confidence: 0.875,
            rule: "tw.lane.dashed".into(),
            standard: "TW-MOTC".into(),
            length: 4.012,
            width: 0.151,
            aspect: 26.57,
            heading_deg: 12.5,
            points: 812,
            mean_intensity: 201.25,
            style: Some("dashed".into()),
            color: None,
            geometry: Geometry::LineString(vec![[302_000.125, 2_770_000.5, 10.25], [302_001.0, 2_770_004.0, 10.3]]),
            station: 15.0,
            offset: -1.75,
        }
    }

    #[test]
    fn numbers_are_rounded_and_negative_zero_is_normalised() {
        let mut c = lane("a");
        c.offset = -0.0001;
        c.width = 0.15049999;
        let text = String::from_utf8(to_bytes(&[c], None).unwrap()).unwrap();
        assert!(text.contains(r#""offset":0.0"#), "{text}");
        assert!(text.contains(r#""width":0.15,"#), "{text}");
        assert!(!text.contains("\"crs\""));
        assert!(text.contains(r#""style":"dashed","color":null"#), "{text}");
    }

    #[test]
    fn crs_member_names_the_epsg_code() {
        let text = String::from_utf8(to_bytes(&[], Some(&Crs::from_epsg(3826))).unwrap()).unwrap();
        assert!(text.contains(r#""crs":{"type":"name","properties":{"name":"urn:ogc:def:crs:EPSG::3826"}}"#), "{text}");
        assert_eq!(
            parse_crs(&serde_json::json!({"type":"name","properties":{"name":"EPSG:3826"}})).unwrap().epsg,
            Some(3826)
        );
    }
}
