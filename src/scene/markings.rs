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
}

/// Largest vertex spacing of a painted line's truth centre line (brief: ≤ 2 m on curves).
const MAX_VERTEX_SPACING: f64 = 2.0;

impl MarkingPlan {
    pub fn new(seed: u64) -> Self {
        MarkingPlan { paints: Vec::new(), truth: Vec::new(), rng: SplitMix64::stream(seed, 0xA11CE) }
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
        let line = Self::centre_line(al, offset, s0, s1);
        let shapes = Self::stripes(&line, width);
        self.push(
            TruthDraft {
                class: MarkingClass::LaneLine,
                style: Some(style),
                color,
                width,
                geometry: PlanGeometry::LineString(line),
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
            self.push(TruthDraft { class, style, color, width, geometry }, shapes);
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
                },
                shapes,
            );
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
        let (o, ax, cx) = Self::frame(al, s, d, reversed);
        let local = arrow_outline(kind);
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
                width: 2.0 * ARROW_SHAFT_HALF,
                geometry: PlanGeometry::Polygon(ring),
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
        for ch in ['0', '1', '5', '6', '停', '慢'] {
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
