//! Processing profiles: a TOML file naming the rule file, the stage chain, each stage's
//! options, tiling and outputs. Every table and key is checked: an unknown one is an error that
//! names the file, the table and the key (with a suggestion), before anything runs.
use crate::assets::{Source, resolve_profile_rules};
use crate::classify::AssembleOptions;
use crate::error::{Error, Result};
use crate::steps::options::RawValue;
use crate::steps::{self, OptKind, OptValue, OptionSpec, Options};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The stages a chain may use, in the only order that makes sense for Path A.
pub const STAGE_ORDER: &[&str] = &["ground", "corridor", "voxel", "outliers", "kerb", "intensity", "cluster"];

/// Options of the assembly (`[classify]` table).
pub static CLASSIFY_OPTIONS: &[OptionSpec] = &[
    spec("split_length", "m", 10.0, 0.5, 1000.0, "Clusters longer than this along the track are cut into pieces."),
    spec("piece_length", "m", 5.0, 0.5, 1000.0, "Length of the station-grid pieces long clusters are cut into."),
    spec("link_max_gap", "m", 14.0, 0.0, 1000.0, "Largest gap between two pieces of one lane-line chain."),
    spec(
        "link_lateral",
        "m",
        0.15,
        0.0,
        10.0,
        "Lateral tolerance when linking lane-line pieces (plus 2 % of the gap).",
    ),
    spec(
        "join_gap",
        "m",
        1.0,
        0.0,
        100.0,
        "Pieces of a dashed line closer than this are one dash broken by a scan gap.",
    ),
    spec("bridge_gap", "m", 14.0, 0.0, 1000.0, "Gaps up to this in a solid line are bridged (occlusion, worn paint)."),
    spec("vertex_step", "m", 1.0, 0.05, 100.0, "Spacing of lane-line centre-line vertices."),
    spec(
        "sparse_window",
        "m",
        10.0,
        0.0,
        1000.0,
        "Along-track window of the search for lines too sparse to cluster (a point or two per metre at grazing range: the other carriageway over a median); 0 disables it.",
    ),
    spec(
        "sparse_min_points",
        "",
        6.0,
        3.0,
        1.0e6,
        "Fewest loose paint points along one offset in a window for a sparse line (half as many 1 m bins must hold one).",
    ),
    spec(
        "sparse_band",
        "m",
        0.1,
        0.01,
        2.0,
        "Half-width of a sparse line's band: the paint's half-width plus the lateral noise at range.",
    ),
    spec("sparse_min_windows", "", 3.0, 1.0, 1.0e6, "Fewest consecutive windows a sparse line spans."),
    spec(
        "sparse_lone_span",
        "m",
        3.0,
        0.0,
        1000.0,
        "Least length a sparse line found in one window alone (fewer than `sparse_min_windows`: a side road's dash across the junction mouth) must span, in 1 m bins holding a point: the shortest lane-line dash of the shipped standards (it-cds Art. 138 c.3: 3 m; TW-MOTC Art. 182: 4 m), so one side-road dash is found; shorter alignments of a few points are too often chance.",
    ),
    spec(
        "sparse_min_share",
        "",
        0.1,
        0.0,
        1.0,
        "Least share of the road-surface returns within a sparse line's band that are paint. Paint returns as densely as the asphalt around it, so a 10-15 cm line holds half or more of its 20 cm band's returns wherever the scan samples it, at grazing range too; a few bright returns along a densely sampled kerb lip or seam hold a few percent. 0.1 lets a line through that kept a fifth of its paint returns (worn); 0 turns the test off.",
    ),
    spec(
        "worn_dash_reach",
        "m",
        12.0,
        0.0,
        100.0,
        "How far beyond each end of a lane-line piece (along the track, at its offset and slope) the search for a worn dash looks: the longest dash module of the shipped standards, a gap and a dash (it-cds Art. 138: 7.5 m + 4.5 m; TW-MOTC Art. 182: 6 m + 4 m). A worn dash is a run of the line's band brighter than the asphalt on both flanks over its whole length, though its returns fell below the paint threshold one by one; 0 turns the search off.",
    ),
    spec(
        "worn_dash_min_length",
        "m",
        1.5,
        0.1,
        100.0,
        "Shortest run of a brighter band taken as a worn dash: half the shortest lane-line dash of the shipped standards (it-cds Art. 138: 3 m), so a worn dash seen over half its length is found; shorter brighter runs (a patch, a seam crossing the line) are not.",
    ),
    spec(
        "worn_dash_min_contrast",
        "",
        1.2,
        1.0,
        10.0,
        "Least contrast (geometric mean of the band's returns over the flanks') of a worn dash: the worn dashes measured on karlsruhe_tw stand 1.2-1.8 times above the asphalt along their length; slight brightenings of clean asphalt (1.1, measured on the presets) stay below.",
    ),
    spec(
        "worn_dash_min_z",
        "",
        6.0,
        1.0,
        100.0,
        "Least z-score of a worn dash's contrast against the asphalt's own spread on the flanks (its mean over n returns, sigma / sqrt(n)): far beyond chance over the few thousand bins one survey searches.",
    ),
];

