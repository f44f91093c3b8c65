//! One function per subcommand; each returns the exit code (0 ok, 1 findings) or an error (2).
use super::{
    Cli, Command, DemoArgs, EvalArgs, ExportArgs, Format, InfoArgs, LogFormatArg, MapFormat, RulesCommand, RunArgs,
    SceneArgs, StepArgs,
};
use roadcode::assets::{AssetKind, Source};
use roadcode::error::{Error, Result};
use roadcode::model::{Crs, TrackIndex, Trajectory};
use roadcode::pipeline::{self, Profile, RulesIdentity, RunRequest};
use roadcode::rules::RuleSet;
use roadcode::steps::{self, StepInput, options::parse_set};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

pub fn dispatch(cli: Cli) -> Result<i32> {
    let quiet = cli.quiet;
    match cli.command {
        Command::Demo(a) => demo(a, quiet),
        Command::Run(a) => run(a, quiet),
        Command::Step(a) => step(a),
        Command::Steps(a) => list_steps(a.format),
        Command::Features(a) => list_features(a.format),
        Command::Scene(a) => scene(a),
        Command::Eval(a) => eval(a),
        Command::Info(a) => info(a),
        Command::Export(a) => export(a, quiet),
        Command::Review(a) => super::review::review(a),
        Command::Rules(r) => rules(r),
    }
}

/// A `--rules` value (or a rule-file operand): a built-in name or a file.
fn rules_source(value: &Path) -> Result<Source> {
    Source::resolve(value, AssetKind::Rules)
}

/// Loads a rule set by name or path.
fn load_rule_set(value: &Path) -> Result<RuleSet> {
    roadcode::assets::load_rules(&rules_source(value)?)
}

/// Writes a report as JSON to stdout. A reader that hangs up early (`| head`) ends the output,
/// not the program with a panic.
fn print_json<T: serde::Serialize>(v: &T) {
    use std::io::Write;
    let text = serde_json::to_string_pretty(v).expect("serialisable");
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}").and_then(|_| out.flush());
}

/// The rule set and its identity for the report: `path` is the file as given, or
/// `builtin:NAME` for a built-in, beside the rule set's source hash.
fn load_rules(source: &Source) -> Result<(RuleSet, RulesIdentity)> {
    let rules = roadcode::assets::load_rules(source)?;
    let identity = RulesIdentity::of(&source.label_path(), &rules);
    Ok((rules, identity))
}

fn build_request(a: &RunArgs, quiet: bool) -> Result<(RunRequest, Source)> {
    let mut profile = Profile::from_source(&Source::resolve(&a.profile, AssetKind::Profile)?)?;
    for s in &a.set {
        let (k, v) = parse_set(s)?;
        profile.set(&k, v)?;
    }
    let rules = a.rules.clone().or_else(|| profile.rules.clone()).ok_or_else(|| {
        Error::usage(format!("no rule file: pass --rules or name one in {} [profile] rules", a.profile.display()))
    })?;
    let rules = rules_source(&rules)?;
    let crs_flag = a.crs.as_deref().map(Crs::parse_flag).transpose().map_err(|m| Error::option("--crs", "crs", m))?;
    let cache_dir = if a.no_cache { None } else { Some(a.cache.clone().unwrap_or_else(|| a.out.join("cache"))) };
    let req = RunRequest {
        cloud: a.cloud.clone(),
        trajectory: a.trajectory.clone(),
        out: a.out.clone(),
        profile,
        crs_flag,
        assign_crs: a.assign_crs,
        cache_dir,
        show_progress: !quiet && std::io::stderr().is_terminal(),
        trajectory_note: None,
    };
    Ok((req, rules))
}

/// `--trajectory auto`: estimates the drive line, writes it to OUT and points the request at it
/// (also with `--dry-run`, so the estimate can be inspected before a run).
fn estimate_trajectory(req: &mut RunRequest) -> Result<()> {
    let est = pipeline::autotrack::estimate(&req.cloud)?;
    std::fs::create_dir_all(&req.out).map_err(|e| Error::io(&req.out, e))?;
    let path = req.out.join(pipeline::autotrack::FILE_NAME);
    pipeline::autotrack::write(&est, &path)?;
    req.trajectory_note = Some(est.note(&req.cloud, &path));
    req.trajectory = path;
    Ok(())
}

