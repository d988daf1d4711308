// Footprint clearance for batched feasibility queries, many scenes in one dispatch.
//
// For query q = (x, y, heading) at label step s of scene k, the clearance is the distance from
// the solid ego footprint P(q) to the nearest constraint at that step: the drivable-region
// boundary, and every agent or static box present at step s. It is 0 when P(q) touches or
// overlaps one, or when P(q) lies outside the drivable region, and it saturates at
// `params.cap` (labels never need more). CPU reference: src/feasibility/cpu.rs (parry2d).
//
// Culling is the host's (src/feasibility/grid.rs): each scene has a uniform grid, and each cell
// lists every boundary segment and, per label step, every box that a footprint centred in the
// cell can reach. A query reads its centre's cell and computes every listed item: on CPU
// adapters the lanes of a SIMD group pay for a branch they skip, so a per-item reject costs
// more than it saves. Distances are compared squared, one square root per query. The inside
// test casts a segment from the footprint centre to the cell's reference point and flips that
// point's status once per boundary crossing; only the segments that touch the cell, which the
// list holds first, can cross it.
//
// Shapes: scenes[K], cells[*] (start, touching, total, box table << 4 | ref << 1 | drivable),
// entries[*] (segments ax, ay, bx, by), box_tables[*] (10 prefix offsets, then box indices),
// boxes[2 * boxes] (centre, frame), queries[Q] -> clearance_out[Q]. Entry points: `clearance`,
// one thread per query; `field`, one thread per pixel of a batch of field images (queries[i]
// names image i).

const WG: u32 = 64u;
const LABEL_STEPS: u32 = 9u;
// Candidate reference points of a cell, in cell units; the host picks one that is well clear of
// every boundary segment in the cell (src/feasibility/grid.rs REF_OFFSETS, same order).
var<private> REF_OFFSETS: array<vec2<f32>, 8> = array<vec2<f32>, 8>(
    vec2<f32>(0.5731, 0.4581), vec2<f32>(0.3129, 0.6877), vec2<f32>(0.7213, 0.2671), vec2<f32>(0.2437, 0.2293),
    vec2<f32>(0.7789, 0.7519), vec2<f32>(0.4417, 0.8803), vec2<f32>(0.8911, 0.5233), vec2<f32>(0.1343, 0.4897),
);

struct Params {
    num_queries: u32,
    cap: f32,
    half_length: f32,
    half_width: f32,
    // Rear axle to footprint centre, along the heading.
    center_offset: f32,
    _pad1: u32,
    // Field images only: grid size, window lower-left corner, pixel size, heading mode.
    resolution: u32,
    window_x0: f32,
    window_y0: f32,
    pixel_size: f32,
    lane_heading: u32,
    _pad0: u32,
};

struct SceneHeader {
    origin: vec2<f32>,
    cell_size: f32,
    nx: u32,
    ny: u32,
    cell_base: u32,
    // 0 when the scene has no drivable region: everything is off-road.
    has_region: u32,
    _pad: u32,
};


struct Query {
    x: f32,
    y: f32,
    heading: f32,
    // scene index << 4 | step
    scene_step: u32,
};

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> scenes: array<SceneHeader>;
@group(0) @binding(2) var<storage, read> box_tables: array<u32>;
@group(0) @binding(3) var<storage, read> boxes: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> cells: array<vec4<u32>>;
// Boundary segments (ax, ay, bx, by) of every cell's list, cell by cell: a segment in several
// lists is stored in each, which saves an indirection per segment.
@group(0) @binding(5) var<storage, read> entries: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> queries: array<Query>;
@group(0) @binding(7) var<storage, read_write> clearance_out: array<f32>;
@group(0) @binding(8) var<storage, read> pixel_headings: array<f32>;

const BOX_TABLE_HEADER: u32 = 10u;

// Squared distance from point p to the axis-aligned box [-h, h] (0 inside).
fn dist2_point_aabb(p: vec2<f32>, h: vec2<f32>) -> f32 {
    let q = max(abs(p) - h, vec2<f32>(0.0));
    return dot(q, q);
}

