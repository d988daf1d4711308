//! Progress of long work on stderr: an indicatif bar on a terminal, and plain lines without one
//! (Slurm, CI, a pipe), so headless batch jobs still say how far they are.

/// A progress bar on stderr. Without a terminal (Slurm, CI, a pipe) the bar is hidden and a
/// plain line `progress: WHAT POS/LEN (P%), R/s, T s` goes out every `plain_interval()`
/// instead, from a thread that ends with the bar (work shorter than the interval prints none).
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = bar(len, what);
    if pb.is_hidden() {
        plain_lines(&pb);
    }
    pb
}

/// The bar alone, for a caller that prints its own lines without a terminal (training).
pub fn bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {per_sec} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_owned());
    pb
}

/// The longest interval `FEASIBLEFLOW_PROGRESS_SECONDS` may ask for, s (a day).
pub const MAX_PROGRESS_SECONDS: f64 = 86_400.0;

/// `FEASIBLEFLOW_PROGRESS_SECONDS` read and checked: `None` when unset, the one-line refusal
/// of anything but a number of seconds in (0, `MAX_PROGRESS_SECONDS`]. `main` checks it before
/// any command runs, so no command meets a bad value.
pub fn progress_seconds() -> Result<Option<f64>, String> {
    let Some(raw) = std::env::var_os("FEASIBLEFLOW_PROGRESS_SECONDS") else { return Ok(None) };
    let text = raw.to_string_lossy();
    match text.trim().parse::<f64>() {
        Ok(s) if s > 0.0 && s <= MAX_PROGRESS_SECONDS => Ok(Some(s)),
        _ => Err(format!(
            "FEASIBLEFLOW_PROGRESS_SECONDS='{text}': expected the seconds between progress lines, a number above 0 and at most {MAX_PROGRESS_SECONDS}"
        )),
    }
}

/// Seconds between plain progress lines: `FEASIBLEFLOW_PROGRESS_SECONDS`, else 5.
pub fn plain_interval() -> std::time::Duration {
    std::time::Duration::from_secs_f64(progress_seconds().ok().flatten().unwrap_or(5.0))
}

fn plain_lines(pb: &indicatif::ProgressBar) {
    let weak = pb.downgrade();
    let every = plain_interval();
    let started = std::time::Instant::now();
    // Detached; a thread that cannot start only makes the run quieter.
    let _ = std::thread::Builder::new().name("progress".into()).spawn(move || {
        let mut next = every;
        loop {
            std::thread::sleep(every.min(std::time::Duration::from_millis(200)));
            let Some(pb) = weak.upgrade() else { return };
            if pb.is_finished() {
                return;
            }
            let t = started.elapsed();
            if t < next {
                continue;
            }
            next = t + every;
            let (pos, len) = (pb.position(), pb.length().unwrap_or(0));
            let pct = if len > 0 { format!(" ({:.0}%)", 100.0 * pos as f64 / len as f64) } else { String::new() };
            let what = match pb.message() {
                m if m.is_empty() => pb.prefix(),
                m => m,
            };
            eprintln!(
                "progress: {what} {pos}/{len}{pct}, {:.1}/s, {:.0} s",
                pos as f64 / t.as_secs_f64(),
                t.as_secs_f64()
            );
        }
    });
}

/// The progress bar of a training command.
pub fn training_bar(name: &str) -> indicatif::ProgressBar {
    let bar = bar(1, name);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}
