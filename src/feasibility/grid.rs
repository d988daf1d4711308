//! Packs many scenes' geometry into the flat buffers of the clearance kernel
//! (`shaders/clearance.wgsl`): per scene a uniform grid whose every cell lists what a footprint
//! centred in that cell can reach, so a query reads one cell and loops over one short list.
//!
//! Why candidate lists rather than "visit the neighbouring cells": on the CPU adapters (Mesa
//! llvmpipe / lavapipe) the invocations of a workgroup run in SIMD lanes under execution masks,
//! and a branch a lane does not take still costs that lane its work; only a loop's trip count
//! saves anything. So the kernel does no per-segment culling at all: the host has already culled
//! to the segments and boxes that can matter for the cell, and the kernel computes every one.
//!
//! Per cell (`cells`, one `vec4<u32>`): the start of its segment list in `entries`, how many of
//! those touch the cell itself (listed first: the only ones the inside test can cross), how many
//! lie within reach in all, and a word `box table << 4 | reference point << 1 | drivable`.
//! Segments are copied into each list they belong to (one load per segment, no indirection).
//! A cell's box table in `box_tables` holds ten prefix offsets (one list per label step) and
//! then global box indices; table 0 is empty and shared by every cell with no box in reach.

use bytemuck::{Pod, Zeroable};

use super::{CLEARANCE_CAP, SceneGeometry};
use crate::scene::LABEL_STEPS;
use crate::scene::sample::{Point, ego};

/// Grid cell edge, metres. A footprint centred in a cell reaches everything within
/// `REACH` of the cell, so lists shrink with the cell until duplicates dominate: on the
/// synthetic sets 6 m cells list about 12 segments a query, against 18 for the cells a
/// footprint's reach box overlaps in a 12 m grid.
pub const CELL_SIZE: f64 = 6.0;
/// Cells per scene at most; larger scenes get larger cells.
pub const MAX_CELLS: f64 = 16384.0;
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
/// Entries per box table before its indices: prefix offsets of the nine label steps.
pub const BOX_TABLE_HEADER: usize = LABEL_STEPS + 1;

/// A batch's buffers stay under about this (a quarter of lavapipe's binding limit): callers run
/// the batch once `over_budget` says so, and a single scene over the adapter's limit is a clear
/// error from the kernel.
pub const BATCH_BYTES: u64 = 32 << 20;

/// Largest clearance the lists are built for: the kernel refuses a larger cap.
pub const PACKED_CAP: f32 = CLEARANCE_CAP;

/// Distance from a footprint centre within which the footprint and `PACKED_CAP` around it lie,
/// with a millimetre to spare for f32 round-off in the kernel.
pub fn reach() -> f64 {
    (ego::LENGTH / 2.0).hypot(ego::WIDTH / 2.0) + PACKED_CAP as f64 + 1e-3
}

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
    /// centre x, centre y, 0, 0 (the host has culled by bounding circle already)
    pub centre: [f32; 4],
    /// cos heading, sin heading, half length, half width
    pub frame: [f32; 4],
}

/// The flat buffers of a batch of scenes; scene `k` is the k-th `push`.
#[derive(Clone, Debug)]
pub struct PackedScenes {
    pub scenes: Vec<SceneHeader>,
    pub boxes: Vec<GpuBox>,
    /// start (into `entries`), touching count, total count, box table << 4 | ref << 1 | drivable
    pub cells: Vec<[u32; 4]>,
    /// Segments (ax, ay, bx, by) of every cell's list, cell by cell.
    pub entries: Vec<[f32; 4]>,
    /// Box tables: per table `BOX_TABLE_HEADER` prefix offsets, then global box indices.
    pub box_tables: Vec<u32>,
    scratch: Scratch,
}

impl Default for PackedScenes {
    fn default() -> Self {
        Self {
            scenes: Vec::new(),
            boxes: Vec::new(),
            cells: Vec::new(),
            entries: Vec::new(),
            box_tables: vec![0; BOX_TABLE_HEADER],
            scratch: Scratch::default(),
        }
    }
}

/// Per-scene working arrays, kept to spare the allocator (a batch packs many scenes).
#[derive(Clone, Debug, Default)]
struct Scratch {
    counts: Vec<[u32; 2]>,
    fill: Vec<[u32; 2]>,
    box_counts: Vec<[u32; LABEL_STEPS]>,
}

