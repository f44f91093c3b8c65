//! The plan-view map widget: the cloud's raster (from a `Backdrop`, e.g. the tile pyramid) with
//! the trajectory and the features drawn over it in class colours, as half-block cells (`▀`, fg
//! = upper pixel, bg = lower pixel: square pixels on a 1:2 cell), truecolor or 256-colour; a
//! scale bar and a north arrow on top.
use crate::model::Geometry;
use crate::review::{ReviewFeature, Status};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};

/// What lies under the features: sampled per frame for the visible window.
pub trait Backdrop {
    /// Fills `out` (`w` × `h` pixels, row 0 north) for a view centred on `centre` at `mpp`
    /// metres per pixel; `None` = no data. `height` asks for height rather than intensity shading.
    fn render(&self, centre: [f64; 2], mpp: f64, w: usize, h: usize, height: bool, out: &mut Vec<Option<[u8; 3]>>);
    /// (minx, miny, maxx, maxy) of the data.
    fn extent(&self) -> Option<[f64; 4]>;
}

/// The part of the plane on screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub centre: [f64; 2],
    /// Metres per pixel (a pixel is a cell wide and half a cell high).
    pub mpp: f64,
}

impl View {
    /// World (x, y) → pixel (column, row) in a `w` × `h` pixel window.
    pub fn to_pixel(&self, x: f64, y: f64, w: usize, h: usize) -> (f64, f64) {
        ((x - self.centre[0]) / self.mpp + w as f64 / 2.0, (self.centre[1] - y) / self.mpp + h as f64 / 2.0)
    }
    /// Pixel centre → world.
    pub fn to_world(&self, px: f64, py: f64, w: usize, h: usize) -> [f64; 2] {
        [self.centre[0] + (px - w as f64 / 2.0) * self.mpp, self.centre[1] - (py - h as f64 / 2.0) * self.mpp]
    }
    /// (minx, miny, maxx, maxy) of the window.
    pub fn bbox(&self, w: usize, h: usize) -> [f64; 4] {
        let (hw, hh) = (w as f64 / 2.0 * self.mpp, h as f64 / 2.0 * self.mpp);
        [self.centre[0] - hw, self.centre[1] - hh, self.centre[0] + hw, self.centre[1] + hh]
    }
}

/// Class colours after seed 000 Fig. 7: stop lines red, crosswalks cyan, guiding lines green,
/// lane lines white (dashed ones yellow); the rest distinct.
pub fn class_colour(f: &ReviewFeature) -> [u8; 3] {
    if f.status == Status::Rejected {
        return [96, 96, 96];
    }
    match f.class.as_str() {
        "stop_line" => [255, 40, 40],
        "crosswalk_line" => [0, 230, 230],
        "guiding_line" => [40, 220, 40],
        "lane_line" if f.attributes.get("style").is_some_and(|s| s == "dashed") => [255, 220, 0],
        "lane_line" => [245, 245, 245],
        "arrow" => [190, 120, 255],
        "text" => [255, 150, 40],
        _ => [120, 170, 255],
    }
}

/// Highlight of the selected feature.
pub const SELECTED: [u8; 3] = [255, 0, 200];
const TRAJECTORY: [u8; 3] = [60, 110, 255];
const PREVIEW: [u8; 3] = [255, 255, 255];

/// How cells are coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Palette {
    TrueColor,
    Indexed256,
}

impl Palette {
    /// Truecolor by default (tmux down-samples RGB itself when its outer terminal lacks it);
    /// the 256-colour palette for terminals known not to take RGB, unless `COLORTERM` says
    /// truecolor/24bit.
    pub fn detect() -> Palette {
        let colorterm = std::env::var("COLORTERM").unwrap_or_default();
        if colorterm.contains("truecolor") || colorterm.contains("24bit") {
            return Palette::TrueColor;
        }
        let term = std::env::var("TERM").unwrap_or_default();
        let limited = ["linux", "vt100", "vt220", "xterm-color", "ansi", "screen", "rxvt"];
        if limited.contains(&term.as_str()) || term.ends_with("-16color") || term.ends_with("-88color") {
            Palette::Indexed256
        } else {
            Palette::TrueColor
        }
    }

    pub fn colour(self, c: [u8; 3]) -> Color {
        match self {
            Palette::TrueColor => Color::Rgb(c[0], c[1], c[2]),
            Palette::Indexed256 => Color::Indexed(xterm256(c)),
        }
    }
}