/// Tiling options (`[tiling]` table).
pub static TILING_OPTIONS: &[OptionSpec] = &[
    spec(
        "tile_length",
        "m",
        250.0,
        10.0,
        1.0e6,
        "Along-track length of a processing tile; memory follows it, not the survey.",
    ),
    spec(
        "overlap",
        "m",
        25.0,
        0.0,
        1000.0,
        "Overlap on each side of a tile; features are kept by the tile holding their centroid.",
    ),
];

const fn spec(
    name: &'static str,
    unit: &'static str,
    default: f64,
    min: f64,
    max: f64,
    doc: &'static str,
) -> OptionSpec {
    OptionSpec { name, kind: OptKind::Float, unit, default: OptValue::Float(default), min, max, doc }
}

/// Which outputs `run` writes (`[outputs]` table).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outputs {
    /// "laz", "las" or "none": the full-resolution classified cloud.
    pub classified_cloud: String,
    pub pcd: bool,
    pub shapefile: bool,
}

impl Default for Outputs {
    fn default() -> Self {
        Outputs { classified_cloud: "laz".into(), pcd: true, shapefile: true }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Profile {
    /// Where the profile came from: its file, or `builtin:NAME` for a profile shipped in the
    /// binary (`None`: the stage defaults of [`Profile::builtin`]).
    pub path: Option<PathBuf>,
    /// blake3 of the profile's text (`None`: the stage defaults), so a report pins it exactly.
    pub hash: Option<String>,
    pub name: String,
    pub description: String,
    /// Rule file named by the profile: a path (resolved relative to the profile's folder) or
    /// `builtin:NAME` (see [`crate::assets::resolve_profile_rules`]).
    pub rules: Option<PathBuf>,
    pub chain: Vec<String>,
    pub stages: BTreeMap<String, Options>,
    pub classify: Options,
    pub tiling: Options,
    pub outputs: Outputs,
}

impl Profile {
    /// Every stage with its defaults, the full chain, no rule file.
    pub fn builtin() -> Self {
        let stages = steps::registry()
            .iter()
            .map(|s| (s.info().name.to_string(), Options::defaults(s.info().name, s.info().options)))
            .collect();
        Profile {
            path: None,
            hash: None,
            name: "builtin".into(),
            description: "built-in defaults".into(),
            rules: None,
            chain: STAGE_ORDER.iter().map(|s| s.to_string()).collect(),
            stages,
            classify: Options::defaults("classify", CLASSIFY_OPTIONS),
            tiling: Options::defaults("tiling", TILING_OPTIONS),
            outputs: Outputs::default(),
        }
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text, path)
    }

    /// A profile file or a built-in profile (`--profile tw-default`).
    pub fn from_source(source: &Source) -> Result<Self> {
        match source {
            Source::File(p) => Self::load(p),
            Source::Builtin(a) => Self::parse_from(a.text, source),
        }
    }

    /// Parses a profile file's text; `path` names it in errors and anchors its `rules` line.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        Self::parse_from(text, &Source::File(path.to_path_buf()))
    }

