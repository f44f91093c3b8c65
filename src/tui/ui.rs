//! Drawing the review screen: title bar, plan-view map, side panel (the feature, why its rule
//! fired, the queue), message line and the command bar of the keys valid now; overlays for help
//! and the menus. Pure function of the `App` state into a ratatui frame.
use super::app::{ATTRIBUTES, App, Mode, STEPS};
use super::keymap::ACTIONS;
use super::map::{self, Canvas, Overlay};
use crate::features::FeatureVector;
use crate::review::{ReviewFeature, Status, Store};
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, List, ListItem, ListState, Paragraph, Wrap};

/// The smallest terminal the screen is laid out for.
pub const MIN_SIZE: (u16, u16) = (80, 24);

pub fn draw<S: Store>(f: &mut Frame, app: &mut App<S>, canvas: &mut Canvas) {
    let area = f.area();
    if area.width < MIN_SIZE.0 || area.height < MIN_SIZE.1 {
        let msg = format!(
            "The terminal is {}×{}; roadcode review needs at least {}×{}.\nEnlarge the window, or press q to quit.",
            area.width, area.height, MIN_SIZE.0, MIN_SIZE.1
        );
        f.render_widget(Paragraph::new(msg).wrap(Wrap { trim: true }), area);
        return;
    }
    let [title, main, message, bar] =
        Layout::vertical([Constraint::Length(1), Constraint::Min(10), Constraint::Length(1), Constraint::Length(1)])
            .areas(area);
    let panel_w = if area.width >= 120 { 44 } else { 34 };
    let [map_area, panel] = Layout::horizontal([Constraint::Min(20), Constraint::Length(panel_w)]).areas(main);

    draw_title(f, app, title);
    draw_map(f, app, canvas, map_area);
    draw_panel(f, app, panel);
    draw_message(f, app, message);
    draw_bar(f, app, bar);

    match &app.mode {
        Mode::Help => draw_help(f, app, main),
        Mode::Relabel { selected } => {
            let items: Vec<String> =
                app.session.classes().iter().enumerate().map(|(i, c)| format!("{} {}", i + 1, c.class)).collect();
            draw_menu(f, map_area, "Re-label as", &items, *selected);
        }
        Mode::AddClass { selected, .. } => {
            let items: Vec<String> =
                app.session.classes().iter().enumerate().map(|(i, c)| format!("{} {}", i + 1, c.class)).collect();
            draw_menu(f, map_area, "Add as", &items, *selected);
        }
        Mode::Attributes { selected } => {
            let cur = app.current();
            let items: Vec<String> = ATTRIBUTES
                .iter()
                .enumerate()
                .map(|(i, (name, _))| {
                    let v = cur.and_then(|f| f.attributes.get(*name)).map_or("-", String::as_str);
                    format!("{} {name:<8} {v}", i + 1)
                })
                .collect();
            draw_menu(f, map_area, "Attributes", &items, *selected);
        }
        Mode::AttributeValue { attribute, selected } => {
            let (name, values) = ATTRIBUTES[*attribute];
            let mut items: Vec<String> =
                values.unwrap_or(&[]).iter().enumerate().map(|(i, v)| format!("{} {v}", i + 1)).collect();
            items.push(format!("{} (unset)", items.len() + 1));
            draw_menu(f, map_area, name, &items, *selected);
        }
        Mode::Layers { selected } => {
            let items: Vec<String> = app
                .session
                .layers()
                .iter()
                .enumerate()
                .map(|(i, (l, vis, n))| format!("{} [{}] {l} ({n})", i + 1, if *vis { "x" } else { " " }))
                .collect();
            draw_menu(f, map_area, "Layers", &items, *selected);
        }
        Mode::TextInput { purpose, input } => {
            let label = match purpose {
                super::app::TextPurpose::Jump => "Jump to feature id".to_string(),
                super::app::TextPurpose::Attribute(n) => format!("{} (empty: unset)", ATTRIBUTES[*n].0),
            };
            let r = centred(map_area, 40, 3);
            f.render_widget(Clear, r);
            f.render_widget(
                Paragraph::new(format!("{input}▏")).block(Block::default().borders(Borders::ALL).title(label)),
                r,
            );
        }
        Mode::Prompt { question, .. } => {
            let w = (question.chars().count() as u16 + 4).min(map_area.width);
            let r = centred(map_area, w, 3);
            f.render_widget(Clear, r);
            f.render_widget(
                Paragraph::new(question.as_str())
                    .style(Style::default().fg(Color::Yellow))
                    .block(Block::default().borders(Borders::ALL)),
                r,
            );
        }
        _ => {}
    }
}

