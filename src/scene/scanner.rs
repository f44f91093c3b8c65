//! The mobile-mapping vehicle and its rotating 2-D profiler: a smooth drive along a lane
//! (speed, lane wander, attitude from the wheels on the actual ground), scan lines
//! perpendicular to the direction of travel, one first-return echo per pulse with range
//! noise, a detection threshold that thins points with range and grazing incidence,
//! physically motivated intensity and a few stray echoes.
use super::geom::{Alignment, Profile, SplitMix64};
use super::world::World;
use crate::model::TrajectorySample;
use rayon::prelude::*;
use std::f64::consts::PI;

/// Class code of stray echoes in the truth classes.
pub const STRAY_CLASS: u8 = 7;

/// The scanner head.
#[derive(Clone, Debug)]
pub struct ScanConfig {
    /// Scan lines (rotations) per second.
    pub line_rate: f64,
    /// Angular step between pulses within a line (degrees).
    pub angle_step_deg: f64,
    pub max_range: f64,
    /// Lever arm of the scanner from the IMU in the body frame (forward, left, up), metres.
    pub lever_arm: [f64; 3],
    /// Range noise: σ of most echoes and of the noisier few, and that fraction.
    pub range_sigma: (f64, f64, f64),
    /// Probability that an echo is a stray (multipath / dust).
    pub stray_rate: f64,
    /// Colour every echo as a camera-coloured survey does (RGB per point, 16 bits per channel).
    pub rgb: bool,
    /// Scanner defects (all off by default).
    pub fx: ScanFx,
}

/// The scanner's defects (see `super::defects`); each draws from a random stream of its own, so
/// a scan with all of them off is the tidy scan, echo for echo.
#[derive(Clone, Debug, Default)]
pub struct ScanFx {
    /// Record the truth class and paint instance of every echo.
    pub truth: bool,
    /// Multipath below the surface: share of ground echoes and depth range (m).
    pub below: Option<(f64, (f64, f64))>,
    /// Isolated echoes in the air: share of pulses.
    pub air: Option<f64>,
    /// σ of the per-line gain.
    pub line_gain_sigma: Option<f64>,
    /// Range (m) where the intensity halves, and the exponent of cos(incidence).
    pub falloff: Option<(f64, f64)>,
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            line_rate: 100.0,
            angle_step_deg: 0.2,
            max_range: 120.0,
            lever_arm: [-0.6, 0.0, 0.35],
            range_sigma: (0.01, 0.027, 0.03),
            stray_rate: 0.0005,
            rgb: false,
            fx: ScanFx::default(),
        }
    }
}

/// The drive: which road, which stretch, how fast.
#[derive(Clone, Debug)]
pub struct Drive {
    pub path: Alignment,
    pub s_start: f64,
    pub s_end: f64,
    /// Lane centre offset (left positive) as a function of station.
    pub lane_offset: Profile,
    /// Mean speed, speed swing amplitude (m/s) and its period (s).
    pub speed: (f64, f64, f64),
    /// Lateral wander amplitude within the lane (m).
    pub wander: f64,
    /// GPS time of the first scan line (s).
    pub t0: f64,
    /// IMU height above the ground (m).
    pub imu_height: f64,
}

/// Vehicle pose at one instant.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    pub imu: [f64; 3],
    pub forward: [f64; 3],
    pub left: [f64; 3],
    pub up: [f64; 3],
    /// Math angle of the heading (radians).
    pub heading: f64,
    pub roll: f64,
    pub pitch: f64,
    pub speed: f64,
}

impl Drive {
    fn station(&self, tau: f64) -> f64 {
        let (v0, a, period) = self.speed;
        let w = 2.0 * PI / period;
        self.s_start + v0 * tau + a / w * (1.0 - (w * tau).cos())
    }
    fn speed_at(&self, tau: f64) -> f64 {
        let (v0, a, period) = self.speed;
        v0 + a * (2.0 * PI * tau / period).sin()
    }
    /// Time from the first to the last scan line.
    pub fn duration(&self) -> f64 {
        let (mut lo, mut hi) = (0.0, (self.s_end - self.s_start) / (self.speed.0 - self.speed.1).max(0.5));
        for _ in 0..80 {
            let m = 0.5 * (lo + hi);
            if self.station(m) < self.s_end { lo = m } else { hi = m }
        }
        lo
    }