fn dist2_point_segment(p: vec2<f32>, a: vec2<f32>, b: vec2<f32>) -> f32 {
    let ab = b - a;
    // A zero-length segment gives t = 0 (0 / tiny), its end point.
    let t = clamp(dot(p - a, ab) / max(dot(ab, ab), 1e-30), 0.0, 1.0);
    let v = p - (a + t * ab);
    return dot(v, v);
}

// Squared distance from the solid box [-h, h] to segment a-b, both in the box's frame. They
// meet unless one of three axes separates them (x, y, the segment's normal). Apart, they are
// nearest at an end point against the box or at the box corner that lies farthest toward the
// segment's line against the segment.
fn dist2_aabb_segment(a: vec2<f32>, b: vec2<f32>, h: vec2<f32>) -> f32 {
    let m = 0.5 * (a + b);
    let e = 0.5 * (b - a);
    let ae = abs(e);
    let meet = abs(m.x) <= h.x + ae.x && abs(m.y) <= h.y + ae.y && abs(m.x * e.y - m.y * e.x) <= h.x * ae.y + h.y * ae.x;
    let n = vec2<f32>(-e.y, e.x);
    // The line lies on the side of the centre that n·m says; the corner extreme that way.
    let toward = select(-1.0, 1.0, dot(n, m) > 0.0);
    let p = toward * select(vec2<f32>(-1.0), vec2<f32>(1.0), n > vec2<f32>(0.0)) * h;
    let d = min(min(dist2_point_aabb(a, h), dist2_point_aabb(b, h)), dist2_point_segment(p, a, b));
    return select(d, 0.0, meet);
}

// World point into the frame of a box at `c` with heading (cs.x = cos, cs.y = sin).
fn to_local(p: vec2<f32>, c: vec2<f32>, cs: vec2<f32>) -> vec2<f32> {
    let d = p - c;
    return vec2<f32>(cs.x * d.x + cs.y * d.y, -cs.y * d.x + cs.x * d.y);
}

// Squared distance between two solid oriented boxes (0 on contact or overlap), worked in A's
// frame: they meet unless one of the four edge normals separates them, and apart they are
// nearest at a vertex of one of them, so eight point-box distances suffice.
fn dist2_obb_obb(ca: vec2<f32>, csa: vec2<f32>, ha: vec2<f32>, cb: vec2<f32>, csb: vec2<f32>, hb: vec2<f32>) -> f32 {
    // B's centre and axes in A's frame.
    let t = to_local(cb, ca, csa);
    let u = vec2<f32>(csa.x * csb.x + csa.y * csb.y, csa.x * csb.y - csa.y * csb.x);
    let v = vec2<f32>(-u.y, u.x);
    // Half extents of B on A's axes, and of A on B's axes.
    let eb = hb.x * abs(u) + hb.y * abs(v);
    let ea = vec2<f32>(dot(ha, abs(u)), dot(ha, abs(v)));
    let tb = vec2<f32>(dot(t, u), dot(t, v));
    let meet = all(abs(t) <= ha + eb) && all(abs(tb) <= hb + ea);
    var d = 1e30;
    for (var i = 0u; i < 4u; i++) {
        let sx = select(-1.0, 1.0, i == 0u || i == 3u);
        let sy = select(-1.0, 1.0, i < 2u);
        d = min(d, dist2_point_aabb(t + sx * hb.x * u + sy * hb.y * v, ha));
        let p = vec2<f32>(sx * ha.x, sy * ha.y) - t;
        d = min(d, dist2_point_aabb(vec2<f32>(dot(p, u), dot(p, v)), hb));
    }
    return select(d, 0.0, meet);
}

