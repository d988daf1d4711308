//! Every WGSL source validates in naga (no adapter needed), and every uniform struct's Rust
//! twin has the WGSL layout's size.

use feasibleflow::gpu::shaders;

#[test]
fn every_shader_validates_in_naga() {
    assert!(!shaders::ALL.is_empty());
    for (name, src) in shaders::ALL {
        if let Err(e) = shaders::validate(name, src) {
            panic!("{e}");
        }
    }
}

/// Size in bytes of the WGSL struct `name` in `source`.
fn wgsl_struct_size(source: &str, name: &str) -> u32 {
    let module = shaders::validate("inline", source).expect("valid");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    let (handle, _) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no struct {name}"));
    layouter[handle].size
}

#[test]
fn uniform_and_storage_twins_match_wgsl_sizes() {
    use feasibleflow::feasibility::{gpu, grid};
    let src = shaders::CLEARANCE;
    assert_eq!(wgsl_struct_size(src, "Params") as usize, size_of::<gpu::Params>());
    assert_eq!(wgsl_struct_size(src, "Query") as usize, size_of::<gpu::GpuQuery>());
    assert_eq!(wgsl_struct_size(src, "SceneHeader") as usize, size_of::<grid::SceneHeader>());
    // Boxes are pairs of vec4<f32> in the shader.
    assert_eq!(size_of::<grid::GpuBox>(), 2 * 16);
}
