//! Typed stage options: declared once per stage with type, unit, default and doc; parsed from
//! TOML profiles or `--set key=value`; unknown keys and ill-typed values are errors.
use crate::error::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OptKind {
    Float,
    Int,
    Bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum OptValue {
    Float(f64),
    Int(i64),
    Bool(bool),
}

impl std::fmt::Display for OptValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            OptValue::Float(v) => write!(f, "{v}"),
            OptValue::Int(v) => write!(f, "{v}"),
            OptValue::Bool(v) => write!(f, "{v}"),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct OptionSpec {
    pub name: &'static str,
    pub kind: OptKind,
    /// Unit of the value ("m", "deg", "" for none).
    pub unit: &'static str,
    pub default: OptValue,
    /// Inclusive valid range for numbers.
    pub min: f64,
    pub max: f64,
    pub doc: &'static str,
}

/// Resolved options of one stage: every declared option has a value.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Options {
    pub stage: String,
    pub values: BTreeMap<String, OptValue>,
}

impl Options {
    /// Defaults for every option of `specs`.
    pub fn defaults(stage: &str, specs: &[OptionSpec]) -> Self {
        Options { stage: stage.to_string(), values: specs.iter().map(|s| (s.name.to_string(), s.default)).collect() }
    }

    /// Applies one raw setting (from TOML or `key=value`), checking name, type and range.
    /// `context` names where the value came from (a profile path and table, or `--set`).
    pub fn set(&mut self, specs: &[OptionSpec], key: &str, raw: RawValue, context: &str) -> Result<()> {
        let spec = specs.iter().find(|s| s.name == key).ok_or_else(|| {
            let names: Vec<&str> = specs.iter().map(|s| s.name).collect();
            let hint =
                crate::util::did_you_mean(key, &names).map(|s| format!("did you mean `{s}`? ")).unwrap_or_default();
            Error::option(
                context,
                key,
                format!("unknown option of stage `{}`; {hint}options are: {}", self.stage, names.join(", ")),
            )
        })?;
        let value = match (spec.kind, raw) {
            (OptKind::Float, RawValue::Float(v)) => OptValue::Float(v),
            (OptKind::Float, RawValue::Int(v)) => OptValue::Float(v as f64),
            (OptKind::Int, RawValue::Int(v)) => OptValue::Int(v),
            (OptKind::Bool, RawValue::Bool(v)) => OptValue::Bool(v),
            (OptKind::Float | OptKind::Int | OptKind::Bool, RawValue::Text(t)) => {
                parse_text(spec, &t).ok_or_else(|| {
                    Error::option(context, key, format!("`{t}` is not a valid {:?}", spec.kind).to_lowercase())
                })?
            }
            (kind, other) => {
                return Err(Error::option(context, key, format!("expected {kind:?}, got {other:?}").to_lowercase()));
            }
        };
        let num = match value {
            OptValue::Float(v) => Some(v),
            OptValue::Int(v) => Some(v as f64),
            OptValue::Bool(_) => None,
        };
        if let Some(v) = num
            && (!v.is_finite() || v < spec.min || v > spec.max)
        {
            return Err(Error::option(
                context,
                key,
                format!("{v} is outside the valid range {} .. {} {}", spec.min, spec.max, spec.unit)
                    .trim_end()
                    .to_string(),
            ));
        }
        self.values.insert(key.to_string(), value);
        Ok(())
    }

    pub fn f64(&self, key: &str) -> f64 {
        match self.values.get(key) {
            Some(OptValue::Float(v)) => *v,
            Some(OptValue::Int(v)) => *v as f64,
            other => {
                panic!("stage {}: option {key} is {other:?} (stage code asked for an undeclared option)", self.stage)
            }
        }
    }
    pub fn usize(&self, key: &str) -> usize {
        match self.values.get(key) {
            Some(OptValue::Int(v)) => *v as usize,
            other => {
                panic!("stage {}: option {key} is {other:?} (stage code asked for an undeclared option)", self.stage)
            }
        }
    }
    pub fn bool(&self, key: &str) -> bool {
        match self.values.get(key) {
            Some(OptValue::Bool(v)) => *v,
            other => {
                panic!("stage {}: option {key} is {other:?} (stage code asked for an undeclared option)", self.stage)
            }
        }
    }
    /// Stable text form for cache keys.
    pub fn cache_key(&self) -> String {
        let mut s = self.stage.clone();
        for (k, v) in &self.values {
            s.push_str(&format!(";{k}={v}"));
        }
        s
    }
}

/// A value before it is checked against a spec.
#[derive(Debug, Clone, PartialEq)]
pub enum RawValue {
    Float(f64),
    Int(i64),
    Bool(bool),
    Text(String),
}

impl RawValue {
    pub fn from_toml(v: &toml::Value) -> Option<Self> {
        match v {
            toml::Value::Float(f) => Some(RawValue::Float(*f)),
            toml::Value::Integer(i) => Some(RawValue::Int(*i)),
            toml::Value::Boolean(b) => Some(RawValue::Bool(*b)),
            toml::Value::String(s) => Some(RawValue::Text(s.clone())),
            _ => None,
        }
    }
}

fn parse_text(spec: &OptionSpec, t: &str) -> Option<OptValue> {
    let t = t.trim();
    // Accept a trailing unit matching the spec ("0.05m", "30 deg").
    let t = if !spec.unit.is_empty() { t.strip_suffix(spec.unit).map(str::trim).unwrap_or(t) } else { t };
    match spec.kind {
        OptKind::Float => t.parse().ok().map(OptValue::Float),
        OptKind::Int => t.parse().ok().map(OptValue::Int),
        OptKind::Bool => t.parse().ok().map(OptValue::Bool),
    }
}

/// Parses `key=value` from the command line.
pub fn parse_set(s: &str) -> Result<(String, RawValue)> {
    let (k, v) = s.split_once('=').ok_or_else(|| Error::usage(format!("--set `{s}`: expected key=value")))?;
    Ok((k.trim().to_string(), RawValue::Text(v.trim().to_string())))
}

#[cfg(test)]
mod tests {
    use super::*;
    const SPECS: &[OptionSpec] = &[OptionSpec {
        name: "edge",
        kind: OptKind::Float,
        unit: "m",
        default: OptValue::Float(0.05),
        min: 0.001,
        max: 10.0,
        doc: "voxel edge",
    }];
    #[test]
    fn unknown_and_bad_values_are_errors() {
        let mut o = Options::defaults("voxel", SPECS);
        assert_eq!(o.f64("edge"), 0.05);
        o.set(SPECS, "edge", RawValue::Text("0.1 m".into()), "--set").unwrap();
        assert_eq!(o.f64("edge"), 0.1);
        let e = o.set(SPECS, "edg", RawValue::Float(0.1), "p.toml [voxel]").unwrap_err().to_string();
        assert!(e.contains("did you mean `edge`"), "{e}");
        let e = o.set(SPECS, "edge", RawValue::Float(-1.0), "p.toml [voxel]").unwrap_err().to_string();
        assert!(e.contains("outside"), "{e}");
        assert!(o.set(SPECS, "edge", RawValue::Bool(true), "x").is_err());
    }
}
