//! safetensors checkpoints, written atomically (util::AtomicFile).
//!
//! Names follow PyTorch: every parameter under its own name (`enc.0.weight`, `enc.0.bias`,
//! `enc.1.norm.weight`), linear weights as [out, in] like `torch.nn.Linear`, f32. A full
//! checkpoint adds the EMA copy (`ema.NAME`), the AdamW moments (`adam.m.NAME`, `adam.v.NAME`),
//! non-parameter tensors the caller stores (`extra.NAME`, e.g. a mixture's means) and string
//! metadata (`step` always). A weights-only file holds the plain names alone (from the live or
//! the EMA weights) and loads into a store without optimizer state; any file with the plain
//! names, a full checkpoint or one written by PyTorch's `safetensors.torch.save_file`, loads
//! that way.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::{NnError, ParamSpec, ParamStore};
use crate::gpu::GpuContext;
use crate::util::AtomicFile;

pub const EMA_PREFIX: &str = "ema.";
pub const ADAM_M_PREFIX: &str = "adam.m.";
pub const ADAM_V_PREFIX: &str = "adam.v.";
pub const EXTRA_PREFIX: &str = "extra.";

fn err(path: &Path, msg: impl Into<String>) -> NnError {
    NnError::Checkpoint { path: path.display().to_string(), msg: msg.into() }
}

/// A non-parameter tensor stored beside the parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtraTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// What a load returns besides the parameters.
#[derive(Clone, Debug, Default)]
pub struct Loaded {
    pub step: u64,
    pub meta: HashMap<String, String>,
    pub extras: Vec<ExtraTensor>,
    /// Whether the file held an EMA copy (else the store's EMA, if any, restarts from the weights).
    pub had_ema: bool,
}

/// Which weights a weights-only file is written from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    Live,
    Ema,
}

/// Device layout -> file layout for one parameter (linear weights transposed).
fn export(spec: &ParamSpec, flat: &[f32]) -> Vec<u8> {
    let v = &flat[spec.id.offset..spec.id.offset + spec.id.len];
    let out: Vec<f32> = if spec.linear_weight {
        let (i, o) = (spec.shape[0], spec.shape[1]);
        (0..o * i).map(|k| v[(k % i) * o + k / i]).collect()
    } else {
        v.to_vec()
    };
    bytemuck::cast_slice(&out).to_vec()
}

/// File layout -> device layout into `flat`.
fn import(spec: &ParamSpec, bytes: &[u8], flat: &mut [f32]) {
    let vals: Vec<f32> = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let dst = &mut flat[spec.id.offset..spec.id.offset + spec.id.len];
    if spec.linear_weight {
        let (i, o) = (spec.shape[0], spec.shape[1]);
        for (k, v) in vals.iter().enumerate() {
            // file [o, i] row k / i, column k % i  ->  device [i, o]
            dst[(k % i) * o + k / i] = *v;
        }
    } else {
        dst.copy_from_slice(&vals);
    }
}

fn write_file(
    path: &Path,
    named: Vec<(String, Vec<u8>, Vec<usize>)>,
    meta: HashMap<String, String>,
) -> Result<(), NnError> {
    let views = named
        .iter()
        .map(|(n, b, shape)| {
            Ok((n.clone(), TensorView::new(Dtype::F32, shape.clone(), b).map_err(|e| err(path, e.to_string()))?))
        })
        .collect::<Result<Vec<_>, NnError>>()?;
    let data = safetensors::serialize(views, Some(meta)).map_err(|e| err(path, e.to_string()))?;
    let data = canonical(&data).map_err(|e| err(path, e))?;
    let mut f = AtomicFile::create(path).map_err(|e| err(path, e.to_string()))?;
    f.write_all(&data).map_err(|e| err(path, e.to_string()))?;
    f.commit().map_err(|e| err(path, e.to_string()))
}

