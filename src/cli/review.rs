//! `roadcode review`: opens a project (locking it), wires the engine to the GeoPackage store,
//! the snap index (the run's marking points), the plan-view raster and the rule file, then hands
//! over to the TUI — or, with `--bench`, times frames instead.
use super::Format;
use clap::{Args, ValueEnum};
use roadcode::assets::{AssetKind, Source};
use roadcode::error::{Error, Result};
use roadcode::project::GpkgStore;
use roadcode::review::{Session, SnapIndex};
use roadcode::tui::{self, App, Keymap, Palette};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct ReviewArgs {
    /// A run folder (holding project.gpkg) or the project file itself.
    pub project: PathBuf,
    /// Who is reviewing (recorded in the edit log); default $USER.
    #[arg(long)]
    pub operator: Option<String>,
    /// Key overrides (TOML: `[keys] confirm = "y"`); default ~/.config/roadcode/keys.toml if present.
    #[arg(long)]
    pub keymap: Option<PathBuf>,
    /// Colours: auto (truecolor, except on terminals known to lack it), truecolor, or 256.
    #[arg(long, value_enum, default_value_t = Colours::Auto)]
    pub colors: Colours,
    /// Rule file (or built-in name) for the "why" panel; default the one recorded by the run
    /// (a file or `builtin:NAME`), with a note if it changed since.
    #[arg(long, value_name = "NAME|FILE")]
    pub rules: Option<PathBuf>,
    /// Don't build or show the plan-view raster.
    #[arg(long)]
    pub no_raster: bool,
    /// Time N frames at 200×60 stepping through the queue (no terminal needed), print the
    /// figures and exit; no edit is made (the queue position is put back).
    #[arg(long, value_name = "N")]
    pub bench: Option<usize>,
    /// Output format of --bench.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Colours {
    Auto,
    Truecolor,
    #[value(name = "256")]
    Indexed256,
}

/// `DIR` → `DIR/project.gpkg` (or `DIR/run/project.gpkg`, a demo folder); a file as is.
pub fn resolve_project(p: &Path) -> Result<PathBuf> {
    if p.is_dir() {
        for c in [p.join("project.gpkg"), p.join("run").join("project.gpkg")] {
            if c.is_file() {
                return Ok(c);
            }
        }
        return Err(Error::input(p, "project", "no project.gpkg in this folder (write one with `roadcode run`)"));
    }
    if !p.exists() {
        return Err(Error::input(p, "project", "no such file or folder"));
    }
    Ok(p.to_path_buf())
}

pub fn operator_name(flag: Option<&str>) -> String {
    flag.map(str::to_string)
        .or_else(|| std::env::var("USER").ok().filter(|u| !u.is_empty()))
        .or_else(|| std::env::var("LOGNAME").ok().filter(|u| !u.is_empty()))
        .unwrap_or_else(|| "unknown".into())
}

