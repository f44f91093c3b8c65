//! Argument parsing and dispatch for the `roadcode` binary.
mod commands;
mod review;

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "roadcode",
    version,
    about = "Mobile-mapping survey data to HD-map road markings, classified by national standards written as rule files",
    long_about = "roadcode reads a georeferenced LAS/LAZ point cloud and the vehicle trajectory, runs a configurable \
pipeline (ground filter, corridor, voxel, outliers, kerb, intensity split, clustering, features), classifies every \
cluster with a national standard written as a rule file, and writes GeoJSON, shapefiles, classified LAS/LAZ, PCD and a \
report.\n\nExit codes: 0 ok, 1 findings (e.g. `eval --min-f1` not met), 2 error.",
    after_help = "Start with `roadcode demo`, then `roadcode run --help`."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Only errors on stderr.
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Text,
    Json,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Generate a sample survey, run the Taiwan profile on it and print the evaluation table.
    Demo(DemoArgs),
    /// Run the whole pipeline on a survey.
    Run(RunArgs),
    /// Run one stage alone: LAS/LAZ/PCD/PLY in, LAS/LAZ/PCD/PLY out.
    Step(StepArgs),
    /// List the stages with their options, units and defaults.
    Steps(FormatArgs),
    /// List the cluster features rules can use.
    Features(FormatArgs),
    /// Write a deterministic synthetic mobile-mapping survey (cloud.laz, trajectory.csv, truth).
    Scene(SceneArgs),
    /// Score predicted features against truth (precision, recall, F1, lane coverage, RMSE).
    Eval(EvalArgs),
    /// Show a LAS/LAZ header (version, format, points, bounds, CRS) or a PLY's points, bounds and fields.
    Info(InfoArgs),
    /// Write the reviewed map of a project (shapefiles, GeoJSON, GeoPackage) and its edit log.
    #[command(
        long_about = "Write the reviewed map of a project. The project is opened read-only and not locked, so an export \
    can run while a review is in progress; it sees every committed edit.\n\nFeatures carry their project id (`fid`) and \
    review `status` besides the run's attributes. Every layer of the rule file is written, empty ones included. Outputs \
    are written to a temporary name and renamed into place.",
        after_help = "Examples:\n  roadcode export out/run --format shp\n  roadcode export out/run/project.gpkg --format geojson \
    --status confirmed,corrected --out map.geojson\n  roadcode export out/run --log csv"
    )]
    Export(ExportArgs),
    /// Review a run's candidates in the terminal: confirm, reject, re-label, move with snapping,
    /// merge, extend, split, add; every edit saved at once and logged.
    #[command(
        long_about = "Open a project (a run folder holding project.gpkg, or the file) in a terminal UI over a plan-view \
raster of the cloud. The queue is ordered least confident first. Every action is committed to the database at once \
(one transaction, WAL), logged with operator, time, before and after, and can be undone. A second reviewer of the same \
project gets a message (lock). Keys: n/p next/previous, c confirm, x reject, r re-label, m move, u undo, Ctrl-r redo, \
? help, q quit; override them with --keymap. See docs/review.md.",
        after_help = "Examples:\n  roadcode review out/demo/run\n  roadcode review out/run/project.gpkg --operator alice --colors 256\n  roadcode review out/run --bench 200 --format json"
    )]
    Review(review::ReviewArgs),
    /// Rule files: list and show the built-ins, check, explain, diff, doc.
    #[command(
        subcommand,
        long_about = "Rule files: list and show the built-ins, check, explain, diff, doc.\n\nWherever a rule file or a \
profile is asked for, a built-in name (`tw-motc`, `it-cds`; profiles `tw-default`, `av2-sparse`) or `builtin:NAME` \
means the file shipped inside the binary, and a path (anything with a `/` or an extension) means that file. A bare \
word that is an existing file in the working directory is that file."
    )]
    Rules(RulesCommand),
}

