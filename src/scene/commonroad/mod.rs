//! CommonRoad scenarios (XML 2018a, 2018b, 2020a) as scene sets: parse a file into a
//! version-neutral document, convert its lanelets into lanes and a welded drivable region,
//! resample its obstacles to 10 Hz, and cut one sample per recorded vehicle and start time.
//! Conventions and decisions: `docs/COMMONROAD.md`.

pub mod consistency;
pub mod document;
pub mod drivable;
pub mod extract;
pub mod lanes;
pub mod parse;
pub mod quality;
pub mod track;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use document::Document;
pub use extract::{Options, Summary};
pub use parse::{ParseError, parse, parse_with};

use crate::scene::sample::Sample;

/// What importing one file gave: its summary, the parser's warnings and the consistency checks.
#[derive(Clone, Debug, Default)]
pub struct FileImport {
    pub summary: Summary,
    pub warnings: Vec<String>,
    pub checks: Vec<consistency::Outcome>,
}

/// One line naming the file and what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ImportError(pub String);

/// Reads, parses, checks (`consistency`) and cuts one file, handing every sample to `emit`.
/// A file that fails a check is refused unless `opts.lenient`, which marks its samples with the
/// checks that failed. Errors are one line that starts with the file's path, and its line where
/// the error has one (`FILE:LINE: <tag>: ...`).
pub fn import_file<E: std::fmt::Display>(
    path: &Path,
    opts: &Options,
    mut emit: impl FnMut(Sample) -> Result<(), E>,
) -> Result<FileImport, ImportError> {
    let at = |e: &dyn std::fmt::Display| ImportError(format!("{}: {e}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| at(&e))?;
    let doc = parse_with(&text, opts.time_step).map_err(|e| match e.line {
        0 => at(&e.msg),
        line => ImportError(format!("{}:{line}: {}", path.display(), e.msg)),
    })?;
    let measured = consistency::measure(&doc);
    let map = lanes::LaneMap::new(&doc);
    let cut = extract::Cut::new(&doc, opts);
    // The samples first: the drivable check measures them, as the summary does.
    let mut samples = Vec::new();
    let summary = cut.emit(&doc, &map, |s| {
        samples.push(s);
        Ok::<(), std::convert::Infallible>(())
    });
    let Ok(summary) = summary;
    let mut q = quality::Quality::default();
    for s in &samples {
        q.add(&quality::check(s));
    }
    let checks = vec![
        consistency::speed(&measured, doc.time_step, doc.times_in_steps),
        consistency::heading(&measured),
        consistency::drivable(q.off_drivable, q.poses),
        consistency::states(&doc),
    ];
    let failed: Vec<(&'static str, &String)> = checks
        .iter()
        .filter_map(|o| match &o.result {
            Some(Err(why)) => Some((o.check.name(), why)),
            _ => None,
        })
        .collect();
    if !failed.is_empty() && !opts.lenient {
        let why: Vec<String> = failed.iter().map(|(name, why)| format!("{name} check: {why}")).collect();
        return Err(at(&format!("{}; --lenient imports it anyway, its samples marked", why.join("; "))));
    }
    let marks: Vec<String> = failed.iter().map(|(name, _)| name.to_string()).collect();
    for mut s in samples {
        if let Some(src) = s.source.as_mut() {
            src.failed_checks.clone_from(&marks);
        }
        emit(s).map_err(|e| at(&e))?;
    }
    Ok(FileImport { summary, warnings: doc.warnings, checks })
}

impl FileImport {
    /// The import's one-line report of file `name`, with the expert poses' quality `q`.
    pub fn report(&self, name: &str, q: &quality::Quality) -> String {
        use crate::util::count;
        let pct = |n, of| format!("{:.1}%", 100.0 * quality::Quality::share(n, of));
        let s = &self.summary;
        let skipped: Vec<String> = s.skipped.iter().map(|(why, n)| format!("{n} {why}")).collect();
        format!(
            "{name}: {} from {}; skipped: {}; no route: {}; expert poses off drivable {}, overlapping an agent {}; checks: {}{}",
            count(s.samples, "sample", "samples"),
            count(s.egos, "vehicle", "vehicles"),
            if skipped.is_empty() { "none".to_owned() } else { skipped.join(", ") },
            s.no_route,
            pct(q.off_drivable, q.poses),
            pct(q.overlaps_agent, q.poses),
            consistency::summary(&self.checks),
            match self.warnings.first() {
                Some(first) => format!("; {} warnings, first: {first}", self.warnings.len()),
                None => String::new(),
            },
        )
    }
}

/// The note `import` gives when `scenario_files` met `repeats` paths already listed.
pub fn repeats_note(repeats: usize) -> Option<String> {
    (repeats > 0).then(|| {
        format!(
            "note: {} led to a file or folder already listed (a repeat, a link or a link loop, a file in a folder also given); each file is imported once",
            crate::util::count(repeats, "path", "paths")
        )
    })
}

/// The scenario files of `paths`: files as given, folders searched recursively for `.xml`
/// (sorted), in the order listed; each real file once (a link, a repeat or a file inside a folder
/// also given is not read twice) and each real folder once (a link loop ends); how many paths
/// led to a file or folder already listed.
pub fn scenario_files(paths: &[PathBuf]) -> Result<(Vec<PathBuf>, usize), ImportError> {
    use std::collections::BTreeSet;
    struct Walk {
        out: Vec<PathBuf>,
        files: BTreeSet<PathBuf>,
        dirs: BTreeSet<PathBuf>,
        repeats: usize,
    }
    fn collect(path: &Path, w: &mut Walk) -> Result<(), ImportError> {
        let real = std::fs::canonicalize(path);
        let meta = std::fs::metadata(path);
        match (&real, &meta) {
            (Ok(real), Ok(m)) if m.is_dir() => {
                if !w.dirs.insert(real.clone()) {
                    w.repeats += 1;
                    return Ok(());
                }
                let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
                    .map_err(|e| ImportError(format!("{}: {e}", path.display())))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .collect();
                entries.sort();
                for e in entries {
                    if e.is_dir() || e.extension().is_some_and(|x| x.eq_ignore_ascii_case("xml")) {
                        collect(&e, w)?;
                    }
                }
                Ok(())
            }
            (Ok(real), Ok(m)) if m.is_file() => {
                if w.files.insert(real.clone()) {
                    w.out.push(path.to_path_buf());
                } else {
                    w.repeats += 1;
                }
                Ok(())
            }
            (_, Ok(_)) => Err(ImportError(format!(
                "{}: not a regular file or folder (a device, FIFO or socket); give CommonRoad XML files or folders of them",
                path.display()
            ))),
            (_, Err(e)) if e.kind() == std::io::ErrorKind::NotFound => {
                Err(ImportError(format!("{}: no such file or folder", path.display())))
            }
            (_, Err(e)) => Err(ImportError(format!("{}: {e}", path.display()))),
        }
    }
    let mut w = Walk { out: Vec::new(), files: BTreeSet::new(), dirs: BTreeSet::new(), repeats: 0 };
    for p in paths {
        collect(p, &mut w)?;
    }
    Ok((w.out, w.repeats))
}

/// An imported set's metadata: the importer, its options and the number of files.
pub fn set_metadata(opts: &Options, files: usize) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::from([
        ("generator".to_owned(), "commonroad-import".to_owned()),
        ("history_s".to_owned(), opts.history.to_string()),
        ("stride_s".to_owned(), opts.stride.to_string()),
        ("files".to_owned(), files.to_string()),
    ]);
    if let Some(t) = opts.time_step {
        meta.insert("time_step_s".to_owned(), t.to_string());
    }
    if opts.lenient {
        meta.insert("lenient".to_owned(), "true".to_owned());
    }
    meta
}