    fn offset(&self, s: f64) -> (f64, f64) {
        let k = 2.0 * PI / 173.0;
        let d = self.lane_offset.at(s) + self.wander * (k * s + 1.3).sin();
        let slope =
            (self.lane_offset.at(s + 0.5) - self.lane_offset.at(s - 0.5)) + self.wander * k * (k * s + 1.3).cos();
        (d, slope)
    }

    pub fn pose(&self, world: &World, tau: f64) -> Pose {
        let s = self.station(tau);
        let (d, slope) = self.offset(s);
        let p = self.path.offset_point(s, d);
        let (_, h0) = self.path.eval(s);
        let heading = h0 + slope.atan();
        let (ch, sh) = (heading.cos(), heading.sin());
        // Attitude from the four wheel contacts on the real ground (wheelbase 2.8 m, track 1.6 m),
        // plus a little suspension vibration.
        let z = |a: f64, c: f64| world.ground_at([p[0] + a * ch - c * sh, p[1] + a * sh + c * ch]).z;
        let (zfl, zfr, zbl, zbr) = (z(1.4, 0.8), z(1.4, -0.8), z(-1.4, 0.8), z(-1.4, -0.8));
        let vib = 0.0006 * (37.0 * tau).sin() + 0.0004 * (23.0 * tau + 1.0).sin();
        let pitch = ((zfl + zfr - zbl - zbr) * 0.5 / 2.8).atan() + vib;
        let roll = ((zfl + zbl - zfr - zbr) * 0.5 / 1.6).atan() + 0.7 * vib;
        let zc = 0.25 * (zfl + zfr + zbl + zbr);
        let (cp, sp, cr, sr) = (pitch.cos(), pitch.sin(), roll.cos(), roll.sin());
        let forward = [ch * cp, sh * cp, sp];
        let left = [-ch * sp * sr - sh * cr, -sh * sp * sr + ch * cr, cp * sr];
        let up = [-ch * sp * cr + sh * sr, -sh * sp * cr - ch * sr, cp * cr];
        let hi = self.imu_height;
        let imu = [p[0] + up[0] * hi, p[1] + up[1] * hi, zc + up[2] * hi];
        Pose { imu, forward, left, up, heading, roll, pitch, speed: self.speed_at(tau) }
    }

    /// Trajectory samples at `rate` Hz over the drive, in absolute coordinates.
    pub fn trajectory(&self, world: &World, rate: f64, origin: [f64; 3]) -> Vec<TrajectorySample> {
        // Like a real INS record, the trajectory runs a second beyond the scan at both ends.
        let n = ((self.duration() + 2.0) * rate).ceil() as usize;
        (0..=n)
            .map(|i| {
                let tau = i as f64 / rate - 1.0;
                let p = self.pose(world, tau);
                TrajectorySample {
                    time: self.t0 + tau,
                    x: origin[0] + p.imu[0],
                    y: origin[1] + p.imu[1],
                    z: origin[2] + p.imu[2],
                    // Degrees clockwise from grid north.
                    heading: (90.0 - p.heading.to_degrees()).rem_euclid(360.0),
                    roll: p.roll.to_degrees(),
                    pitch: p.pitch.to_degrees(),
                }
            })
            .collect()
    }
}

#[derive(Clone, Copy)]
struct Echo {
    xyz: [f32; 3],
    intensity: u16,
    time: f64,
    class: u8,
    rgb: [u16; 3],
    truth: u8,
    instance: u32,
}

/// The echoes of one scan line (local coordinates); `rgb` is empty unless the scan is coloured.
#[derive(Default)]
pub struct LineEchoes {
    pub xyz: Vec<[f32; 3]>,
    pub intensity: Vec<u16>,
    pub time: Vec<f64>,
    pub class: Vec<u8>,
    pub rgb: Vec<[u16; 3]>,
    /// Truth classes and paint instances (empty unless the scan records them: `ScanFx::truth`).
    pub truth: Vec<u8>,
    pub instance: Vec<u32>,
}