/// The same file with its JSON header's keys sorted (safetensors writes the metadata map in
/// hash order, which differs from run to run): equal contents give equal bytes.
fn canonical(bytes: &[u8]) -> Result<Vec<u8>, String> {
    use std::collections::BTreeMap;
    let n = u64::from_le_bytes(bytes[..8].try_into().map_err(|_| "short file")?) as usize;
    let header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| e.to_string())?;
    let sorted: BTreeMap<String, serde_json::Value> = header
        .into_iter()
        .map(|(k, v)| match v {
            serde_json::Value::Object(o) => {
                let inner: BTreeMap<String, serde_json::Value> = o.into_iter().collect();
                (k, serde_json::to_value(inner).expect("a map serialises"))
            }
            v => (k, v),
        })
        .collect();
    let mut h = serde_json::to_vec(&sorted).map_err(|e| e.to_string())?;
    h.resize(h.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + h.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// The `format` metadata of a weights-only file (`save_weights`).
pub const WEIGHTS_FORMAT: &str = "feasibleflow-weights-1";

/// Writes a full checkpoint: parameters, EMA (when the store has one), AdamW moments, `extras`,
/// `step` and `meta`.
pub fn save(
    ctx: &GpuContext,
    store: &ParamStore,
    step: u64,
    meta: &[(&str, String)],
    extras: &[ExtraTensor],
    path: &Path,
) -> Result<(), NnError> {
    let p = store.params.read(ctx)?;
    let m = store.m.read(ctx)?;
    let v = store.v.read(ctx)?;
    let e = store.ema.as_ref().map(|t| t.read(ctx)).transpose()?;
    let mut named: Vec<(String, Vec<u8>, Vec<usize>)> = Vec::new();
    for s in &store.specs {
        let mut sources = vec![("", &p), (ADAM_M_PREFIX, &m), (ADAM_V_PREFIX, &v)];
        if let Some(e) = &e {
            sources.push((EMA_PREFIX, e));
        }
        for (prefix, data) in sources {
            named.push((format!("{prefix}{}", s.name), export(s, data), s.export_shape()));
        }
    }
    for x in extras {
        if x.data.len() != x.shape.iter().product::<usize>() {
            return Err(err(path, format!("extra tensor {} does not match its shape", x.name)));
        }
        named.push((format!("{EXTRA_PREFIX}{}", x.name), bytemuck::cast_slice(&x.data).to_vec(), x.shape.clone()));
    }
    let mut md: HashMap<String, String> = meta.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    md.insert("step".into(), step.to_string());
    md.insert("format".into(), "feasibleflow-checkpoint-1".into());
    write_file(path, named, md)
}

/// Writes the plain parameter names only (from the live or EMA weights), plus `meta`.
pub fn save_weights(
    ctx: &GpuContext,
    store: &ParamStore,
    source: Source,
    meta: &[(&str, String)],
    path: &Path,
) -> Result<(), NnError> {
    save_weights_with(ctx, store, source, meta, &[], path)
}

/// `save_weights` with `extras` beside the weights (a model's non-parameter tensors).
pub fn save_weights_with(
    ctx: &GpuContext,
    store: &ParamStore,
    source: Source,
    meta: &[(&str, String)],
    extras: &[ExtraTensor],
    path: &Path,
) -> Result<(), NnError> {
    let t = match source {
        Source::Live => &store.params,
        Source::Ema => store.ema.as_ref().ok_or_else(|| err(path, "the store has no EMA copy to export"))?,
    };
    let data = t.read(ctx)?;
    let mut named: Vec<(String, Vec<u8>, Vec<usize>)> =
        store.specs.iter().map(|s| (s.name.clone(), export(s, &data), s.export_shape())).collect();
    for x in extras {
        if x.data.len() != x.shape.iter().product::<usize>() {
            return Err(err(path, format!("extra tensor {} does not match its shape", x.name)));
        }
        named.push((format!("{EXTRA_PREFIX}{}", x.name), bytemuck::cast_slice(&x.data).to_vec(), x.shape.clone()));
    }
    let mut md: HashMap<String, String> = meta.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    md.insert("format".into(), WEIGHTS_FORMAT.into());
    write_file(path, named, md)
}

/// The parsed file: tensors by name and the metadata.
struct File {
    bytes: Vec<u8>,
    meta: HashMap<String, String>,
}

fn read_file(path: &Path) -> Result<File, NnError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, e.to_string()))?;
    if bytes.is_empty() {
        return Err(err(path, "empty file (not a safetensors checkpoint)"));
    }
    let (_, meta) =
        SafeTensors::read_metadata(&bytes).map_err(|e| err(path, format!("not a safetensors file: {e}")))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    SafeTensors::deserialize(&bytes).map_err(|e| err(path, format!("not a safetensors file: {e}")))?;
    Ok(File { bytes, meta })
}

/// Reads tensor `name` of `st` into `flat` at `spec` (file shape checked).
fn take(path: &Path, st: &SafeTensors, name: &str, spec: &ParamSpec, flat: &mut [f32]) -> Result<(), NnError> {
    let t = st.tensor(name).map_err(|_| err(path, format!("missing tensor {name}")))?;
    let want = spec.export_shape();
    if t.dtype() != Dtype::F32 || t.shape() != want.as_slice() {
        return Err(err(path, format!("tensor {name} is {:?} {:?}, expected F32 {:?}", t.dtype(), t.shape(), want)));
    }
    finite(path, name, t.data())?;
    import(spec, t.data(), flat);
    Ok(())
}