fn run(a: RunArgs, quiet: bool) -> Result<i32> {
    let (mut req, rules_source) = build_request(&a, quiet)?;
    if req.trajectory.as_os_str() == pipeline::autotrack::AUTO {
        estimate_trajectory(&mut req)?;
    }
    let (rules, identity) = load_rules(&rules_source)?;
    if a.dry_run {
        let plan = pipeline::plan(&req)?;
        match a.format {
            Format::Json => print_json(
                &serde_json::json!({ "plan": plan, "rules": { "path": identity.path, "id": identity.id, "version": identity.version, "hash": identity.hash, "classes": rules.classes().len() }, "profile": { "path": req.profile.path, "name": req.profile.name, "hash": req.profile.hash } }),
            ),
            Format::Text => {
                let format = if pipeline::source::is_whole_file(&req.cloud) {
                    "PLY, read whole".to_string()
                } else {
                    format!("LAS {}, format {}", plan.cloud.version, plan.cloud.point_format)
                };
                println!("cloud      {} ({format}, {} points)", req.cloud.display(), plan.cloud.points);
                println!("crs        {}", plan.crs.clone().unwrap_or_else(|| "none".into()));
                println!(
                    "trajectory {} ({} samples, {:.1} m)",
                    req.trajectory.display(),
                    plan.trajectory_samples,
                    plan.trajectory_length_m
                );
                println!(
                    "rules      {} {} {} ({} classes)",
                    identity.path.display(),
                    identity.id,
                    identity.version,
                    rules.classes().len()
                );
                println!(
                    "profile    {} ({})",
                    req.profile.path.as_deref().unwrap_or(Path::new("stage defaults")).display(),
                    req.profile.name
                );
                println!("tiles      {}", plan.tiles.len());
                println!("chain      {}", plan.chain.join(" → "));
                for (stage, opts) in &plan.stages {
                    let o: Vec<String> = opts.values.iter().map(|(k, v)| format!("{k}={v}")).collect();
                    println!("  {stage:<10} {}", o.join(" "));
                }
                println!("outputs    {}", plan.outputs.join(", "));
            }
        }
        for w in &plan.warnings {
            eprintln!("roadcode: warning: {w}");
        }
        return Ok(0);
    }
    let outcome = pipeline::run(&req, &rules, &identity)?;
    let r = &outcome.report;
    if !quiet {
        for w in &r.warnings {
            eprintln!("roadcode: warning: {w}");
        }
    }
    match a.format {
        Format::Json => print_json(r),
        Format::Text => {
            println!(
                "{} points in {:.2} s ({:.2} M points/s), {} tiles",
                r.cloud.points,
                r.seconds,
                r.points_per_second / 1e6,
                r.tiles
            );
            for s in &r.stages {
                let cache = if s.cache_hits + s.cache_misses > 0 {
                    format!("  cache {} hit / {} miss", s.cache_hits, s.cache_misses)
                } else {
                    String::new()
                };
                println!("  {:<16} {:>8.3} s  {:>10} → {:<10}{cache}", s.name, s.seconds, s.points_in, s.points_out);
            }
            let counts: Vec<String> = r.counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
            println!("features: {} ({})", r.features, counts.join(", "));
            println!("outputs in {}", req.out.display());
        }
    }
    Ok(0)
}

