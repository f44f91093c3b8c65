//! The compiled classification program and its evaluator: the hot path.
//!
//! A predicate is a list of *terms* — `operand ∈ interval` — combined by a small postfix program
//! of `and`/`or`/`not`. An operand is a feature index, a ratio of two features, or a few
//! arithmetic instructions; constants and units were folded by the compiler, so evaluation does no
//! lookups and no allocation. A pure conjunction (the common case) is evaluated as a straight list
//! with early exit.
use crate::features::N_FEATURES;

/// Arithmetic instructions of an operand (postfix, evaluated on a fixed-size stack).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AOp {
    Feat(u16),
    Const(f64),
    Add,
    Sub,
    Mul,
    Div,
    Neg,
}

/// Deepest arithmetic stack the compiler accepts.
pub const MAX_STACK: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Operand {
    Feature(u16),
    Ratio(u16, u16),
    /// `start..start+len` in the rule set's code vector.
    Code(u32, u32),
}

/// One comparison: `lo (<|<=) operand (<|<=) hi`, or `operand != lo`.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    pub operand: Operand,
    pub lo: f64,
    pub hi: f64,
    pub lo_incl: bool,
    pub hi_incl: bool,
    pub not_equal: bool,
    /// Scale that normalises the margin (see `margin`).
    pub scale: f64,
}

#[inline(always)]
pub fn eval_code(code: &[AOp], f: &[f64; N_FEATURES]) -> f64 {
    let mut stack = [0.0f64; MAX_STACK];
    let mut sp = 0usize;
    for op in code {
        match *op {
            AOp::Feat(i) => {
                stack[sp] = f[i as usize];
                sp += 1;
            }
            AOp::Const(c) => {
                stack[sp] = c;
                sp += 1;
            }
            AOp::Neg => stack[sp - 1] = -stack[sp - 1],
            bin => {
                sp -= 1;
                let b = stack[sp];
                let a = &mut stack[sp - 1];
                *a = match bin {
                    AOp::Add => *a + b,
                    AOp::Sub => *a - b,
                    AOp::Mul => *a * b,
                    _ => *a / b,
                };
            }
        }
    }
    if sp == 0 { f64::NAN } else { stack[sp - 1] }
}

impl Term {
    #[inline(always)]
    pub fn value(&self, code: &[AOp], f: &[f64; N_FEATURES]) -> f64 {
        match self.operand {
            Operand::Feature(i) => f[i as usize],
            Operand::Ratio(a, b) => f[a as usize] / f[b as usize],
            Operand::Code(s, l) => eval_code(&code[s as usize..(s + l) as usize], f),
        }
    }

    /// Whether the term holds for `v`; false for NaN (unknown) whatever the operator.
    #[inline(always)]
    pub fn holds(&self, v: f64) -> bool {
        if self.not_equal {
            return !v.is_nan() && v != self.lo;
        }
        let above = if self.lo_incl { v >= self.lo } else { v > self.lo };
        let below = if self.hi_incl { v <= self.hi } else { v < self.hi };
        above & below
    }

    /// Signed normalised margin: > 0 inside (1 at the centre of a two-sided range), < 0 outside,
    /// −∞ for an unknown value. One-sided: distance beyond the threshold / `scale` (|threshold|,
    /// or one base unit for a zero threshold).
    pub fn margin(&self, v: f64) -> f64 {
        if v.is_nan() {
            return f64::NEG_INFINITY;
        }
        if self.not_equal {
            return (v - self.lo).abs() / self.scale - if v == self.lo { 1.0 } else { 0.0 };
        }
        let from_lo = if self.lo.is_finite() { (v - self.lo) / self.scale } else { f64::INFINITY };
        let from_hi = if self.hi.is_finite() { (self.hi - v) / self.scale } else { f64::INFINITY };
        let m = from_lo.min(from_hi);
        if m.is_infinite() && m > 0.0 { f64::MAX } else { m }
    }
}

/// A term of a plain conjunction, copied next to its class for the fast path: closed bounds
/// (open ones moved one ulp inwards), so the test is two comparisons; NaN fails both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastTerm {
    pub operand: Operand,
    pub lo: f64,
    pub hi: f64,
}

impl FastTerm {
    pub fn of(t: &Term) -> Option<FastTerm> {
        if t.not_equal {
            return None;
        }
        let lo = if t.lo_incl || t.lo.is_infinite() { t.lo } else { t.lo.next_up() };
        let hi = if t.hi_incl || t.hi.is_infinite() { t.hi } else { t.hi.next_down() };
        Some(FastTerm { operand: t.operand, lo, hi })
    }
}

/// Postfix boolean instructions over term results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BOp {
    Term(u32),
    And,
    Or,
    Not,
}

/// Deepest boolean stack the compiler accepts (bits of a u64).
pub const MAX_BOOL_STACK: usize = 64;

