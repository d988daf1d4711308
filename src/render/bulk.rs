//! Renders a stream of scenes: the GPU evaluates the field of a batch of (scene, step) images
//! while a second thread draws and encodes the previous batch. Memory holds two batches.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use super::View;
use super::canvas::Canvas;
use super::field::{draw, lane_headings};
use crate::feasibility::gpu::ClearanceKernel;
use crate::feasibility::grid::PackedScenes;
use crate::feasibility::{INFLATION_RADII, SceneGeometry};
use crate::gpu::GpuContext;
use crate::scene::Sample;
use crate::util::AtomicFile;

/// Pixels (threads) per GPU batch: bounds memory at ~16 MB of clearances per batch.
pub const PIXELS_PER_BATCH: usize = 1 << 22;
/// Classes need clearance only up to the largest radius; a hair above keeps class 4 exact.
pub const RENDER_CAP: f32 = INFLATION_RADII[3] + 0.25;

#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub steps: Vec<u8>,
    pub view: View,
    pub lane_heading: bool,
    /// One image per scene with the steps side by side, instead of one per step.
    pub strip: bool,
    /// The directory written into (a staging `util::output::OutputDir` in the commands).
    pub out_dir: PathBuf,
    /// Set index of the first sample streamed (file names carry set indices).
    pub first_index: usize,
}

struct Batch {
    first_index: usize,
    samples: Vec<Sample>,
    clearance: Vec<f32>,
}

/// Label steps to draw (`render --steps`): `1-8`, `0,4,8` or `3`; a step given twice is an
/// error.
pub fn parse_steps(s: &str) -> Result<Vec<u8>, String> {
    let bad = || format!("--steps '{s}': expected a range like 1-8 or a list like 0,4,8 of steps in 0..8");
    let mut out = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim().parse::<u8>().map_err(|_| bad())?, b.trim().parse::<u8>().map_err(|_| bad())?),
            None => {
                let v = part.parse::<u8>().map_err(|_| bad())?;
                (v, v)
            }
        };
        if a > b || b > 8 {
            return Err(bad());
        }
        for step in a..=b {
            if out.contains(&step) {
                return Err(format!("--steps '{s}': step {step} is listed twice"));
            }
            out.push(step);
        }
    }
    Ok(out)
}

/// `<index:06>_<token>_<what>.png` in `dir`, the token reduced to `[A-Za-z0-9_-]`.
pub fn file_name(dir: &Path, index: usize, token: &str, what: &str) -> PathBuf {
    let safe: String =
        token.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    dir.join(format!("{index:06}_{safe}_{what}.png"))
}

/// Whether `name` is a file `render_set` writes (an image or the index), so that a directory
/// holding only such files is a previous run's output.
pub fn is_output_name(name: &str) -> bool {
    let digits = name.bytes().take_while(u8::is_ascii_digit).count();
    name == INDEX_FILE || (digits >= 6 && name[digits..].starts_with('_') && name.ends_with(".png"))
}

/// The table of the scenes a run rendered: `index,token`.
pub const INDEX_FILE: &str = "index.csv";

fn write_batch(b: &Batch, opts: &RenderOptions) -> std::io::Result<usize> {
    let per_image = (opts.view.window.resolution as usize).pow(2);
    let mut written = 0;
    for (k, sample) in b.samples.iter().enumerate() {
        let index = b.first_index + k;
        let images: Vec<Canvas> = opts
            .steps
            .iter()
            .enumerate()
            .map(|(j, &step)| {
                let at = (k * opts.steps.len() + j) * per_image;
                draw(sample, step as usize, &b.clearance[at..at + per_image], &opts.view)
            })
            .collect();
        if opts.strip {
            let res = opts.view.window.resolution as usize;
            let mut strip = Canvas::new(res * images.len(), res, [0, 0, 0]);
            for (j, img) in images.iter().enumerate() {
                strip.blit(img, j * res, 0);
            }
            strip.save_png(&file_name(&opts.out_dir, index, &sample.token, "strip"))?;
            written += 1;
        } else {
            for (img, step) in images.iter().zip(&opts.steps) {
                img.save_png(&file_name(&opts.out_dir, index, &sample.token, &format!("s{step}")))?;
                written += 1;
            }
        }
    }
    Ok(written)
}

/// What a run produced.
#[derive(Clone, Debug, Default)]
pub struct RenderStats {
    pub scenes: usize,
    pub images: usize,
}

