//! Outputs that never destroy an input and never stay half-written.
//!
//! Every command that writes follows three steps, so that a failure or a signal at any point
//! leaves the disk as it was:
//!
//! 1. **Check before the work.** [`check_file`] (an output file) or [`OutputDir::create`] (a
//!    directory of outputs) run before any input is processed. They refuse an output that is a
//!    directory where a file is wanted (or the reverse), whose parent folder is missing, that is
//!    one of the inputs (the same file, also through symbolic or hard links; for a directory,
//!    one that holds an input), that exists and is not a regular file (a symbolic link, a
//!    device, a FIFO, a socket), which the final rename would replace, or that is a mount
//!    point (`/`, /proc, a bind mount), which no rename can replace.
//! 2. **Write under a temporary name of this process's own.** [`AtomicFile`](super::AtomicFile)
//!    writes `NAME.XXXXXXXX.tmp` (eight random hex digits, created with create-new semantics
//!    beside `NAME`, so no other file is ever opened or truncated) and renames it over `NAME`
//!    on `commit`; [`OutputDir`] fills `NAME.XXXXXXXX.tmp/` and swaps it in for `NAME` on
//!    `commit`. Dropped uncommitted (every error path), both remove their temporary and only
//!    it. Two processes writing the same output at once each publish their own whole result
//!    by a rename: the last one wins, whole, and neither reports success over the other's half.
//!    A run killed outright (SIGKILL) may leave its `NAME.XXXXXXXX.tmp`: each temporary
//!    has a hidden owner record beside it (`.NAME.XXXXXXXX.tmp.owner`, `util::owner`), and the
//!    first temporary a later run makes in that folder first removes those whose owner is
//!    dead, saying so; a file that only looks like a temporary (no valid record) is never
//!    touched. What is made inside a staging directory goes with it and needs no record.
//! 3. **Clean up on signals.** Temporaries are registered process-wide while they exist.
//!    [`remove_temporaries_on_signal`], called once at the start of `main` (before any thread
//!    is spawned), removes them (and their records) on the terminating signals (SIGINT,
//!    SIGTERM, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2, SIGALRM) and then lets the signal end the
//!    process as it would have, so a shell or scheduler sees the signal it sent.
//!
//! ```text
//! output::check_file(&args.out, &[&args.scenes, &args.queries])?; // refuses --out = an input
//! let reader = SceneReader::open(&args.scenes)?;                   // inputs' headers next
//! let mut f = AtomicFile::create(&args.out)?;   // labels.csv.XXXXXXXX.tmp: removed on error or signal
//! ... the work, writing into f ...
//! f.commit()?;                                  // renamed to labels.csv
//!
//! let dir = OutputDir::create(&args.out, &[&args.scenes], args.force, is_output_name)?;
//! ... write into dir.path() (DIR.XXXXXXXX.tmp/) ...
//! dir.commit()?;                                // DIR.XXXXXXXX.tmp/ replaces DIR
//! ```

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use super::owner::{self, Role};

/// A temporary that exists now, and its owner record (`util::owner`) where it has one.
struct Temporary {
    path: PathBuf,
    record: Option<PathBuf>,
}

/// The temporaries that exist now: removed on a signal.
static TEMPORARIES: Mutex<Vec<Temporary>> = Mutex::new(Vec::new());

fn temporaries() -> MutexGuard<'static, Vec<Temporary>> {
    TEMPORARIES.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `f` on the registry of temporaries under its lock (a signal handled meanwhile waits).
fn locked<T>(f: impl FnOnce(&mut Vec<Temporary>) -> T) -> T {
    f(&mut temporaries())
}

/// Whether `folder` is one of this process's own temporaries (a staging directory): what is
/// made inside it goes with it, so it needs no owner record, nor a look for dead runs' ones.
fn own_temporary(registry: &[Temporary], folder: &Path) -> bool {
    registry.iter().any(|t| t.path == folder)
}

/// Runs `create` (which makes the temporary `path`, for the output `dest`, holding `role`) and
/// registers `path`, under the registry's lock: a signal handled meanwhile waits, so it cannot
/// miss the new temporary. Its owner record is written first, so no temporary of ours is ever
/// without one (a record whose temporary was never made is only a record).
fn track<T>(path: &Path, dest: &Path, role: Role, create: impl FnOnce() -> io::Result<T>) -> io::Result<T> {
    locked(|t| {
        let record = if own_temporary(t, &parent_of(path)) { None } else { owner::mark(path, dest, role)? };
        match create() {
            Ok(made) => {
                t.push(Temporary { path: path.to_path_buf(), record });
                Ok(made)
            }
            Err(e) => {
                if let Some(r) = record {
                    let _ = fs::remove_file(r);
                }
                Err(e)
            }
        }
    })
}