    fn parse_from(text: &str, source: &Source) -> Result<Self> {
        let label = source.label_path();
        let path = label.as_path();
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let place = match e.span() {
                Some(span) => {
                    let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                    format!("line {line}")
                }
                None => "TOML".to_string(),
            };
            Error::input(path, place, e.message().to_string())
        })?;
        let mut p = Profile::builtin();
        p.path = Some(path.to_path_buf());
        p.hash = Some(crate::util::hash_bytes(text.as_bytes()));
        p.name = source.stem();
        let ctx = |table: &str| format!("{} [{table}]", path.display());
        let stage_names: Vec<&str> = STAGE_ORDER.to_vec();
        for (table, value) in &doc {
            let tbl = value
                .as_table()
                .ok_or_else(|| Error::option(path.display().to_string(), table, "expected a table ([name])"))?;
            match table.as_str() {
                "profile" => {
                    for (k, v) in tbl {
                        match k.as_str() {
                            "name" => p.name = string(v, &ctx(table), k)?,
                            "description" => p.description = string(v, &ctx(table), k)?,
                            "rules" => {
                                p.rules = Some(resolve_profile_rules(&string(v, &ctx(table), k)?, source)?);
                            }
                            "chain" => {
                                let arr = v
                                    .as_array()
                                    .ok_or_else(|| Error::option(ctx(table), k, "expected an array of stage names"))?;
                                p.chain = arr.iter().map(|s| string(s, &ctx(table), k)).collect::<Result<_>>()?;
                            }
                            other => {
                                return Err(unknown_key(
                                    &ctx(table),
                                    other,
                                    &["name", "description", "rules", "chain"],
                                ));
                            }
                        }
                    }
                }
                "outputs" => {
                    for (k, v) in tbl {
                        match k.as_str() {
                            "classified_cloud" => {
                                let s = string(v, &ctx(table), k)?;
                                if !["laz", "las", "none"].contains(&s.as_str()) {
                                    return Err(Error::option(
                                        ctx(table),
                                        k,
                                        format!("`{s}`: expected \"laz\", \"las\" or \"none\""),
                                    ));
                                }
                                p.outputs.classified_cloud = s;
                            }
                            "pcd" => p.outputs.pcd = boolean(v, &ctx(table), k)?,
                            "shapefile" => p.outputs.shapefile = boolean(v, &ctx(table), k)?,
                            other => {
                                return Err(unknown_key(&ctx(table), other, &["classified_cloud", "pcd", "shapefile"]));
                            }
                        }
                    }
                }
                "classify" => apply(&mut p.classify, CLASSIFY_OPTIONS, tbl, &ctx(table))?,
                "tiling" => apply(&mut p.tiling, TILING_OPTIONS, tbl, &ctx(table))?,
                stage if stage_names.contains(&stage) => {
                    let step = steps::find(stage)?;
                    let opts = p.stages.get_mut(stage).expect("every stage has defaults");
                    apply(opts, step.info().options, tbl, &ctx(table))?;
                }
                other => {
                    let mut known: Vec<&str> = vec!["profile", "outputs", "classify", "tiling"];
                    known.extend(stage_names.iter());
                    let hint = crate::util::did_you_mean(other, &known)
                        .map(|s| format!(" (did you mean [{s}]?)"))
                        .unwrap_or_default();
                    return Err(Error::option(
                        path.display().to_string(),
                        format!("[{other}]"),
                        format!("unknown table{hint}; tables are: {}", known.join(", ")),
                    ));
                }
            }
        }
        p.validate_chain()?;
        Ok(p)
    }

    fn context(&self) -> String {
        match &self.path {
            Some(p) => format!("{} [profile]", p.display()),
            None => "built-in profile".into(),
        }
    }

    /// The chain must name known stages, each once, in pipeline order, and end with the
    /// intensity split and clustering (everything after needs clusters).
    pub fn validate_chain(&self) -> Result<()> {
        let ctx = self.context();
        let mut last = None;
        for name in &self.chain {
            let pos = STAGE_ORDER.iter().position(|s| s == name).ok_or_else(|| {
                let hint = crate::util::did_you_mean(name, STAGE_ORDER)
                    .map(|s| format!(" (did you mean `{s}`?)"))
                    .unwrap_or_default();
                Error::option(&ctx, "chain", format!("unknown stage `{name}`{hint}"))
            })?;
            if let Some(l) = last
                && pos <= l
            {
                return Err(Error::option(
                    &ctx,
                    "chain",
                    format!("stage `{name}` is out of order or repeated; the order is {}", STAGE_ORDER.join(" → ")),
                ));
            }
            last = Some(pos);
        }
        for needed in ["intensity", "cluster"] {
            if !self.chain.iter().any(|s| s == needed) {
                return Err(Error::option(&ctx, "chain", format!("the chain must include `{needed}`")));
            }
        }
        Ok(())
    }

    pub fn has(&self, stage: &str) -> bool {
        self.chain.iter().any(|s| s == stage)
    }

    pub fn stage(&self, name: &str) -> &Options {
        &self.stages[name]
    }

    pub fn assemble_options(&self) -> AssembleOptions {
        let c = &self.classify;
        AssembleOptions {
            split_length: c.f64("split_length"),
            piece_length: c.f64("piece_length"),
            link_max_gap: c.f64("link_max_gap"),
            link_lateral: c.f64("link_lateral"),
            join_gap: c.f64("join_gap"),
            bridge_gap: c.f64("bridge_gap"),
            vertex_step: c.f64("vertex_step"),
            sparse: crate::classify::sparse_lines::SparseLineParams {
                window: c.f64("sparse_window"),
                min_points: c.f64("sparse_min_points").round() as usize,
                band: c.f64("sparse_band"),
                min_windows: c.f64("sparse_min_windows").round() as usize,
                min_share: c.f64("sparse_min_share"),
                lone_span: c.f64("sparse_lone_span"),
            },
            worn_dash: crate::classify::worn_dashes::WornDashParams {
                reach: c.f64("worn_dash_reach"),
                min_length: c.f64("worn_dash_min_length"),
                min_contrast: c.f64("worn_dash_min_contrast"),
                min_z: c.f64("worn_dash_min_z"),
            },
        }
    }

    /// Applies `--set stage.key=value` overrides.
    pub fn set(&mut self, dotted: &str, raw: RawValue) -> Result<()> {
        let (table, key) = dotted
            .split_once('.')
            .ok_or_else(|| Error::usage(format!("--set `{dotted}`: expected stage.key=value")))?;
        let ctx = format!("--set {dotted}");
        match table {
            "classify" => self.classify.set(CLASSIFY_OPTIONS, key, raw, &ctx),
            "tiling" => self.tiling.set(TILING_OPTIONS, key, raw, &ctx),
            stage => {
                let step = steps::find(stage)?;
                self.stages.get_mut(stage).expect("every stage has defaults").set(step.info().options, key, raw, &ctx)
            }
        }
    }
}