fn orient(a: vec2<f32>, b: vec2<f32>, c: vec2<f32>) -> f32 {
    return (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
}

// Whether segment p-r crosses boundary segment a-b (half-open at a-b's end points so a
// crossing through a shared vertex counts once).
fn crosses(p: vec2<f32>, r: vec2<f32>, a: vec2<f32>, b: vec2<f32>) -> bool {
    let sa = orient(p, r, a) > 0.0;
    let sb = orient(p, r, b) > 0.0;
    let op = orient(a, b, p);
    let or = orient(a, b, r);
    return sa != sb && (op > 0.0) != (or > 0.0);
}

// Clearance of the footprint with its rear axle at (x, y, heading), scene `k`, label step `step`.
fn clearance_of(k: u32, step: u32, x: f32, y: f32, heading: f32) -> f32 {
    let scene = scenes[k];
    let cap = params.cap;
    let cs = vec2<f32>(cos(heading), sin(heading));
    let c = vec2<f32>(x, y) + params.center_offset * cs;
    let h = vec2<f32>(params.half_length, params.half_width);
    if (scene.has_region == 0u) {
        return 0.0;
    }
    // Outside the grid is outside the drivable region's bounds.
    let g = (c - scene.origin) / scene.cell_size;
    if (g.x < 0.0 || g.y < 0.0 || g.x >= f32(scene.nx) || g.y >= f32(scene.ny)) {
        return 0.0;
    }
    let gx = u32(g.x);
    let gy = u32(g.y);
    let cell = cells[scene.cell_base + gy * scene.nx + gx];
    var inside = (cell.w & 1u) == 1u;
    let ref_point = scene.origin + scene.cell_size * (vec2<f32>(f32(gx), f32(gy)) + REF_OFFSETS[(cell.w >> 1u) & 7u]);

    var d2 = cap * cap;
    // Segments touching the cell: distance and the crossing parity.
    for (var i = cell.x; i < cell.x + cell.y; i++) {
        let s = entries[i];
        if (crosses(c, ref_point, s.xy, s.zw)) {
            inside = !inside;
        }
        d2 = min(d2, dist2_aabb_segment(to_local(s.xy, c, cs), to_local(s.zw, c, cs), h));
    }
    // The rest of the list: distance only.
    for (var i = cell.x + cell.y; i < cell.x + cell.z; i++) {
        let s = entries[i];
        d2 = min(d2, dist2_aabb_segment(to_local(s.xy, c, cs), to_local(s.zw, c, cs), h));
    }

    // This step's boxes in reach of the cell.
    let table = cell.w >> 4u;
    let first = table + BOX_TABLE_HEADER;
    for (var j = first + box_tables[table + step]; j < first + box_tables[table + step + 1u]; j++) {
        // Each box is two vec4s: (centre x, centre y, 0, 0) and
        // (cos heading, sin heading, half length, half width).
        let bi = box_tables[j];
        let centre = boxes[2u * bi];
        let frame = boxes[2u * bi + 1u];
        d2 = min(d2, dist2_obb_obb(c, cs, h, centre.xy, frame.xy, frame.zw));
    }
    if (!inside) {
        return 0.0;
    }
    return min(sqrt(d2), cap);
}

fn thread_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

// One thread per listed query.
@compute @workgroup_size(WG)
fn clearance(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let qi = thread_index(gid, nwg);
    if (qi >= params.num_queries) {
        return;
    }
    let q = queries[qi];
    clearance_out[qi] = clearance_of(q.scene_step >> 4u, q.scene_step & 15u, q.x, q.y, q.heading);
}

// One thread per pixel of a field image: image i is (scene, step) = images[i], pixel p of a
// resolution x resolution grid over the window; heading from `pixel_headings` (one image's worth
// per scene) or the ego heading 0.
@compute @workgroup_size(WG)
fn field(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ti = thread_index(gid, nwg);
    let per_image = params.resolution * params.resolution;
    if (ti >= params.num_queries) {
        return;
    }
    let image = ti / per_image;
    let p = ti % per_image;
    let row = p / params.resolution;
    let col = p % params.resolution;
    let info = queries[image];
    // Row 0 is the top of the image: +y is left of the ego, drawn up.
    let x = params.window_x0 + (f32(col) + 0.5) * params.pixel_size;
    let y = params.window_y0 + (f32(params.resolution - 1u - row) + 0.5) * params.pixel_size;
    var heading = 0.0;
    if (params.lane_heading != 0u) {
        heading = pixel_headings[(info.scene_step >> 4u) * per_image + p];
    }
    clearance_out[ti] = clearance_of(info.scene_step >> 4u, info.scene_step & 15u, x, y, heading);
}
