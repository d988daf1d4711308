//! One feasibility-field image: the class of every pixel's pose, with the drivable boundary,
//! lane centrelines, the boxes at that step, the expert plan and a legend drawn over it; for a
//! planner, the exact or the predicted field (expected class on the same colour scale) with its
//! K candidates and the selected plan.

use super::canvas::{Canvas, Rgb};
use crate::feasibility::class_of;
use crate::feasibility::gpu::Window;
use crate::geometry::{Obb, ego_footprint};
use crate::scene::sample::{PLAN_STEPS, Pose};
use crate::scene::{Sample, frame_of_step};

/// Class 0 (contact or off-road) .. 4 (more than 2 m clear).
pub const CLASS_COLORS: [Rgb; 5] = [[92, 18, 32], [214, 84, 44], [240, 184, 64], [160, 212, 104], [46, 150, 84]];
const BOUNDARY: Rgb = [255, 255, 255];
const LANE: Rgb = [150, 150, 160];
const AGENT: Rgb = [30, 60, 200];
const PLAN: Rgb = [230, 40, 230];
const EGO: Rgb = [0, 230, 255];
const CANDIDATE: Rgb = [0, 0, 0];
const SELECTED: Rgb = [255, 255, 255];
const INK: Rgb = [0, 0, 0];
/// Pixels the predicted field is not drawn at: a grey hatch no class colour resembles.
const NOT_PREDICTED: [Rgb; 2] = [[60, 60, 60], [100, 100, 100]];

/// How far from the step's candidate poses (the ego at t = 0) the predicted field is drawn, in
/// m. The decoder is trained on queries within 1 m of trajectories drawn like the candidates
/// (the mixture's modes and draws from them) and of the expert; away from those it was never
/// asked, and there it can say the opposite of the exact field. Twice the pattern's reach.
pub const PREDICTED_REACH_M: f64 = 2.0;

/// Per pixel of `view`, whether it lies within `PREDICTED_REACH_M` of a candidate's pose at
/// `step` (of the ego's pose for step 0).
pub fn predicted_support(view: &View, step: usize, plans: &[[Pose; PLAN_STEPS]]) -> Vec<bool> {
    let res = view.window.resolution;
    let poses: Vec<[f64; 2]> = if (1..=PLAN_STEPS).contains(&step) {
        plans.iter().map(|p| [p[step - 1].x, p[step - 1].y]).collect()
    } else {
        vec![[0.0, 0.0]]
    };
    let r2 = PREDICTED_REACH_M * PREDICTED_REACH_M;
    (0..res * res)
        .map(|i| {
            let c = view.pixel_center(i % res, i / res);
            poses.iter().any(|q| (q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) <= r2)
        })
        .collect()
}

/// How metres map to pixels.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub window: Window,
}

impl View {
    /// `View::new`, after checking the options `--resolution` (16..=2048 pixels) and `--extent`
    /// (a positive number of metres).
    pub fn checked(resolution: u32, extent: f64) -> Result<Self, String> {
        if !(extent.is_finite() && extent > 0.0) {
            return Err(format!("--extent must be a positive number of metres, got {extent}"));
        }
        if !(16..=2048).contains(&resolution) {
            return Err(format!("--resolution must be in 16..=2048, got {resolution}"));
        }
        Ok(Self::new(resolution, extent))
    }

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
    let mut c = paint(view, clearance.iter().map(|&d| CLASS_COLORS[class_of(d) as usize]));
    draw_scene(&mut c, sample, step, view, None);
    c
}

/// A planner's candidates for `draw_scene`: K plans and the index of the selected one.
#[derive(Clone, Copy, Debug)]
pub struct Candidates<'a> {
    pub plans: &'a [[Pose; PLAN_STEPS]],
    pub chosen: usize,
}

