//! Road markings laid out by the Taiwan MOTC rules (standards-facts.md §1): every marking is
//! written twice, once as paint in the world (what the scanner sees) and once as a truth feature
//! (what `eval` scores against). Lines follow the alignment; footprints are exact polygons.
use super::geom::{Alignment, Profile, SplitMix64};
use super::world::{Paint, PaintShape};
use crate::model::MarkingClass;

/// Paint colours; reflectances drawn per feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Color {
    White,
    Yellow,
}

impl Color {
    /// Visible-light albedo per channel (R, G, B) of fresh paint, what a survey camera records:
    /// white road paint is a slightly warm white, yellow paint an amber yellow (hue ~45°). Fixed
    /// per colour (not drawn), so scenes without colour keep their random streams.
    pub fn albedo(self) -> [f64; 3] {
        match self {
            Color::White => [0.86, 0.86, 0.82],
            Color::Yellow => [0.88, 0.66, 0.12],
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Color::White => "white",
            Color::Yellow => "yellow",
        }
    }
}

/// Plan geometry of a truth feature; z is added from the ground later.
#[derive(Clone, Debug)]
pub enum PlanGeometry {
    LineString(Vec<[f64; 2]>),
    /// Closed ring, counter-clockwise, first point repeated last.
    Polygon(Vec<[f64; 2]>),
}

#[derive(Clone, Debug)]
pub struct TruthDraft {
    pub class: MarkingClass,
    pub style: Option<&'static str>,
    pub color: Color,
    pub width: f64,
    pub geometry: PlanGeometry,
    /// Kind of crossing stripe drawn by the `crossings` defect (None otherwise).
    pub subtype: Option<&'static str>,
}

/// Crossing styles of the `crossings` defect.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CrossingStyle {
    /// Taiwan 枕木紋 ladder (Art. 185): bars parallel to traffic, 40 cm, gap `gap`.
    TwLadder { gap: f64 },
    /// Italian zebrature (Art. 145): stripes parallel to traffic, 50 cm wide, 50 cm apart.
    Zebra,
    /// Stripes parallel to traffic between two transverse border bars (30 cm) at their ends.
    LadderBorder,
    /// Taiwan 斑馬紋 mid-block zebra (Art. 186): two 10 cm border lines across the road and
    /// 40 cm stripes at 45°, 40 cm apart, between them.
    TwDiagonal,
}

/// How the defects `crossings` and `paint-sizes` change what a preset lays out.
#[derive(Clone, Debug)]
pub struct PlanStyle {
    pub crossings: bool,
    pub sizes: bool,
    /// Draw the sizes and styles per marking (the original presets); false: the preset chooses
    /// them itself (`mixed`).
    pub vary: bool,
    pub line_width: (f64, f64),
    pub symbol_scale: (f64, f64),
    pub stripe_length: (f64, f64),
    rng: SplitMix64,
}

/// Arrow kinds of Art. 188 (straight, turns, split straight+turn).
#[derive(Clone, Copy, Debug)]
pub enum ArrowKind {
    Straight,
    Left,
    Right,
    StraightRight,
    StraightLeft,
}

/// Collects paint and truth in a fixed order (the output order).
pub struct MarkingPlan {
    pub paints: Vec<Paint>,
    pub truth: Vec<TruthDraft>,
    rng: SplitMix64,
    /// Defect styles (None: the tidy plan).
    pub style: Option<PlanStyle>,
}

/// Largest vertex spacing of a painted line's truth centre line (brief: ≤ 2 m on curves).
const MAX_VERTEX_SPACING: f64 = 2.0;

impl MarkingPlan {
    pub fn new(seed: u64) -> Self {
        MarkingPlan { paints: Vec::new(), truth: Vec::new(), rng: SplitMix64::stream(seed, 0xA11CE), style: None }
    }

    /// The plan with the paint defects of `d` (`crossings`, `paint-sizes`) varied per marking.
    pub fn with_defects(mut self, seed: u64, d: &super::defects::Defects) -> Self {
        use super::defects::id;
        if d.is_on(id::CROSSINGS) || d.is_on(id::PAINT_SIZES) {
            self.style = Some(PlanStyle {
                crossings: d.is_on(id::CROSSINGS),
                sizes: d.is_on(id::PAINT_SIZES),
                vary: true,
                line_width: d.ranges.line_width,
                symbol_scale: d.ranges.symbol_scale,
                stripe_length: d.ranges.stripe_length,
                rng: super::defects::Defects::rng(seed, id::PAINT_SIZES),
            });
        }
        self
    }