fn demo(a: DemoArgs, quiet: bool) -> Result<i32> {
    let scene_dir = a.out.join("scene");
    let run_dir = a.out.join("run");
    if !quiet {
        eprintln!(
            "roadcode demo: writing the `{}` sample survey (seed {}) to {}",
            a.preset,
            a.seed,
            scene_dir.display()
        );
    }
    let summary = roadcode::scene::generate(&a.preset, a.seed, &roadcode::scene::SceneOptions::default(), &scene_dir)?;
    if !quiet {
        eprintln!(
            "roadcode demo: {} points, {} truth features, {:.0} m; running {}",
            summary.points,
            summary.truth_features,
            summary.length_m,
            a.profile.display()
        );
    }
    let args = RunArgs {
        cloud: scene_dir.join("cloud.laz"),
        trajectory: scene_dir.join("trajectory.csv"),
        out: run_dir.clone(),
        profile: a.profile.clone(),
        rules: None,
        crs: None,
        assign_crs: false,
        cache: None,
        no_cache: false,
        set: vec![],
        dry_run: false,
        format: Format::Text,
    };
    let (req, rules_source) = build_request(&args, quiet)?;
    let (rules, identity) = load_rules(&rules_source)?;
    let outcome = pipeline::run(&req, &rules, &identity)?;
    // Score what the survey can show: truth markings no ray reached (behind a median barrier,
    // beyond range) are left out, as a surveyor would not digitise them from this cloud either.
    let mut eval_opts = roadcode::eval::EvalOptions::default();
    eval_opts.min_truth_points = DEMO_MIN_TRUTH_POINTS;
    eval_opts.min_scanned_fraction = DEMO_MIN_SCANNED_FRACTION;
    let report = roadcode::eval::evaluate_files(
        &scene_dir.join("truth.geojson"),
        &run_dir.join("features.geojson"),
        &eval_opts,
    )?;
    match a.format {
        Format::Json => print_json(&serde_json::json!({ "run": outcome.report, "eval": report })),
        Format::Text => {
            println!(
                "roadcode demo — preset `{}`: {} points in {:.2} s ({:.2} M points/s), {} features",
                a.preset,
                outcome.report.cloud.points,
                outcome.report.seconds,
                outcome.report.points_per_second / 1e6,
                outcome.report.features
            );
            println!(
                "(scored: truth markings with at least {DEMO_MIN_TRUTH_POINTS} scanned paint points over at least {:.0} % of their extent)",
                DEMO_MIN_SCANNED_FRACTION * 100.0
            );
            println!("{}", report.to_table());
            println!("outputs in {}", run_dir.display());
            println!("review them: roadcode review {}", run_dir.display());
        }
    }
    Ok(0)
}

/// Truth features with fewer scanned paint points are not scored by the demo.
const DEMO_MIN_TRUTH_POINTS: f64 = 20.0;
/// Truth features the scan observed over less than this share of their extent are not scored.
const DEMO_MIN_SCANNED_FRACTION: f64 = 0.5;

fn step(a: StepArgs) -> Result<i32> {
    let stage = steps::find(&a.name)?;
    let info = stage.info();
    let mut opts = steps::Options::defaults(info.name, info.options);
    for s in &a.set {
        let (k, v) = parse_set(s)?;
        opts.set(info.options, &k, v, &format!("--set {s}"))?;
    }
    let cloud = roadcode::io::read_cloud(&a.input)?;
    if cloud.is_empty() {
        return Err(Error::input(&a.input, "points", "the cloud has no points"));
    }
    let traj = a.trajectory.as_deref().map(Trajectory::load_csv).transpose()?;
    let track = traj.as_ref().map(|t| TrackIndex::new(t, cloud.origin, 100.0));
    let n = cloud.len();
    let t = std::time::Instant::now();
    let (out, report) = stage.run(StepInput { cloud, track: track.as_ref() }, &opts)?;
    let seconds = t.elapsed().as_secs_f64();
    roadcode::io::write_cloud(&a.output, &out)?;
    match a.format {
        Format::Json => print_json(
            &serde_json::json!({ "stage": info.name, "options": opts, "seconds": seconds, "report": report }),
        ),
        Format::Text => {
            println!("{}: {} → {} points in {:.3} s", info.name, n, report.points_out, seconds);
            for (k, v) in &report.figures {
                println!("  {k} = {v}");
            }
        }
    }
    Ok(0)
}

fn list_steps(format: Format) -> Result<i32> {
    let all = steps::registry();
    let infos: Vec<&steps::StepInfo> = all.iter().map(|s| s.info()).collect();
    match format {
        Format::Json => print_json(&infos),
        Format::Text => {
            for i in infos {
                println!("{} — {}\n  ({})", i.name, i.summary, i.reference);
                for o in i.options {
                    let unit = if o.unit.is_empty() { String::new() } else { format!(" {}", o.unit) };
                    println!(
                        "  {:<18} {:?}, default {}{unit}, range {}..{}: {}",
                        o.name, o.kind, o.default, o.min, o.max, o.doc
                    );
                }
            }
        }
    }
    Ok(0)
}

