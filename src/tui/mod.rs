//! `roadcode review`: the terminal UI, a thin layer over the review engine. `app` is the state
//! machine (modes and actions), `ui` draws it, `map` is the plan-view widget, `keymap` the one
//! `Action` enum and its keys. This module owns the terminal: raw mode, the alternate screen, a
//! panic hook that restores it, and the event loop that redraws only after an event (ratatui's
//! buffer diff then writes only the changed cells).
pub mod app;
pub mod keymap;
pub mod map;
pub mod raster_backdrop;
pub mod ui;

pub use app::App;
pub use keymap::{Action, Key, Keymap};
pub use map::{Backdrop, Palette, View};

use crate::error::{Error, Result};
use crate::review::Store;
use ratatui::Terminal;
use ratatui::backend::{Backend, CrosstermBackend, TestBackend};
use ratatui::crossterm::event::{self, Event, KeyEventKind};
use ratatui::layout::Rect;
use std::io::Write;
use std::time::Instant;

/// Runs the UI until the operator quits. The terminal is restored on every exit path, a panic
/// included (ratatui's init installs the hook).
pub fn run<S: Store>(mut app: App<S>) -> Result<()> {
    use std::io::IsTerminal;
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        return Err(Error::Usage("roadcode review needs a terminal (stdin and stdout must be a TTY)".into()));
    }
    let mut terminal = ratatui::try_init().map_err(|e| Error::Usage(format!("cannot set up the terminal: {e}")))?;
    let result = event_loop(&mut terminal, &mut app);
    ratatui::restore();
    result
}

fn event_loop<B: Backend>(terminal: &mut Terminal<B>, app: &mut App<impl Store>) -> Result<()>
where
    B::Error: std::fmt::Display,
{
    let mut canvas = map::Canvas::default();
    let term_err = |e: &dyn std::fmt::Display| Error::Usage(format!("terminal: {e}"));
    terminal.draw(|f| ui::draw(f, app, &mut canvas)).map_err(|e| term_err(&e))?;
    app.centre_on_current();
    loop {
        terminal.draw(|f| ui::draw(f, app, &mut canvas)).map_err(|e| term_err(&e))?;
        if app.quit {
            return Ok(());
        }
        let ev = event::read().map_err(|e| term_err(&e))?;
        match ev {
            Event::Key(k) if k.kind == KeyEventKind::Press => {
                if let Some(key) = Key::from_event(&k) {
                    app.on_key(key);
                }
            }
            Event::Resize(..) => {}
            _ => continue,
        }
    }
}

/// Renders the screen once into a `TestBackend` of `w` × `h` cells (snapshots, tests).
pub fn render_to_test_backend<S: Store>(app: &mut App<S>, w: u16, h: u16) -> TestBackend {
    let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("test backend");
    let mut canvas = map::Canvas::default();
    // Twice: the first frame measures the map so the view can zoom to the feature.
    let _ = terminal.draw(|f| ui::draw(f, app, &mut canvas));
    app.centre_on_current();
    let _ = terminal.draw(|f| ui::draw(f, app, &mut canvas));
    terminal.backend().clone()
}

/// Text of a `TestBackend` screen, one line per row (symbols only), for snapshots.
pub fn screen_text(b: &TestBackend) -> String {
    let buf = b.buffer();
    let mut out = String::new();
    for y in 0..buf.area.height {
        let mut line = String::new();
        for x in 0..buf.area.width {
            line.push_str(buf[(x, y)].symbol());
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

/// Figures of `bench_frames`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FrameBench {
    pub width: u16,
    pub height: u16,
    pub frames: usize,
    pub mean_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
    /// Bytes the terminal backend wrote for the first (full) frame.
    pub first_frame_bytes: usize,
    /// Mean bytes written per redraw while stepping through the queue.
    pub mean_step_bytes: f64,
    /// Mean bytes written when redrawing with nothing changed.
    pub idle_redraw_bytes: f64,
}

/// Counts what the crossterm backend would send to the terminal.
#[derive(Default)]
struct CountingWriter {
    bytes: std::rc::Rc<std::cell::Cell<usize>>,
}

impl Write for CountingWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.bytes.set(self.bytes.get() + buf.len());
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Steps through the queue (`n`) `frames` times at `w` × `h` cells, timing each full draw
/// (map sampling, features, panel, diff) and counting the escape-code bytes written per redraw.
/// The session's cursor is restored afterwards.
pub fn bench_frames<S: Store>(app: &mut App<S>, w: u16, h: u16, frames: usize) -> Result<FrameBench> {
    let writer = CountingWriter::default();
    let count = writer.bytes.clone();
    let backend = CrosstermBackend::new(writer);
    let opts = ratatui::TerminalOptions { viewport: ratatui::Viewport::Fixed(Rect::new(0, 0, w, h)) };
    let mut terminal =
        Terminal::with_options(backend, opts).map_err(|e| Error::Usage(format!("bench terminal: {e}")))?;
    let mut canvas = map::Canvas::default();
    let start_cursor = app.session.current().map(|f| f.id);
    let draw = |t: &mut Terminal<CrosstermBackend<CountingWriter>>, app: &mut App<S>, canvas: &mut map::Canvas| {
        t.draw(|f| ui::draw(f, app, canvas)).map(|_| ()).map_err(|e| Error::Usage(format!("bench draw: {e}")))
    };
    draw(&mut terminal, app, &mut canvas)?;
    let first = count.get();
    let mut times = Vec::with_capacity(frames);
    let mut step_bytes = 0usize;
    for _ in 0..frames {
        app.on_action(Action::Next);
        let before = count.get();
        let t = Instant::now();
        draw(&mut terminal, app, &mut canvas)?;
        times.push(t.elapsed().as_secs_f64() * 1000.0);
        step_bytes += count.get() - before;
    }
    let before = count.get();
    let idle_n = 10;
    for _ in 0..idle_n {
        draw(&mut terminal, app, &mut canvas)?;
    }
    let idle = (count.get() - before) as f64 / idle_n as f64;
    if let Some(id) = start_cursor {
        let _ = app.session.jump(id);
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len().max(1);
    Ok(FrameBench {
        width: w,
        height: h,
        frames,
        mean_ms: times.iter().sum::<f64>() / n as f64,
        p95_ms: sorted.get((n * 95 / 100).min(n - 1)).copied().unwrap_or(0.0),
        max_ms: sorted.last().copied().unwrap_or(0.0),
        first_frame_bytes: first,
        mean_step_bytes: step_bytes as f64 / n as f64,
        idle_redraw_bytes: idle,
    })
}