#[derive(Args, Debug)]
pub struct FormatArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Sample scene preset (see `roadcode scene --list`).
    #[arg(long, default_value = "junction")]
    pub preset: String,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (scene in OUT/scene, run in OUT/run).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Processing profile: a built-in name (`tw-default`, `av2-sparse`; see `roadcode rules list`)
    /// or a TOML file. A word without `/` or extension that is not a file here is a built-in name.
    #[arg(long, default_value = roadcode::assets::DEFAULT_PROFILE, value_name = "NAME|FILE")]
    pub profile: PathBuf,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Input point cloud (.las or .laz streamed; .ply read whole).
    #[arg(long)]
    pub cloud: PathBuf,
    /// Trajectory CSV with a header: time,x,y,z,heading[,roll,pitch] (heading: degrees clockwise from grid north),
    /// or `auto` to estimate the drive line from the cloud (written to OUT/trajectory.estimated.csv; a warning says so).
    #[arg(long)]
    pub trajectory: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Processing profile: a built-in name (`tw-default`, `av2-sparse`; see `roadcode rules list`)
    /// or a TOML file. A word without `/` or extension that is not a file here is a built-in name.
    #[arg(long, default_value = roadcode::assets::DEFAULT_PROFILE, value_name = "NAME|FILE")]
    pub profile: PathBuf,
    /// Rule file: a built-in name (`tw-motc`, `it-cds`) or a file (default: the one the profile names).
    #[arg(long, value_name = "NAME|FILE")]
    pub rules: Option<PathBuf>,
    /// CRS of cloud and trajectory, EPSG:NNNN. Used when the file has none; an error when the file declares another.
    #[arg(long)]
    pub crs: Option<String>,
    /// Let --crs override the CRS the file declares.
    #[arg(long, requires = "crs")]
    pub assign_crs: bool,
    /// Stage cache folder (default: OUT/cache).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Do not read or write the stage cache.
    #[arg(long, conflicts_with = "cache")]
    pub no_cache: bool,
    /// Override a profile option: stage.key=value (repeatable), e.g. voxel.edge=0.04.
    #[arg(long = "set", value_name = "STAGE.KEY=VALUE")]
    pub set: Vec<String>,
    /// Validate inputs, profile, rules and CRS and print the plan, without processing.
    #[arg(long)]
    pub dry_run: bool,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Args, Debug)]
