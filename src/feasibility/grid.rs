//! Packs many scenes' geometry into the flat buffers of the clearance kernel
//! (`shaders/clearance.wgsl`): boundary segments clipped into a uniform grid per scene, a drivable
//! flag per cell reference point, and the boxes of each label step.

use bytemuck::{Pod, Zeroable};

use super::SceneGeometry;
use crate::scene::LABEL_STEPS;
use crate::scene::model::Point;

/// Grid cell edge, metres: with a 4 m cap and the 2.8 m footprint radius a query touches at
/// most 2 × 2 cells of this size. Measured on lavapipe, 12-16 m cells beat 4-8 m ones: the
/// per-segment bounding-box reject is cheaper than visiting more cells.
pub const CELL_SIZE: f64 = 12.0;
/// Cells per axis at most; larger scenes get larger cells.
pub const MAX_CELLS_PER_AXIS: f64 = 256.0;
/// A reference point closer than this to a boundary segment is not used (f32 parity safety).
pub const REF_MIN_CLEARANCE: f64 = 0.05;
/// Same values and order as `REF_OFFSETS` in the shader.
pub const REF_OFFSETS: [[f64; 2]; 8] = [
    [0.5731, 0.4581],
    [0.3129, 0.6877],
    [0.7213, 0.2671],
    [0.2437, 0.2293],
    [0.7789, 0.7519],
    [0.4417, 0.8803],
    [0.8911, 0.5233],
    [0.1343, 0.4897],
];

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SceneHeader {
    pub origin: [f32; 2],
    pub cell_size: f32,
    pub nx: u32,
    pub ny: u32,
    pub cell_base: u32,
    pub has_region: u32,
    pub _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GpuBox {
    /// centre x, centre y, bounding radius, 0: all the culling test reads
    pub disc: [f32; 4],
    /// cos heading, sin heading, half length, half width
    pub frame: [f32; 4],
}

/// The flat buffers of a batch of scenes; scene `k` is the k-th `push`.
#[derive(Clone, Debug, Default)]
pub struct PackedScenes {
    pub scenes: Vec<SceneHeader>,
    pub step_boxes: Vec<[u32; 2]>,
    pub boxes: Vec<GpuBox>,
    /// start, count (into `cell_segments`), (ref offset index << 1 | drivable), 0
    pub cells: Vec<[u32; 4]>,
    /// The segments of every cell, cell by cell.
    pub cell_segments: Vec<[f32; 4]>,
}

fn distance_point_segment(p: Point, a: Point, b: Point) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let l2 = abx * abx + aby * aby;
    let t = if l2 > 0.0 { (((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (p[0] - a[0] - t * abx).hypot(p[1] - a[1] - t * aby)
}

/// The part of segment a-b inside the box [lo, hi] (Liang-Barsky), if any.
fn clip_segment(a: Point, b: Point, lo: Point, hi: Point) -> Option<(Point, Point)> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        if d[k] == 0.0 {
            if a[k] < lo[k] || a[k] > hi[k] {
                return None;
            }
        } else {
            let (ta, tb) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
            if t0 > t1 {
                return None;
            }
        }
    }
    let at = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            [a[0] + t * d[0], a[1] + t * d[1]]
        }
    };
    Some((at(t0), at(t1)))
}

impl PackedScenes {
    pub fn len(&self) -> usize {
        self.scenes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.scenes.is_empty()
    }

    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Appends one scene and returns its index in the batch.
    pub fn push(&mut self, geom: &SceneGeometry) -> u32 {
        let index = self.scenes.len() as u32;
        for step in 0..LABEL_STEPS {
            let start = self.boxes.len() as u32;
            self.boxes.extend(geom.boxes[step].iter().map(|b| {
                let (s, c) = b.heading.sin_cos();
                GpuBox {
                    disc: [b.cx as f32, b.cy as f32, b.radius() as f32, 0.0],
                    frame: [c as f32, s as f32, b.half_length as f32, b.half_width as f32],
                }
            }));
            self.step_boxes.push([start, geom.boxes[step].len() as u32]);
        }
        let header = match geom.region.bounds() {
            None => SceneHeader::default(),
            Some((lo, hi)) => self.push_grid(geom, lo, hi),
        };
        self.scenes.push(header);
        index
    }