/// Unregisters `path`; its owner record goes once the temporary has (renamed into place or
/// removed); one that could not be removed keeps its record, for a later run to clear.
fn forget(registry: &mut Vec<Temporary>, path: &Path) {
    registry.retain(|t| {
        if t.path != path {
            return true;
        }
        if let (Some(r), Err(_)) = (&t.record, fs::symlink_metadata(&t.path)) {
            let _ = fs::remove_file(r);
        }
        false
    });
}

/// Runs `finish` (the rename into place, or the removal) and unregisters `path`, under the lock:
/// a signal never sees a half-done rename.
pub(crate) fn untrack<T>(path: &Path, finish: impl FnOnce() -> T) -> T {
    locked(|t| {
        let r = finish();
        forget(t, path);
        r
    })
}

fn remove_path(p: &Path) -> io::Result<()> {
    match fs::symlink_metadata(p) {
        Ok(m) if m.is_dir() => fs::remove_dir_all(p),
        Ok(_) => fs::remove_file(p),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Installs the handler of the signals whose default ends the process (SIGINT, SIGTERM,
/// SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2, SIGALRM, SIGPIPE is left to the writers) that removes the
/// registered temporaries and then ends the process by that signal (after a line `error:
/// interrupted by SIGTERM ...`). Call once, first thing in `main`. (SIGKILL cannot be caught.)
#[cfg(unix)]
pub fn remove_temporaries_on_signal() -> io::Result<()> {
    use signal_hook::consts::{SIGALRM, SIGHUP, SIGINT, SIGQUIT, SIGTERM, SIGUSR1, SIGUSR2};
    const NAMED: [(i32, &str); 7] = [
        (SIGINT, "SIGINT"),
        (SIGTERM, "SIGTERM"),
        (SIGHUP, "SIGHUP"),
        (SIGQUIT, "SIGQUIT"),
        (SIGUSR1, "SIGUSR1"),
        (SIGUSR2, "SIGUSR2"),
        (SIGALRM, "SIGALRM"),
    ];
    let mut signals = signal_hook::iterator::Signals::new(NAMED.map(|(s, _)| s))?;
    std::thread::Builder::new().name("signals".into()).spawn(move || {
        if let Some(sig) = signals.forever().next() {
            // Held until the process ends: no temporary is created or committed after this.
            let t = temporaries();
            let removed = t
                .iter()
                .filter(|t| {
                    let gone = remove_path(&t.path).is_ok();
                    if let (true, Some(r)) = (gone, &t.record) {
                        let _ = fs::remove_file(r);
                    }
                    gone
                })
                .count();
            let name = NAMED.iter().find(|(s, _)| *s == sig).map_or("a signal", |(_, n)| n);
            eprintln!("error: interrupted by {name}; {removed} unfinished output(s) removed");
            let _ = signal_hook::low_level::emulate_default_handler(sig);
            std::process::exit(128 + sig);
        }
    })?;
    Ok(())
}

#[cfg(not(unix))]
pub fn remove_temporaries_on_signal() -> io::Result<()> {
    Ok(())
}

fn refuse(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// The folder `path` goes in (`.` for a bare name).
fn parent_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Whether `a` and `b` name the same existing file (through links of either kind).
pub fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(x), Ok(y)) = (fs::metadata(a), fs::metadata(b)) else { return false };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        x.dev() == y.dev() && x.ino() == y.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (x, y);
        fs::canonicalize(a).ok() == fs::canonicalize(b).ok()
    }
}

/// What `path` itself is (not following a link) when it exists and is neither a regular file
/// nor a directory: the outputs' renames would replace it, so it is refused.
fn special_kind(path: &Path) -> Option<&'static str> {
    let t = fs::symlink_metadata(path).ok()?.file_type();
    if t.is_file() || t.is_dir() {
        return None;
    }
    if t.is_symlink() {
        return Some("a symbolic link");
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return Some("a character device");
        }
        if t.is_block_device() {
            return Some("a block device");
        }
        if t.is_fifo() {
            return Some("a FIFO");
        }
        if t.is_socket() {
            return Some("a socket");
        }
    }
    Some("not a regular file")
}

