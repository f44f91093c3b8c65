//! Physical dimensions and units of rule literals: checked at compile time and converted to the
//! registry's base units (m, m², degrees, points per m²).
use crate::features::Dim;

/// Exponents of the base dimensions. Ratios and counts are dimensionless.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Dims {
    pub len: i8,
    pub ang: i8,
    pub inten: i8,
    pub px: i8,
    pub time: i8,
}

impl Dims {
    pub const NONE: Dims = Dims { len: 0, ang: 0, inten: 0, px: 0, time: 0 };
    pub const LENGTH: Dims = Dims { len: 1, ..Dims::NONE };

    pub fn of(dim: Dim) -> Dims {
        match dim {
            Dim::Length => Dims { len: 1, ..Dims::NONE },
            Dim::Area => Dims { len: 2, ..Dims::NONE },
            Dim::Angle => Dims { ang: 1, ..Dims::NONE },
            Dim::Ratio | Dim::Count => Dims::NONE,
            Dim::Density => Dims { len: -2, ..Dims::NONE },
            Dim::Intensity => Dims { inten: 1, ..Dims::NONE },
        }
    }
    pub fn mul(self, o: Dims) -> Dims {
        Dims {
            len: self.len.saturating_add(o.len),
            ang: self.ang.saturating_add(o.ang),
            inten: self.inten.saturating_add(o.inten),
            px: self.px.saturating_add(o.px),
            time: self.time.saturating_add(o.time),
        }
    }
    pub fn div(self, o: Dims) -> Dims {
        self.mul(Dims {
            len: o.len.saturating_neg(),
            ang: o.ang.saturating_neg(),
            inten: o.inten.saturating_neg(),
            px: o.px.saturating_neg(),
            time: o.time.saturating_neg(),
        })
    }
    pub fn is_none(self) -> bool {
        self == Dims::NONE
    }

    /// A human name: "a length (m)", "an area (m²)", "a pure number".
    pub fn describe(self) -> String {
        match self {
            d if d == Dims::NONE => "a pure number".into(),
            Dims { len: 1, ang: 0, inten: 0, px: 0, time: 0 } => "a length (m)".into(),
            Dims { len: 2, ang: 0, inten: 0, px: 0, time: 0 } => "an area (m²)".into(),
            Dims { len: -2, ang: 0, inten: 0, px: 0, time: 0 } => "a density (pts/m²)".into(),
            Dims { len: 0, ang: 1, inten: 0, px: 0, time: 0 } => "an angle (deg)".into(),
            Dims { len: 0, ang: 0, inten: 1, px: 0, time: 0 } => "an intensity (sensor units)".into(),
            Dims { len: 0, ang: 0, inten: 0, px: 1, time: 0 } => "a pixel count (px)".into(),
            Dims { len: 0, ang: 0, inten: 0, px: 0, time: 1 } => "a time (s)".into(),
            d => format!("a quantity in {}", d.symbol()),
        }
    }

    /// Base-unit symbol: "m", "m²", "deg", "m^-2 deg" …
    pub fn symbol(self) -> String {
        let mut parts = Vec::new();
        for (name, e) in [("m", self.len), ("deg", self.ang), ("I", self.inten), ("px", self.px), ("s", self.time)] {
            match e {
                0 => {}
                1 => parts.push(name.to_string()),
                2 if name == "m" => parts.push("m²".to_string()),
                e => parts.push(format!("{name}^{e}")),
            }
        }
        if parts.is_empty() { String::new() } else { parts.join(" ") }
    }

    /// Units a user may write for this dimension (for hints).
    pub fn suggestion(self) -> &'static str {
        match self {
            Dims { len: 1, ang: 0, inten: 0, px: 0, time: 0 } => "m, cm or mm",
            Dims { len: 2, ang: 0, inten: 0, px: 0, time: 0 } => "m² or cm²",
            Dims { len: -2, ang: 0, inten: 0, px: 0, time: 0 } => "pts/m²",
            Dims { len: 0, ang: 1, inten: 0, px: 0, time: 0 } => "deg, ° or rad",
            Dims { len: 0, ang: 0, inten: 0, px: 1, time: 0 } => "px",
            Dims { len: 0, ang: 0, inten: 0, px: 0, time: 1 } => "s",
            d if d.is_none() => "no unit (or %)",
            _ => "a matching unit",
        }
    }
}

/// Scale to base units and dimension of a unit as written; `None` if unknown.
pub fn unit(symbol: &str) -> Option<(f64, Dims)> {
    let l = |e: i8| Dims { len: e, ..Dims::NONE };
    Some(match symbol {
        "m" => (1.0, l(1)),
        "cm" => (0.01, l(1)),
        "mm" => (0.001, l(1)),
        "km" => (1000.0, l(1)),
        "m²" | "m2" => (1.0, l(2)),
        "cm²" | "cm2" => (1.0e-4, l(2)),
        "pts/m²" | "pts/m2" | "/m²" | "/m2" => (1.0, l(-2)),
        "deg" | "°" => (1.0, Dims { ang: 1, ..Dims::NONE }),
        "rad" => (180.0 / std::f64::consts::PI, Dims { ang: 1, ..Dims::NONE }),
        "%" => (0.01, Dims::NONE),
        "px" => (1.0, Dims { px: 1, ..Dims::NONE }),
        "s" => (1.0, Dims { time: 1, ..Dims::NONE }),
        _ => return None,
    })
}

/// Formats a base-unit value with its unit symbol, stably (for docs, explain, warnings).
pub fn fmt_quantity(v: f64, d: Dims) -> String {
    let num = fmt_num(v);
    let sym = d.symbol();
    if sym.is_empty() { num } else { format!("{num} {sym}") }
}

/// Stable short float formatting: up to 4 significant decimals, no trailing zeros.
pub fn fmt_num(v: f64) -> String {
    if v.is_nan() {
        return "unknown".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { "∞".into() } else { "-∞".into() };
    }
    if v != 0.0 && (v.abs() >= 1.0e6 || v.abs() < 1.0e-4) {
        return format!("{v:.3e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.to_string() }
}