fn list_features(format: Format) -> Result<i32> {
    use roadcode::features::FEATURES;
    match format {
        Format::Json => print_json(&FEATURES),
        Format::Text => {
            for f in FEATURES {
                println!("{:<18} {:<10} {:?}: {}", f.name, format!("{:?}", f.dim).to_lowercase(), f.scope, f.doc);
            }
        }
    }
    Ok(0)
}

fn scene(a: SceneArgs) -> Result<i32> {
    if a.list {
        for p in roadcode::scene::presets() {
            println!("{:<10} {}", p.name, p.summary);
        }
        for m in roadcode::scene::modifiers() {
            println!("+{:<9} {} (append to a preset, e.g. curve+{})", m.name, m.summary, m.name);
        }
        println!("defects (--defects all,no-NAME,... or +NAME / +no-NAME; off by default except in mixed):");
        for d in roadcode::scene::defects::DEFECTS.iter() {
            println!("  {:<12} {}", d.name, d.summary);
        }
        return Ok(0);
    }
    let (mut preset, out) = (a.preset.unwrap(), a.out.unwrap());
    for item in a.defects.as_deref().unwrap_or("").split(',').map(str::trim).filter(|s| !s.is_empty()) {
        preset.push('+');
        preset.push_str(match item {
            "all" => "defects",
            "none" => "no-defects",
            other => other,
        });
    }
    let opts = roadcode::scene::SceneOptions { density_scale: a.density_scale, length_m: a.length };
    let s = roadcode::scene::generate(&preset, a.seed, &opts, &out)?;
    match a.format {
        Format::Json => print_json(&s),
        Format::Text => println!(
            "{preset} (seed {}): {} points, {} truth features, {:.0} m → {}",
            a.seed,
            s.points,
            s.truth_features,
            s.length_m,
            out.display()
        ),
    }
    Ok(0)
}

fn eval(a: EvalArgs) -> Result<i32> {
    if !a.pool.is_empty() {
        return eval_pool(&a);
    }
    let pred = a.pred.as_deref().ok_or_else(|| Error::usage("eval needs --pred"))?;
    if a.points {
        use roadcode::eval::points;
        let pred_map = if a.map.is_empty() { points::default_pred_map() } else { points::parse_map(&a.map)? };
        let truth_map =
            if a.truth_map.is_empty() { points::default_truth_map() } else { points::parse_map(&a.truth_map)? };
        let truth = a.truth_cloud.as_deref().ok_or_else(|| Error::usage("eval --points needs --truth-cloud"))?;
        let report = points::evaluate_points(truth, pred, a.stages.as_deref(), &pred_map, &truth_map)?;
        match a.format {
            Format::Json => println!("{}", report.to_json()),
            Format::Text => println!("{}", report.to_table()),
        }
        return Ok(0);
    }
    let mut opts = roadcode::eval::EvalOptions::default();
    for s in &a.set {
        let (k, v) = s.split_once('=').ok_or_else(|| Error::usage(format!("--set `{s}`: expected key=value")))?;
        opts.set(k.trim(), v.trim())?;
    }
    let truths: Vec<&Path> = a.truth.iter().map(|p| p.as_path()).collect();
    let report = roadcode::eval::evaluate_truth_files(&truths, pred, &opts)?;
    let mut failures = Vec::new();
    if let Some(min) = a.min_f1 {
        failures.extend(report.min_f1_failures(&["stop_line", "crosswalk_line", "guiding_line", "arrow"], min));
    }
    if let Some(min) = a.min_coverage {
        failures.extend(report.lane_failures(min, f64::INFINITY, 0.0));
    }
    match a.format {
        Format::Json => println!("{}", report.to_json()),
        Format::Text => println!("{}", report.to_table()),
    }
    for f in &failures {
        eprintln!("roadcode: eval: {f}");
    }
    Ok(if failures.is_empty() { 0 } else { 1 })
}

