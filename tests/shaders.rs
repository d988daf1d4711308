//! Every WGSL source validates in naga (no adapter needed), and every uniform struct's Rust
//! twin has the WGSL layout's size.

use feasibleflow::gpu::shaders;

#[test]
fn every_shader_validates_in_naga() {
    assert!(!shaders::ALL.is_empty());
    let nn_shaders = feasibleflow::nn::shaders().map(|s| (s.file, s.source));
    for (name, src) in shaders::ALL.iter().copied().chain(nn_shaders) {
        if let Err(e) = shaders::validate(name, src) {
            panic!("{e}");
        }
    }
}

/// Every engine shader is listed by its op family with the uniform it declares, and that
/// uniform has its Rust twin's size; every file under shaders/nn/ with an entry point is listed
/// (the others are fragments prepended to listed ones), so an op's shader cannot go unchecked.
#[test]
fn every_nn_shader_is_listed_with_its_uniform_twin() {
    let mut listed = Vec::new();
    for s in feasibleflow::nn::shaders() {
        let module = shaders::validate(s.file, s.source).unwrap_or_else(|e| panic!("{e}"));
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let (h, _) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(s.uniform))
            .unwrap_or_else(|| panic!("{}: no struct {}", s.file, s.uniform));
        assert_eq!(layouter[h].size as usize, s.uniform_size, "{}: {} WGSL and Rust sizes", s.file, s.uniform);
        listed.push(s.file.to_owned());
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/nn");
    let mut entry_points = 0;
    for f in std::fs::read_dir(&dir).expect("shaders/nn") {
        let path = f.expect("a directory entry").path();
        let src = std::fs::read_to_string(&path).expect("a WGSL file");
        if src.contains("@compute") {
            let name = format!("nn/{}", path.file_name().unwrap().to_string_lossy());
            assert!(listed.contains(&name), "{name} has an entry point but no op family lists it");
            entry_points += 1;
        }
    }
    assert_eq!(entry_points, listed.len(), "every listed shader is a file of shaders/nn/");
}

/// The generated register-blocked linear kernels of every variant validate too (subgroup
/// operations allowed: the subgroup variant uses them).
#[test]
fn every_generated_linear_kernel_validates_in_naga() {
    use feasibleflow::nn::ops::linear::{LinearConfig, LinearDims, LinearKernels, MatmulDims};
    for kernels in [LinearKernels::Blocked, LinearKernels::Subgroup] {
        let sources = LinearConfig::new(kernels).generated_sources();
        assert!(sources.len() >= 3);
        for (name, src) in sources {
            let module = shaders::validate_with(&name, &src, kernels == LinearKernels::Subgroup)
                .unwrap_or_else(|e| panic!("{e}"));
            // Their uniforms are the Pod twins of linear.rs.
            let mut layouter = naga::proc::Layouter::default();
            layouter.update(module.to_ctx()).expect("layout");
            let uniform = if name.contains("forward") {
                ("LinearDims", size_of::<LinearDims>())
            } else {
                ("MatmulDims", size_of::<MatmulDims>())
            };
            let (h, _) =
                module.types.iter().find(|(_, t)| t.name.as_deref() == Some(uniform.0)).expect("the uniform struct");
            assert_eq!(layouter[h].size as usize, uniform.1, "{name}: {} WGSL and Rust sizes", uniform.0);
        }
    }
}

/// The linear backward's act_bias is built once per activation: every one validates.
#[test]
fn every_act_bias_kernel_validates_in_naga() {
    use feasibleflow::nn::Activation;
    use feasibleflow::nn::ops::linear::act_bias_source;
    for act in Activation::ALL {
        let src = act_bias_source(act);
        assert!(src.contains(&format!("const ACT: u32 = {}u;", act.code())), "{act:?}");
        shaders::validate(&format!("act_bias {act:?}"), &src).unwrap_or_else(|e| panic!("{e}"));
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

/// The constants the host packs by and the shader reads by are written twice (WGSL has no
/// includes): the reference-point offsets and the box-table header length must agree, or the
/// inside test starts from the wrong point.
#[test]
fn clearance_constants_match_the_host() {
    use feasibleflow::feasibility::grid;
    let src = shaders::CLEARANCE;
    let decl = src.find("REF_OFFSETS: array<vec2<f32>, 8> = array<vec2<f32>, 8>(").expect("REF_OFFSETS in the shader");
    let body = &src[decl..src[decl..].find(");").expect("end of REF_OFFSETS") + decl];
    let numbers: Vec<f64> = body
        .split("vec2<f32>(")
        .skip(1)
        .flat_map(|v| v.split(')').next().unwrap().split(',').map(|x| x.trim().parse::<f64>().expect("a number")))
        .collect();
    let host: Vec<f64> = grid::REF_OFFSETS.iter().flatten().copied().collect();
    assert_eq!(numbers, host, "REF_OFFSETS differ between grid.rs and clearance.wgsl");
    let header = format!("const BOX_TABLE_HEADER: u32 = {}u;", grid::BOX_TABLE_HEADER);
    assert!(src.contains(&header), "the shader should declare `{header}`");
}