pub fn review(a: ReviewArgs) -> Result<i32> {
    let path = resolve_project(&a.project)?;
    let operator = operator_name(a.operator.as_deref());
    let keymap = match &a.keymap {
        Some(k) => Keymap::load(k)?,
        None => match std::env::var("HOME").map(|h| PathBuf::from(h).join(".config/roadcode/keys.toml")) {
            Ok(p) if p.is_file() => Keymap::load(&p)?,
            _ => Keymap::default(),
        },
    };
    // A bench must not take the review lock from an operator, nor write: open without the lock
    // on a copy-free read path.
    let store = if a.bench.is_some() {
        GpkgStore::open_unlocked(&path, &operator)?
    } else {
        GpkgStore::open(&path, &operator)?
    };
    // After the lock, so a second reviewer learns who holds the project whatever their terminal.
    {
        use std::io::IsTerminal;
        if a.bench.is_none() && (!std::io::stdout().is_terminal() || !std::io::stdin().is_terminal()) {
            return Err(Error::Usage(
                "roadcode review needs a terminal (stdin and stdout must be a TTY); over SSH use `ssh -t`".into(),
            ));
        }
    }
    let runs = store.runs()?;
    let mut session = Session::open(store, &operator)?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut notes: Vec<String> = Vec::new();

    // Snap targets: the run's marking points; without markings.pcd (a profile may switch the PCD
    // outputs off), the marking classes (≥ 64) of the classified cloud.
    let markings = dir.join("markings.pcd");
    let classified = ["cloud.laz", "cloud.las"].iter().map(|n| dir.join(n)).find(|p| p.is_file());
    let snap_points = |cloud: &roadcode::model::PointCloud, only_markings: bool| {
        let base = roadcode::model::cloud::class::MARKING_BASE;
        let pts: Vec<[f64; 2]> = (0..cloud.len())
            .filter(|&i| !only_markings || cloud.classification[i] >= base)
            .map(|i| {
                let p = cloud.world(i);
                [p[0], p[1]]
            })
            .collect();
        SnapIndex::new(pts, 0.25)
    };
    if markings.is_file() {
        session.set_snap_index(snap_points(&roadcode::io::pcd::read(&markings)?, false));
    } else if let Some(c) = classified {
        eprintln!("roadcode review: no markings.pcd; taking the snap points from {}", c.display());
        session.set_snap_index(snap_points(&roadcode::io::read_cloud(&c)?, true));
    } else {
        notes.push("no markings.pcd or cloud.laz: snapping off".into());
    }

    let rules_path = a.rules.clone().or_else(|| runs.last().map(|r| PathBuf::from(&r.rules)));
    // An explicit --rules that names nothing is an error; a recorded rule file that is gone is a note.
    let rules_source = match (&a.rules, &rules_path) {
        (Some(p), _) => Some(Source::resolve(p, AssetKind::Rules)?),
        (None, Some(p)) => Source::resolve(p, AssetKind::Rules).ok().filter(|s| match s {
            Source::File(f) => f.is_file(),
            Source::Builtin(_) => true,
        }),
        (None, None) => None,
    };
    let rules = match &rules_source {
        Some(source) => match roadcode::assets::load_rules(source) {
            Ok(r) => {
                if a.rules.is_none() && runs.last().is_some_and(|run| run.rules_hash != r.source_hash()) {
                    notes.push(format!("{} changed since the run", source.label()));
                }
                Some(r)
            }
            Err(e) => {
                notes.push(format!("rules not loaded: {e}"));
                None
            }
        },
        None => None,
    };

    let title = path.display().to_string();
    let mut app = App::new(session, keymap, title);
    app.rules = rules;
    app.palette = match a.colors {
        Colours::Auto => Palette::detect(),
        Colours::Truecolor => Palette::TrueColor,
        Colours::Indexed256 => Palette::Indexed256,
    };
    if !a.no_raster {
        match tui::raster_backdrop::open(&path) {
            Ok(b) => app.backdrop = Some(Box::new(b)),
            Err(e) => notes.push(format!("no raster ({e})")),
        }
    }
    if !notes.is_empty() {
        app.backdrop_note = Some(notes.join("; "));
    }

    if let Some(n) = a.bench {
        let r = tui::bench_frames(&mut app, 200, 60, n.max(1))?;
        match a.format {
            Format::Json => println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default()),
            Format::Text => println!(
                "{} frames at {}×{}: mean {:.2} ms, p95 {:.2} ms, max {:.2} ms; bytes: first frame {}, per queue step {:.0}, idle redraw {:.0}",
                r.frames,
                r.width,
                r.height,
                r.mean_ms,
                r.p95_ms,
                r.max_ms,
                r.first_frame_bytes,
                r.mean_step_bytes,
                r.idle_redraw_bytes
            ),
        }
        return Ok(0);
    }
    tui::run(app)?;
    Ok(0)
}
