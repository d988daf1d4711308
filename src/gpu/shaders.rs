//! Every WGSL source of the crate, in one list, so one test can validate them all with naga.

/// (file name under `shaders/`, source).
pub const ALL: &[(&str, &str)] = &[("clearance.wgsl", CLEARANCE)];

pub const CLEARANCE: &str = include_str!("../../shaders/clearance.wgsl");

/// Parses and validates one WGSL source with naga; the error names the file and the line.
pub fn validate(name: &str, source: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
        .validate(&module)
        .map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    Ok(module)
}