/// `eval --pool`: one reliability table over several `eval --format json` reports.
fn eval_pool(a: &EvalArgs) -> Result<i32> {
    use roadcode::eval::reliability::Reliability;
    let mut opts = roadcode::eval::EvalOptions::default();
    for s in &a.set {
        let (k, v) = s.split_once('=').ok_or_else(|| Error::usage(format!("--set `{s}`: expected key=value")))?;
        opts.set(k.trim(), v.trim())?;
    }
    let mut parts = Vec::new();
    for path in &a.pool {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::input(path, format!("line {}, column {}", e.line(), e.column()), e.to_string()))?;
        let r = Reliability::from_report_json(&v).ok_or_else(|| {
            Error::input(path, "reliability", "no reliability table (write it with `roadcode eval --format json`)")
        })?;
        parts.push((path.display().to_string(), r));
    }
    let pooled = Reliability::pool(&parts, opts.reliability_min_count);
    match a.format {
        Format::Json => print_json(&serde_json::json!({ "reliability": pooled })),
        Format::Text => print!("{}", pooled.to_table()),
    }
    Ok(0)
}

fn info(a: InfoArgs) -> Result<i32> {
    if roadcode::io::ext(&a.file) == "ply" {
        return info_ply(a);
    }
    let i = roadcode::io::las::info(&a.file)?;
    match a.format {
        Format::Json => print_json(&i),
        Format::Text => {
            println!(
                "{}: LAS {} point format {}{}",
                a.file.display(),
                i.version,
                i.point_format,
                if i.compressed { " (LAZ)" } else { "" }
            );
            println!("points {}", i.points);
            println!("min    {:.3} {:.3} {:.3}", i.min[0], i.min[1], i.min[2]);
            println!("max    {:.3} {:.3} {:.3}", i.max[0], i.max[1], i.max[2]);
            println!("crs    {}", i.crs.as_ref().map(|c| c.name()).unwrap_or_else(|| "none".into()));
            println!("time   {}", if i.has_time { "GPS time" } else { "none" });
        }
    }
    Ok(0)
}

/// PLY has no header bounds or CRS: the points are read for the bounds, and the vertex
/// properties are listed as the file's fields.
fn info_ply(a: InfoArgs) -> Result<i32> {
    let i = roadcode::io::ply::info(&a.file)?;
    match a.format {
        Format::Json => print_json(&i),
        Format::Text => {
            println!("{}: PLY {}", a.file.display(), i.format);
            println!("points {}", i.points);
            println!("min    {:.3} {:.3} {:.3}", i.min[0], i.min[1], i.min[2]);
            println!("max    {:.3} {:.3} {:.3}", i.max[0], i.max[1], i.max[2]);
            println!("fields {}", i.fields.join(", "));
            for (name, count) in &i.other_elements {
                println!("skip   {count} {name} (not read)");
            }
            println!("crs    none (PLY carries no CRS)");
        }
    }
    Ok(0)
}

fn export(a: ExportArgs, quiet: bool) -> Result<i32> {
    use roadcode::project::{ExportFormat, ExportOptions, LogFormat};
    let opts = ExportOptions {
        format: a.format.map(|f| match f {
            MapFormat::Shp => ExportFormat::Shp,
            MapFormat::Geojson => ExportFormat::Geojson,
            MapFormat::Gpkg => ExportFormat::Gpkg,
        }),
        statuses: a.status.as_deref().map(roadcode::project::parse_statuses).transpose()?,
        out: a.out,
        log: a.log.map(|l| match l {
            LogFormatArg::Csv => LogFormat::Csv,
            LogFormatArg::Json => LogFormat::Json,
        }),
    };
    let s = roadcode::project::export(&a.project, &opts)?;
    if a.format.is_some() {
        let layers: Vec<String> = s.layers.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "{} features ({}) of {} [{}]",
            s.features,
            layers.join(", "),
            s.project.display(),
            s.statuses.join(", ")
        );
    }
    if opts.log.is_some() {
        println!("{} edit-log rows", s.log_rows);
    }
    if !quiet {
        for w in &s.written {
            eprintln!("roadcode: wrote {}", w.display());
        }
    }
    Ok(0)
}

