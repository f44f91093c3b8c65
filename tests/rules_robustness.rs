//! Robustness and speed: mutated rule files never panic (property test with a seeded generator),
//! and the evaluation benchmark (`cargo test --release --test rules_robustness -- --ignored`).
use roadcode::features::FeatureVector;
use roadcode::features::registry::{FEATURES, N_FEATURES};
use roadcode::rules::{RuleSet, check, compile_str_diagnostics, explain, render_doc};
use std::path::Path;
use std::time::{Duration, Instant};

/// xorshift64*: a small seeded generator, so every run tries the same inputs.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: &[&str] = &[
    "{",
    "}",
    "(",
    ")",
    "..",
    "=",
    ",",
    "#",
    "\"",
    "\n",
    " and ",
    " or ",
    " not ",
    " in ",
    "class ",
    "when ",
    "const ",
    "node ",
    "anchor ",
    "width",
    "length / width",
    " m",
    " cm",
    "°",
    "%",
    " m²",
    "0.30",
    "-7.0",
    "1e308",
    "999999999999999999999",
    "<",
    ">=",
    "!=",
    "-",
    "*",
    "/",
    "+",
    "extends \"x\"",
    "include \"/dev/null\"",
    "standard \"X\"",
    "otherwise",
    "derive style = \"a\"",
    "é",
    "停",
];

fn mutate(rng: &mut Rng, src: &str) -> String {
    let mut bytes: Vec<char> = src.chars().collect();
    for _ in 0..1 + rng.below(6) {
        let at = rng.below(bytes.len() + 1);
        match rng.below(4) {
            0 if !bytes.is_empty() => {
                let n = 1 + rng.below(12);
                let end = (at + n).min(bytes.len());
                bytes.drain(at.min(end)..end);
            }
            1 => {
                let t = TOKENS[rng.below(TOKENS.len())];
                for (k, c) in t.chars().enumerate() {
                    bytes.insert((at + k).min(bytes.len()), c);
                }
            }
            2 if bytes.len() > 2 => {
                // duplicate a slice (repeated classes, nested parens)
                let a = rng.below(bytes.len());
                let b = (a + rng.below(80)).min(bytes.len());
                let piece: Vec<char> = bytes[a..b].to_vec();
                let at = at.min(bytes.len());
                bytes.splice(at..at, piece);
            }
            _ => {
                if !bytes.is_empty() {
                    let i = at.min(bytes.len() - 1);
                    bytes[i] = TOKENS[rng.below(TOKENS.len())].chars().next().unwrap_or('x');
                }
            }
        }
    }
    bytes.into_iter().collect()
}

fn random_vector(rng: &mut Rng) -> FeatureVector {
    let mut f = FeatureVector::default();
    for (i, d) in FEATURES.iter().enumerate() {
        f.values[i] = match rng.below(8) {
            0 => f64::NAN,
            1 => -1.0,
            _ => d.min.max(0.0) + (rng.next() % 10_000) as f64 / 10_000.0 * (d.max.min(100.0) - d.min.max(0.0)),
        };
    }
    f
}

/// Mutates the shipped files for `budget` (env ROADCODE_FUZZ_SECS, default 5 s); returns the count.
fn fuzz(budget: Duration) -> u64 {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("rules");
    let seeds: Vec<String> =
        ["tw-motc.rules", "it-cds.rules"].iter().map(|f| std::fs::read_to_string(dir.join(f)).unwrap()).collect();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < budget {
        let which = rng.below(seeds.len());
        let src = mutate(&mut rng, &seeds[which]);
        let out = compile_str_diagnostics("fuzz.rules", &src);
        let _ = out.render();
        let _ = out.render_json();
        if let Some(r) = &out.rules {
            let f = random_vector(&mut rng);
            let _ = r.classify(&f);
            let _ = explain(r, &f);
            let _ = check(r).render();
            let _ = render_doc(r);
            for c in 0..r.classes().len() {
                let _ = r.derive(c, &f);
            }
        }
        n += 1;
    }
    n
}

#[test]
fn mutated_rule_files_never_panic() {
    let secs: u64 = std::env::var("ROADCODE_FUZZ_SECS").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let n = fuzz(Duration::from_secs(secs));
    eprintln!("fuzz: {n} mutated rule files in {secs} s, no panic");
    assert!(n > 10, "the fuzz loop must actually run ({n})");
}

#[test]
#[ignore = "benchmark: run with --release -- --ignored --nocapture"]
fn bench_cluster_evaluations_per_second() {
    let r = RuleSet::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/tw-motc.rules")).unwrap();
    let mut rng = Rng(42);
    // a realistic mix: mostly lane-line-like bars, some symbols, some noise
    let vectors: Vec<FeatureVector> = (0..4096)
        .map(|k| {
            let mut f = random_vector(&mut rng);
            if k % 3 != 0 {
                let len = 1.0 + (k % 40) as f64 * 0.2;
                let w = 0.08 + (k % 9) as f64 * 0.02;
                f.values[roadcode::features::registry::idx::LENGTH] = len;
                f.values[roadcode::features::registry::idx::WIDTH] = w;
                f.values[roadcode::features::registry::idx::ASPECT] = len / w;
                f.values[roadcode::features::registry::idx::FILL] = 0.9;
                f.values[roadcode::features::registry::idx::ANGLE_TO_TRACK] = (k % 90) as f64;
            }
            f
        })
        .collect();
    assert_eq!(vectors[0].values.len(), N_FEATURES);
    let n = 20_000_000usize;
    let start = Instant::now();
    let mut hits = 0usize;
    for i in 0..n {
        if let Some(d) = r.classify(std::hint::black_box(&vectors[i & 4095])) {
            hits += d.class + 1;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let rate = n as f64 / secs;
    eprintln!(
        "rules bench: {n} classify calls in {secs:.3} s = {:.1} M evaluations/s on one core (checksum {hits})",
        rate / 1e6
    );
    assert!(rate >= 10.0e6, "{:.1} M/s is below the 10 M/s target", rate / 1e6);
}