fn draw_title<S: Store>(f: &mut Frame, app: &App<S>, area: Rect) {
    let total = app.session.features().iter().filter(|x| x.status != Status::Deleted).count();
    let reviewed =
        app.session.features().iter().filter(|x| !matches!(x.status, Status::Candidate | Status::Deleted)).count();
    let mut spans = vec![
        Span::styled(" roadcode review ", Style::default().fg(Color::Black).bg(Color::Cyan)),
        Span::raw(format!(" {} ", app.title)),
        Span::styled(format!(" {reviewed}/{total} reviewed "), Style::default().fg(Color::Green)),
        Span::raw(format!(" operator {} ", app.session.operator())),
    ];
    if let Some(n) = &app.backdrop_note {
        spans.push(Span::styled(format!(" {n} "), Style::default().fg(Color::Yellow)));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn draw_map<S: Store>(f: &mut Frame, app: &mut App<S>, canvas: &mut Canvas, area: Rect) {
    let (w, h) = (area.width as usize, area.height as usize * 2);
    app.map_px = (w, h);
    canvas.reset(w, h);
    let bbox = app.view.bbox(w, h);
    let selected = app.current();
    let features: Vec<&ReviewFeature> =
        app.session.visible_in(bbox).filter(|x| Some(x.id) != selected.map(|s| s.id)).collect();
    let traj: Option<Vec<[f64; 3]>> = app.session.trajectory().map(|t| t.samples.clone());
    let cursor = match &app.mode {
        Mode::Draw { cursor, .. } => Some(*cursor),
        _ => None,
    };
    let overlay = Overlay { features, selected, preview: app.preview(), trajectory: traj.as_deref(), cursor };
    map::paint(canvas, &app.view, app.backdrop.as_deref(), app.height_shading, &overlay);
    canvas.blit(f.buffer_mut(), area, app.palette);

    // Scale bar (bottom left) and north arrow (top right), drawn as text over the map.
    let (metres, cells) = map::scale_bar(app.view.mpp, (area.width / 4).max(4));
    let bar = format!("├{}┤ {}", "─".repeat(cells.saturating_sub(2) as usize), map::format_metres(metres));
    let bar_w = bar.chars().count() as u16;
    let style = Style::default().fg(Color::White).bg(Color::Black);
    if area.height > 2 && area.width > bar_w + 2 {
        f.render_widget(Paragraph::new(bar).style(style), Rect::new(area.x + 1, area.y + area.height - 1, bar_w, 1));
    }
    if area.width > 6 {
        f.render_widget(Paragraph::new("N▲").style(style), Rect::new(area.x + area.width - 3, area.y, 2, 1));
    }
    let shade = if app.height_shading { "height" } else { "intensity" };
    let status = format!(" {} · {:.3} m/px ", shade, app.view.mpp);
    let sw = status.chars().count() as u16;
    if area.width > sw + bar_w + 4 {
        f.render_widget(
            Paragraph::new(status).style(style),
            Rect::new(area.x + area.width - sw - 1, area.y + area.height - 1, sw, 1),
        );
    }
}

fn status_style(s: Status) -> Style {
    match s {
        Status::Candidate => Style::default().fg(Color::Yellow),
        Status::Confirmed => Style::default().fg(Color::Green),
        Status::Corrected => Style::default().fg(Color::Cyan),
        Status::Rejected => Style::default().fg(Color::Red),
        Status::Added => Style::default().fg(Color::Magenta),
        Status::Deleted => Style::default().fg(Color::DarkGray),
    }
}

fn fmt_value(_name: &str, v: f64) -> String {
    if v.abs() >= 1000.0 { format!("{v:.0}") } else { format!("{v:.3}") }
}

fn draw_panel<S: Store>(f: &mut Frame, app: &App<S>, area: Rect) {
    let block = Block::default().borders(Borders::LEFT);
    let inner = block.inner(area);
    f.render_widget(block, area);
    let queue_h = (inner.height / 3).clamp(4, 12);
    let [detail, queue] = Layout::vertical([Constraint::Min(6), Constraint::Length(queue_h)]).areas(inner);

    let mut lines: Vec<Line> = Vec::new();
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let dim = Style::default().fg(Color::Gray);
    match app.current() {
        None => lines.push(Line::from("The queue is empty (all layers hidden?)")),
        Some(ft) => {
            let n = app.session.queue().len();
            lines.push(Line::from(vec![
                Span::styled(format!("#{} ", ft.id), bold),
                Span::styled(ft.class.clone(), Style::default().fg(colour_of(app, ft))),
                Span::styled(format!("  {}/{n}", app.session.cursor() + 1), dim),
            ]));
            lines.push(Line::from(vec![
                Span::raw("status "),
                Span::styled(ft.status.as_str(), status_style(ft.status)),
                Span::raw(format!("  conf {:.2}", ft.confidence)),
            ]));
            lines.push(Line::from(Span::styled(format!("rule {}", ft.rule), dim)));
            lines.push(Line::from(Span::styled(format!("key {}  layer {}", ft.key, ft.layer), dim)));
            let attrs: Vec<String> = ft.attributes.iter().map(|(k, v)| format!("{k}={v}")).collect();
            if !attrs.is_empty() {
                lines.push(Line::from(format!("attrs {}", attrs.join(" "))));
            }
            lines.push(Line::from(format!("station {:.1} m  offset {:+.2} m", ft.station, ft.offset)));
            lines.extend(why_lines(app, ft));
            if let Mode::Move { vertex, offset } = &app.mode {
                lines.push(Line::from(Span::styled(
                    format!(
                        "MOVE {} by {:+.2},{:+.2} m ({}) step {} m snap {}",
                        vertex.map_or("feature".to_string(), |v| format!("vertex {v}")),
                        offset[0],
                        offset[1],
                        if app.track_frame { "along,across" } else { "east,north" },
                        STEPS[app.step],
                        if app.snap { "on" } else { "off" }
                    ),
                    Style::default().fg(Color::Yellow),
                )));
            }
            if let Mode::Extend { at_end, distance } = &app.mode {
                lines.push(Line::from(Span::styled(
                    format!(
                        "EXTEND {} by {distance:.2} m step {} m",
                        if *at_end { "end" } else { "start" },
                        STEPS[app.step]
                    ),
                    Style::default().fg(Color::Yellow),
                )));
            }
        }
    }
    f.render_widget(Paragraph::new(lines).wrap(Wrap { trim: false }), detail);

    // The queue around the cursor.
    let q = app.session.queue();
    let items: Vec<ListItem> = q
        .iter()
        .filter_map(|id| app.session.feature(*id))
        .map(|ft| {
            let mark = match ft.status {
                Status::Candidate => "·",
                Status::Confirmed => "✓",
                Status::Corrected => "✎",
                Status::Rejected => "✗",
                Status::Added => "+",
                Status::Deleted => " ",
            };
            ListItem::new(Line::from(vec![
                Span::styled(format!("{mark} "), status_style(ft.status)),
                Span::raw(format!("{:>5} {:<14} {:.2}", ft.id, ft.class, ft.confidence)),
            ]))
        })
        .collect();
    let mut state = ListState::default().with_selected(Some(app.session.cursor()));
    let list = List::new(items)
        .block(Block::default().borders(Borders::TOP).title("queue (least sure first)"))
        .highlight_style(Style::default().add_modifier(Modifier::REVERSED));
    f.render_stateful_widget(list, queue, &mut state);
}

fn colour_of<S: Store>(app: &App<S>, ft: &ReviewFeature) -> Color {
    let c = map::class_colour(ft);
    app.palette.colour(c)
}

/// The rule's terms for the feature's class with their values and margins (`rules explain`), or
/// the measured values when no rule file is at hand.
fn why_lines<'a, S: Store>(app: &App<S>, ft: &ReviewFeature) -> Vec<Line<'a>> {
    let mut out = Vec::new();
    let mut fv = FeatureVector::default();
    for (k, v) in &ft.evidence {
        if let Some(i) = crate::features::registry::lookup(k) {
            fv.set(i, *v);
        }
    }
    if let (Some(rules), false) = (&app.rules, ft.evidence.is_empty()) {
        let e = crate::rules::explain::explain(rules, &fv);
        if let Some(c) =
            e.classes.iter().find(|c| c.rule_id == ft.rule).or_else(|| e.classes.iter().find(|c| c.class == ft.class))
        {
            out.push(Line::from(Span::styled(
                format!("why: {} {}", c.rule_id, if c.matched { "matched" } else { "no longer matches" }),
                Style::default().add_modifier(Modifier::BOLD),
            )));
            for t in &c.terms {
                let (mark, style) = if t.pass {
                    ("✓", Style::default().fg(Color::Green))
                } else {
                    ("✗", Style::default().fg(Color::Red))
                };
                let value = t.value.map_or("?".to_string(), |v| fmt_value(&t.quantity, v));
                let margin = t.margin.map_or(String::new(), |m| format!(" ({m:+.2})"));
                out.push(Line::from(vec![
                    Span::styled(format!("{mark} "), style),
                    Span::raw(format!("{} = {value}{margin}", t.text)),
                ]));
            }
            if let Some(l) = &e.closest_loser {
                out.push(Line::from(Span::styled(format!("closest other: {l}"), Style::default().fg(Color::Gray))));
            }
            return out;
        }
    }
    if !ft.evidence.is_empty() {
        out.push(Line::from(Span::styled("measured", Style::default().add_modifier(Modifier::BOLD))));
        for k in ["length", "width", "aspect", "angle_to_track", "points", "mean_intensity", "paint_contrast"] {
            if let Some(v) = ft.evidence.get(k) {
                out.push(Line::from(format!("  {k} {}", fmt_value(k, *v))));
            }
        }
    }
    out
}

fn draw_message<S: Store>(f: &mut Frame, app: &App<S>, area: Rect) {
    if let Some((m, err)) = &app.message {
        let style = if *err { Style::default().fg(Color::Red) } else { Style::default().fg(Color::Green) };
        f.render_widget(Paragraph::new(m.as_str()).style(style), area);
    }
}

fn draw_bar<S: Store>(f: &mut Frame, app: &App<S>, area: Rect) {
    let mut spans = Vec::new();
    for (k, what) in app.command_bar() {
        spans.push(Span::styled(format!(" {k} "), Style::default().fg(Color::Black).bg(Color::Gray)));
        spans.push(Span::raw(format!(" {what} ")));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn draw_help<S: Store>(f: &mut Frame, app: &App<S>, area: Rect) {
    use super::keymap::Action as A;
    let r = centred(area, area.width.saturating_sub(2).min(120), area.height);
    f.render_widget(Clear, r);
    // Paired actions share a line so the whole map fits an 80×24 terminal.
    let pairs = [
        (A::Up, A::Down, "pan / move up, down"),
        (A::Left, A::Right, "pan / move left, right"),
        (A::ZoomIn, A::ZoomOut, "zoom in, out"),
        (A::StepUp, A::StepDown, "move step larger, smaller"),
    ];
    let mut entries: Vec<(String, &str)> = Vec::new();
    for (a, _, d, _) in ACTIONS {
        if let Some((x, y, text)) = pairs.iter().find(|p| p.0 == *a) {
            entries.push((format!("{} {}", app.keymap.key_label(*x), app.keymap.key_label(*y)), text));
        } else if !pairs.iter().any(|p| p.1 == *a) {
            entries.push((app.keymap.key_label(*a), d));
        }
    }
    let inner_w = r.width.saturating_sub(2) as usize;
    let col = inner_w / 2;
    let key_w = 8;
    let desc_w = col.saturating_sub(key_w + 2).max(8);
    let mut lines = vec![Line::from(Span::styled(
        "Keys (TOML keymap: [keys] confirm = \"y\"). Each action is saved at once.",
        Style::default().add_modifier(Modifier::BOLD),
    ))];
    let half = entries.len().div_ceil(2);
    for i in 0..half {
        let cell = |j: usize| {
            entries.get(j).map_or(String::new(), |(k, d)| format!("{:>key_w$}  {:<desc_w$}", k, truncate(d, desc_w)))
        };
        lines.push(Line::from(format!("{}{}", cell(i), cell(i + half))));
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" help (any key closes) ")),
        r,
    );
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n { s.to_string() } else { s.chars().take(n - 1).chain(std::iter::once('…')).collect() }
}

fn draw_menu(f: &mut Frame, area: Rect, title: &str, items: &[String], selected: usize) {
    let w = items.iter().map(|s| s.chars().count()).max().unwrap_or(10).max(title.len() + 2) as u16 + 4;
    let h = items.len() as u16 + 2;
    let r = centred(area, w.min(area.width), h.min(area.height));
    f.render_widget(Clear, r);
    let list = List::new(items.iter().map(|s| ListItem::new(s.as_str())).collect::<Vec<_>>())
        .block(Block::default().borders(Borders::ALL).title(format!(" {title} ")))
        .highlight_style(Style::default().add_modifier(Modifier::REVERSED));
    let mut state = ListState::default().with_selected(Some(selected));
    f.render_stateful_widget(list, r, &mut state);
}

fn centred(area: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(area.width);
    let h = h.min(area.height);
    Rect::new(area.x + (area.width - w) / 2, area.y + (area.height - h) / 2, w, h)
}