    /// A drawn lane-line width when sizes vary (else `width`).
    fn line_width(&mut self, width: f64) -> f64 {
        match self.style.as_mut() {
            Some(st) if st.sizes && st.vary && width <= 0.16 => st.rng.range(st.line_width.0, st.line_width.1),
            _ => width,
        }
    }

    /// A drawn arrow/glyph scale when sizes vary (else 1).
    fn symbol_scale(&mut self) -> f64 {
        match self.style.as_mut() {
            Some(st) if st.sizes && st.vary => st.rng.range(st.symbol_scale.0, st.symbol_scale.1),
            _ => 1.0,
        }
    }

    fn reflectance(&mut self, color: Color) -> f64 {
        match color {
            Color::White => self.rng.range(0.6, 0.8),
            Color::Yellow => self.rng.range(0.35, 0.5),
        }
    }

    fn push(&mut self, draft: TruthDraft, shapes: Vec<PaintShape>) {
        let feature = self.truth.len() as u32;
        let reflectance = self.reflectance(draft.color);
        for shape in shapes {
            self.paints.push(Paint { shape, class: draft.class, feature, reflectance, rgb: draft.color.albedo() });
        }
        self.truth.push(draft);
    }

    /// Centre-line vertices from `s0` to `s1` along `offset`, spaced ≤ 2 m.
    fn centre_line(al: &Alignment, offset: &Profile, s0: f64, s1: f64) -> Vec<[f64; 2]> {
        let mut n = ((s1 - s0) / MAX_VERTEX_SPACING).ceil().max(1.0) as usize;
        loop {
            let line: Vec<[f64; 2]> = (0..=n)
                .map(|i| {
                    let s = s0 + (s1 - s0) * i as f64 / n as f64;
                    al.offset_point(s, offset.at(s))
                })
                .collect();
            // Outside a bend the painted line is longer than the station span: refine until it fits.
            if line.windows(2).all(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) <= MAX_VERTEX_SPACING) {
                return line;
            }
            n += n / 8 + 1;
        }
    }

    fn stripes(line: &[[f64; 2]], width: f64) -> Vec<PaintShape> {
        line.windows(2).map(|w| PaintShape::Stripe { a: w[0], b: w[1], half_width: 0.5 * width }).collect()
    }

    /// A continuous line (`style` solid or double) from `s0` to `s1`.
    pub fn solid(
        &mut self,
        al: &Alignment,
        offset: &Profile,
        s0: f64,
        s1: f64,
        width: f64,
        color: Color,
        style: &'static str,
    ) {
        let width = self.line_width(width);
        let line = Self::centre_line(al, offset, s0, s1);
        let shapes = Self::stripes(&line, width);
        self.push(
            TruthDraft {
                class: MarkingClass::LaneLine,
                style: Some(style),
                color,
                width,
                geometry: PlanGeometry::LineString(line),
                subtype: None,
            },
            shapes,
        );
    }

    /// Double line (Art. 165: two lines of `width`, `gap` apart), both features styled "double".
    pub fn double(&mut self, al: &Alignment, centre: f64, s0: f64, s1: f64, width: f64, gap: f64, color: Color) {
        let half = 0.5 * (width + gap);
        for d in [centre + half, centre - half] {
            self.solid(al, &Profile::constant(d), s0, s1, width, color, "double");
        }
    }

    /// A dashed line: dashes of `dash` every `dash + gap`, starting at `s0`, each its own feature.
    /// Lane lines are centre lines; guiding lines (Art. 189-1) are footprints.
    #[allow(clippy::too_many_arguments)]
    pub fn dashed(
        &mut self,
        al: &Alignment,
        offset: &Profile,
        s0: f64,
        s1: f64,
        dash: f64,
        gap: f64,
        width: f64,
        color: Color,
        class: MarkingClass,
    ) {
        // Other dash standards and widths when sizes vary (lane lines only).
        let (mut dash, mut gap, mut width) = (dash, gap, width);
        if class == MarkingClass::LaneLine
            && let Some(st) = self.style.as_mut()
            && st.sizes
            && st.vary
        {
            const STANDARDS: [(f64, f64); 3] = [(3.0, 4.5), (4.0, 6.0), (4.5, 7.5)];
            (dash, gap) = STANDARDS[(st.rng.next_u64() % 3) as usize];
            width = st.rng.range(st.line_width.0, st.line_width.1);
        }
        // Dash and gap lengths are measured along the painted line itself, which on a curve
        // differs from the centre-line station by the factor (1 − offset·curvature).
        let mut s = s0;
        loop {
            let end = station_after(al, offset, s, dash);
            if end > s1 + 1e-9 {
                break;
            }
            let line = Self::centre_line(al, offset, s, end);
            let shapes = Self::stripes(&line, width);
            let geometry = if class.is_linear() {
                PlanGeometry::LineString(line)
            } else {
                PlanGeometry::Polygon(strip_ring(&line, width))
            };
            let style = class.is_linear().then_some("dashed");
            self.push(TruthDraft { class, style, color, width, geometry, subtype: None }, shapes);
            s = station_after(al, offset, end, gap);
        }
    }

    /// A transverse bar at station `s` from offset `d0` to `d1` (stop line), `width` along the road.
    pub fn transverse(&mut self, al: &Alignment, s: f64, d0: f64, d1: f64, width: f64, class: MarkingClass) {
        let line = vec![al.offset_point(s, d0), al.offset_point(s, d1)];
        let ring = strip_ring(&line, width);
        let shapes = Self::stripes(&line, width);
        let span = (d1 - d0).abs();
        self.push(
            TruthDraft {
                class,
                style: None,
                color: Color::White,
                width: width.min(span),
                geometry: PlanGeometry::Polygon(ring),
                subtype: None,
            },
            shapes,
        );
    }

    /// A ladder crosswalk (Art. 185) across the road at stations [s_near, s_near + bar_length]:
    /// bars parallel to traffic, `bar_width` wide, uniform `gap`, centred on `centre` over `span`.
    #[allow(clippy::too_many_arguments)]
    pub fn crosswalk(
        &mut self,
        al: &Alignment,
        s_near: f64,
        bar_length: f64,
        bar_width: f64,
        gap: f64,
        centre: f64,
        span: f64,
    ) {
        let varied = self.style.as_mut().filter(|st| st.crossings && st.vary).map(|st| {
            let style = match st.rng.next_u64() % 4 {
                0 => CrossingStyle::TwLadder { gap },
                1 => CrossingStyle::Zebra,
                2 => CrossingStyle::LadderBorder,
                _ => CrossingStyle::TwDiagonal,
            };
            (style, st.rng.range(st.stripe_length.0, st.stripe_length.1))
        });
        if let Some((style, length)) = varied {
            let length = if matches!(style, CrossingStyle::TwLadder { .. }) { bar_length } else { length };
            return self.crossing(al, s_near, length, style, centre, span, None);
        }
        let pitch = bar_width + gap;
        let n = ((span + gap) / pitch).floor().max(1.0) as usize;
        let first = centre - 0.5 * (n as f64 * pitch - gap) + 0.5 * bar_width;
        for k in 0..n {
            let d = first + k as f64 * pitch;
            let line = vec![al.offset_point(s_near, d), al.offset_point(s_near + bar_length, d)];
            let ring = strip_ring(&line, bar_width);
            let shapes = Self::stripes(&line, bar_width);
            self.push(
                TruthDraft {
                    class: MarkingClass::CrosswalkLine,
                    style: None,
                    color: Color::White,
                    width: bar_width,
                    geometry: PlanGeometry::Polygon(ring),
                    subtype: None,
                },
                shapes,
            );
        }
    }

    fn crossing_piece(&mut self, ring: Vec<[f64; 2]>, width: f64, subtype: &'static str) {
        let mut open = ring;
        make_ccw(&mut open);
        let shapes = vec![PaintShape::Polygon { ring: open.clone() }];
        open.push(open[0]);
        self.push(
            TruthDraft {
                class: MarkingClass::CrosswalkLine,
                style: None,
                color: Color::White,
                width,
                geometry: PlanGeometry::Polygon(open),
                subtype: Some(subtype),
            },
            shapes,
        );
    }

    /// A crossing of `style` over stations [s_near, s_near + length], centred on `centre` over
    /// `span` (lateral), leaving out the lateral range `skip` (a refuge island). Every stripe and
    /// border bar is its own crosswalk_line piece.
    #[allow(clippy::too_many_arguments)]
    pub fn crossing(
        &mut self,
        al: &Alignment,
        s_near: f64,
        length: f64,
        style: CrossingStyle,
        centre: f64,
        span: f64,
        skip: Option<(f64, f64)>,
    ) {
        let (lo, hi) = (centre - 0.5 * span, centre + 0.5 * span);
        let clear = |a: f64, b: f64| skip.is_none_or(|(s0, s1)| b < s0 || a > s1);
        let quad = |s0: f64, s1: f64, a0: f64, a1: f64, b0: f64, b1: f64| {
            // Lateral [a0, a1] at s0 and [b0, b1] at s1.
            vec![al.offset_point(s0, a0), al.offset_point(s1, b0), al.offset_point(s1, b1), al.offset_point(s0, a1)]
        };
        match style {
            CrossingStyle::TwLadder { .. } | CrossingStyle::Zebra | CrossingStyle::LadderBorder => {
                let (w, gap, sub) = match style {
                    CrossingStyle::TwLadder { gap } => (0.4, gap, "ladder"),
                    CrossingStyle::Zebra => (0.5, 0.5, "zebra"),
                    _ => (0.5, 0.5, "ladder"),
                };
                let border = if style == CrossingStyle::LadderBorder { 0.3 } else { 0.0 };
                let (s0, s1) = (s_near + border, s_near + length - border);
                let pitch = w + gap;
                let n = ((span + gap) / pitch).floor().max(1.0) as usize;
                let first = centre - 0.5 * (n as f64 * pitch - gap);
                for k in 0..n {
                    let a = first + k as f64 * pitch;
                    if clear(a, a + w) {
                        self.crossing_piece(quad(s0, s1, a, a + w, a, a + w), w, sub);
                    }
                }
                if border > 0.0 {
                    for s in [s_near, s_near + length - border] {
                        self.border_bars(al, s, border, lo, hi, skip);
                    }
                }
            }
            CrossingStyle::TwDiagonal => {
                let bw = 0.10;
                for s in [s_near, s_near + length - bw] {
                    self.border_bars(al, s, bw, lo, hi, skip);
                }
                // 40 cm stripes at 45°, 40 cm apart (measured square to the stripes).
                let (s0, s1) = (s_near + bw + 0.1, s_near + length - bw - 0.1);
                let run = s1 - s0;
                let w = 0.4 * std::f64::consts::SQRT_2;
                let mut a = lo;
                while a + w + run <= hi {
                    if clear(a, a + w + run) {
                        self.crossing_piece(quad(s0, s1, a, a + w, a + run, a + run + w), 0.4, "diagonal");
                    }
                    a += 2.0 * w;
                }
            }
        }
    }

    /// Transverse border bars at station `s` (`width` along the road) over [lo, hi], split
    /// around `skip`.
    fn border_bars(&mut self, al: &Alignment, s: f64, width: f64, lo: f64, hi: f64, skip: Option<(f64, f64)>) {
        let parts = match skip {
            Some((a, b)) if a > lo && b < hi => vec![(lo, a - 0.2), (b + 0.2, hi)],
            _ => vec![(lo, hi)],
        };
        for (a, b) in parts {
            let ring = vec![
                al.offset_point(s, a),
                al.offset_point(s + width, a),
                al.offset_point(s + width, b),
                al.offset_point(s, b),
            ];
            self.crossing_piece(ring, width, "border");
        }
    }

    /// Local frame at station `s`, offset `d`: origin, along and left unit vectors (flipped for
    /// traffic driving against the alignment).
    fn frame(al: &Alignment, s: f64, d: f64, reversed: bool) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let (_, h) = al.eval(s);
        let sg = if reversed { -1.0 } else { 1.0 };
        (al.offset_point(s, d), [sg * h.cos(), sg * h.sin()], [-sg * h.sin(), sg * h.cos()])
    }

    /// An arrow (Art. 188; sizes only in figures → UNCONFIRMED: 5 m long, 1 m head, 0.25 m shaft)
    /// whose tail is at station `s` and lane centre `d`.
    pub fn arrow(&mut self, al: &Alignment, s: f64, d: f64, kind: ArrowKind, reversed: bool) {
        let scale = self.symbol_scale();
        self.arrow_scaled(al, s, d, kind, reversed, scale);
    }

    /// [`MarkingPlan::arrow`] scaled by `scale` (length and width).
    pub fn arrow_scaled(&mut self, al: &Alignment, s: f64, d: f64, kind: ArrowKind, reversed: bool, scale: f64) {
        let (o, ax, cx) = Self::frame(al, s, d, reversed);
        let local: Vec<(f64, f64)> = if scale == 1.0 {
            arrow_outline(kind)
        } else {
            arrow_outline(kind).into_iter().map(|(a, c)| (a * scale, c * scale)).collect()
        };
        let mut ring: Vec<[f64; 2]> =
            local.iter().map(|&(a, c)| [o[0] + a * ax[0] + c * cx[0], o[1] + a * ax[1] + c * cx[1]]).collect();
        make_ccw(&mut ring);
        let shapes = vec![PaintShape::Polygon { ring: ring.clone() }];
        ring.push(ring[0]);
        self.push(
            TruthDraft {
                class: MarkingClass::Arrow,
                style: None,
                color: Color::White,
                width: 2.0 * ARROW_SHAFT_HALF * scale,
                geometry: PlanGeometry::Polygon(ring),
                subtype: None,
            },
            shapes,
        );
    }

    /// A row of glyphs read left to right, bottom edge at station `s`, centred on `d`;
    /// `cell` = (across, along) size of one glyph pixel.
    #[allow(clippy::too_many_arguments)]
    pub fn text(
        &mut self,
        al: &Alignment,
        s: f64,
        d: f64,
        text: &str,
        cell: (f64, f64),
        spacing: f64,
        color: Color,
        reversed: bool,
    ) {
        let k = self.symbol_scale();
        let (cell, spacing) = if k == 1.0 { (cell, spacing) } else { ((cell.0 * k, cell.1 * k), spacing * k) };
        let glyphs: Vec<Vec<Vec<bool>>> = text.chars().map(glyph).collect();
        let widths: Vec<f64> = glyphs.iter().map(|g| g[0].len() as f64 * cell.0).collect();
        let total = widths.iter().sum::<f64>() + spacing * (glyphs.len().saturating_sub(1)) as f64;
        let (o, ax, cx) = Self::frame(al, s, d, reversed);
        // The reader's left is +across: the first glyph sits there.
        let mut left = 0.5 * total;
        for (g, w) in glyphs.into_iter().zip(widths) {
            let c = left - 0.5 * w;
            let origin = [o[0] + c * cx[0], o[1] + c * cx[1]];
            let mut ring = glyph_outline(&g, origin, ax, cx, cell);
            make_ccw(&mut ring);
            ring.push(ring[0]);
            let shape = PaintShape::Glyph { origin, along: ax, across: cx, cell, rows: g };
            self.push(
                TruthDraft {
                    class: MarkingClass::Text,
                    style: None,
                    color,
                    width: cell.0,
                    geometry: PlanGeometry::Polygon(ring),
                    subtype: None,
                },
                vec![shape],
            );
            left -= w + spacing;
        }
    }
}

