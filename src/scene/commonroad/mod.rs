//! CommonRoad scenarios (XML 2018a, 2018b, 2020a) as scene sets: parse a file into a
//! version-neutral document, convert its lanelets into lanes and a welded drivable region,
//! resample its obstacles to 10 Hz, and cut one sample per recorded vehicle and start time.
//! Conventions and decisions: `docs/COMMONROAD.md`.

pub mod document;
pub mod drivable;
pub mod extract;
pub mod lanes;
pub mod parse;
pub mod quality;
pub mod track;

use std::path::Path;

pub use document::Document;
pub use extract::{Options, Summary};
pub use parse::{ParseError, parse};

use crate::scene::model::Sample;

/// What importing one file gave: its summary and the parser's warnings.
#[derive(Clone, Debug, Default)]
pub struct FileImport {
    pub summary: Summary,
    pub warnings: Vec<String>,
}

/// One line naming the file and what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ImportError(pub String);

/// Reads, parses and cuts one file, handing every sample to `emit`. Errors are one line that
/// starts with the file's path.
pub fn import_file<E: std::fmt::Display>(
    path: &Path,
    opts: &Options,
    emit: impl FnMut(Sample) -> Result<(), E>,
) -> Result<FileImport, ImportError> {
    let at = |e: &dyn std::fmt::Display| ImportError(format!("{}: {e}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| at(&e))?;
    let doc = parse(&text).map_err(|e| at(&e))?;
    let map = lanes::LaneMap::new(&doc);
    let summary = extract::extract(&doc, &map, opts, emit).map_err(|e| at(&e))?;
    Ok(FileImport { summary, warnings: doc.warnings })
}