/// Camera colour of a surface of albedo `albedo` under this line's exposure: multiplicative
/// shading and exposure noise (shared by the channels) plus per-channel sensor noise, drawn from
/// the colour stream so an uncoloured scan of the same scene is point for point the same.
fn camera_colour(albedo: [f64; 3], exposure: f64, rng: &mut SplitMix64) -> [u16; 3] {
    let shade = exposure * (1.0 + 0.06 * rng.normal());
    std::array::from_fn(|k| {
        let v = albedo[k] * shade * (1.0 + 0.03 * rng.normal()) + 0.015 * rng.normal();
        (v.clamp(0.0, 1.0) * 65535.0).round() as u16
    })
}

/// Scans the whole drive; lines in parallel, each with its own RNG stream, so the output is
/// identical for any number of threads.
pub fn scan(world: &World, drive: &Drive, cfg: &ScanConfig, seed: u64) -> Vec<LineEchoes> {
    let lines = (drive.duration() * cfg.line_rate).floor() as usize + 1;
    (0..lines).into_par_iter().map(|i| scan_line(world, drive, cfg, seed, i)).collect()
}

fn scan_line(world: &World, drive: &Drive, cfg: &ScanConfig, seed: u64, line: usize) -> LineEchoes {
    let mut rng = SplitMix64::stream(seed, line as u64);
    let tau = line as f64 / cfg.line_rate;
    let pose = drive.pose(world, tau);
    let la = cfg.lever_arm;
    let origin: [f64; 3] =
        std::array::from_fn(|k| pose.imu[k] + pose.forward[k] * la[0] + pose.left[k] * la[1] + pose.up[k] * la[2]);
    let step = cfg.angle_step_deg.to_radians();
    let pulses = (2.0 * PI / step).round() as usize;
    let pulse_dt = 1.0 / (cfg.line_rate * pulses as f64);
    let travel = pose.speed / cfg.line_rate;
    // Objects the scan plane (swept over one rotation) can reach, binned by their angular
    // extent in the plane so each pulse tests only the objects in its direction.
    let bins = AngularBins::new(world, &pose, origin, travel, cfg.max_range);
    let phase = rng.uniform() * step;
    let (sigma, sigma_wide, wide_share) = cfg.range_sigma;
    let line_seed = rng.next_u64();
    // Auto-exposure drifts a little from line to line (own stream: see `camera_colour`).
    let exposure =
        if cfg.rgb { 0.95 + 0.05 * SplitMix64::stream(line_seed ^ 0xC0_10E5, u64::MAX).normal() } else { 1.0 };
    let fx = &cfg.fx;
    let line_gain = match fx.line_gain_sigma {
        Some(sigma) => (1.0 + sigma * SplitMix64::stream(line_seed ^ 0x6A1_0000, u64::MAX).normal()).max(0.5),
        None => 1.0,
    };
    let noisy_scan = fx.below.is_some() || fx.air.is_some();
    let mut echoes: Vec<Option<Echo>> = vec![None; pulses];
    // Two sweeps outward from the nadir (left side then up, right side then up). In a vertical
    // plane a ray above its neighbour first meets a height field farther out, so each pulse's
    // ground search starts where the previous one's ended (less a margin for tilt and motion).
    let nadir = ((1.5 * PI - phase) / step).round() as i64;
    let half = pulses as i64 / 2;
    for (dir, count) in [(1i64, half), (-1i64, pulses as i64 - half)] {
        let mut reached = 0.0f64;
        for j in 0..count {
            let k = (nadir + dir * (j + (dir < 0) as i64)).rem_euclid(pulses as i64) as usize;
            let mut rng = SplitMix64::stream(line_seed, k as u64);
            let theta = phase + k as f64 * step;
            let (st, ct) = theta.sin_cos();
            let d: [f64; 3] = std::array::from_fn(|i| ct * pose.left[i] + st * pose.up[i]);
            let dt = k as f64 * pulse_dt;
            let o: [f64; 3] = std::array::from_fn(|i| origin[i] + pose.forward[i] * pose.speed * dt);
            let ground_from = ((reached - 0.02) / ct.abs().max(1e-6)).max(0.0);
            let hit = world.cast(o, d, cfg.max_range, ground_from, bins.at(theta), &mut rng);
            reached = hit.map_or(cfg.max_range, |h| h.t) * ct.abs();
            if noisy_scan {
                // Defect noise, from a stream of its own: an isolated echo in the air (birds,
                // dust, rain) or a multipath echo below the surface, instead of the true echo.
                let mut nrng = SplitMix64::stream(line_seed ^ 0x0015_E000, k as u64);
                let mut noise: Option<(f64, u8)> = None;
                if let Some(rate) = fx.air
                    && nrng.chance(rate)
                {
                    let r = match hit {
                        Some(h) => h.t * nrng.range(0.25, 0.97),
                        None => nrng.range(1.5, 40.0),
                    };
                    noise = Some((r, super::defects::truth::HIGH_NOISE));
                }
                if let Some((rate, (d0, d1))) = fx.below
                    && let Some(h) = hit
                    && noise.is_none()
                    && d[2] < -0.08
                    && matches!(h.truth, 2 | 11 | 67)
                    && nrng.chance(rate)
                {
                    noise = Some((h.t + nrng.range(d0, d1) / -d[2], super::defects::truth::LOW_NOISE));
                }
                if let Some((range, truth)) = noise {
                    let p: [f64; 3] = std::array::from_fn(|i| o[i] + d[i] * range);
                    echoes[k] = Some(Echo {
                        xyz: [p[0] as f32, p[1] as f32, p[2] as f32],
                        intensity: nrng.range(300.0, 9000.0) as u16,
                        time: drive.t0 + tau + dt,
                        class: STRAY_CLASS,
                        rgb: if cfg.rgb {
                            hit.map_or([0; 3], |h| camera_colour(h.rgb, exposure, &mut nrng))
                        } else {
                            [0; 3]
                        },
                        truth,
                        instance: 0,
                    });
                    continue;
                }
            }
            let Some(hit) = hit else { continue };
            let r = hit.t;
            // Received power ∝ ρ·cos(incidence)/r²; paint with glass beads is retro-reflective, so
            // its return depends far less on the incidence angle.
            let angular = if hit.retro {
                hit.cos_incidence.max(1e-3).powf(0.3)
            } else if let Some((_, exponent)) = fx.falloff {
                hit.cos_incidence.powf(exponent)
            } else {
                hit.cos_incidence
            };
            let received = hit.reflectance * angular / (r * r).max(1.0);
            let threshold = 1.2e-6;
            let p_detect = 1.0 / (1.0 + (threshold / received.max(1e-12)).powi(3));
            if !rng.chance(p_detect) {
                continue;
            }
            let noisy = if rng.chance(wide_share) { sigma_wide } else { sigma };
            let mut range = r + noisy * rng.normal();
            if hit.rough > 0.0 {
                // Rough grass: blades above the soil and a spread of ranges.
                let mut grng = SplitMix64::stream(line_seed ^ 0x6_2A55, k as u64);
                range += hit.rough * grng.normal() - grng.uniform().powi(3) * 0.12 / (-d[2]).max(0.1);
            }
            let mut class = hit.class;
            let mut truth = hit.truth;
            let mut instance = hit.instance;
            // Range fall-off after the sensor's near-range compensation: flat near, ~1/r² far.
            let falloff = match fx.falloff {
                Some((half, _)) => 1.0 / (1.0 + (r / half).powi(2)),
                None => 1.0 / (1.0 + (r / 18.0).powi(2)),
            };
            let gain = 62_000.0 * line_gain;
            let mut intensity =
                gain * hit.reflectance * angular * falloff * (1.0 + 0.04 * rng.normal()) + 40.0 + 15.0 * rng.normal();
            if rng.chance(cfg.stray_rate) {
                // Multipath below the surface or an echo from dust in the air.
                let above = rng.chance(0.5);
                range = if above { r * rng.range(0.15, 0.85) } else { r + rng.range(0.5, 3.0) };
                intensity = rng.range(30.0, 900.0);
                class = STRAY_CLASS;
                truth = if above { super::defects::truth::HIGH_NOISE } else { super::defects::truth::LOW_NOISE };
                instance = 0;
            }
            let p: [f64; 3] = std::array::from_fn(|i| o[i] + d[i] * range);
            let rgb = if cfg.rgb {
                let mut crng = SplitMix64::stream(line_seed ^ 0xC0_10E5, k as u64);
                // Stray echoes are coloured from the surface the camera saw along the ray.
                camera_colour(hit.rgb, exposure, &mut crng)
            } else {
                [0; 3]
            };
            echoes[k] = Some(Echo {
                xyz: [p[0] as f32, p[1] as f32, p[2] as f32],
                intensity: intensity.clamp(0.0, 65535.0) as u16,
                time: drive.t0 + tau + dt,
                class,
                rgb,
                truth,
                instance,
            });
        }
    }
    let mut out = LineEchoes::default();
    let n = echoes.iter().flatten().count();
    out.xyz.reserve_exact(n);
    out.intensity.reserve_exact(n);
    out.time.reserve_exact(n);
    out.class.reserve_exact(n);
    if cfg.rgb {
        out.rgb.reserve_exact(n);
    }
    if fx.truth {
        out.truth.reserve_exact(n);
        out.instance.reserve_exact(n);
    }
    // Firing order.
    for e in echoes.into_iter().flatten() {
        out.xyz.push(e.xyz);
        out.intensity.push(e.intensity);
        out.time.push(e.time);
        out.class.push(e.class);
        if cfg.rgb {
            out.rgb.push(e.rgb);
        }
        if fx.truth {
            out.truth.push(e.truth);
            out.instance.push(e.instance);
        }
    }
    out
}