/// `rules calibrate`: one `calibrate` clause per class from the scored predictions of eval reports.
fn calibrate(evals: &[PathBuf], min_block: usize, format: Format) -> Result<i32> {
    use roadcode::eval::reliability::{Outcome, fit_calibration};
    let mut by_class: std::collections::BTreeMap<String, Vec<Outcome>> = Default::default();
    for path in evals {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::usage(format!("{}: not an eval JSON report: {e}", path.display())))?;
        let preds = v.pointer("/reliability/predictions").and_then(|p| p.as_array()).ok_or_else(|| {
            Error::usage(format!(
                "{}: no reliability.predictions (write it with `roadcode eval --format json`)",
                path.display()
            ))
        })?;
        for (k, p) in preds.iter().enumerate() {
            let (Some(class), Some(confidence), Some(correct)) =
                (p["class"].as_str(), p["confidence"].as_f64(), p["correct"].as_bool())
            else {
                return Err(Error::usage(format!(
                    "{}: reliability.predictions[{k}] needs class, confidence and correct",
                    path.display()
                )));
            };
            by_class.entry(class.to_string()).or_default().push(Outcome { confidence, correct });
        }
    }
    let fits: Vec<(String, usize, Vec<(f64, f64)>)> =
        by_class.into_iter().map(|(c, o)| (c, o.len(), fit_calibration(&o, min_block.max(1)))).collect();
    match format {
        Format::Json => print_json(&serde_json::json!(
            fits.iter()
                .map(|(c, n, k)| serde_json::json!({"class": c, "predictions": n, "knots": k}))
                .collect::<Vec<_>>()
        )),
        Format::Text => {
            let files: Vec<String> = evals.iter().map(|p| p.display().to_string()).collect();
            println!("# fitted by `roadcode rules calibrate --min-block {min_block}` on {}", files.join(", "));
            for (c, n, k) in &fits {
                let knots: Vec<String> = k.iter().map(|(r, p)| format!("{r} -> {p}")).collect();
                println!("{c} ({n} predictions): calibrate {}", knots.join(", "));
            }
        }
    }
    Ok(0)
}

fn rules(cmd: RulesCommand) -> Result<i32> {
    match cmd {
        RulesCommand::List { format } => list_builtins(format),
        RulesCommand::Show { name } => {
            let name = name.strip_prefix(roadcode::assets::BUILTIN_PREFIX).unwrap_or(&name);
            let asset = roadcode::assets::builtin(AssetKind::Rules, name)
                .or_else(|| roadcode::assets::builtin(AssetKind::Profile, name))
                .ok_or_else(|| {
                    let all: Vec<&str> = roadcode::assets::ASSETS.iter().map(|a| a.name).collect();
                    let hint = roadcode::util::did_you_mean(name, &all)
                        .map(|s| format!(" (did you mean `{s}`?)"))
                        .unwrap_or_default();
                    Error::usage(format!(
                        "rules show `{name}`: no built-in of that name{hint}; built-ins: {}",
                        all.join(", ")
                    ))
                })?;
            print!("{}", asset.text);
            Ok(0)
        }
        RulesCommand::Calibrate { evals, min_block, format } => calibrate(&evals, min_block, format),
        RulesCommand::Check { files, format } => {
            if files.is_empty() {
                return Err(Error::usage("rules check: name at least one rule file"));
            }
            let mut errors = 0;
            let mut json = Vec::new();
            for f in &files {
                let report = roadcode::assets::check_rules(&rules_source(f)?)?;
                errors += report.errors();
                match format {
                    Format::Json => json.push(report.to_json()),
                    Format::Text => print!("{}", report.render()),
                }
            }
            if format == Format::Json {
                print_json(&json);
            }
            if errors > 0 {
                return Err(Error::Rules {
                    summary: format!("{errors} error(s) in the rule files"),
                    rendered: String::new(),
                });
            }
            Ok(0)
        }
        RulesCommand::Explain { file, features, run, cluster, format } => {
            let rules = load_rule_set(&file)?;
            let (f, header) = match (features, run, cluster) {
                (Some(features), _, _) => {
                    let f = roadcode::features::FeatureVector::parse_assignments(&features)
                        .map_err(|m| Error::option("--features", "features", m))?;
                    (f, None)
                }
                (None, Some(dir), Some(id)) => {
                    let records = roadcode::rules::diff::load_clusters(&dir)?;
                    let path = dir.join("clusters.json");
                    let record = roadcode::rules::diff::find_cluster(&records, &id, &path)?;
                    let f = roadcode::rules::diff::feature_vector(record)
                        .map_err(|m| Error::input(&path, format!("cluster `{id}`"), m))?;
                    let stored = record.class.as_deref().unwrap_or(roadcode::rules::diff::NONE);
                    (f, Some(format!("cluster {id} of {} (stored class: {stored})\n", dir.display())))
                }
                _ => return Err(Error::usage("rules explain: give --features, or --run DIR with --cluster ID")),
            };
            let e = roadcode::rules::explain(&rules, &f);
            match format {
                Format::Json => print_json(&e),
                Format::Text => print!("{}{}", header.unwrap_or_default(), e.render(&rules)),
            }
            Ok(0)
        }
        RulesCommand::Diff { old, new, run, out, max_rows, fail_on_change, format } => {
            let (old_rules, new_rules) = (load_rule_set(&old)?, load_rule_set(&new)?);
            let records = roadcode::rules::diff::load_clusters(&run)?;
            let d = roadcode::rules::diff(&old_rules, &new_rules, &records, &run.join("clusters.json"))?;
            if let Some(path) = &out {
                let crs = roadcode::rules::diff::run_crs(&run)?;
                roadcode::util::write_atomic(path, d.changes_geojson(crs.as_ref()).as_bytes())?;
            }
            match format {
                Format::Json => print_json(&d),
                Format::Text => print!("{}", d.render_text(max_rows)),
            }
            if let Some(path) = &out {
                eprintln!("roadcode: wrote {} ({} changed clusters)", path.display(), d.changed);
            }
            Ok(if fail_on_change && d.has_changes() { 1 } else { 0 })
        }
        RulesCommand::Doc { file, out } => {
            let source = rules_source(&file)?;
            let rules = roadcode::assets::load_rules(&source)?;
            let md = roadcode::rules::render_doc(&rules);
            let out = out.unwrap_or_else(|| PathBuf::from("docs/standards").join(format!("{}.md", source.stem())));
            if out.as_os_str() == "-" {
                print!("{md}");
            } else {
                if let Some(d) = out.parent() {
                    std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
                }
                roadcode::util::write_atomic(&out, md.as_bytes())?;
                eprintln!("roadcode: wrote {}", out.display());
            }
            Ok(0)
        }
    }
}