/// Refuses an existing `out` that is not a regular file (see `special_kind`).
pub(crate) fn check_regular(out: &Path) -> io::Result<()> {
    match special_kind(out) {
        Some(kind) => Err(refuse(format!(
            "{}: is {kind}; outputs are written as regular files and it would be replaced (give a new name)",
            out.display()
        ))),
        None => Ok(()),
    }
}

/// The longest file name the common file systems take, bytes.
const MAX_NAME_BYTES: usize = 255;

/// A name beside `path` that no file has yet: `NAME.XXXXXXXX.tmp`, eight hex digits drawn from
/// the process's random hasher keys, its id and a counter.
fn temporary_name(path: &Path, attempt: u32) -> PathBuf {
    use std::hash::{BuildHasher, Hasher};
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    h.write_u32(attempt);
    if let Ok(t) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        h.write_u128(t.as_nanos());
    }
    let suffix = format!(".{:08x}.tmp", h.finish() as u32);
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    // A legal name of up to 255 bytes leaves no room for the suffix: its temporary keeps as
    // much of it as fits (cut at a character), so any name the system takes can be written.
    // Its owner record's name is longer still (`.NAME.XXXXXXXX.tmp.owner`).
    let room = MAX_NAME_BYTES - suffix.len() - owner::RECORD_EXTRA;
    if name.len() > room {
        let text = name.to_string_lossy().into_owned();
        let cut = (0..=room).rev().find(|&i| text.is_char_boundary(i)).unwrap_or(0);
        name = std::ffi::OsString::from(&text[..cut]);
    }
    name.push(suffix);
    path.with_file_name(name)
}

/// Creates (with `make`, which must fail with `AlreadyExists` on a taken name and never open an
/// existing file) and registers a fresh temporary beside `path`, holding `role`, with its owner
/// record; returns its name. The first temporary in a folder first clears the temporaries of
/// dead runs there (`owner::clear_dead`).
pub(crate) fn create_temporary<T>(
    path: &Path,
    role: Role,
    make: impl Fn(&Path) -> io::Result<T>,
) -> io::Result<(PathBuf, T)> {
    const ATTEMPTS: u32 = 64;
    let folder = parent_of(path);
    if !locked(|t| own_temporary(t, &folder)) {
        owner::clear_dead(&folder);
    }
    for attempt in 0..ATTEMPTS {
        let tmp = temporary_name(path, attempt);
        match track(&tmp, path, role, || make(&tmp)) {
            Ok(made) => return Ok((tmp, made)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io::Error::new(e.kind(), format!("cannot create {}: {e}", tmp.display()))),
        }
    }
    Err(io::Error::new(io::ErrorKind::AlreadyExists, format!("no free temporary name beside {}", path.display())))
}

fn check_parent(out: &Path) -> io::Result<()> {
    let parent = parent_of(out);
    match fs::metadata(&parent) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(refuse(format!("{}: not a directory (in the output path {})", parent.display(), out.display()))),
        Err(e) => Err(refuse(format!("{}: cannot write {} there: {e}", parent.display(), out.display()))),
    }
}

/// Whether `path` is a mount point, which the final rename cannot replace (EBUSY), so it is
/// refused before the work: the root `/`, a file system's root (on another device than its
/// folder: /proc, /dev/shm), or a bind mount of a folder or a file on the same device, found
/// in /proc/self/mountinfo. A symbolic link is not one (it is refused as a link).
fn mount_point(path: &Path) -> bool {
    let Ok(own) = fs::symlink_metadata(path) else { return false };
    if own.file_type().is_symlink() {
        return false;
    }
    let Ok(canon) = fs::canonicalize(path) else { return false };
    let Some(parent) = canon.parent() else { return true };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if fs::metadata(parent).is_ok_and(|p| p.dev() != own.dev()) {
            return true;
        }
    }
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::ffi::OsStrExt;
        if let Ok(info) = fs::read("/proc/self/mountinfo") {
            return mount_points(&info).any(|m| m == canon.as_os_str().as_bytes());
        }
    }
    let _ = parent;
    false
}