/// Nearest xterm-256 colour: the 6×6×6 cube or the 24-step grey ramp, whichever is closer.
pub fn xterm256(c: [u8; 3]) -> u8 {
    const STEPS: [i32; 6] = [0, 95, 135, 175, 215, 255];
    let nearest = |v: u8| -> usize {
        let v = v as i32;
        (0..6).min_by_key(|&i| (STEPS[i] - v).abs()).unwrap_or(0)
    };
    let (r, g, b) = (nearest(c[0]), nearest(c[1]), nearest(c[2]));
    let cube = [STEPS[r], STEPS[g], STEPS[b]];
    let d = |a: [i32; 3]| (0..3).map(|i| (a[i] - c[i] as i32).pow(2)).sum::<i32>();
    let mean = (c[0] as i32 + c[1] as i32 + c[2] as i32) / 3;
    let grey_i = ((mean - 8).max(0) / 10).min(23);
    let gv = 8 + grey_i * 10;
    if d([gv, gv, gv]) < d(cube) { 232 + grey_i as u8 } else { 16 + (36 * r + 6 * g + b) as u8 }
}

/// Reusable pixel canvas of one frame.
#[derive(Default)]
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub px: Vec<Option<[u8; 3]>>,
}

impl Canvas {
    pub fn reset(&mut self, w: usize, h: usize) {
        self.w = w;
        self.h = h;
        self.px.clear();
        self.px.resize(w * h, None);
    }

    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = Some(c);
        }
    }

    /// Bresenham between two pixel positions, `thick` adds the 4-neighbours.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3], thick: bool) {
        // Clip crudely: skip segments wholly far outside (keeps a zoomed-in frame cheap).
        let lim = (self.w.max(self.h) * 4) as f64;
        if (a.0 < -lim && b.0 < -lim)
            || (a.1 < -lim && b.1 < -lim)
            || (a.0 > lim && b.0 > lim)
            || (a.1 > lim && b.1 > lim)
        {
            return;
        }
        let (mut x0, mut y0) = (a.0.floor() as i64, a.1.floor() as i64);
        let (x1, y1) = (b.0.floor() as i64, b.1.floor() as i64);
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        let mut guard = 0;
        loop {
            self.put(x0, y0, c);
            if thick {
                self.put(x0 + 1, y0, c);
                self.put(x0, y0 + 1, c);
            }
            if (x0 == x1 && y0 == y1) || guard > 100_000 {
                break;
            }
            guard += 1;
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }

    /// Draws a geometry's outline (a polygon smaller than a few pixels is filled so it shows).
    pub fn geometry(&mut self, view: &View, g: &Geometry, c: [u8; 3], thick: bool) {
        let pts: Vec<(f64, f64)> = g.points().iter().map(|p| view.to_pixel(p[0], p[1], self.w, self.h)).collect();
        if pts.len() == 1 {
            self.put(pts[0].0 as i64, pts[0].1 as i64, c);
        }
        for w in pts.windows(2) {
            self.line(w[0], w[1], c, thick);
        }
        if let Geometry::Polygon(_) = g {
            let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for p in &pts {
                x0 = x0.min(p.0);
                y0 = y0.min(p.1);
                x1 = x1.max(p.0);
                y1 = y1.max(p.1);
            }
            if x1 - x0 < 40.0 && y1 - y0 < 40.0 {
                let ring: Vec<[f64; 3]> = pts.iter().map(|p| [p.0, p.1, 0.0]).collect();
                for y in y0.floor() as i64..=y1.ceil() as i64 {
                    for x in x0.floor() as i64..=x1.ceil() as i64 {
                        if crate::review::geom::contains(&ring, x as f64 + 0.5, y as f64 + 0.5) {
                            self.put(x, y, c);
                        }
                    }
                }
            }
        }
    }

    /// Writes the canvas into `area` as half-block cells.
    pub fn blit(&self, buf: &mut Buffer, area: Rect, palette: Palette) {
        for cy in 0..area.height as usize {
            for cx in 0..area.width as usize {
                let (up, lo) = (self.get(cx, 2 * cy), self.get(cx, 2 * cy + 1));
                let Some(cell) = buf.cell_mut((area.x + cx as u16, area.y + cy as u16)) else { continue };
                match (up, lo) {
                    (None, None) => {
                        cell.set_symbol(" ").set_style(Style::reset());
                    }
                    (u, l) => {
                        let fg = u.map_or(Color::Reset, |c| palette.colour(c));
                        let bg = l.map_or(Color::Reset, |c| palette.colour(c));
                        cell.set_symbol("▀").set_fg(fg).set_bg(bg);
                        if u.is_none() {
                            // An empty upper half: draw the lower half-block instead.
                            cell.set_symbol("▄").set_fg(bg).set_bg(Color::Reset);
                        }
                    }
                }
            }
        }
    }

    fn get(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        if x < self.w && y < self.h { self.px[y * self.w + x] } else { None }
    }
}