/// One line of `rules list`.
#[derive(serde::Serialize)]
struct BuiltinEntry {
    kind: AssetKind,
    name: &'static str,
    /// `builtin:NAME`, as `report.json` records it.
    label: String,
    /// The repository file it was embedded from.
    file: &'static str,
    /// Rule file: the standard id; profile: the profile's name.
    id: String,
    /// Rule file: the standard's version; profile: empty.
    version: String,
    /// The hash `report.json` records (rule set source hash; blake3 of a profile's text).
    hash: String,
    /// blake3 of the text.
    content_hash: String,
    /// Profile: the rule file it names; rule file: its title.
    detail: String,
}

fn list_builtins(format: Format) -> Result<i32> {
    let mut entries = Vec::new();
    for a in roadcode::assets::ASSETS {
        let source = Source::Builtin(a);
        let (id, version, hash, detail) = match a.kind {
            AssetKind::Rules => {
                let r = roadcode::assets::load_rules(&source)?;
                let st = r.standard();
                (st.id.clone(), st.version.clone(), r.source_hash().to_string(), st.title.clone())
            }
            AssetKind::Profile => {
                let p = Profile::from_source(&source)?;
                let rules = p.rules.as_deref().map(|r| r.display().to_string()).unwrap_or_default();
                (p.name.clone(), String::new(), a.content_hash(), format!("rules {rules}: {}", p.description))
            }
        };
        entries.push(BuiltinEntry {
            kind: a.kind,
            name: a.name,
            label: a.label(),
            file: a.file,
            id,
            version,
            hash,
            content_hash: a.content_hash(),
            detail,
        });
    }
    match format {
        Format::Json => print_json(&entries),
        Format::Text => {
            for (kind, heading) in [(AssetKind::Rules, "rule files"), (AssetKind::Profile, "profiles")] {
                println!("{heading} (built in; use the name with --rules/--profile, `rules show NAME` prints one):");
                for e in entries.iter().filter(|e| e.kind == kind) {
                    let version = if e.version.is_empty() { String::new() } else { format!(" {}", e.version) };
                    println!("  {:<11} {}{version}  {}  (from {})", e.name, e.id, &e.hash, e.file);
                    println!("  {:<11} {}", "", e.detail);
                }
            }
        }
    }
    Ok(0)
}