/// The mount points a /proc/self/mountinfo text lists (each line's fifth field), with the
/// kernel's octal escapes (`\040` for a space, `\011`, `\012`, `\134`) undone.
fn mount_points(info: &[u8]) -> impl Iterator<Item = Vec<u8>> + '_ {
    info.split(|&b| b == b'\n').filter_map(|line| line.split(|&b| b == b' ').nth(4)).map(|field| {
        let mut out = Vec::with_capacity(field.len());
        let mut i = 0;
        while i < field.len() {
            let octal =
                field.get(i + 1..i + 4).filter(|d| field[i] == b'\\' && d.iter().all(|c| (b'0'..=b'7').contains(c)));
            match octal {
                Some(d) => {
                    out.push(d.iter().fold(0u8, |v, c| v.wrapping_mul(8).wrapping_add(c - b'0')));
                    i += 4;
                }
                None => {
                    out.push(field[i]);
                    i += 1;
                }
            }
        }
        out
    })
}

/// Refuses what the final rename could not do: a mount point at `out`.
fn check_replaceable(out: &Path) -> io::Result<()> {
    if mount_point(out) {
        return Err(refuse(format!(
            "{}: is a mount point; an output cannot replace it (write beside it, or inside it)",
            out.display()
        )));
    }
    Ok(())
}

/// Checks, before the work, that `out` can be written as a file and is none of `inputs`.
pub fn check_file(out: &Path, inputs: &[&Path]) -> io::Result<()> {
    if fs::metadata(out).is_ok_and(|m| m.is_dir()) {
        return Err(refuse(format!("{}: is a directory; the output is a file", out.display())));
    }
    if out.as_os_str().as_encoded_bytes().ends_with(b"/") {
        return Err(refuse(format!("{}: ends in '/', which names a directory; the output is a file", out.display())));
    }
    check_replaceable(out)?;
    check_parent(out)?;
    for input in inputs {
        if same_file(out, input) {
            return Err(refuse(format!(
                "{}: is also an input ({}); refusing to overwrite it",
                out.display(),
                input.display()
            )));
        }
    }
    check_regular(out)
}

/// A directory of outputs, filled under `NAME.XXXXXXXX.tmp/` and swapped in for `NAME` on
/// `commit`. Dropped uncommitted, the temporary directory is removed and `NAME` is untouched.
pub struct OutputDir {
    dest: PathBuf,
    tmp: PathBuf,
    committed: bool,
}

/// Whether a rename into `dest` failed because another process put a directory there meanwhile.
fn taken(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::DirectoryNotEmpty | io::ErrorKind::AlreadyExists)
}