/// Objects near the scan plane, indexed by in-plane angle (`BINS` equal sectors, compressed rows).
struct AngularBins {
    starts: Vec<u32>,
    items: Vec<u32>,
}

const BINS: usize = 720;

impl AngularBins {
    fn new(world: &World, pose: &Pose, origin: [f64; 3], travel: f64, max_range: f64) -> Self {
        let mut spans: Vec<(u32, i64, i64)> = Vec::new();
        let bin = 2.0 * PI / BINS as f64;
        for (i, o) in world.objects.iter().enumerate() {
            let v: [f64; 3] = std::array::from_fn(|k| o.bound_centre[k] - origin[k]);
            let dot = |a: [f64; 3]| v[0] * a[0] + v[1] * a[1] + v[2] * a[2];
            let along = dot(pose.forward);
            let r = o.bound_radius + travel + 0.05;
            if along < -r || along > r + travel {
                continue;
            }
            let (x, y) = (dot(pose.left), dot(pose.up));
            let dist = x.hypot(y);
            if dist - r > max_range {
                continue;
            }
            let (lo, hi) = if dist <= r {
                (0, BINS as i64 - 1)
            } else {
                let centre = y.atan2(x).rem_euclid(2.0 * PI);
                let half = (r / dist).asin();
                (((centre - half) / bin).floor() as i64, ((centre + half) / bin).floor() as i64)
            };
            spans.push((i as u32, lo, hi));
        }
        let mut counts = vec![0u32; BINS + 1];
        let each = |lo: i64, hi: i64, f: &mut dyn FnMut(usize)| {
            let n = (hi - lo + 1).min(BINS as i64);
            for k in 0..n {
                f((lo + k).rem_euclid(BINS as i64) as usize);
            }
        };
        for &(_, lo, hi) in &spans {
            each(lo, hi, &mut |b| counts[b + 1] += 1);
        }
        for b in 1..=BINS {
            counts[b] += counts[b - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[BINS] as usize];
        for &(i, lo, hi) in &spans {
            each(lo, hi, &mut |b| {
                items[fill[b] as usize] = i;
                fill[b] += 1;
            });
        }
        AngularBins { starts: counts, items }
    }

    fn at(&self, theta: f64) -> &[u32] {
        let b = ((theta.rem_euclid(2.0 * PI)) / (2.0 * PI) * BINS as f64) as usize % BINS;
        &self.items[self.starts[b] as usize..self.starts[b + 1] as usize]
    }
}