/// Renders every sample of `samples` into `opts.out_dir`; `on_scene` is called after each
/// batch's scenes are queued (for progress).
pub fn render_set<E>(
    ctx: &GpuContext,
    kernel: &ClearanceKernel,
    samples: impl Iterator<Item = Result<Sample, E>>,
    opts: &RenderOptions,
    mut on_batch: impl FnMut(usize),
) -> Result<RenderStats, String>
where
    E: std::fmt::Display,
{
    let res = opts.view.window.resolution as usize;
    let per_scene = res * res * opts.steps.len();
    let scenes_per_batch = (PIXELS_PER_BATCH / per_scene.max(1)).max(1);
    let mut stats = RenderStats::default();
    let mut tokens: Vec<String> = Vec::new();
    std::thread::scope(|scope| -> Result<(), String> {
        let (tx, rx) = mpsc::sync_channel::<Batch>(1);
        let writer = scope.spawn(move || -> std::io::Result<usize> {
            let mut n = 0;
            for b in rx {
                n += write_batch(&b, opts)?;
            }
            Ok(n)
        });
        let mut pending: Vec<Sample> = Vec::new();
        let mut first_index = opts.first_index;
        // One packer for every batch: it keeps its memory between them.
        let mut packed = PackedScenes::default();
        let mut send = |pending: &mut Vec<Sample>, first_index: &mut usize| -> Result<(), String> {
            if pending.is_empty() {
                return Ok(());
            }
            packed.clear();
            let mut images = Vec::new();
            let mut headings = Vec::new();
            for s in pending.iter() {
                let k = packed.push(&SceneGeometry::new(s));
                images.extend(opts.steps.iter().map(|&st| (k, st)));
                if opts.lane_heading {
                    headings.extend(lane_headings(s, &opts.view));
                }
            }
            let clearance = kernel
                .fields(ctx, &packed, &images, opts.view.window, opts.lane_heading.then_some(&headings[..]), RENDER_CAP)
                .map_err(|e| e.to_string())?;
            let samples = std::mem::take(pending);
            let n = samples.len();
            tx.send(Batch { first_index: *first_index, samples, clearance })
                .map_err(|_| "image writer stopped".to_string())?;
            *first_index += n;
            on_batch(n);
            Ok(())
        };
        for s in samples {
            let s = s.map_err(|e| e.to_string())?;
            tokens.push(s.token.clone());
            pending.push(s);
            if pending.len() >= scenes_per_batch {
                send(&mut pending, &mut first_index)?;
            }
        }
        send(&mut pending, &mut first_index)?;
        drop(send);
        drop(tx);
        stats.images = writer.join().map_err(|_| "image writer panicked".to_string())?.map_err(|e| e.to_string())?;
        Ok(())
    })?;
    stats.scenes = tokens.len();
    write_index(&opts.out_dir, opts.first_index, &tokens)?;
    Ok(stats)
}

/// Writes `INDEX_FILE` into `dir`: the rendered scenes' set indices (from `first_index`) and
/// tokens.
pub fn write_index(dir: &Path, first_index: usize, tokens: &[String]) -> Result<(), String> {
    let mut index = AtomicFile::create(dir.join(INDEX_FILE)).map_err(|e| e.to_string())?;
    let mut write = || -> std::io::Result<()> {
        writeln!(index, "index,token")?;
        for (i, t) in tokens.iter().enumerate() {
            writeln!(index, "{},{t}", first_index + i)?;
        }
        Ok(())
    };
    write().map_err(|e| e.to_string())?;
    index.commit().map_err(|e| e.to_string())
}

/// The images of a render directory `dir`, by name in order, with their bytes.
fn images_of(dir: &Path) -> std::io::Result<Vec<(String, Vec<u8>)>> {
    let at = |e: std::io::Error| std::io::Error::other(format!("{}: {e}", dir.display()));
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(at)?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != INDEX_FILE && is_output_name(n))
        .collect();
    names.sort();
    names.into_iter().map(|n| std::fs::read(dir.join(&n)).map(|b| (n, b)).map_err(at)).collect()
}

/// Writes `shard`'s stamp (job `job`, the index's rows, the images beside it and the digest of
/// both: `util::shard::Stamp`) as the first line of the index in `dir`, for `merge`.
pub fn stamp_index(dir: &Path, shard: crate::util::shard::Shard, job: &str) -> std::io::Result<()> {
    use crate::util::shard::{Stamp, body_digest};
    let index = dir.join(INDEX_FILE);
    let body = std::fs::read(&index).map_err(|e| std::io::Error::other(format!("{}: {e}", index.display())))?;
    let images = images_of(dir)?;
    let stamp = Stamp {
        shard,
        job: job.to_owned(),
        rows: body.iter().filter(|&&b| b == b'\n').count().saturating_sub(1),
        images: Some(images.len()),
        digest: body_digest(&body, images.iter().map(|(n, b)| (n.as_str(), b.as_slice()))),
    };
    let stamped = [format!("{stamp}\n").into_bytes(), body].concat();
    crate::util::merge::write_whole(&index, &stamped)
}