/// The station at which the line at `offset` has run `length` metres beyond station `s`.
fn station_after(al: &Alignment, offset: &Profile, s: f64, length: f64) -> f64 {
    let step = 0.05;
    let (mut st, mut run) = (s, 0.0);
    let mut p = al.offset_point(st, offset.at(st));
    loop {
        let q = al.offset_point(st + step, offset.at(st + step));
        let seg = (q[0] - p[0]).hypot(q[1] - p[1]);
        if run + seg >= length {
            return st + step * (length - run) / seg;
        }
        run += seg;
        st += step;
        p = q;
    }
}

/// Closed rectangle ring around a two-point (or polyline) centre line of width `width`.
fn strip_ring(line: &[[f64; 2]], width: f64) -> Vec<[f64; 2]> {
    let (a, b) = (line[0], line[line.len() - 1]);
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let n = [-(b[1] - a[1]) / len * 0.5 * width, (b[0] - a[0]) / len * 0.5 * width];
    let mut ring = vec![
        [a[0] - n[0], a[1] - n[1]],
        [b[0] - n[0], b[1] - n[1]],
        [b[0] + n[0], b[1] + n[1]],
        [a[0] + n[0], a[1] + n[1]],
    ];
    make_ccw(&mut ring);
    ring.push(ring[0]);
    ring
}

