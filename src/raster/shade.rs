//! Pixel colours: intensity as percentile-stretched grey, height as a colour ramp, and grey with
//! marking pixels tinted. Colours come from lookup tables built once per pyramid, so rendering a
//! pixel is a table read.

/// How `Pyramid::render` colours pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Shading {
    /// Mean intensity, stretched between its 2nd and 98th percentiles, as grey.
    Intensity,
    /// Mean height on a blue → green → yellow → red ramp over its 2nd–98th percentiles.
    Height,
    /// Intensity grey, blended toward amber by the pixel's marking fraction.
    IntensityMarkings,
}

/// Exponent applied to the stretched intensity: < 1 lifts the dark asphalt tones, where most
/// pixels lie, so the road texture stays visible next to bright paint.
const GREY_GAMMA: f64 = 0.6;
/// Anchors of the height ramp (t, rgb): perceptually ordered, readable on dark terminals.
const RAMP: [(f64, [f64; 3]); 5] = [
    (0.0, [48.0, 18.0, 140.0]),
    (0.25, [40.0, 130.0, 240.0]),
    (0.5, [30.0, 210.0, 120.0]),
    (0.75, [250.0, 200.0, 40.0]),
    (1.0, [220.0, 40.0, 20.0]),
];
const MARKING_TINT: [f64; 3] = [255.0, 190.0, 0.0];

pub(super) struct Tables {
    grey: Vec<u8>,
    ramp: [[u8; 3]; 256],
    /// Height ramp span in millimetres relative to `z_ref`.
    z_lo: f64,
    z_span: f64,
}

impl Tables {
    pub fn new(intensity: [f64; 2], height: [f64; 2], z_ref: f64) -> Tables {
        let (lo, span) = (intensity[0], (intensity[1] - intensity[0]).max(1.0));
        let grey = (0..=u16::MAX as u32)
            .map(|i| {
                let t = ((i as f64 - lo) / span).clamp(0.0, 1.0);
                (255.0 * t.powf(GREY_GAMMA)).round() as u8
            })
            .collect();
        let mut ramp = [[0u8; 3]; 256];
        for (i, c) in ramp.iter_mut().enumerate() {
            let t = i as f64 / 255.0;
            let k = RAMP.windows(2).position(|w| t <= w[1].0).unwrap_or(RAMP.len() - 2);
            let ((t0, a), (t1, b)) = (RAMP[k], RAMP[k + 1]);
            let f = (t - t0) / (t1 - t0);
            *c = [0, 1, 2].map(|j| (a[j] + (b[j] - a[j]) * f).round() as u8);
        }
        Tables { grey, ramp, z_lo: (height[0] - z_ref) * 1000.0, z_span: ((height[1] - height[0]) * 1000.0).max(1.0) }
    }

    #[inline]
    pub fn grey(&self, intensity: u16) -> [u8; 3] {
        let g = self.grey[intensity as usize];
        [g, g, g]
    }

    #[inline]
    pub fn height(&self, z_mm: i64) -> [u8; 3] {
        let t = ((z_mm as f64 - self.z_lo) / self.z_span).clamp(0.0, 1.0);
        self.ramp[(t * 255.0).round() as usize]
    }

    #[inline]
    pub fn marked(&self, intensity: u16, marking: u8) -> [u8; 3] {
        let g = self.grey[intensity as usize];
        if marking == 0 {
            return [g, g, g];
        }
        // Tint at least half-way so a pixel with a few paint points is still visibly marked.
        let f = 0.5 + 0.5 * marking as f64 / 255.0;
        let bright = (g as f64).max(160.0) / 255.0;
        [0, 1, 2].map(|j| (g as f64 * (1.0 - f) + MARKING_TINT[j] * bright * f).round() as u8)
    }
}
