//! safetensors checkpoints: every named parameter, its AdamW moments (`adam.m.NAME`,
//! `adam.v.NAME`) and the step in the metadata. Written through util::AtomicFile; loading
//! checks every name and shape.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::{NnError, ParamStore};
use crate::gpu::GpuContext;
use crate::util::AtomicFile;

fn err(path: &Path, msg: impl Into<String>) -> NnError {
    NnError::Checkpoint { path: path.display().to_string(), msg: msg.into() }
}

/// Writes parameters, moments and `step` (plus `extra` metadata) to `path` atomically.
pub fn save(
    ctx: &GpuContext,
    store: &ParamStore,
    step: u64,
    extra: &[(&str, String)],
    path: &Path,
) -> Result<(), NnError> {
    let p = store.params.read(ctx)?;
    let m = store.m.read(ctx)?;
    let v = store.v.read(ctx)?;
    let mut bytes: Vec<(String, Vec<u8>, Vec<usize>)> = Vec::new();
    for s in &store.specs {
        let r = s.id.offset..s.id.offset + s.id.len;
        for (prefix, data) in [("", &p), ("adam.m.", &m), ("adam.v.", &v)] {
            bytes.push((
                format!("{prefix}{}", s.name),
                bytemuck::cast_slice(&data[r.clone()]).to_vec(),
                s.shape.clone(),
            ));
        }
    }
    let views = bytes
        .iter()
        .map(|(n, b, shape)| {
            Ok((n.clone(), TensorView::new(Dtype::F32, shape.clone(), b).map_err(|e| err(path, e.to_string()))?))
        })
        .collect::<Result<Vec<_>, NnError>>()?;
    let mut meta: HashMap<String, String> = extra.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    meta.insert("step".into(), step.to_string());
    let data = safetensors::serialize(views, Some(meta)).map_err(|e| err(path, e.to_string()))?;
    let mut f = AtomicFile::create(path).map_err(|e| err(path, e.to_string()))?;
    f.write_all(&data).map_err(|e| err(path, e.to_string()))?;
    f.commit().map_err(|e| err(path, e.to_string()))
}

/// Loads a checkpoint into `store` (same names and shapes required); returns the step and the
/// metadata.
pub fn load(ctx: &GpuContext, store: &ParamStore, path: &Path) -> Result<(u64, HashMap<String, String>), NnError> {
    let data = std::fs::read(path).map_err(|e| err(path, e.to_string()))?;
    let (_, meta) = SafeTensors::read_metadata(&data).map_err(|e| err(path, format!("not a safetensors file: {e}")))?;
    let st = SafeTensors::deserialize(&data).map_err(|e| err(path, format!("not a safetensors file: {e}")))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let step = meta.get("step").and_then(|s| s.parse::<u64>().ok()).ok_or_else(|| err(path, "metadata has no step"))?;
    let n = store.len();
    let mut bufs = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    let expected = 3 * store.specs.len();
    if st.len() != expected {
        return Err(err(path, format!("{} tensors, expected {expected}", st.len())));
    }
    for s in &store.specs {
        for (k, prefix) in ["", "adam.m.", "adam.v."].iter().enumerate() {
            let name = format!("{prefix}{}", s.name);
            let t = st.tensor(&name).map_err(|_| err(path, format!("missing tensor {name}")))?;
            if t.dtype() != Dtype::F32 || t.shape() != s.shape.as_slice() {
                return Err(err(
                    path,
                    format!("tensor {name} is {:?} {:?}, expected F32 {:?}", t.dtype(), t.shape(), s.shape),
                ));
            }
            let vals: &[u8] = t.data();
            let dst = &mut bufs[k][s.id.offset..s.id.offset + s.id.len];
            for (d, c) in dst.iter_mut().zip(vals.chunks_exact(4)) {
                *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            }
        }
    }
    store.params.write(ctx, &bufs[0])?;
    store.m.write(ctx, &bufs[1])?;
    store.v.write(ctx, &bufs[2])?;
    Ok((step, meta))
}
