//! One feasibility-field image: the class of every pixel's pose, with the drivable boundary,
//! lane centrelines, the boxes at that step, the expert plan and a legend drawn over it.

use super::canvas::{Canvas, Rgb};
use crate::feasibility::class_of;
use crate::feasibility::gpu::Window;
use crate::geometry::{Obb, ego_footprint};
use crate::scene::{Sample, frame_of_step};

/// Class 0 (contact or off-road) .. 4 (more than 2 m clear).
pub const CLASS_COLORS: [Rgb; 5] = [[92, 18, 32], [214, 84, 44], [240, 184, 64], [160, 212, 104], [46, 150, 84]];
const BOUNDARY: Rgb = [255, 255, 255];
const LANE: Rgb = [150, 150, 160];
const AGENT: Rgb = [30, 60, 200];
const PLAN: Rgb = [230, 40, 230];
const EGO: Rgb = [0, 230, 255];
const INK: Rgb = [0, 0, 0];

/// How metres map to pixels.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub window: Window,
}

impl View {
    /// A window `extent` metres wide, a quarter behind the ego and centred laterally.
    pub fn new(resolution: u32, extent: f64) -> Self {
        let pixel_size = (extent / resolution as f64) as f32;
        Self { window: Window { resolution, x0: (-0.25 * extent) as f32, y0: (-0.5 * extent) as f32, pixel_size } }
    }

    pub fn to_px(&self, p: [f64; 2]) -> [f64; 2] {
        let w = &self.window;
        let res = w.resolution as f64;
        [(p[0] - w.x0 as f64) / w.pixel_size as f64 - 0.5, res - 0.5 - (p[1] - w.y0 as f64) / w.pixel_size as f64]
    }

    /// World centre of pixel (col, row).
    pub fn pixel_center(&self, col: u32, row: u32) -> [f64; 2] {
        let w = &self.window;
        [
            w.x0 as f64 + (col as f64 + 0.5) * w.pixel_size as f64,
            w.y0 as f64 + ((w.resolution - 1 - row) as f64 + 0.5) * w.pixel_size as f64,
        ]
    }
}

fn outline(c: &mut Canvas, view: &View, b: &Obb, color: Rgb, thick: i64) {
    let pts: Vec<[f64; 2]> = b.corners().iter().map(|&p| view.to_px(p)).collect();
    c.polyline(&pts, true, color, thick);
}

/// Draws the image of `sample` at label `step` from that image's clearances (row-major).
pub fn draw(sample: &Sample, step: usize, clearance: &[f32], view: &View) -> Canvas {
    let res = view.window.resolution as usize;
    let mut c = Canvas::new(res, res, INK);
    for (i, &d) in clearance.iter().enumerate().take(res * res) {
        c.pixels[3 * i..3 * i + 3].copy_from_slice(&CLASS_COLORS[class_of(d) as usize]);
    }
    for lane in &sample.map.lanes {
        let pts: Vec<[f64; 2]> = lane.centerline.iter().map(|&p| view.to_px(p)).collect();
        c.polyline(&pts, false, LANE, 1);
    }
    for poly in &sample.map.drivable {
        for ring in std::iter::once(&poly.exterior).chain(&poly.holes) {
            let pts: Vec<[f64; 2]> = ring.iter().map(|&p| view.to_px(p)).collect();
            c.polyline(&pts, true, BOUNDARY, 1);
        }
    }
    let frame = frame_of_step(step);
    for a in &sample.agents {
        if let Some(s) = a.at(frame) {
            outline(&mut c, view, &Obb::centered(s.pose, a.length, a.width), AGENT, 2);
        }
    }
    let thick = if res >= 256 { 2 } else { 1 };
    let mut plan: Vec<[f64; 2]> = vec![view.to_px([0.0, 0.0])];
    plan.extend(sample.expert_plan().iter().map(|p| view.to_px([p.x, p.y])));
    c.polyline(&plan, false, PLAN, thick);
    for p in &plan {
        c.fill_rect(p[0] as i64 - 1, p[1] as i64 - 1, 3, 3, PLAN);
    }
    outline(&mut c, view, &ego_footprint(sample.ego[frame].pose), EGO, thick);
    legend(&mut c, step, if res >= 256 { 2 } else { 1 });
    c
}

/// Class swatches 0..4 and the time of the step, top left.
fn legend(c: &mut Canvas, step: usize, scale: i64) {
    let sw = 6 * scale;
    c.fill_rect(0, 0, 5 * (sw + 4 * scale) + 2 * scale, sw + 10 * scale, INK);
    for (k, color) in CLASS_COLORS.iter().enumerate() {
        let x = scale + k as i64 * (sw + 4 * scale);
        c.fill_rect(x, scale, sw, sw, *color);
        c.text(x + sw / 2 - scale, sw + 3 * scale, &k.to_string(), [255, 255, 255], scale);
    }
    let t = format!("t={:.1}s", 0.5 * step as f64);
    c.text(c.width as i64 - (t.len() as i64 * 4 + 1) * scale, scale, &t, [255, 255, 255], scale);
}

/// Heading of the nearest lane centreline at every pixel of `view`, sampled on a grid 4× coarser
/// than the image (headings vary slowly), or 0 where the map has no lanes.
pub fn lane_headings(sample: &Sample, view: &View) -> Vec<f32> {
    const COARSE: u32 = 4;
    let res = view.window.resolution;
    let segs: Vec<([f64; 2], [f64; 2])> =
        sample.map.lanes.iter().flat_map(|l| l.centerline.windows(2).map(|w| (w[0], w[1]))).collect();
    let n = res.div_ceil(COARSE);
    let mut coarse = vec![0.0f32; (n * n) as usize];
    for r in 0..n {
        for col in 0..n {
            let p = view.pixel_center((col * COARSE + COARSE / 2).min(res - 1), (r * COARSE + COARSE / 2).min(res - 1));
            let mut best = (f64::INFINITY, 0.0);
            for (a, b) in &segs {
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let l2 = dx * dx + dy * dy;
                if l2 == 0.0 {
                    continue;
                }
                let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0);
                let d = (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy);
                if d < best.0 {
                    best = (d, dy.atan2(dx));
                }
            }
            coarse[(r * n + col) as usize] = best.1 as f32;
        }
    }
    (0..res * res).map(|i| coarse[((i / res / COARSE) * n + (i % res) / COARSE) as usize]).collect()
}