/// Signed area of an open or closed ring (positive = counter-clockwise).
pub fn signed_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (p, q) = (ring[i], ring[(i + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum::<f64>()
        * 0.5
}

fn make_ccw(ring: &mut [[f64; 2]]) {
    if signed_area(ring) < 0.0 {
        ring.reverse();
    }
}

const ARROW_SHAFT_HALF: f64 = 0.125;

/// Arrow outlines in (along, left) metres, tail at (0, 0): 5 m long, head 1.2 m long and 1 m wide.
fn arrow_outline(kind: ArrowKind) -> Vec<(f64, f64)> {
    let w = ARROW_SHAFT_HALF;
    let straight_head = [(3.8, -w), (3.8, -0.5), (5.0, 0.0), (3.8, 0.5), (3.8, w)];
    // A turn: the shaft bends sideways at `at`, ending in a head pointing to the side.
    let turn = |at: f64, side: f64| -> Vec<(f64, f64)> {
        vec![
            (at - w, side * w),
            (at - w, side * 0.6),
            (at - 0.5, side * 0.6),
            (at, side * 1.6),
            (at + 0.5, side * 0.6),
            (at + w, side * 0.6),
            (at + w, side * w),
        ]
    };
    let mut v = vec![(0.0, -w)];
    match kind {
        ArrowKind::Straight => {
            v.extend(straight_head);
            v.push((0.0, w));
        }
        ArrowKind::Left => {
            // The right side runs to the top, then the bend goes left.
            v = vec![
                (0.0, -w),
                (4.5 + w, -w),
                (4.5 + w, 0.6),
                (5.0, 0.6),
                (4.5, 1.6),
                (4.0, 0.6),
                (4.5 - w, 0.6),
                (4.5 - w, w),
                (0.0, w),
            ];
        }
        ArrowKind::Right => {
            v = vec![
                (0.0, w),
                (4.5 + w, w),
                (4.5 + w, -0.6),
                (5.0, -0.6),
                (4.5, -1.6),
                (4.0, -0.6),
                (4.5 - w, -0.6),
                (4.5 - w, -w),
                (0.0, -w),
            ];
        }
        ArrowKind::StraightRight => {
            v.extend(turn(2.5, -1.0));
            v.extend(straight_head);
            v.push((0.0, w));
        }
        ArrowKind::StraightLeft => {
            v.extend(straight_head);
            let mut t = turn(2.5, 1.0);
            t.reverse();
            v.extend(t);
            v.push((0.0, w));
        }
    }
    v
}

/// Pixel glyphs: rows from the far end (top) to the near end; every glyph is one 4-connected
/// region so it paints as one marking. Digits 5×7, characters 9×11.
fn glyph(c: char) -> Vec<Vec<bool>> {
    let rows: &[&str] = match c {
        '0' => &["#####", "#...#", "#...#", "#...#", "#...#", "#...#", "#####"],
        '1' => &[".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."],
        '5' => &["#####", "#....", "#####", "....#", "....#", "....#", "#####"],
        '6' => &["#####", "#....", "#....", "#####", "#...#", "#...#", "#####"],
        '3' => &["#####", "....#", "....#", ".####", "....#", "....#", "#####"],
        '4' => &["#...#", "#...#", "#...#", "#####", "....#", "....#", "....#"],
        'S' => &["#####", "#....", "#....", "#####", "....#", "....#", "#####"],
        'T' => &["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."],
        'O' => &["#####", "#...#", "#...#", "#...#", "#...#", "#...#", "#####"],
        'P' => &["#####", "#...#", "#...#", "#####", "#....", "#....", "#...."],
        'B' => &["####.", "#...#", "#...#", "#####", "#...#", "#...#", "####."],
        'U' => &["#...#", "#...#", "#...#", "#...#", "#...#", "#...#", "#####"],
        '停' => &[
            ".#...#...",
            ".#.#####.",
            "##...#...",
            "##.#####.",
            ".#.#...#.",
            ".#.#####.",
            ".#...#...",
            ".#.######",
            ".#.#..#.#",
            ".#....#..",
            ".######..",
        ],
        '慢' => &[
            ".#.#####.",
            "##.#.#.#.",
            ".#.#####.",
            ".#...#...",
            ".########",
            ".#.#.#.#.",
            ".#.######",
            ".#...#...",
            ".#.#####.",
            ".#..#.#..",
            ".#.##.##.",
        ],
        _ => &["#"],
    };
    rows.iter().map(|r| r.chars().map(|ch| ch == '#').collect()).collect()
}

/// Outer boundary of a glyph's pixels, in world coordinates (open ring).
fn glyph_outline(rows: &[Vec<bool>], origin: [f64; 2], ax: [f64; 2], cx: [f64; 2], cell: (f64, f64)) -> Vec<[f64; 2]> {
    let (nr, nc) = (rows.len() as i64, rows[0].len() as i64);
    let filled = |r: i64, c: i64| r >= 0 && c >= 0 && r < nr && c < nc && rows[r as usize][c as usize];
    // Directed boundary edges in grid vertex coordinates (col, row), filled cell on the left
    // when walking with row growing downward mirrored — orientation is fixed afterwards.
    let mut edges: Vec<((i64, i64), (i64, i64))> = Vec::new();
    for r in 0..nr {
        for c in 0..nc {
            if !filled(r, c) {
                continue;
            }
            if !filled(r - 1, c) {
                edges.push(((c, r), (c + 1, r)));
            }
            if !filled(r, c + 1) {
                edges.push(((c + 1, r), (c + 1, r + 1)));
            }
            if !filled(r + 1, c) {
                edges.push(((c + 1, r + 1), (c, r + 1)));
            }
            if !filled(r, c - 1) {
                edges.push(((c, r + 1), (c, r)));
            }
        }
    }
    let mut used = vec![false; edges.len()];
    let mut loops: Vec<Vec<(i64, i64)>> = Vec::new();
    for start in 0..edges.len() {
        if used[start] {
            continue;
        }
        let mut lp = vec![edges[start].0];
        used[start] = true;
        let mut cur = start;
        loop {
            let (from, to) = edges[cur];
            if to == lp[0] {
                break;
            }
            lp.push(to);
            let dir = (to.0 - from.0, to.1 - from.1);
            // At a vertex with two ways out (diagonal pixels), take the sharper turn so loops stay simple.
            let next = (0..edges.len()).filter(|&i| !used[i] && edges[i].0 == to).min_by_key(|&i| {
                let nd = (edges[i].1.0 - to.0, edges[i].1.1 - to.1);
                let cross = dir.0 * nd.1 - dir.1 * nd.0;
                (cross <= 0) as i32
            });
            match next {
                Some(i) => {
                    used[i] = true;
                    cur = i;
                }
                None => break,
            }
        }
        loops.push(lp);
    }
    let area = |lp: &Vec<(i64, i64)>| {
        let n = lp.len();
        (0..n).map(|i| (lp[i].0 * lp[(i + 1) % n].1 - lp[(i + 1) % n].0 * lp[i].1) as f64).sum::<f64>().abs()
    };
    let outer = loops.into_iter().max_by(|a, b| area(a).total_cmp(&area(b))).unwrap_or_default();
    // Drop collinear vertices.
    let n = outer.len();
    let simplified: Vec<(i64, i64)> = (0..n)
        .filter(|&i| {
            let (p, q, r) = (outer[(i + n - 1) % n], outer[i], outer[(i + 1) % n]);
            (q.0 - p.0) * (r.1 - q.1) - (q.1 - p.1) * (r.0 - q.0) != 0
        })
        .map(|i| outer[i])
        .collect();
    let (h, half_w) = (nr as f64 * cell.1, nc as f64 * cell.0 * 0.5);
    simplified
        .into_iter()
        .map(|(c, r)| {
            let across = half_w - c as f64 * cell.0;
            let along = h - r as f64 * cell.1;
            [origin[0] + along * ax[0] + across * cx[0], origin[1] + along * ax[1] + across * cx[1]]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::world::point_in_ring;

    fn connected(rows: &[Vec<bool>]) -> bool {
        let (nr, nc) = (rows.len(), rows[0].len());
        let total = rows.iter().flatten().filter(|b| **b).count();
        let start = (0..nr * nc).find(|&i| rows[i / nc][i % nc]).unwrap();
        let mut seen = vec![false; nr * nc];
        let mut stack = vec![start];
        seen[start] = true;
        let mut count = 0;
        while let Some(i) = stack.pop() {
            count += 1;
            let (r, c) = ((i / nc) as i64, (i % nc) as i64);
            for (dr, dc) in [(0, 1), (1, 0), (0, -1), (-1, 0)] {
                let (r2, c2) = (r + dr, c + dc);
                if r2 >= 0 && c2 >= 0 && (r2 as usize) < nr && (c2 as usize) < nc {
                    let j = r2 as usize * nc + c2 as usize;
                    if rows[r2 as usize][c2 as usize] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        count == total
    }

    #[test]
    fn glyphs_are_single_regions_and_outlines_cover_them() {
        for ch in ['0', '1', '3', '4', '5', '6', 'S', 'T', 'O', 'P', 'B', 'U', '停', '慢'] {
            let g = glyph(ch);
            assert!(connected(&g), "glyph {ch} is not one connected region");
            let ring = glyph_outline(&g, [0.0, 0.0], [0.0, 1.0], [-1.0, 0.0], (0.2, 0.25));
            let shape = PaintShape::Glyph {
                origin: [0.0, 0.0],
                along: [0.0, 1.0],
                across: [-1.0, 0.0],
                cell: (0.2, 0.25),
                rows: g.clone(),
            };
            // Every painted pixel centre lies inside the outer outline.
            for (r, row) in g.iter().enumerate() {
                for (c, &on) in row.iter().enumerate() {
                    let along = (g.len() - r) as f64 * 0.25 - 0.125;
                    let across = g[0].len() as f64 * 0.1 - c as f64 * 0.2 - 0.1;
                    let p = [-across, along];
                    assert_eq!(shape_contains(&shape, p), on, "{ch} pixel {r},{c}");
                    if on {
                        assert!(point_in_ring(p, &ring), "{ch} pixel {r},{c} outside its outline");
                    }
                }
            }
        }
    }

    fn shape_contains(s: &PaintShape, p: [f64; 2]) -> bool {
        let paint = Paint {
            shape: s.clone(),
            class: MarkingClass::Text,
            feature: 0,
            reflectance: 0.7,
            rgb: Color::White.albedo(),
        };
        crate::scene::world::World::new(vec![], vec![], test_ground(), vec![], vec![paint], 1).paint_at(p).is_some()
    }

    fn test_ground() -> crate::scene::world::GroundParams {
        crate::scene::world::GroundParams {
            base_z: 0.0,
            grade: [0.0, 0.0],
            undulation: (0.0, 100.0),
            undulation_dir: [1.0, 0.0],
            camber: 0.02,
            kerb_height: 0.15,
            sidewalk_width: 3.0,
            sidewalk_slope: 0.02,
        }
    }

    #[test]
    fn arrows_are_simple_counter_clockwise_and_sized() {
        for kind in
            [ArrowKind::Straight, ArrowKind::Left, ArrowKind::Right, ArrowKind::StraightRight, ArrowKind::StraightLeft]
        {
            let pts: Vec<[f64; 2]> = arrow_outline(kind).iter().map(|&(a, c)| [a, c]).collect();
            let area = signed_area(&pts).abs();
            assert!(area > 1.0 && area < 4.0, "{kind:?} area {area}");
            let len = pts.iter().map(|p| p[0]).fold(f64::MIN, f64::max);
            assert!((len - 5.0).abs() < 1e-9, "{kind:?} length {len}");
            // No two non-adjacent edges cross.
            let n = pts.len();
            for i in 0..n {
                for j in i + 2..n {
                    if i == 0 && j == n - 1 {
                        continue;
                    }
                    assert!(
                        !segments_cross(pts[i], pts[(i + 1) % n], pts[j], pts[(j + 1) % n]),
                        "{kind:?} edges {i} and {j} cross"
                    );
                }
            }
        }
    }

    fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
        let o = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
        let (d1, d2, d3, d4) = (o(c, d, a), o(c, d, b), o(a, b, c), o(a, b, d));
        d1 * d2 < 0.0 && d3 * d4 < 0.0
    }
}