/// The field a planner's image shows.
#[derive(Clone, Copy, Debug)]
pub enum Field<'a> {
    /// Exact clearances per pixel (row-major), drawn by class.
    Exact(&'a [f32]),
    /// Predicted class probabilities per pixel: each pixel the colour of its expected class
    /// E[c] on the exact field's class scale (`class_ramp`), within `PREDICTED_REACH_M` of
    /// the step's candidates; elsewhere a grey hatch (not predicted).
    Predicted(&'a [[f32; 5]]),
}

/// One step of a field with the exact image's overlays, a planner's candidates and `caption`
/// (bottom left).
pub fn draw_planned(
    sample: &Sample,
    step: usize,
    field: Field,
    view: &View,
    cands: Candidates,
    caption: &str,
) -> Canvas {
    let mut c = match field {
        Field::Exact(clearance) => paint(view, clearance.iter().map(|&d| CLASS_COLORS[class_of(d) as usize])),
        Field::Predicted(probs) => paint(view, predicted_colors(view, step, cands.plans, probs).into_iter()),
    };
    draw_scene(&mut c, sample, step, view, Some(cands));
    label(&mut c, caption);
    c
}

/// The predicted panel's pixels: the expected class's colour within `PREDICTED_REACH_M` of the
/// step's candidates, the grey hatch elsewhere.
pub fn predicted_colors(view: &View, step: usize, plans: &[[Pose; PLAN_STEPS]], probs: &[[f32; 5]]) -> Vec<Rgb> {
    let res = view.window.resolution as usize;
    let near = predicted_support(view, step, plans);
    let hatch = |i: usize| NOT_PREDICTED[(i % res + i / res) / 3 % 2];
    probs
        .iter()
        .zip(near)
        .enumerate()
        .map(|(i, (p, n))| if n { class_ramp(expected_class(p)) } else { hatch(i) })
        .collect()
}

/// E[c] = sum of k P(c = k).
pub fn expected_class(p: &[f32; 5]) -> f32 {
    p.iter().enumerate().map(|(k, &q)| k as f32 * q).sum()
}

/// The class scale made continuous: `CLASS_COLORS[k]` at e = k, linear between neighbours,
/// clamped to 0..=4.
pub fn class_ramp(e: f32) -> Rgb {
    let e = if e.is_finite() { e.clamp(0.0, 4.0) } else { 0.0 };
    let k = (e.floor() as usize).min(3);
    let f = e - k as f32;
    let (a, b) = (CLASS_COLORS[k], CLASS_COLORS[k + 1]);
    std::array::from_fn(|i| (a[i] as f32 + f * (b[i] as f32 - a[i] as f32)).round() as u8)
}

/// An image of `view` filled with one colour per pixel (row-major).
fn paint(view: &View, colors: impl Iterator<Item = Rgb>) -> Canvas {
    let res = view.window.resolution as usize;
    let mut c = Canvas::new(res, res, INK);
    for (i, rgb) in colors.enumerate().take(res * res) {
        c.pixels[3 * i..3 * i + 3].copy_from_slice(&rgb);
    }
    c
}

/// Text on a black band at the bottom left.
fn label(c: &mut Canvas, text: &str) {
    let scale = if c.width >= 256 { 2 } else { 1 };
    let h = 7 * scale;
    c.fill_rect(0, c.height as i64 - h, (text.len() as i64 * 4 + 2) * scale, h, INK);
    c.text(scale, c.height as i64 - 6 * scale, text, [255, 255, 255], scale);
}

/// Lanes, the drivable boundary, the agents at `step`, the expert plan, the ego at `step`,
/// a planner's candidates when given, and the legend, over a painted field.
fn draw_scene(c: &mut Canvas, sample: &Sample, step: usize, view: &View, cands: Option<Candidates>) {
    let res = view.window.resolution as usize;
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
            outline(c, view, &Obb::centered(s.pose, a.length, a.width), AGENT, 2);
        }
    }
    let thick = if res >= 256 { 2 } else { 1 };
    let mut plan: Vec<[f64; 2]> = vec![view.to_px([0.0, 0.0])];
    plan.extend(sample.expert_plan().iter().map(|p| view.to_px([p.x, p.y])));
    c.polyline(&plan, false, PLAN, thick);
    for p in &plan {
        c.fill_rect(p[0] as i64 - 1, p[1] as i64 - 1, 3, 3, PLAN);
    }
    outline(c, view, &ego_footprint(sample.ego[frame].pose), EGO, thick);
    if let Some(k) = cands {
        draw_candidates(c, view, step, k, thick);
    }
    legend(c, step, if res >= 256 { 2 } else { 1 });
}