/// What the map shows besides the backdrop.
pub struct Overlay<'a> {
    pub features: Vec<&'a ReviewFeature>,
    pub selected: Option<&'a ReviewFeature>,
    /// A not-yet-committed geometry (move / extend / draw preview).
    pub preview: Option<Geometry>,
    pub trajectory: Option<&'a [[f64; 3]]>,
    /// Drawing cursor (add mode), world coordinates.
    pub cursor: Option<[f64; 2]>,
}

/// Renders one frame of the map into `canvas` (backdrop, trajectory, features, selection).
pub fn paint(canvas: &mut Canvas, view: &View, backdrop: Option<&dyn Backdrop>, height: bool, overlay: &Overlay<'_>) {
    let (w, h) = (canvas.w, canvas.h);
    if let Some(b) = backdrop {
        b.render(view.centre, view.mpp, w, h, height, &mut canvas.px);
        canvas.px.resize(w * h, None);
        // Quantise the raster's tones: neighbouring cells then often share a colour, and the
        // terminal backend sends a colour code only when it changes, so a redraw over SSH costs
        // far fewer bytes; 16 levels per channel still show paint, asphalt texture and kerbs.
        for p in canvas.px.iter_mut().flatten() {
            *p = p.map(|c| (c & 0xF0) | 0x08);
        }
    }
    if let Some(t) = overlay.trajectory {
        // Thin the trajectory to about one vertex per pixel.
        let step = ((view.mpp / 0.5).ceil() as usize).max(1);
        let pts: Vec<(f64, f64)> = t.iter().step_by(step).map(|s| view.to_pixel(s[0], s[1], w, h)).collect();
        for p in pts.windows(2) {
            canvas.line(p[0], p[1], TRAJECTORY, false);
        }
    }
    for f in &overlay.features {
        canvas.geometry(view, &f.geometry, class_colour(f), false);
    }
    if let Some(s) = overlay.selected {
        canvas.geometry(view, &s.geometry, SELECTED, true);
    }
    if let Some(p) = &overlay.preview {
        canvas.geometry(view, p, PREVIEW, true);
    }
    if let Some(c) = overlay.cursor {
        let (x, y) = view.to_pixel(c[0], c[1], w, h);
        for d in -3i64..=3 {
            canvas.put(x as i64 + d, y as i64, PREVIEW);
            canvas.put(x as i64, y as i64 + d, PREVIEW);
        }
    }
}

/// A round scale-bar length (1, 2, 5 × 10^k m) spanning at most `max_cells` cells.
pub fn scale_bar(mpp: f64, max_cells: u16) -> (f64, u16) {
    let max_m = mpp * max_cells as f64;
    let mut best = (mpp, 1);
    let mut e = -2.0f64;
    while e < 6.0 {
        for m in [1.0, 2.0, 5.0] {
            let len = m * 10f64.powf(e);
            if len <= max_m {
                best = (len, ((len / mpp).round() as u16).max(1));
            }
        }
        e += 1.0;
    }
    best
}

pub fn format_metres(m: f64) -> String {
    if m >= 1000.0 {
        format!("{} km", m / 1000.0)
    } else if m >= 1.0 {
        format!("{m} m")
    } else {
        format!("{} cm", (m * 100.0).round())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixels_and_world_round_trip_north_up() {
        let v = View { centre: [100.0, 200.0], mpp: 0.5 };
        let (px, py) = v.to_pixel(101.0, 201.0, 40, 20);
        assert_eq!((px, py), (22.0, 8.0), "east is right, north is up");
        assert_eq!(v.to_world(px, py, 40, 20), [101.0, 201.0]);
    }

    #[test]
    fn xterm_palette_maps_primaries_and_greys() {
        assert_eq!(xterm256([255, 0, 0]), 196);
        assert_eq!(xterm256([0, 0, 0]), 16);
        assert_eq!(xterm256([128, 128, 128]), 244);
    }

    #[test]
    fn scale_bar_is_a_round_length() {
        let (m, cells) = scale_bar(0.1, 20);
        assert_eq!(m, 2.0);
        assert_eq!(cells, 20);
        assert_eq!(format_metres(0.5), "50 cm");
    }
}