    fn push_grid(&mut self, geom: &SceneGeometry, lo: Point, hi: Point) -> SceneHeader {
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let cell = CELL_SIZE.max(extent / MAX_CELLS_PER_AXIS);
        let origin = [lo[0] - 0.01, lo[1] - 0.01];
        let nx = ((hi[0] - origin[0]) / cell).floor() as usize + 1;
        let ny = ((hi[1] - origin[1]) / cell).floor() as usize + 1;
        let segs: Vec<(Point, Point)> = geom.region.segments().collect();
        // Each cell holds the pieces of the segments that cross it (clipped to the cell grown by
        // `grow`): the kernel's bounding-box reject is then tight for long straight edges, and
        // the pieces a query visits cover every boundary point within its reach.
        let mut bins: Vec<Vec<(Point, Point)>> = vec![Vec::new(); nx * ny];
        let grow = 1e-3 * cell;
        let to_cell = |v: f64, o: f64, n: usize| (((v - o) / cell).floor().max(0.0) as usize).min(n - 1);
        for (a, b) in &segs {
            let (x0, x1) =
                (to_cell(a[0].min(b[0]) - grow, origin[0], nx), to_cell(a[0].max(b[0]) + grow, origin[0], nx));
            let (y0, y1) =
                (to_cell(a[1].min(b[1]) - grow, origin[1], ny), to_cell(a[1].max(b[1]) + grow, origin[1], ny));
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    let lo = [origin[0] + cell * cx as f64 - grow, origin[1] + cell * cy as f64 - grow];
                    let hi = [lo[0] + cell + 2.0 * grow, lo[1] + cell + 2.0 * grow];
                    if let Some(piece) = clip_segment(*a, *b, lo, hi) {
                        bins[cy * nx + cx].push(piece);
                    }
                }
            }
        }
        // Each cell's reference point: the first offset well clear of the cell's segments, else
        // the clearest one.
        let mut refs: Vec<(u32, Point)> = Vec::with_capacity(nx * ny);
        for cy in 0..ny {
            for cx in 0..nx {
                let bin = &bins[cy * nx + cx];
                let candidate = |off: &[f64; 2]| {
                    let p = [origin[0] + cell * (cx as f64 + off[0]), origin[1] + cell * (cy as f64 + off[1])];
                    let d = bin.iter().map(|&(a, b)| distance_point_segment(p, a, b)).fold(f64::INFINITY, f64::min);
                    (p, d)
                };
                let (choice, (p, _)) = REF_OFFSETS
                    .iter()
                    .enumerate()
                    .map(|(i, off)| (i, candidate(off)))
                    .find(|(_, (_, d))| *d >= REF_MIN_CLEARANCE)
                    .unwrap_or_else(|| {
                        REF_OFFSETS
                            .iter()
                            .enumerate()
                            .map(|(i, off)| (i, candidate(off)))
                            .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
                            .expect("eight candidates")
                    });
                refs.push((choice as u32, p));
            }
        }
        let points: Vec<Point> = refs.iter().map(|r| r.1).collect();
        let inside = geom.region.contains_many(&points);
        let cell_base = self.cells.len() as u32;
        for (i, bin) in bins.iter().enumerate() {
            self.cells.push([self.cell_segments.len() as u32, bin.len() as u32, refs[i].0 << 1 | inside[i] as u32, 0]);
            self.cell_segments.extend(bin.iter().map(|(a, b)| [a[0] as f32, a[1] as f32, b[0] as f32, b[1] as f32]));
        }
        SceneHeader {
            origin: [origin[0] as f32, origin[1] as f32],
            cell_size: cell as f32,
            nx: nx as u32,
            ny: ny as u32,
            cell_base,
            has_region: 1,
            _pad: 0,
        }
    }
}