fn distance_point_segment(p: Point, a: Point, b: Point) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let l2 = abx * abx + aby * aby;
    let t = if l2 > 0.0 { (((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (p[0] - a[0] - t * abx).hypot(p[1] - a[1] - t * aby)
}

/// A scene's grid: where it starts, its cell edge and size.
#[derive(Clone, Copy)]
struct Grid {
    origin: Point,
    cell: f64,
    nx: usize,
    ny: usize,
}

impl Grid {
    /// Cells whose rectangles meet [lo, hi] (clamped to the grid; empty when outside it).
    fn range(&self, lo: Point, hi: Point) -> Option<([usize; 2], [usize; 2])> {
        let axis = |lo: f64, hi: f64, o: f64, n: usize| {
            let (a, b) = (((lo - o) / self.cell).floor(), ((hi - o) / self.cell).floor());
            if b < 0.0 || a >= n as f64 { None } else { Some((a.max(0.0) as usize, (b as usize).min(n - 1))) }
        };
        let (x0, x1) = axis(lo[0], hi[0], self.origin[0], self.nx)?;
        let (y0, y1) = axis(lo[1], hi[1], self.origin[1], self.ny)?;
        Some(([x0, y0], [x1, y1]))
    }

    fn cell_lo(&self, cx: usize, cy: usize) -> Point {
        [self.origin[0] + self.cell * cx as f64, self.origin[1] + self.cell * cy as f64]
    }
}

impl PackedScenes {
    pub fn len(&self) -> usize {
        self.scenes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.scenes.is_empty()
    }

    /// Bytes of each storage buffer the kernel binds, named.
    pub fn buffer_bytes(&self) -> [(&'static str, u64); 5] {
        let b = |n: usize, each: usize| (n * each) as u64;
        [
            ("scene headers", b(self.scenes.len(), size_of::<SceneHeader>())),
            ("boxes", b(self.boxes.len(), size_of::<GpuBox>())),
            ("grid cells", b(self.cells.len(), 16)),
            ("cell segment lists", b(self.entries.len(), 16)),
            ("box tables", b(self.box_tables.len(), 4)),
        ]
    }

    /// Whether a buffer has grown past `BATCH_BYTES`: time to run the batch.
    pub fn over_budget(&self) -> bool {
        self.buffer_bytes().iter().any(|&(_, b)| b > BATCH_BYTES)
    }

    /// Empties the batch but keeps its memory: packing batch after batch into one
    /// `PackedScenes` spares the page faults of fresh allocations (a third of the packing time
    /// of a 200-scene batch).
    pub fn clear(&mut self) {
        self.scenes.clear();
        self.boxes.clear();
        self.cells.clear();
        self.entries.clear();
        self.box_tables.clear();
        self.box_tables.resize(BOX_TABLE_HEADER, 0);
    }

    /// Appends one scene and returns its index in the batch.
    pub fn push(&mut self, geom: &SceneGeometry) -> u32 {
        let index = self.scenes.len() as u32;
        let header = match geom.region.bounds() {
            None => SceneHeader::default(),
            Some((lo, hi)) => self.push_grid(geom, lo, hi),
        };
        self.scenes.push(header);
        index
    }

    /// Appends the scene's boxes and, per cell, the table of each step's boxes whose bounding
    /// disc comes within reach; the cells' table offsets (0: the shared empty table).
    fn push_box_tables(&mut self, geom: &SceneGeometry, grid: &Grid, reach: f64) -> Vec<u32> {
        // Boxes: each step's list holds the boxes whose bounding disc comes within reach.
        let n = grid.nx * grid.ny;
        let nx = grid.nx;
        let mut box_counts = std::mem::take(&mut self.scratch.box_counts);
        box_counts.clear();
        box_counts.resize(n, [0; LABEL_STEPS]);
        let box_range = |b: &crate::geometry::Obb| {
            let r = reach + b.radius();
            grid.range([b.cx - r, b.cy - r], [b.cx + r, b.cy + r])
        };
        for (step, boxes) in geom.boxes.iter().enumerate() {
            for b in boxes {
                let Some((c0, c1)) = box_range(b) else { continue };
                for cy in c0[1]..=c1[1] {
                    for cx in c0[0]..=c1[0] {
                        box_counts[cy * nx + cx][step] += 1;
                    }
                }
            }
        }
        // Table offsets per cell (0: the shared empty table), then the indices.
        let mut tables: Vec<u32> = Vec::with_capacity(n);
        for bc in box_counts.iter() {
            if bc.iter().all(|&c| c == 0) {
                tables.push(0);
                continue;
            }
            tables.push(self.box_tables.len() as u32);
            let mut sum = 0;
            self.box_tables.push(0);
            for c in bc {
                sum += c;
                self.box_tables.push(sum);
            }
            self.box_tables.resize(self.box_tables.len() + sum as usize, u32::MAX);
        }
        for (step, boxes) in geom.boxes.iter().enumerate() {
            for b in boxes {
                let global = self.boxes.len() as u32;
                let (s, c) = b.heading.sin_cos();
                self.boxes.push(GpuBox {
                    centre: [b.cx as f32, b.cy as f32, 0.0, 0.0],
                    frame: [c as f32, s as f32, b.half_length as f32, b.half_width as f32],
                });
                let Some((c0, c1)) = box_range(b) else { continue };
                for cy in c0[1]..=c1[1] {
                    for cx in c0[0]..=c1[0] {
                        let i = cy * nx + cx;
                        let t = tables[i] as usize;
                        // Fill each step's list from its end: box_counts counts down to 0.
                        box_counts[i][step] -= 1;
                        let slot =
                            t + BOX_TABLE_HEADER + self.box_tables[t + step] as usize + box_counts[i][step] as usize;
                        self.box_tables[slot] = global;
                    }
                }
            }
        }
        self.scratch.box_counts = box_counts;
        tables
    }

    fn push_grid(&mut self, geom: &SceneGeometry, lo: Point, hi: Point) -> SceneHeader {
        let (w, h) = (hi[0] - lo[0], hi[1] - lo[1]);
        let cell = CELL_SIZE.max(((w + CELL_SIZE) * (h + CELL_SIZE) / MAX_CELLS).sqrt());
        let origin = [lo[0] - 0.01, lo[1] - 0.01];
        let nx = ((hi[0] - origin[0]) / cell).floor() as usize + 1;
        let ny = ((hi[1] - origin[1]) / cell).floor() as usize + 1;
        let grid = Grid { origin, cell, nx, ny };
        let n = nx * ny;
        let reach = reach();
        // A segment touches a cell when its bounding box meets the cell grown by `touch`: a
        // superset of the segments that cross the cell, which is all the inside test needs.
        let touch = 1e-3 * cell;
        let segs: Vec<(Point, Point)> = geom.region.segments().collect();
        let bbox = |a: Point, b: Point, g: f64| {
            ([a[0].min(b[0]) - g, a[1].min(b[1]) - g], [a[0].max(b[0]) + g, a[1].max(b[1]) + g])
        };
        // Per segment: the cells in reach, and within them those it touches.
        let ranges: Vec<Option<(([usize; 2], [usize; 2]), ([usize; 2], [usize; 2]))>> = segs
            .iter()
            .map(|&(a, b)| {
                let (lo, hi) = bbox(a, b, reach);
                let reached = grid.range(lo, hi)?;
                let (lo, hi) = bbox(a, b, touch);
                Some((reached, grid.range(lo, hi).unwrap_or(([usize::MAX; 2], [0; 2]))))
            })
            .collect();
        let far = |t: &([usize; 2], [usize; 2]), cx: usize, cy: usize| {
            (cx < t.0[0] || cx > t.1[0] || cy < t.0[1] || cy > t.1[1]) as usize
        };

        let tables = self.push_box_tables(geom, &grid, reach);
        // Two passes over (segment, cell) pairs: count, then fill in place.
        let Scratch { counts, fill, .. } = &mut self.scratch;
        counts.clear();
        counts.resize(n, [0, 0]);
        for ((c0, c1), t) in ranges.iter().flatten() {
            for cy in c0[1]..=c1[1] {
                for (cx, c) in counts[cy * nx..][c0[0]..=c1[0]].iter_mut().enumerate() {
                    c[far(t, cx + c0[0], cy)] += 1;
                }
            }
        }
        let cell_base = self.cells.len() as u32;
        fill.clear();
        let mut start = self.entries.len();
        for c in counts.iter() {
            // [next touching slot, next reaching slot]
            fill.push([start as u32, (start + c[0] as usize) as u32]);
            start += (c[0] + c[1]) as usize;
        }
        let entries_base = self.entries.len();
        self.entries.resize(start, [0.0; 4]);
        for (&(a, b), r) in segs.iter().zip(&ranges) {
            let Some(((c0, c1), t)) = r else { continue };
            let seg = [a[0] as f32, a[1] as f32, b[0] as f32, b[1] as f32];
            for cy in c0[1]..=c1[1] {
                for (cx, f) in fill[cy * nx..][c0[0]..=c1[0]].iter_mut().enumerate() {
                    let slot = &mut f[far(t, cx + c0[0], cy)];
                    self.entries[*slot as usize] = seg;
                    *slot += 1;
                }
            }
        }

        // Each cell's reference point: the first offset well clear of the cell's touching
        // segments, else the clearest one.
        let mut refs: Vec<u32> = Vec::with_capacity(n);
        let mut points: Vec<Point> = Vec::with_capacity(n);
        let mut at = entries_base;
        for cy in 0..ny {
            for cx in 0..nx {
                let c = counts[cy * nx + cx];
                let touching = &self.entries[at..at + c[0] as usize];
                at += (c[0] + c[1]) as usize;
                let base = grid.cell_lo(cx, cy);
                let point = |off: &[f64; 2]| [base[0] + cell * off[0], base[1] + cell * off[1]];
                let clear = |off: &[f64; 2]| {
                    let p = point(off);
                    touching
                        .iter()
                        .map(|s| distance_point_segment(p, [s[0] as f64, s[1] as f64], [s[2] as f64, s[3] as f64]))
                        .fold(f64::INFINITY, f64::min)
                };
                let choice = if touching.is_empty() {
                    0
                } else {
                    REF_OFFSETS.iter().position(|o| clear(o) >= REF_MIN_CLEARANCE).unwrap_or_else(|| {
                        (0..REF_OFFSETS.len())
                            .max_by(|&i, &j| clear(&REF_OFFSETS[i]).total_cmp(&clear(&REF_OFFSETS[j])))
                            .expect("eight candidates")
                    })
                };
                refs.push(choice as u32);
                points.push(point(&REF_OFFSETS[choice]));
            }
        }
        let inside = geom.region.contains_many(&points);

        for i in 0..n {
            let c = counts[i];
            let start = fill[i][0] - c[0];
            assert!(tables[i] < 1 << 28, "box tables overflow the cell word");
            self.cells.push([start, c[0], c[0] + c[1], tables[i] << 4 | refs[i] << 1 | inside[i] as u32]);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Obb, Region};
    use crate::scene::sample::Polygon;

    fn scene(boxes: Vec<Obb>) -> SceneGeometry {
        let ring = vec![[0.0, -5.0], [100.0, -5.0], [100.0, 5.0], [0.0, 5.0]];
        let mut all: [Vec<Obb>; LABEL_STEPS] = Default::default();
        all[3] = boxes;
        SceneGeometry { region: Region::new(&[Polygon { exterior: ring, holes: vec![] }]), boxes: all }
    }

    /// Every segment within reach of a cell is in its list, touching ones first; every box is in
    /// the lists of the cells it can matter to, at its own step only.
    #[test]
    fn cell_lists_hold_everything_in_reach() {
        let b = Obb { cx: 40.0, cy: 0.0, heading: 0.3, half_length: 2.0, half_width: 1.0 };
        let g = scene(vec![b]);
        let mut p = PackedScenes::default();
        p.push(&g);
        p.push(&g);
        let h = p.scenes[1];
        let segs: Vec<(Point, Point)> = g.region.segments().collect();
        let r = reach();
        for cy in 0..h.ny as usize {
            for cx in 0..h.nx as usize {
                let c = p.cells[h.cell_base as usize + cy * h.nx as usize + cx];
                let list = &p.entries[c[0] as usize..(c[0] + c[2]) as usize];
                let lo = [
                    h.origin[0] as f64 + h.cell_size as f64 * cx as f64,
                    h.origin[1] as f64 + h.cell_size as f64 * cy as f64,
                ];
                let centre = [lo[0] + h.cell_size as f64 / 2.0, lo[1] + h.cell_size as f64 / 2.0];
                let half = h.cell_size as f64 / 2.0;
                for (a, bb) in &segs {
                    let s = [a[0] as f32, a[1] as f32, bb[0] as f32, bb[1] as f32];
                    // Distance from the cell centre less than reach (minus the half-diagonal) must be listed.
                    if distance_point_segment(centre, *a, *bb) + half * 2f64.sqrt() < r {
                        assert!(list.contains(&s), "cell ({cx},{cy}) misses {s:?}");
                    }
                    let crosses = distance_point_segment(centre, *a, *bb) < half;
                    if crosses {
                        assert!(list[..c[1] as usize].contains(&s), "cell ({cx},{cy}) lists {s:?} late");
                    }
                }
                let t = (c[3] >> 4) as usize;
                let near = ((b.cx - centre[0]).hypot(b.cy - centre[1])) + half * 2f64.sqrt() < r + b.radius();
                for step in 0..LABEL_STEPS {
                    let (s, e) = (p.box_tables[t + step] as usize, p.box_tables[t + step + 1] as usize);
                    let ids = &p.box_tables[t + BOX_TABLE_HEADER + s..t + BOX_TABLE_HEADER + e];
                    assert!(ids.iter().all(|&i| i == 1), "scene 1's box is global index 1: {ids:?}");
                    if step == 3 && near {
                        assert_eq!(ids, &[1]);
                    }
                    if step != 3 {
                        assert!(ids.is_empty());
                    }
                }
            }
        }
        assert_eq!(p.boxes.len(), 2);
    }
}