pub struct StepArgs {
    /// Stage name (see `roadcode steps`).
    pub name: String,
    /// Input cloud (.las, .laz, .pcd, .ply).
    #[arg(short, long)]
    pub input: PathBuf,
    /// Output cloud (.las, .laz, .pcd, .ply).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Stage option key=value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Trajectory CSV, for stages that need it (corridor, kerb, intensity bands).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Args, Debug)]
pub struct SceneArgs {
    /// Preset name.
    #[arg(long, required_unless_present = "list")]
    pub preset: Option<String>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Multiply the scanner line rate (point count).
    #[arg(long, default_value_t = 1.0)]
    pub density_scale: f64,
    /// Highway length in metres.
    #[arg(long)]
    pub length: Option<f64>,
    /// World defects over the preset's default, comma-separated, applied in order: `all`,
    /// `none`, NAME or no-NAME (names in `--list`), e.g. `all,no-parked-cars`.
    #[arg(long, value_name = "LIST")]
    pub defects: Option<String>,
    /// List the presets.
    #[arg(long)]
    pub list: bool,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Truth GeoJSON (repeatable: e.g. lines and crosswalk areas of a map).
    #[arg(long, required_unless_present_any = ["points", "pool"])]
    pub truth: Vec<PathBuf>,
    /// Predicted features.geojson (with --points: the run's classified cloud.las|laz).
    #[arg(long, required_unless_present = "pool")]
    pub pred: Option<PathBuf>,
    /// Pool the reliability tables of several `eval --format json` reports (one per survey)
    /// into one table: counts added bin by bin.
    #[arg(long, num_args = 1.., value_name = "REPORT.json", conflicts_with_all = ["truth", "pred", "points"])]
    pub pool: Vec<PathBuf>,
    /// Per-point evaluation: --truth-cloud (per-point truth classes) against --pred (a run's
    /// classified cloud; per-stage survival from the cloud.stage sidecar beside it).
    #[arg(long, requires = "truth_cloud", conflicts_with = "truth")]
    pub points: bool,
    /// With --points: the truth cloud (LAS/LAZ, `classification` = per-point truth).
    #[arg(long, requires = "points")]
    pub truth_cloud: Option<PathBuf>,
    /// With --points: predicted class code → category (CODE=NAME or FROM..TO=NAME, comma-separated,
    /// repeatable). Default 2=ground,11=road,64..69=paint.
    #[arg(long, requires = "points", value_name = "CODE=NAME,...")]
    pub map: Vec<String>,
    /// With --points: truth class code → category, as --map. Default 2=ground,11=road,67=paint.
    #[arg(long, requires = "points", value_name = "CODE=NAME,...")]
    pub truth_map: Vec<String>,
    /// With --points: the stage sidecar (default: cloud.stage beside --pred, when present).
    #[arg(long, requires = "points")]
    pub stages: Option<PathBuf>,
    /// Exit 1 when a class's F1 is below this (stop, crosswalk, guiding line, arrow).
    #[arg(long)]
    pub min_f1: Option<f64>,
    /// Exit 1 when lane-line length coverage is below this.
    #[arg(long)]
    pub min_coverage: Option<f64>,
    /// Evaluation option key=value (repeatable): match_iou, lane_tolerance_m, crosswalk_areas, region, ...
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MapFormat {
    /// One ESRI shapefile per layer (.shp/.shx/.dbf/.prj/.cpg) in the --out folder.
    Shp,
    /// One GeoJSON FeatureCollection with the `crs` member.
    Geojson,
    /// A clean GeoPackage holding only the selected features (itself a roadcode project, empty edit log).
    Gpkg,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LogFormatArg {
    /// edit_log.csv: RFC 4180, before/after as JSON text.
    Csv,
    /// edit_log.json: an array of log entries.
    Json,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The project: a `roadcode run` output folder (its project.gpkg) or a .gpkg file.
    #[arg(value_name = "DIR|PROJECT.gpkg")]
    pub project: PathBuf,
    /// Map format. Optional when only --log is wanted.
    #[arg(long, value_enum, required_unless_present = "log")]
    pub format: Option<MapFormat>,
    /// Statuses to export, comma-separated: candidate, confirmed, corrected, rejected, added, deleted.
    /// Default: all but rejected and deleted.
    #[arg(long, value_name = "STATUS,...")]
    pub status: Option<String>,
    /// Output folder (shp) or file (geojson, gpkg). Default: PROJECT_DIR/export/shp, export/features.geojson, export/map.gpkg.
    #[arg(long, value_name = "PATH")]
    pub out: Option<PathBuf>,
    /// Also write the edit log (all columns) as edit_log.csv or edit_log.json beside the map
    /// (in the shapefile folder, or the folder of the --out file; PROJECT_DIR/export without --format).
    #[arg(long, value_enum)]
    pub log: Option<LogFormatArg>,
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    pub file: PathBuf,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Subcommand, Debug)]
pub enum RulesCommand {
    /// List the rule files and profiles built into the binary: name, standard id, version, hash.
    ///
    /// `hash` is what `report.json` records for a run with that built-in (for a rule file the
    /// rule set's source hash, for a profile blake3 of its text); `--format json` adds each rule
    /// file's content hash (blake3 of the text, as `b3sum` prints for the repository file).
    List {
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Write a built-in rule file or profile to stdout (e.g. to start a country file from it).
    #[command(
        after_help = "Examples:\n  roadcode rules show tw-motc > rules/xx-national.rules\n  roadcode rules show tw-default > my-profile.toml"
    )]
    Show {
        /// Built-in name (see `roadcode rules list`), optionally as `builtin:NAME`.
        name: String,
    },
    /// Compile rule files and analyse them (never-matching, shadowed, overlapping classes, gaps, physical ranges).
    Check {
        /// Rule files or built-in names.
        #[arg(value_name = "NAME|FILE")]
        files: Vec<PathBuf>,
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Explain the classification of one feature vector: every term, value, pass/fail, margin.
    ///
    /// The vector is given with --features, or taken from a run: --run DIR --cluster ID reads
    /// DIR/clusters.json (ids as in `rules diff` and the run's cluster records).
    Explain {
        /// Rule file or built-in name.
        #[arg(value_name = "NAME|FILE")]
        file: PathBuf,
        /// Feature values, name=value,... (base units: m, m², deg).
        #[arg(long, required_unless_present = "run", conflicts_with_all = ["run", "cluster"])]
        features: Option<String>,
        /// Output folder of `roadcode run` whose clusters.json holds the cluster.
        #[arg(long, requires = "cluster", value_name = "DIR")]
        run: Option<PathBuf>,
        /// Cluster id in DIR/clusters.json (e.g. c-5cfae59b54).
        #[arg(long, requires = "run", value_name = "ID")]
        cluster: Option<String>,
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Change impact of a rule-file edit: re-classify a run's cached clusters under OLD and NEW.
    ///
    /// Reports the edit (constants, classes, changed lines), counts by class and by from → to,
    /// and every changed cluster by id. Exit code 0 whatever changed, unless --fail-on-change.
    Diff {
        /// The rule file before the edit (file or built-in name).
        #[arg(value_name = "OLD")]
        old: PathBuf,
        /// The rule file after the edit (file or built-in name).
        #[arg(value_name = "NEW")]
        new: PathBuf,
        /// Output folder of `roadcode run` (reads DIR/clusters.json, and the CRS of DIR/features.geojson).
        #[arg(long, value_name = "DIR")]
        run: PathBuf,
        /// Write the changed clusters' footprints as a GeoJSON FeatureCollection.
        #[arg(long, value_name = "CHANGES.geojson")]
        out: Option<PathBuf>,
        /// Changed clusters listed in the text table (all of them are in --format json and --out).
        #[arg(long, default_value_t = 50)]
        max_rows: usize,
        /// Exit 1 when any cluster changed class or attributes (for CI).
        #[arg(long)]
        fail_on_change: bool,
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Fit each class's `calibrate` clause from scored runs: `roadcode eval --format json` outputs
    /// of labelled surveys, run with rules that have no `calibrate` clause (their confidences are
    /// the rules' own).
    ///
    /// Per class, the predictions are sorted by confidence and pooled into blocks of at least
    /// --min-block whose precision never falls (isotonic regression); each block is one knot.
    /// Paste the lines into the rule file's classes, with a comment naming the surveys.
    Calibrate {
        /// `roadcode eval --format json` outputs (their `reliability.predictions`).
        #[arg(value_name = "EVAL.json", required = true)]
        evals: Vec<PathBuf>,
        /// Fewest predictions a knot stands for.
        #[arg(long, default_value_t = 25)]
        min_block: usize,
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Render a Markdown summary of a rule file (into docs/standards/ by default).
    Doc {
        /// Rule file or built-in name.
        #[arg(value_name = "NAME|FILE")]
        file: PathBuf,
        /// Output file (default: docs/standards/<file stem or built-in name>.md; `-` for stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    match commands::dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("roadcode: error: {e}");
            if let roadcode::Error::Rules { rendered, .. } = &e {
                eprintln!("{rendered}");
            }
            e.exit_code()
        }
    }
}
