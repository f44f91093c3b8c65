//! Parser: source text → typed AST (`ast.rs`). pest's types never leave this module.
//!
//! The file is read one top-level item at a time, so that after a syntax error the parser can
//! resynchronise at the next line that starts a top-level item and go on: every syntax error of a
//! file is reported at once, and the items that did parse are still checked by the compiler.
use super::ast::*;
use super::diag::Diag;
use pest::Parser;
use pest::iterators::Pair;

#[derive(pest_derive::Parser)]
#[grammar = "../grammar/roadcode.pest"]
struct RuleParser;

/// Keywords that start a top-level item (resynchronisation points after a syntax error).
const TOP_LEVEL: &[&str] =
    &["standard", "include", "extends", "const", "confidence", "class", "tier", "evidence", "group", "support", "node"];

/// Every keyword of the language (for "did you mean" on syntax errors).
pub const KEYWORDS: &[&str] = &[
    "standard",
    "title",
    "version",
    "source",
    "include",
    "extends",
    "const",
    "class",
    "output",
    "layer",
    "priority",
    "attr",
    "when",
    "derive",
    "otherwise",
    "confidence",
    "calibrate",
    "and",
    "or",
    "not",
    "in",
    "tier",
    "rank",
    "evidence",
    "auxiliary",
    "advance",
    "tolerance",
    "group",
    "node",
    "anchor",
    "support",
    "gain",
    "require",
    "unless",
    "within",
    "place",
    "window",
    "max",
];

/// Deepest parenthesis nesting accepted (keeps recursion bounded for any input).
const MAX_PAREN_DEPTH: usize = 32;
/// Most operators accepted in one arithmetic chain (`a + b + c …`).
const MAX_CHAIN: usize = 64;

/// Parses one file. Returns what parsed and all syntax errors.
pub fn parse_file(file: usize, src: &str) -> (FileAst, Vec<Diag>) {
    let mut diags = Vec::new();
    let mut items = Vec::new();
    if let Some(d) = check_nesting(file, src) {
        return (FileAst::default(), vec![d]);
    }
    let mut pos = 0;
    loop {
        pos = skip_trivia(src, pos);
        if pos >= src.len() {
            break;
        }
        match RuleParser::parse(Rule::one_item, &src[pos..]) {
            Ok(mut pairs) => {
                let top = pairs.next().expect("one_item yields one pair");
                let consumed = top.as_span().end();
                let mut cx = Cx { file, base: pos, diags: &mut diags };
                for p in top.into_inner() {
                    if p.as_rule() != Rule::EOI
                        && let Some(item) = cx.item(p)
                    {
                        items.push(item);
                    }
                }
                if consumed == 0 {
                    break; // cannot happen (an item is never empty), but never loop forever
                }
                pos += consumed;
            }
            Err(e) => {
                let (err_at, d) = syntax_diag(file, src, pos, e);
                diags.push(d);
                match resync(src, pos, err_at) {
                    Some(next) => pos = next,
                    None => break,
                }
            }
        }
    }
    (FileAst { items }, diags)
}

/// Skips whitespace and comments.
fn skip_trivia(src: &str, mut pos: usize) -> usize {
    let b = src.as_bytes();
    while pos < b.len() {
        if src[pos..].starts_with('\u{FEFF}') {
            pos += '\u{FEFF}'.len_utf8();
        } else if b[pos].is_ascii_whitespace() {
            pos += 1;
        } else if b[pos] == b'#' {
            while pos < b.len() && b[pos] != b'\n' {
                pos += 1;
            }
        } else {
            break;
        }
    }
    pos
}

/// Rejects pathological nesting before pest recurses into it.
fn check_nesting(file: usize, src: &str) -> Option<Diag> {
    let mut depth = 0usize;
    let mut in_comment = false;
    let mut in_string = false;
    let mut escaped = false;
    for (i, c) in src.char_indices() {
        if in_comment {
            in_comment = c != '\n';
        } else if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' || c == '\n' {
                in_string = false;
            }
        } else {
            match c {
                '#' => in_comment = true,
                '"' => in_string = true,
                '(' => {
                    depth += 1;
                    if depth > MAX_PAREN_DEPTH {
                        return Some(
                            Diag::error(
                                "too-deep",
                                Span { file, start: i, end: i + 1 },
                                format!("parentheses nested deeper than {MAX_PAREN_DEPTH} levels"),
                            )
                            .label("too deep")
                            .hint("split the predicate into named constants or simpler terms"),
                        );
                    }
                }
                ')' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
    }
    None
}

