//! Figures of this process for the benchmarks (Linux `/proc`; `None` elsewhere).

/// Peak resident memory of this process in MiB (Linux), for memory-bound claims.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = s.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// CPU time consumed by all threads of this process so far, in seconds (Linux; software
/// adapters run their shaders on this process's threads). A load-independent companion to
/// wall-clock figures on a busy machine.
pub fn process_cpu_seconds() -> Option<f64> {
    let mut total = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let stat = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
        total += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total as f64 * 1e-9)
}

/// Writes to stdout as a Unix tool does: a reader that went away (EPIPE: `| head`, `| grep -q`)
/// ends the process quietly with the status a SIGPIPE death gives (141); any other failure
/// (a full disk: `> /dev/full`) is returned, for the command's one error line, never a panic.
/// Commands that also write `--out` write it first.
pub fn write_stdout(args: std::fmt::Arguments) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_fmt(args).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(141),
        Err(e) => Err(std::io::Error::new(e.kind(), format!("stdout: {e}"))),
        Ok(()) => Ok(()),
    }
}

/// `print!` through [`write_stdout`], in a command: returns its one-line failure.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {
        $crate::util::process::write_stdout(format_args!($($t)*))?
    };
}

/// `println!` through [`write_stdout`].
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => { $crate::out!("{}\n", format_args!($($t)*)) };
}