/// What `merge_renders` joined.
#[derive(Clone, Copy, Debug)]
pub struct Merged {
    pub images: usize,
    pub scenes: usize,
}

/// Joins the render directories `inputs` (the shards of one job, in order: `util::shard`) into
/// `out`, replaced as a whole (`util::output::OutputDir`; `force`: even when it holds files that
/// are not a render's): the images copied, the indices concatenated.
pub fn merge_renders(inputs: &[&Path], out: &Path, force: bool) -> std::io::Result<Merged> {
    use crate::util::merge::{ShardTable, concat_tables, write_whole};
    let refuse = |msg: String| std::io::Error::other(msg);
    let mut images: Vec<(PathBuf, std::ffi::OsString)> = Vec::new();
    let mut last: Option<(u64, &Path)> = None;
    let mut indexes = Vec::new();
    for dir in inputs {
        let at = |e: std::io::Error| refuse(format!("{}: {e}", dir.display()));
        for e in std::fs::read_dir(dir).map_err(at)? {
            let e = e.map_err(at)?;
            let name = e.file_name();
            let text = name.to_string_lossy();
            if !is_output_name(&text) || !e.path().is_file() {
                return Err(refuse(format!(
                    "{}: '{text}' is not a render output file; merge the directories `render` wrote",
                    dir.display()
                )));
            }
            if text != INDEX_FILE {
                images.push((e.path(), name));
            }
        }
        let index = dir.join(INDEX_FILE);
        if !index.is_file() {
            return Err(refuse(format!("{}: no {INDEX_FILE}: not a render output", dir.display())));
        }
        let table = ShardTable::read(&index)?;
        if table.stamp.is_some() {
            let own = images_of(dir)?;
            table.check_body(&index, own.iter().map(|(n, b)| (n.as_str(), b.as_slice())), Some(own.len()))?;
        }
        // Set indices must grow from one input to the next, as the shards' slices do.
        for (k, row) in table.rows.lines().enumerate() {
            let i: u64 = row.split(',').next().and_then(|v| v.parse().ok()).ok_or_else(|| {
                refuse(format!("{}:{}: expected 'index,token', found '{row}'", index.display(), k + 2))
            })?;
            if let Some((prev, prev_dir)) = last.filter(|(p, _)| *p >= i) {
                return Err(refuse(format!(
                    "{}: scene {i} comes after scene {prev} of {}; give the shards in order, 0/N first",
                    dir.display(),
                    prev_dir.display()
                )));
            }
            last = Some((i, dir));
        }
        indexes.push(index);
    }
    let index_refs: Vec<&Path> = indexes.iter().map(PathBuf::as_path).collect();
    let (merged, scenes) = concat_tables(&index_refs, false)?;
    let staged = crate::util::output::OutputDir::create(out, inputs, force, is_output_name)?;
    for (path, name) in &images {
        let to = staged.path().join(name);
        if to.exists() {
            return Err(refuse(format!("{}: {} is in two inputs", path.display(), name.to_string_lossy())));
        }
        std::fs::copy(path, &to)
            .map_err(|e| refuse(format!("cannot copy {} to {}: {e}", path.display(), to.display())))?;
    }
    write_whole(&staged.path().join(INDEX_FILE), merged.as_bytes())?;
    staged.commit()?;
    Ok(Merged { images: images.len(), scenes })
}

/// `bench render`'s figures: the exact fields of plan steps 1..8 of `samples` drawn in `view`
/// into `dir`, with images per second and the process's peak memory, as one JSON line.
pub fn bench<E: std::fmt::Display>(
    ctx: &GpuContext,
    samples: impl Iterator<Item = Result<Sample, E>>,
    view: View,
    dir: &Path,
) -> Result<serde_json::Value, String> {
    let kernel = ClearanceKernel::new(ctx);
    let opts = RenderOptions {
        steps: (1..=8).collect(),
        view,
        lane_heading: false,
        strip: false,
        out_dir: dir.to_path_buf(),
        first_index: 0,
    };
    let t = std::time::Instant::now();
    let stats = render_set(ctx, &kernel, samples, &opts, |_| {})?;
    let secs = t.elapsed().as_secs_f64();
    Ok(serde_json::json!({
        "bench": "render",
        "adapter": ctx.adapter.name,
        "scenes": stats.scenes,
        "images": stats.images,
        "resolution": view.window.resolution,
        "seconds": secs,
        "images_per_s": stats.images as f64 / secs,
        "peak_rss_mib": crate::util::process::peak_rss_mib(),
    }))
}
