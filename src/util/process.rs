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

/// The memory this machine can give a new allocation now, in bytes: Linux's `MemAvailable`
/// (free memory plus the caches it can reclaim, without swap). `None` where /proc/meminfo
/// cannot be read or has no such line (other systems, old kernels): callers then skip their
/// check and say nothing.
pub fn available_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_mem_available(&text)
}

/// `MemAvailable:  22817840 kB` of a /proc/meminfo text, in bytes.
fn parse_mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find_map(|l| l.strip_prefix("MemAvailable:"))?;
    let mut words = line.split_whitespace();
    let kb: u64 = words.next()?.parse().ok()?;
    (words.next() == Some("kB")).then(|| kb.saturating_mul(1024))
}

/// `bytes` for a message: `480 GB`, `2.5 GB`, `310 MB` (decimal units, as `free -g` is not:
/// they are estimates, two figures are plenty).
pub fn human_bytes(bytes: u64) -> String {
    let gb = bytes as f64 / 1e9;
    if gb >= 9.95 {
        format!("{gb:.0} GB")
    } else if gb >= 0.1 {
        format!("{gb:.1} GB")
    } else {
        format!("{:.0} MB", (bytes as f64 / 1e6).max(1.0))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn mem_available_is_read_in_bytes_and_a_bad_file_is_none() {
        let text = "MemTotal:       24683708 kB\nMemFree:         1234567 kB\nMemAvailable:   22817840 kB\n";
        assert_eq!(super::parse_mem_available(text), Some(22817840 * 1024));
        assert_eq!(super::parse_mem_available("MemTotal: 5 kB\n"), None);
        assert_eq!(super::parse_mem_available("MemAvailable: lots\n"), None);
        assert_eq!(super::parse_mem_available("MemAvailable: 5 pages\n"), None);
        assert_eq!(super::human_bytes(480_000_000_000), "480 GB");
        assert_eq!(super::human_bytes(2_460_000_000), "2.5 GB");
        assert_eq!(super::human_bytes(310_000_000), "0.3 GB");
        assert_eq!(super::human_bytes(31_000_000), "31 MB");
    }
}
