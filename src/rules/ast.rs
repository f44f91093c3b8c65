//! The typed syntax tree of a rule file. The parser builds it from pest's pairs (which never leave
//! `parser.rs`); the compiler checks and lowers it. Every node carries a `Span` into its file.

/// A byte range in one source file (`file` indexes the compiler's file table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Span {
    pub file: usize,
    pub start: usize,
    pub end: usize,
}

impl Span {
    pub fn to(self, other: Span) -> Span {
        Span { file: self.file, start: self.start.min(other.start), end: self.end.max(other.end) }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Ident {
    pub name: String,
    pub span: Span,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArithOp {
    Add,
    Sub,
    Mul,
    Div,
}

impl ArithOp {
    pub fn symbol(self) -> &'static str {
        match self {
            ArithOp::Add => "+",
            ArithOp::Sub => "-",
            ArithOp::Mul => "*",
            ArithOp::Div => "/",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A number with an optional unit as written (`0.30 m`, `60°`, `3`).
    Num {
        value: f64,
        unit: Option<Ident>,
        span: Span,
    },
    /// A feature or a named constant (resolved by the compiler).
    Name(Ident),
    Neg(Box<Expr>, Span),
    Bin(Box<Expr>, ArithOp, Box<Expr>, Span),
}

impl Expr {
    pub fn span(&self) -> Span {
        match self {
            Expr::Num { span, .. } | Expr::Neg(_, span) | Expr::Bin(_, _, _, span) => *span,
            Expr::Name(i) => i.span,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmpOp {
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
}

impl CmpOp {
    pub fn symbol(self) -> &'static str {
        match self {
            CmpOp::Lt => "<",
            CmpOp::Le => "<=",
            CmpOp::Gt => ">",
            CmpOp::Ge => ">=",
            CmpOp::Eq => "==",
            CmpOp::Ne => "!=",
        }
    }
    /// The operator seen from the other side (`a < b` ⇔ `b > a`).
    pub fn flipped(self) -> CmpOp {
        match self {
            CmpOp::Lt => CmpOp::Gt,
            CmpOp::Le => CmpOp::Ge,
            CmpOp::Gt => CmpOp::Lt,
            CmpOp::Ge => CmpOp::Le,
            other => other,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Range {
    pub lo: Expr,
    pub hi: Expr,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Pred {
    Compare { lhs: Expr, op: CmpOp, rhs: Expr, span: Span },
    InRange { value: Expr, range: Range, span: Span },
    And(Vec<Pred>, Span),
    Or(Vec<Pred>, Span),
    Not(Box<Pred>, Span),
}

impl Pred {
    pub fn span(&self) -> Span {
        match self {
            Pred::Compare { span, .. }
            | Pred::InRange { span, .. }
            | Pred::And(_, span)
            | Pred::Or(_, span)
            | Pred::Not(_, span) => *span,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct StringLit {
    pub value: String,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct StandardAst {
    pub id: StringLit,
    pub title: Option<StringLit>,
    pub version: Option<StringLit>,
    pub sources: Vec<StringLit>,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DeriveAst {
    pub attr: Ident,
    pub value: StringLit,
    /// `None` = `otherwise`.
    pub when: Option<Pred>,
    pub span: Span,
}

/// `group within D max A x B`: the class's pieces are parts of one marking (a glyph's strokes),
/// joined when their footprints lie within `D` of each other while the group's box fits `A × B`.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupAst {
    pub within: Expr,
    /// The two sides of the largest box, as written (either order).
    pub max: [Expr; 2],
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClassAst {
    pub name: Option<Ident>,
    pub output: Option<Ident>,
    pub layer: Option<StringLit>,
    pub priority: Option<Expr>,
    pub attrs: Vec<(Ident, StringLit)>,
    pub when: Vec<Pred>,
    pub derives: Vec<DeriveAst>,
    pub confidence: Option<Expr>,
    /// The `support N` of the class's `confidence` clause.
    pub support: Option<Expr>,
    /// The `calibrate` clause's knots (rule confidence, observed precision), with its span.
    pub calibrate: Option<(Vec<(Expr, Expr)>, Span)>,
    /// Every `group` clause (the compiler accepts one and reports the others).
    pub groups: Vec<GroupAst>,
    pub span: Span,
    /// Span of the body between the braces (for `doc`, which quotes the class's comments).
    pub body: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct WindowRef {
    pub class: Ident,
    pub range: Range,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct NodeAst {
    pub name: Option<Ident>,
    pub anchors: Vec<Ident>,
    pub supports: Vec<WindowRef>,
    pub requires: Vec<WindowRef>,
    pub unless: Vec<WindowRef>,
    pub place: Option<Expr>,
    pub window: Option<Range>,
    pub span: Span,
    pub body: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    Standard(StandardAst),
    Include(StringLit),
    Extends(StringLit),
    Const {
        name: Ident,
        value: Expr,
        span: Span,
    },
    /// `confidence K [support N]`.
    DefaultConfidence(Expr, Option<Expr>, Span),
    Class(ClassAst),
    Tier {
        name: Ident,
        rank: Expr,
        confidence: Expr,
        span: Span,
    },
    Evidence {
        name: Ident,
        tier: Option<Ident>,
        advance_tolerance: Option<Expr>,
        span: Span,
    },
    Group {
        name: Ident,
        members: Vec<Ident>,
        span: Span,
    },
    SupportGain(Expr, Span),
    Node(NodeAst),
}

/// One parsed file: the items that parsed (possibly after syntax errors elsewhere).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FileAst {
    pub items: Vec<Item>,
}