/// Refuses a tensor holding a NaN or an infinity (a corrupt file would plan NaN), naming it.
fn finite(path: &Path, name: &str, data: &[u8]) -> Result<(), NnError> {
    let bad = data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .enumerate()
        .find(|(_, v)| !v.is_finite());
    match bad {
        Some((k, v)) => {
            Err(err(path, format!("tensor {name}: element {k} is {v}, not finite; the checkpoint is corrupt")))
        }
        None => Ok(()),
    }
}

fn known(name: &str, store: &ParamStore) -> bool {
    let plain = [EMA_PREFIX, ADAM_M_PREFIX, ADAM_V_PREFIX].iter().fold(name, |n, p| n.strip_prefix(p).unwrap_or(n));
    name.starts_with(EXTRA_PREFIX) || store.find(plain).is_some()
}

/// Loads a full checkpoint into `store`: parameters and moments (every name and shape checked),
/// the EMA copy when the file has one (else a store with an EMA restarts it from the loaded
/// weights), extras and metadata. The returned step is the update count to resume from.
pub fn load(ctx: &GpuContext, store: &mut ParamStore, path: &Path) -> Result<Loaded, NnError> {
    let f = read_file(path)?;
    let st = SafeTensors::deserialize(&f.bytes).map_err(|e| err(path, e.to_string()))?;
    let step =
        f.meta.get("step").and_then(|s| s.parse::<u64>().ok()).ok_or_else(|| err(path, "metadata has no step"))?;
    let n = store.len();
    let mut bufs = [vec![0f32; n], vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    let had_ema = store.specs.first().is_some_and(|s| st.tensor(&format!("{EMA_PREFIX}{}", s.name)).is_ok());
    for s in &store.specs {
        take(path, &st, &s.name, s, &mut bufs[0])?;
        take(path, &st, &format!("{ADAM_M_PREFIX}{}", s.name), s, &mut bufs[1])?;
        take(path, &st, &format!("{ADAM_V_PREFIX}{}", s.name), s, &mut bufs[2])?;
        if had_ema {
            take(path, &st, &format!("{EMA_PREFIX}{}", s.name), s, &mut bufs[3])?;
        }
    }
    if let Some(bad) = st.names().into_iter().find(|n| !known(n, store)) {
        return Err(err(path, format!("tensor {bad} belongs to no parameter of this model")));
    }
    let extras = read_extras(path, &st)?;
    store.params.write(ctx, &bufs[0])?;
    store.m.write(ctx, &bufs[1])?;
    store.v.write(ctx, &bufs[2])?;
    if had_ema {
        if store.ema.is_none() {
            store.enable_ema(ctx);
        }
        store.ema.as_ref().expect("enabled").write(ctx, &bufs[3])?;
    } else if store.ema.is_some() {
        store.enable_ema(ctx);
    }
    Ok(Loaded { step, meta: f.meta, extras, had_ema })
}

/// Loads the plain parameter names of any checkpoint or weights file (other tensors ignored);
/// moments are zeroed and a store with an EMA restarts it from these weights.
pub fn load_weights(ctx: &GpuContext, store: &mut ParamStore, path: &Path) -> Result<Loaded, NnError> {
    let f = read_file(path)?;
    let st = SafeTensors::deserialize(&f.bytes).map_err(|e| err(path, e.to_string()))?;
    let mut flat = vec![0f32; store.len()];
    for s in &store.specs {
        take(path, &st, &s.name, s, &mut flat)?;
    }
    let extras = read_extras(path, &st)?;
    store.params.write(ctx, &flat)?;
    let zeros = vec![0f32; store.len()];
    store.m.write(ctx, &zeros)?;
    store.v.write(ctx, &zeros)?;
    if store.ema.is_some() {
        store.enable_ema(ctx);
    }
    let step = f.meta.get("step").and_then(|s| s.parse().ok()).unwrap_or(0);
    Ok(Loaded { step, meta: f.meta, extras, had_ema: false })
}

fn read_extras(path: &Path, st: &SafeTensors) -> Result<Vec<ExtraTensor>, NnError> {
    let mut out = Vec::new();
    let mut names: Vec<String> =
        st.names().into_iter().filter(|n| n.starts_with(EXTRA_PREFIX)).map(|n| n.to_string()).collect();
    names.sort();
    for n in names {
        let t = st.tensor(&n).map_err(|e| err(path, e.to_string()))?;
        if t.dtype() != Dtype::F32 {
            return Err(err(path, format!("tensor {n} is {:?}, expected F32", t.dtype())));
        }
        finite(path, &n, t.data())?;
        let data = t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        out.push(ExtraTensor { name: n[EXTRA_PREFIX.len()..].to_owned(), shape: t.shape().to_vec(), data });
    }
    Ok(out)
}

/// Reads only the metadata of a checkpoint (e.g. to check its config before building a model).
pub fn read_meta(path: &Path) -> Result<HashMap<String, String>, NnError> {
    Ok(read_file(path)?.meta)
}