fn apply(opts: &mut Options, specs: &[OptionSpec], tbl: &toml::Table, ctx: &str) -> Result<()> {
    for (k, v) in tbl {
        let raw =
            RawValue::from_toml(v).ok_or_else(|| Error::option(ctx, k, "expected a number, boolean or string"))?;
        opts.set(specs, k, raw, ctx)?;
    }
    Ok(())
}

fn string(v: &toml::Value, ctx: &str, key: &str) -> Result<String> {
    v.as_str().map(str::to_string).ok_or_else(|| Error::option(ctx, key, "expected a string"))
}

fn boolean(v: &toml::Value, ctx: &str, key: &str) -> Result<bool> {
    v.as_bool().ok_or_else(|| Error::option(ctx, key, "expected true or false"))
}

fn unknown_key(ctx: &str, key: &str, known: &[&str]) -> Error {
    let hint = crate::util::did_you_mean(key, known).map(|s| format!("did you mean `{s}`? ")).unwrap_or_default();
    Error::option(ctx, key, format!("unknown key; {hint}keys are: {}", known.join(", ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects_unknown_options() {
        let p = Path::new("p.toml");
        let ok = Profile::parse("[voxel]\nedge = 0.1\n[tiling]\ntile_length = 100\n", p).unwrap();
        assert_eq!(ok.stage("voxel").f64("edge"), 0.1);
        assert_eq!(ok.tiling.f64("tile_length"), 100.0);
        let e = Profile::parse("[voxel]\nedgee = 0.1\n", p).unwrap_err().to_string();
        assert!(e.contains("p.toml [voxel]") && e.contains("edgee") && e.contains("did you mean `edge`"), "{e}");
        let e = Profile::parse("[voxle]\nedge = 0.1\n", p).unwrap_err().to_string();
        assert!(e.contains("[voxle]") && e.contains("did you mean [voxel]"), "{e}");
        let e = Profile::parse("[profile]\nchain = [\"voxel\", \"ground\", \"intensity\", \"cluster\"]\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("out of order"), "{e}");
        let e = Profile::parse("[voxel\nedge = 1\n", p).unwrap_err().to_string();
        assert!(e.contains("p.toml: line 1"), "{e}");
    }
}