/// A compiled predicate.
#[derive(Debug, Clone, PartialEq)]
pub struct Predicate {
    pub code: Vec<BOp>,
    /// Set when the predicate is a plain conjunction of these terms.
    pub conjunction: Option<Vec<u32>>,
    /// The same conjunction as contiguous closed-interval terms (empty when not applicable).
    pub fast: Vec<FastTerm>,
}

impl Predicate {
    #[inline]
    pub fn holds(&self, terms: &[Term], code: &[AOp], f: &[f64; N_FEATURES]) -> bool {
        if !self.fast.is_empty() {
            for t in &self.fast {
                let v = match t.operand {
                    Operand::Feature(i) => f[i as usize],
                    Operand::Ratio(a, b) => f[a as usize] / f[b as usize],
                    Operand::Code(s, l) => eval_code(&code[s as usize..(s + l) as usize], f),
                };
                if !(v >= t.lo && v <= t.hi) {
                    return false;
                }
            }
            return true;
        }
        if let Some(list) = &self.conjunction {
            for &t in list {
                let t = &terms[t as usize];
                if !t.holds(t.value(code, f)) {
                    return false;
                }
            }
            return true;
        }
        let mut bits: u64 = 0;
        let mut sp = 0u32;
        for op in &self.code {
            match *op {
                BOp::Term(t) => {
                    let t = &terms[t as usize];
                    let b = t.holds(t.value(code, f)) as u64;
                    bits = (bits << 1) | b;
                    sp += 1;
                }
                BOp::Not => bits ^= 1,
                BOp::And => {
                    let b = bits & 1;
                    bits >>= 1;
                    bits = (bits & !1) | (bits & b);
                    sp -= 1;
                }
                BOp::Or => {
                    let b = bits & 1;
                    bits >>= 1;
                    bits |= b;
                    sp -= 1;
                }
            }
        }
        sp > 0 && bits & 1 == 1
    }

    /// The predicate's margin: `and` takes the smallest, `or` the largest, `not` negates.
    pub fn margin(&self, terms: &[Term], code: &[AOp], f: &[f64; N_FEATURES]) -> f64 {
        let mut stack = [0.0f64; MAX_BOOL_STACK];
        let mut sp = 0usize;
        for op in &self.code {
            match *op {
                BOp::Term(t) => {
                    let t = &terms[t as usize];
                    stack[sp] = t.margin(t.value(code, f));
                    sp += 1;
                }
                BOp::Not => stack[sp - 1] = -stack[sp - 1],
                BOp::And => {
                    sp -= 1;
                    stack[sp - 1] = stack[sp - 1].min(stack[sp]);
                }
                BOp::Or => {
                    sp -= 1;
                    stack[sp - 1] = stack[sp - 1].max(stack[sp]);
                }
            }
        }
        if sp == 0 { f64::NEG_INFINITY } else { stack[sp - 1] }
    }
}

/// The share of a classification's confidence its evidence supports: 1 − e^(−points / support)
/// (63 % at `support` points, 95 % at three times as many); 1 without a `support`. A shape read
/// from a dozen returns may be anything the scan happened to cut; one read from hundreds is what
/// it looks like.
pub fn evidence_share(points: f64, support: Option<f64>) -> f64 {
    match support {
        Some(s) if points.is_finite() => 1.0 - (-points.max(0.0) / s).exp(),
        Some(_) => 0.0,
        None => 1.0,
    }
}

/// A class's confidence in a piece: the logistic of its margin, times the share its evidence
/// supports, through its `calibrate` knots.
pub fn class_confidence(margin: f64, points: f64, steepness: f64, support: Option<f64>, knots: &[(f64, f64)]) -> f64 {
    calibrated(confidence_from_margin(margin, steepness) * evidence_share(points, support), knots)
}

/// A rule confidence mapped through a class's `calibrate` knots (rule confidence, observed
/// precision): linear between knots, the nearest knot's precision beyond them; unchanged
/// without knots.
pub fn calibrated(raw: f64, knots: &[(f64, f64)]) -> f64 {
    let (Some(first), Some(last)) = (knots.first(), knots.last()) else {
        return raw;
    };
    if raw <= first.0 {
        return first.1;
    }
    if raw >= last.0 {
        return last.1;
    }
    let k = knots.partition_point(|(r, _)| *r <= raw);
    let ((r0, p0), (r1, p1)) = (knots[k - 1], knots[k]);
    p0 + (p1 - p0) * (raw - r0) / (r1 - r0)
}

/// Confidence from a margin: the logistic `1 / (1 + e^(−k·m))`, so 0.5 at a threshold and
/// approaching 1 deep inside every range; `k` is the class's `confidence` steepness.
pub fn confidence_from_margin(margin: f64, steepness: f64) -> f64 {
    if margin.is_nan() {
        return 0.0;
    }
    let x = (steepness * margin).clamp(-60.0, 60.0);
    1.0 / (1.0 + (-x).exp())
}