/// The K candidates as thin black lines from the ego with a dot at `step`; the selected plan
/// thick white, with its footprint at `step`.
fn draw_candidates(c: &mut Canvas, view: &View, step: usize, k: Candidates, thick: i64) {
    let path = |p: &[Pose; PLAN_STEPS]| -> Vec<[f64; 2]> {
        std::iter::once(view.to_px([0.0, 0.0])).chain(p.iter().map(|q| view.to_px([q.x, q.y]))).collect()
    };
    let at = |p: &[Pose; PLAN_STEPS]| (1..=PLAN_STEPS).contains(&step).then(|| p[step - 1]);
    for (_, p) in k.plans.iter().enumerate().filter(|(m, _)| *m != k.chosen) {
        c.polyline(&path(p), false, CANDIDATE, 1);
        if let Some(q) = at(p) {
            let px = view.to_px([q.x, q.y]);
            c.fill_rect(px[0] as i64 - 1, px[1] as i64 - 1, 3, 3, CANDIDATE);
        }
    }
    if let Some(p) = k.plans.get(k.chosen) {
        c.polyline(&path(p), false, SELECTED, thick + 1);
        if let Some(q) = at(p) {
            outline(c, view, &ego_footprint(q), SELECTED, thick);
        }
    }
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

/// The pose of every pixel of `view` (row-major, the exact field's order): its centre, heading
/// along the ego's x axis or `headings[pixel]` (`lane_headings`).
pub fn pixel_poses(view: &View, headings: Option<&[f32]>) -> Vec<Pose> {
    let res = view.window.resolution;
    (0..res * res)
        .map(|i| {
            let p = view.pixel_center(i % res, i / res);
            Pose::new(p[0], p[1], headings.map_or(0.0, |h| h[i as usize] as f64))
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_predicted_field_uses_the_exact_fields_colour_scale() {
        for (k, c) in CLASS_COLORS.iter().enumerate() {
            assert_eq!(class_ramp(k as f32), *c);
            let mut p = [0.0; 5];
            p[k] = 1.0;
            assert_eq!(expected_class(&p), k as f32);
        }
        let mid = class_ramp(2.5);
        for i in 0..3 {
            let (a, b) = (CLASS_COLORS[2][i].min(CLASS_COLORS[3][i]), CLASS_COLORS[2][i].max(CLASS_COLORS[3][i]));
            assert!((a..=b).contains(&mid[i]), "{mid:?} lies between classes 2 and 3");
        }
        assert_eq!(
            (class_ramp(-1.0), class_ramp(9.0), class_ramp(f32::NAN)),
            (CLASS_COLORS[0], CLASS_COLORS[4], CLASS_COLORS[0])
        );
        // A scene with nothing drawn over the bottom right: those pixels are the field's.
        let mut s = crate::scene::synth::generate(1, 0);
        s.map.lanes.clear();
        s.map.drivable.clear();
        s.agents.clear();
        let view = View::new(32, 64.0);
        let probs: Vec<[f32; 5]> = (0..32 * 32)
            .map(|i| {
                let a = (i % 7) as f32 / 6.0;
                [0.1 * a, 0.2, 0.3 * (1.0 - a), 0.2, 0.3 - 0.1 * a + 0.3 * a]
            })
            .collect();
        let c = draw_planned(&s, 4, Field::Predicted(&probs), &view, Candidates { plans: &[], chosen: 0 }, "");
        for i in [32 * 31 - 1, 32 * 32 - 1, 32 * 30 - 2] {
            // No candidate: nothing is predicted, the panel is the grey hatch.
            assert_eq!(c.pixels[3 * i..3 * i + 3], predicted_colors(&view, 4, &[], &probs)[i], "pixel {i}");
            assert!(NOT_PREDICTED.iter().any(|g| c.pixels[3 * i..3 * i + 3] == *g));
        }
        // A candidate whose step-4 pose is the centre of pixel (col 20, row 10): that pixel and its
        // four neighbours (centres 2 m away on a 2 m grid) are predicted, the diagonal ones (2.8 m)
        // and everything farther are not; the predicted ones take the class scale.
        let at = view.pixel_center(20, 10);
        let plan = [Pose::new(at[0], at[1], 0.0); PLAN_STEPS];
        let near = predicted_support(&view, 4, &[plan]);
        let on: Vec<usize> = (0..32 * 32).filter(|&i| near[i]).collect();
        assert_eq!(on, [9 * 32 + 20, 10 * 32 + 19, 10 * 32 + 20, 10 * 32 + 21, 11 * 32 + 20]);
        let colors = predicted_colors(&view, 4, &[plan], &probs);
        assert_eq!(colors[10 * 32 + 20], class_ramp(expected_class(&probs[10 * 32 + 20])));
        assert!(NOT_PREDICTED.contains(&colors[11 * 32 + 21]));
        // Step 0 (t = 0): the ego's pose is the support.
        assert!(predicted_support(&view, 0, &[plan]).iter().filter(|&&n| n).count() >= 1);
        assert!(!predicted_support(&view, 0, &[plan])[10 * 32 + 20]);
        // The poses of the pixels are the exact kernel's: centres, row 0 at the top.
        let poses = pixel_poses(&view, None);
        let w = view.window;
        assert_eq!((poses[0].x, poses[0].y), ((w.x0 + 0.5 * w.pixel_size) as f64, (w.y0 + 31.5 * w.pixel_size) as f64));
        assert_eq!(poses[32 * 32 - 1].y, (w.y0 + 0.5 * w.pixel_size) as f64);
    }
}