fn line_start(src: &str, pos: usize) -> usize {
    src[..pos.min(src.len())].rfind('\n').map(|i| i + 1).unwrap_or(0)
}

/// The next line at or after the error's line that begins with a top-level keyword.
fn resync(src: &str, item_start: usize, err_at: usize) -> Option<usize> {
    let mut ls = line_start(src, err_at);
    loop {
        if ls > item_start {
            let first = skip_trivia_inline(src, ls);
            let word: String = src[first..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            if TOP_LEVEL.contains(&word.as_str()) && !is_class_group(&src[first..]) {
                return Some(first);
            }
        }
        let nl = src[ls..].find('\n')?;
        ls += nl + 1;
        if ls >= src.len() {
            return None;
        }
    }
}

/// Whether `rest` starts with a class's `group within` clause, which shares its first word with
/// the top-level `group NAME = …` (resynchronising there would report the class's next line as a
/// second error).
fn is_class_group(rest: &str) -> bool {
    let mut words = rest.split_whitespace();
    words.next() == Some("group") && words.next() == Some("within")
}

fn skip_trivia_inline(src: &str, mut pos: usize) -> usize {
    let b = src.as_bytes();
    while pos < b.len() && (b[pos] == b' ' || b[pos] == b'\t') {
        pos += 1;
    }
    pos
}

fn friendly(rule: &Rule) -> String {
    use Rule::*;
    let s = match rule {
        EOI => "end of file",
        lbrace => "`{`",
        rbrace => "`}`",
        lparen => "`(`",
        rparen => "`)`",
        dotdot => "`..`",
        equals => "`=`",
        comma => "`,`",
        ident => "a name",
        number | quantity => "a number",
        unit => "a unit",
        string => "a string in double quotes",
        str_inner => "string text",
        cmp_op => "a comparison operator (<, <=, >, >=, ==, !=)",
        mul_op => "`*` or `/`",
        add_op => "`+` or `-`",
        arith | product | factor => "an expression",
        pred | and_pred | not_pred | compare | in_range => "a predicate",
        range => "a range `lo .. hi`",
        win_ref => "`CLASS within LO .. HI`",
        neg => "`-`",
        paren_arith | paren_pred => "`(`",
        std_field => "`title`, `version` or `source`",
        k_and => "`and`",
        k_or => "`or`",
        k_in => "`in`",
        class_def | k_class => "`class`",
        node_def | k_node => "`node`",
        standard | k_standard => "`standard`",
        include | k_include => "`include`",
        extends | k_extends => "`extends`",
        const_def | k_const => "`const`",
        default_confidence | k_confidence | confidence_c => "`confidence`",
        confidence_support => "`support`",
        calibrate_c | k_calibrate | knot => "`calibrate`",
        maps_to => "`->`",
        tier_def | k_tier => "`tier`",
        evidence_def | k_evidence => "`evidence`",
        group_def | k_group => "`group`",
        gain_def => "`support gain`",
        output_c | k_output => "`output`",
        layer_c | k_layer => "`layer`",
        priority_c | k_priority => "`priority`",
        attr_c | k_attr => "`attr`",
        when_c | k_when => "`when`",
        derive_c | k_derive => "`derive`",
        otherwise_c | k_otherwise => "`otherwise`",
        k_not => "`not`",
        k_rank => "`rank`",
        k_title => "`title`",
        k_version => "`version`",
        k_source => "`source`",
        auxiliary_c | k_auxiliary => "`auxiliary`",
        advance_c | k_advance => "`advance`",
        k_tolerance => "`tolerance`",
        anchor_c | k_anchor => "`anchor`",
        support_c | k_support => "`support`",
        k_gain => "`gain`",
        require_c | k_require => "`require`",
        unless_c | k_unless => "`unless`",
        k_within => "`within`",
        place_c | k_place => "`place`",
        group_c => "`group within D max L x W`",
        k_max => "`max`",
        k_by => "`x` (as in `2.7 m x 1.7 m`)",
        window_c | k_window => "`window`",
        other => return format!("{other:?}"),
    };
    s.to_string()
}

fn syntax_diag(file: usize, src: &str, base: usize, e: pest::error::Error<Rule>) -> (usize, Diag) {
    let e = e.renamed_rules(friendly);
    let (start, end) = match e.location {
        pest::error::InputLocation::Pos(p) => (base + p, base + p),
        pest::error::InputLocation::Span((s, t)) => (base + s, base + t),
    };
    let start = start.min(src.len());
    // Underline the offending token (up to the next whitespace) so the caret has a width.
    let token_end = src[start..].find(|c: char| c.is_whitespace()).map(|n| start + n).unwrap_or(src.len());
    let end = end.max(token_end.min(start + 24)).max(start);
    let end = super::diag::floor_char_boundary(src, end);
    let message = e.variant.message().to_string();
    let word: String = src[start..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
    let mut d =
        Diag::error("syntax", Span { file, start, end }, format!("syntax error: {message}")).label("unexpected here");
    if !word.is_empty()
        && !KEYWORDS.contains(&word.as_str())
        && let Some(k) = crate::util::did_you_mean(&word, KEYWORDS)
    {
        d = d.hint(format!("did you mean the keyword `{k}`?"));
    }
    // Inside a `group` clause the words are fixed: say how the clause goes.
    if d.hint.is_none() && (message.contains("expected `max`") || message.contains("expected `x`")) {
        d = d.hint("a class's group clause reads `group within DISTANCE max LENGTH x WIDTH`, e.g. `group within 0.35 m max 2.7 m x 1.7 m`");
    }
    // A block whose closing brace is missing runs into the next top-level item.
    let item_word: String = src[base..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
    if (item_word == "class" || item_word == "node") && d.hint.is_none() {
        let at_line_start = skip_trivia_inline(src, line_start(src, start)) == start;
        if at_line_start && TOP_LEVEL.contains(&word.as_str()) && !is_class_group(&src[start..]) {
            if let Some(b) = src[base..start].find('{') {
                d = d.related(Span { file, start: base + b, end: base + b + 1 }, "this `{` is never closed");
            }
            d = d.hint(format!("the `{item_word}` block above is missing its closing `}}`"));
        }
    }
    if src[start..].starts_with('"') && !src[start + 1..].lines().next().unwrap_or("").contains('"') {
        d = d.hint("this string is not closed on its line");
    }
    (start, d)
}

/// Converts pairs to AST nodes; semantic-free, but records limits (chain length) as errors.
struct Cx<'d> {
    file: usize,
    base: usize,
    diags: &'d mut Vec<Diag>,
}

/// Children of a pair without punctuation tokens.
fn children(p: Pair<'_, Rule>) -> impl Iterator<Item = Pair<'_, Rule>> {
    p.into_inner().filter(|q| {
        !matches!(
            q.as_rule(),
            Rule::lbrace | Rule::rbrace | Rule::lparen | Rule::rparen | Rule::dotdot | Rule::equals | Rule::comma
        )
    })
}

impl Cx<'_> {
    fn span(&self, p: &Pair<Rule>) -> Span {
        let s = p.as_span();
        Span { file: self.file, start: self.base + s.start(), end: self.base + s.end() }
    }

    fn ident(&self, p: Pair<Rule>) -> Ident {
        Ident { name: p.as_str().to_string(), span: self.span(&p) }
    }

    fn string(&self, p: Pair<Rule>) -> StringLit {
        let span = self.span(&p);
        let inner = children(p).next().map(|i| i.as_str()).unwrap_or("");
        let mut value = String::new();
        let mut chars = inner.chars();
        while let Some(c) = chars.next() {
            if c == '\\' {
                match chars.next() {
                    Some('n') => value.push('\n'),
                    Some('t') => value.push('\t'),
                    Some(other) => value.push(other),
                    None => {}
                }
            } else {
                value.push(c);
            }
        }
        StringLit { value, span }
    }

    fn item(&mut self, p: Pair<Rule>) -> Option<Item> {
        let span = self.span(&p);
        Some(match p.as_rule() {
            Rule::standard => {
                let mut inner = children(p);
                inner.next(); // k_standard
                let id = self.string(inner.next()?);
                let mut st = StandardAst { id, title: None, version: None, sources: vec![], span };
                for f in inner {
                    let mut fi = f.into_inner();
                    let k = fi.next()?;
                    let v = self.string(fi.next()?);
                    match k.as_rule() {
                        Rule::k_title => st.title = Some(v),
                        Rule::k_version => st.version = Some(v),
                        _ => st.sources.push(v),
                    }
                }
                Item::Standard(st)
            }
            Rule::include => Item::Include(self.string(children(p).nth(1)?)),
            Rule::extends => Item::Extends(self.string(children(p).nth(1)?)),
            Rule::const_def => {
                let mut inner = children(p).skip(1);
                let name = self.ident(inner.next()?);
                let value = self.arith(inner.next()?)?;
                Item::Const { name, value, span }
            }
            Rule::default_confidence => {
                let mut i = children(p).skip(1);
                let steepness = self.arith(i.next()?)?;
                let support = match i.next() {
                    Some(s) => Some(self.arith(children(s).nth(1)?)?),
                    None => None,
                };
                Item::DefaultConfidence(steepness, support, span)
            }
            Rule::gain_def => Item::SupportGain(self.arith(children(p).nth(2)?)?, span),
            Rule::class_def => Item::Class(self.class(p)?),
            Rule::node_def => Item::Node(self.node(p)?),
            Rule::tier_def => {
                let mut inner = children(p);
                inner.next();
                let name = self.ident(inner.next()?);
                inner.next();
                let rank = self.arith(inner.next()?)?;
                inner.next();
                let confidence = self.arith(inner.next()?)?;
                Item::Tier { name, rank, confidence, span }
            }
            Rule::evidence_def => {
                let mut inner = children(p);
                inner.next();
                let name = self.ident(inner.next()?);
                let mut tier = None;
                let mut advance_tolerance = None;
                while let Some(q) = inner.next() {
                    match q.as_rule() {
                        Rule::k_tier => tier = Some(self.ident(inner.next()?)),
                        Rule::advance_c => advance_tolerance = Some(self.arith(children(q).nth(2)?)?),
                        _ => {}
                    }
                }
                Item::Evidence { name, tier, advance_tolerance, span }
            }
            Rule::group_def => {
                let mut inner = children(p).skip(1);
                let name = self.ident(inner.next()?);
                let members = inner.map(|q| self.ident(q)).collect();
                Item::Group { name, members, span }
            }
            _ => return None,
        })
    }

    fn class(&mut self, p: Pair<Rule>) -> Option<ClassAst> {
        let span = self.span(&p);
        let src = p.as_str();
        let body = match (src.find('{'), src.rfind('}')) {
            (Some(a), Some(b)) if b > a => Span { file: self.file, start: span.start + a + 1, end: span.start + b },
            _ => span,
        };
        let mut c = ClassAst { span, body, ..Default::default() };
        for q in children(p) {
            match q.as_rule() {
                Rule::ident => c.name = Some(self.ident(q)),
                Rule::output_c => c.output = Some(self.ident(children(q).nth(1)?)),
                Rule::layer_c => {
                    let v = children(q).nth(1)?;
                    c.layer = Some(if v.as_rule() == Rule::string {
                        self.string(v)
                    } else {
                        StringLit { value: v.as_str().to_string(), span: self.span(&v) }
                    });
                }
                Rule::priority_c => c.priority = Some(self.arith(children(q).nth(1)?)?),
                Rule::attr_c => {
                    let mut i = children(q).skip(1);
                    let name = self.ident(i.next()?);
                    let value = self.string(i.next()?);
                    c.attrs.push((name, value));
                }
                Rule::when_c => c.when.push(self.pred(children(q).nth(1)?)?),
                Rule::derive_c => {
                    let dspan = self.span(&q);
                    let mut i = children(q).skip(1);
                    let attr = self.ident(i.next()?);
                    let value = self.string(i.next()?);
                    let next = i.next()?;
                    let when = if next.as_rule() == Rule::k_when { Some(self.pred(i.next()?)?) } else { None };
                    c.derives.push(DeriveAst { attr, value, when, span: dspan });
                }
                Rule::confidence_c => {
                    let mut i = children(q).skip(1);
                    c.confidence = Some(self.arith(i.next()?)?);
                    if let Some(s) = i.next() {
                        c.support = Some(self.arith(children(s).nth(1)?)?);
                    }
                }
                Rule::calibrate_c => {
                    let cspan = self.span(&q);
                    let mut knots = Vec::new();
                    for k in children(q).filter(|k| k.as_rule() == Rule::knot) {
                        let mut i = children(k);
                        let raw = self.arith(i.next()?)?;
                        let precision = self.arith(i.nth(1)?)?;
                        knots.push((raw, precision));
                    }
                    c.calibrate = Some((knots, cspan));
                }
                Rule::group_c => {
                    let gspan = self.span(&q);
                    // k_group k_within D k_max A k_by B
                    let mut i = children(q).skip(2);
                    let within = self.arith(i.next()?)?;
                    let a = self.arith(i.nth(1)?)?;
                    let b = self.arith(i.nth(1)?)?;
                    c.groups.push(GroupAst { within, max: [a, b], span: gspan });
                }
                _ => {}
            }
        }
        Some(c)
    }

    fn node(&mut self, p: Pair<Rule>) -> Option<NodeAst> {
        let span = self.span(&p);
        let src = p.as_str();
        let body = match (src.find('{'), src.rfind('}')) {
            (Some(a), Some(b)) if b > a => Span { file: self.file, start: span.start + a + 1, end: span.start + b },
            _ => span,
        };
        let mut n = NodeAst { span, body, ..Default::default() };
        for q in children(p) {
            match q.as_rule() {
                Rule::ident => n.name = Some(self.ident(q)),
                Rule::anchor_c => n.anchors.extend(children(q).skip(1).map(|i| self.ident(i))),
                Rule::support_c | Rule::require_c | Rule::unless_c => {
                    let rule = q.as_rule();
                    let mut refs = Vec::new();
                    for w in children(q).skip(1) {
                        refs.push(self.win_ref(w)?);
                    }
                    match rule {
                        Rule::support_c => n.supports.extend(refs),
                        Rule::require_c => n.requires.extend(refs),
                        _ => n.unless.extend(refs),
                    }
                }
                Rule::place_c => n.place = Some(self.arith(children(q).nth(1)?)?),
                Rule::window_c => n.window = Some(self.range(children(q).nth(1)?)?),
                _ => {}
            }
        }
        Some(n)
    }

    fn win_ref(&mut self, p: Pair<Rule>) -> Option<WindowRef> {
        let span = self.span(&p);
        let mut i = children(p);
        let class = self.ident(i.next()?);
        i.next();
        let range = self.range(i.next()?)?;
        Some(WindowRef { class, range, span })
    }

    fn range(&mut self, p: Pair<Rule>) -> Option<Range> {
        let span = self.span(&p);
        let mut i = children(p);
        let lo = self.arith(i.next()?)?;
        let hi = self.arith(i.next()?)?;
        Some(Range { lo, hi, span })
    }

    fn pred(&mut self, p: Pair<Rule>) -> Option<Pred> {
        let span = self.span(&p);
        match p.as_rule() {
            Rule::pred | Rule::and_pred => {
                let is_or = p.as_rule() == Rule::pred;
                let mut parts = Vec::new();
                for q in children(p) {
                    if matches!(q.as_rule(), Rule::k_or | Rule::k_and) {
                        continue;
                    }
                    parts.push(self.pred(q)?);
                }
                if parts.len() == 1 {
                    parts.pop()
                } else if is_or {
                    Some(Pred::Or(parts, span))
                } else {
                    Some(Pred::And(parts, span))
                }
            }
            Rule::not_pred => {
                let mut nots = Vec::new();
                let mut inner = None;
                for q in children(p) {
                    if q.as_rule() == Rule::k_not {
                        nots.push(self.span(&q));
                    } else {
                        inner = Some(self.pred(q)?);
                    }
                }
                let mut e = inner?;
                if nots.len() > MAX_CHAIN {
                    self.diags.push(Diag::error("too-long", span, "too many `not`s").label("here"));
                    return None;
                }
                for s in nots.into_iter().rev() {
                    // To the end of the whole `not (...)`, its closing parenthesis included.
                    let sp = s.to(e.span()).to(Span { start: s.start, ..span });
                    e = Pred::Not(Box::new(e), sp);
                }
                Some(e)
            }
            Rule::paren_pred => self.pred(children(p).next()?),
            Rule::compare => {
                let mut i = children(p);
                let lhs = self.arith(i.next()?)?;
                let op = match i.next()?.as_str() {
                    "<" => CmpOp::Lt,
                    "<=" | "≤" => CmpOp::Le,
                    ">" => CmpOp::Gt,
                    ">=" | "≥" => CmpOp::Ge,
                    "==" => CmpOp::Eq,
                    _ => CmpOp::Ne,
                };
                let rhs = self.arith(i.next()?)?;
                Some(Pred::Compare { lhs, op, rhs, span })
            }
            Rule::in_range => {
                let mut i = children(p);
                let value = self.arith(i.next()?)?;
                i.next();
                let range = self.range(i.next()?)?;
                Some(Pred::InRange { value, range, span })
            }
            _ => None,
        }
    }

    fn arith(&mut self, p: Pair<Rule>) -> Option<Expr> {
        let span = self.span(&p);
        match p.as_rule() {
            Rule::arith | Rule::product => {
                let mut i = children(p);
                let mut acc = self.arith(i.next()?)?;
                let mut n = 0;
                while let Some(op) = i.next() {
                    n += 1;
                    if n > MAX_CHAIN {
                        self.diags.push(
                            Diag::error("too-long", span, format!("expression has more than {MAX_CHAIN} operators"))
                                .label("too long"),
                        );
                        return None;
                    }
                    let rhs = self.arith(i.next()?)?;
                    let o = match op.as_str() {
                        "+" => ArithOp::Add,
                        "-" => ArithOp::Sub,
                        "*" => ArithOp::Mul,
                        _ => ArithOp::Div,
                    };
                    let s = acc.span().to(rhs.span());
                    acc = Expr::Bin(Box::new(acc), o, Box::new(rhs), s);
                }
                Some(acc)
            }
            Rule::factor => {
                let mut negs = Vec::new();
                let mut atom = None;
                for q in children(p) {
                    if q.as_rule() == Rule::neg {
                        negs.push(self.span(&q));
                    } else {
                        atom = Some(self.arith(q)?);
                    }
                }
                let mut e = atom?;
                if negs.len() > MAX_CHAIN {
                    self.diags.push(Diag::error("too-long", span, "too many `-` signs").label("here"));
                    return None;
                }
                for s in negs.into_iter().rev() {
                    let sp = s.to(e.span());
                    e = Expr::Neg(Box::new(e), sp);
                }
                Some(e)
            }
            Rule::paren_arith => self.arith(children(p).next()?),
            Rule::quantity => {
                let mut i = children(p);
                let num = i.next()?;
                let value: f64 = match num.as_str().parse() {
                    Ok(v) => v,
                    Err(_) => {
                        self.diags.push(Diag::error("bad-number", span, format!("`{}` is not a number", num.as_str())));
                        return None;
                    }
                };
                if !value.is_finite() {
                    self.diags.push(
                        Diag::error("bad-number", span, format!("`{}` is too large", num.as_str())).label("not finite"),
                    );
                    return None;
                }
                let unit = i.next().map(|u| self.ident(u));
                // The span ends at the last token: pest's implicit whitespace before an absent unit
                // would otherwise be included.
                let end = unit.as_ref().map(|u| u.span.end).unwrap_or(self.base + num.as_span().end());
                let span = Span { end, ..span };
                Some(Expr::Num { value, unit, span })
            }
            Rule::ident => Some(Expr::Name(self.ident(p))),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyword_boundary() {
        let (ast, d) = parse_file(0, "class x { when android < 2 m and order > 1 m }");
        assert!(d.is_empty(), "{d:?}");
        assert_eq!(ast.items.len(), 1);
        let (_, d) = parse_file(0, "class x { when width < 3 m ordinal < 2 }");
        assert_eq!(d.len(), 1);
    }

    #[test]
    fn resynchronises() {
        let src = "class a { when width < }\nclass b { when width < 1 m }\nclass c { when  }\n";
        let (ast, d) = parse_file(0, src);
        assert_eq!(d.len(), 2, "{d:?}");
        assert_eq!(ast.items.len(), 1);
    }

    #[test]
    fn deep_nesting_rejected() {
        let src = format!("class a {{ when {}width < 1 m{} }}", "(".repeat(200), ")".repeat(200));
        let (_, d) = parse_file(0, &src);
        assert_eq!(d[0].code, "too-deep");
    }
}
