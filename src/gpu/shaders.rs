//! The WGSL sources outside the network engine, in one list, and naga validation for every
//! source (the engine's own are listed by its op families: nn::shaders).

/// (file name under `shaders/`, source).
pub const ALL: &[(&str, &str)] = &[("clearance.wgsl", CLEARANCE)];

pub const CLEARANCE: &str = include_str!("../../shaders/clearance.wgsl");

/// Parses and validates one WGSL source with naga; the error names the file and the line.
pub fn validate(name: &str, source: &str) -> Result<naga::Module, String> {
    validate_with(name, source, false)
}

/// As [`validate`], allowing compute-stage subgroup operations when `subgroups` (the kernels
/// generated for adapters that have them).
pub fn validate_with(name: &str, source: &str, subgroups: bool) -> Result<naga::Module, String> {
    use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags, Validator};
    let module = naga::front::wgsl::parse_str(source).map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    let mut v = if subgroups {
        let mut v = Validator::new(ValidationFlags::all(), Capabilities::SUBGROUP);
        v.subgroup_stages(ShaderStages::COMPUTE).subgroup_operations(SubgroupOperationSet::all());
        v
    } else {
        Validator::new(ValidationFlags::all(), Capabilities::empty())
    };
    v.validate(&module).map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    Ok(module)
}