impl OutputDir {
    /// Checks `dest` (see the module docs) and creates the empty staging directory (and `dest`'s
    /// missing parents). An existing `dest` is replaced on commit when it is empty, holds only
    /// entries for which `owned(name)` says this command writes them (a previous run's output),
    /// or `force` is set; otherwise it is refused. `dest` may not hold an input or the current
    /// directory.
    pub fn create(dest: &Path, inputs: &[&Path], force: bool, owned: impl Fn(&str) -> bool) -> io::Result<Self> {
        if let Some(kind) = special_kind(dest) {
            return Err(refuse(format!(
                "{}: is {kind}; the output directory would replace it (give a new name)",
                dest.display()
            )));
        }
        // Before the folder's contents are judged: `--force` cannot replace a mount point either.
        check_replaceable(dest)?;
        match fs::metadata(dest) {
            Ok(m) if !m.is_dir() => {
                return Err(refuse(format!("{}: exists and is not a directory", dest.display())));
            }
            Ok(_) => {
                let canon = fs::canonicalize(dest)?;
                for input in inputs {
                    if fs::canonicalize(input).is_ok_and(|i| i.starts_with(&canon)) {
                        return Err(refuse(format!(
                            "{}: holds the input {}; write the output elsewhere",
                            dest.display(),
                            input.display()
                        )));
                    }
                }
                if std::env::current_dir().is_ok_and(|c| c.starts_with(&canon)) {
                    return Err(refuse(format!(
                        "{}: holds the current directory; it cannot be replaced",
                        dest.display()
                    )));
                }
                let entries = fs::read_dir(dest).map_err(|e| refuse(format!("{}: {e}", dest.display())))?;
                let mut foreign: Vec<String> = entries
                    .filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| !owned(n))
                    .collect();
                foreign.sort();
                if let (Some(first), false) = (foreign.first(), force) {
                    return Err(refuse(format!(
                        "{}: not empty, and '{first}' (of {} entries) is not this command's output; pass --force to replace the directory",
                        dest.display(),
                        foreign.len()
                    )));
                }
            }
            Err(_) => {
                let parent = parent_of(dest);
                if fs::metadata(&parent).is_err() {
                    fs::create_dir_all(&parent)
                        .map_err(|e| refuse(format!("cannot create {}: {e}", parent.display())))?;
                }
            }
        }
        check_parent(dest)?;
        let (tmp, ()) =
            create_temporary(dest, Role::Staging, |p| fs::create_dir(p)).map_err(|e| refuse(e.to_string()))?;
        Ok(Self { dest: dest.to_path_buf(), tmp, committed: false })
    }

    /// Where the run writes: the staging directory.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The directory the outputs will have once committed.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Replaces `dest` by the staged directory: the directory there now (checked at `create`, or
    /// put there meanwhile by another writer of the same output) is moved aside under a fresh
    /// name and removed once the staged one is in place, so `dest` always holds one whole run.
    pub fn commit(mut self) -> io::Result<()> {
        const ATTEMPTS: usize = 16;
        self.committed = true;
        let (tmp, dest) = (self.tmp.clone(), self.dest.clone());
        let mut aside: Vec<PathBuf> = Vec::new();
        let mut outcome = Err(io::Error::new(io::ErrorKind::ResourceBusy, "other processes keep replacing it"));
        for _ in 0..ATTEMPTS {
            // A fresh empty directory is what a directory may be renamed over.
            let old = match fs::symlink_metadata(&dest) {
                Ok(_) => match create_temporary(&dest, Role::Aside, |p| fs::create_dir(p)) {
                    Ok((old, ())) => Some(old),
                    Err(e) => {
                        outcome = Err(e);
                        break;
                    }
                },
                Err(_) => None,
            };
            // Both renames under the registry's lock: a signal sees the old run or the new one.
            let step = locked(|registry| -> io::Result<bool> {
                if let Some(old) = old {
                    match fs::rename(&dest, &old) {
                        Ok(()) => aside.push(old),
                        Err(e) => {
                            let _ = fs::remove_dir(&old);
                            forget(registry, &old);
                            if e.kind() != io::ErrorKind::NotFound {
                                return Err(e);
                            }
                        }
                    }
                }
                match fs::rename(&tmp, &dest) {
                    Ok(()) => {
                        forget(registry, &tmp);
                        Ok(true)
                    }
                    Err(e) if taken(&e) => Ok(false),
                    Err(e) => Err(e),
                }
            });
            match step {
                Ok(true) => {
                    outcome = Ok(());
                    break;
                }
                Ok(false) => continue,
                Err(e) => {
                    outcome = Err(e);
                    break;
                }
            }
        }
        if outcome.is_err() {
            let _ = untrack(&tmp, || remove_path(&tmp));
            // Put back what was there before, if nothing took its place.
            if let Some(first) = aside.first()
                && fs::symlink_metadata(&dest).is_err()
                && untrack(first, || fs::rename(first, &dest)).is_ok()
            {
                aside.remove(0);
            }
        }
        for old in &aside {
            let _ = untrack(old, || remove_path(old));
        }
        outcome.map_err(|e| {
            io::Error::new(e.kind(), format!("cannot move {} into place as {}: {e}", tmp.display(), dest.display()))
        })
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = untrack(&self.tmp, || remove_path(&self.tmp));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ff-output-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_output_that_is_an_input_or_a_directory_is_refused() {
        let d = dir("file");
        let input = d.join("in.mcap");
        fs::write(&input, b"x").unwrap();
        let err = |out: &Path| check_file(out, &[&input]).unwrap_err().to_string();
        assert!(err(&input).contains("is also an input"));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&input, d.join("soft")).unwrap();
            fs::hard_link(&input, d.join("hard")).unwrap();
            assert!(err(&d.join("soft")).contains("is also an input"));
            assert!(err(&d.join("hard")).contains("is also an input"));
        }
        assert!(err(&d).contains("is a directory"));
        assert!(err(&d.join("missing/out.csv")).contains("missing"));
        assert!(err(&input.join("out.csv")).contains("not a directory"));
        check_file(&d.join("new.csv"), &[&input]).unwrap();
        // Things the final rename would replace are refused, and left as they are.
        #[cfg(unix)]
        {
            let fifo = d.join("fifo");
            assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
            assert!(err(&fifo).contains("is a FIFO"), "{}", err(&fifo));
            std::os::unix::fs::symlink(d.join("elsewhere"), d.join("dangling")).unwrap();
            assert!(err(&d.join("dangling")).contains("is a symbolic link"));
            assert!(err(Path::new("/dev/null")).contains("is a character device"));
        }
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn mountinfo_mount_points_are_read_with_their_escapes_undone() {
        let info = b"22 28 0:21 / /proc rw,relatime - proc proc rw\n\
            90 28 254:0 /data /mnt/my\\040disk\\134x rw - ext4 /dev/vda rw\n\
            91 28 254:0 /etc/h /etc/hostname rw - ext4 /dev/vda rw\n";
        let m: Vec<Vec<u8>> = mount_points(info).collect();
        assert_eq!(m, [b"/proc".to_vec(), b"/mnt/my disk\\x".to_vec(), b"/etc/hostname".to_vec()]);
        assert!(mount_point(Path::new("/")), "the root is a mount point");
        let d = dir("mount");
        assert!(!mount_point(&d) && !mount_point(&d.join("missing")));
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_directory_output_replaces_its_previous_run_or_is_refused() {
        let d = dir("dir");
        let out = d.join("img");
        let owned = |n: &str| n.ends_with(".png");
        // A first run, then a run that fails: the first run's files stay.
        let o = OutputDir::create(&out, &[], false, owned).unwrap();
        fs::write(o.path().join("a.png"), b"1").unwrap();
        fs::write(o.path().join("b.png"), b"1").unwrap();
        o.commit().unwrap();
        let o = OutputDir::create(&out, &[], false, owned).unwrap();
        fs::write(o.path().join("a.png"), b"2").unwrap();
        drop(o);
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1, "only img/ is left");
        assert_eq!(fs::read(out.join("b.png")).unwrap(), b"1");
        // A second run with fewer images replaces the whole directory.
        let o = OutputDir::create(&out, &[], false, owned).unwrap();
        fs::write(o.path().join("a.png"), b"3").unwrap();
        o.commit().unwrap();
        assert_eq!(fs::read(out.join("a.png")).unwrap(), b"3");
        assert!(!out.join("b.png").exists());
        // Someone else's file: refused without --force, replaced with it.
        fs::write(out.join("notes.txt"), b"mine").unwrap();
        let e = OutputDir::create(&out, &[], false, owned).err().unwrap().to_string();
        assert!(e.contains("notes.txt") && e.contains("--force"), "{e}");
        OutputDir::create(&out, &[], true, owned).unwrap().commit().unwrap();
        assert!(!out.join("notes.txt").exists());
        // An input inside it, or a file where a directory should be: refused.
        fs::write(out.join("set.mcap"), b"x").unwrap();
        let e = OutputDir::create(&out, &[&out.join("set.mcap")], true, owned).err().unwrap().to_string();
        assert!(e.contains("holds the input"), "{e}");
        let e = OutputDir::create(&out.join("set.mcap"), &[], true, owned).err().unwrap().to_string();
        assert!(e.contains("not a directory"), "{e}");
        // A folder named like older versions' temporary, holding the input: never touched.
        let theirs = out.with_file_name("img.tmp");
        fs::create_dir(&theirs).unwrap();
        fs::write(theirs.join("notes"), b"x").unwrap();
        let o = OutputDir::create(&out, &[&theirs.join("notes")], true, owned).unwrap();
        fs::write(o.path().join("c.png"), b"4").unwrap();
        o.commit().unwrap();
        assert_eq!(fs::read(theirs.join("notes")).unwrap(), b"x");
        assert_eq!(fs::read(out.join("c.png")).unwrap(), b"4");
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&out, d.join("link")).unwrap();
            let e = OutputDir::create(&d.join("link"), &[], true, owned).err().unwrap().to_string();
            assert!(e.contains("is a symbolic link"), "{e}");
        }
        let mut left: Vec<String> =
            fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        left.sort();
        assert_eq!(left, ["img", "img.tmp", "link"][..if cfg!(unix) { 3 } else { 2 }]);
        fs::remove_dir_all(&d).unwrap();
    }
}
