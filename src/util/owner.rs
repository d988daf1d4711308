//! Owner records of temporaries, so that a later run can tell a dead run's temporary from
//! anything else and remove it.
//!
//! A run killed outright (SIGKILL, a power cut, the OOM killer) leaves its `NAME.XXXXXXXX.tmp`
//! (a file, or a staging directory). The name alone proves nothing: a user's own
//! `x.12345678.tmp` looks the same. So each temporary is created after a hidden sibling,
//! `.NAME.XXXXXXXX.tmp.owner`, and that record is removed only after the temporary is gone:
//!
//! ```text
//! feasibleflow temporary
//! temporary NAME.XXXXXXXX.tmp
//! for NAME
//! role staging                  (or aside: a previous output moved aside to be replaced)
//! pid 12345
//! start 987654                  (the process's start, clock ticks after boot: /proc/PID/stat)
//! boot 6d1c58e0-...             (/proc/sys/kernel/random/boot_id)
//! host NAME                     (/proc/sys/kernel/hostname)
//! pidns pid:[4026531836]        (/proc/self/ns/pid)
//! ```
//!
//! The first time a process creates a temporary in a folder, it reads the records there
//! ([`clear_dead`]). A temporary whose record is valid, is owned by this user, and names an
//! owner that is dead (no such process, or the pid now belongs to a process started at another
//! time, or the machine has rebooted since) is removed, saying so in one line; an `aside` whose
//! output is missing (its run died between the two renames of a directory commit) is put back
//! instead. Everything else is left alone: temporaries without a record (a user's look-alike, an
//! older version's), a record that does not parse, a live owner's, and those whose owner cannot
//! be looked up from here (another machine on a shared file system, another pid namespace).
//! Without /proc (other systems) no records are written and nothing is removed.

use std::collections::HashSet;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// The record's first line.
const HEADER: &str = "feasibleflow temporary";
/// What a record's name adds to its temporary's: a leading `.` and `.owner`.
pub(crate) const RECORD_EXTRA: usize = 1 + ".owner".len();

/// What a temporary holds, which decides what a later run does with a dead owner's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Role {
    /// An output being written: removed.
    Staging,
    /// A previous output moved aside while a directory output replaces it: put back when the
    /// output is missing, else removed.
    Aside,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Staging => "staging",
            Role::Aside => "aside",
        }
    }
}

/// The hidden record beside the temporary `tmp`.
pub(crate) fn record_of(tmp: &Path) -> PathBuf {
    let mut name = std::ffi::OsString::from(".");
    name.push(tmp.file_name().unwrap_or_default());
    name.push(".owner");
    tmp.with_file_name(name)
}

/// A process as the records name it.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Identity {
    pid: u32,
    start: u64,
    boot: String,
    host: String,
    pidns: String,
}

/// This process, with its effective user id; `None` without /proc.
fn me() -> Option<&'static (Identity, u32)> {
    static ME: OnceLock<Option<(Identity, u32)>> = OnceLock::new();
    ME.get_or_init(|| {
        let pid = std::process::id();
        let (_, start) = process_stat(pid).ok()??;
        let read = |p: &str| fs::read_to_string(p).ok().map(|s| s.trim().to_owned()).filter(|s| !s.is_empty());
        let pidns = fs::read_link("/proc/self/ns/pid").ok()?.to_str()?.to_owned();
        let status = fs::read_to_string("/proc/self/status").ok()?;
        let uid = status.lines().find_map(|l| l.strip_prefix("Uid:"))?.split_whitespace().nth(1)?.parse().ok()?;
        let id = Identity {
            pid,
            start,
            boot: read("/proc/sys/kernel/random/boot_id")?,
            host: read("/proc/sys/kernel/hostname")?,
            pidns,
        };
        Some((id, uid))
    })
    .as_ref()
}

/// The state letter and the start time (clock ticks after boot) of process `pid`; `None`
/// when there is no such process.
fn process_stat(pid: u32) -> io::Result<Option<(char, u64)>> {
    let text = match fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e),
    };
    // `pid (comm) state ...`: comm may hold spaces and parentheses, so the fields are counted
    // after its last ')'. The state is field 3, the start time field 22.
    let bad = || io::Error::new(io::ErrorKind::InvalidData, format!("/proc/{pid}/stat: unexpected format"));
    let rest = &text[text.rfind(')').ok_or_else(bad)? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let state = fields.first().and_then(|s| s.chars().next()).ok_or_else(bad)?;
    let start = fields.get(19).and_then(|s| s.parse().ok()).ok_or_else(bad)?;
    Ok(Some((state, start)))
}

/// The record of the temporary `tmp` for the output `dest`, as written.
fn record_text(tmp: &str, dest: &str, role: Role, id: &Identity) -> String {
    format!(
        "{HEADER}\ntemporary {tmp}\nfor {dest}\nrole {}\npid {}\nstart {}\nboot {}\nhost {}\npidns {}\n",
        role.name(),
        id.pid,
        id.start,
        id.boot,
        id.host,
        id.pidns
    )
}

/// Writes the record of the temporary `tmp` (not created yet) for the output `dest`: created
/// new, so a taken name fails with `AlreadyExists`. `None` where this process has no identity
/// to record (no /proc) or a name is not UTF-8 (such a temporary stays unrecorded, as before).
pub(crate) fn mark(tmp: &Path, dest: &Path, role: Role) -> io::Result<Option<PathBuf>> {
    use std::io::Write;
    let Some((id, _)) = me() else { return Ok(None) };
    let (Some(t), Some(d)) = (tmp.file_name().and_then(|n| n.to_str()), dest.file_name().and_then(|n| n.to_str()))
    else {
        return Ok(None);
    };
    let path = record_of(tmp);
    let mut f = fs::File::options().write(true).create_new(true).open(&path)?;
    if let Err(e) = f.write_all(record_text(t, d, role, id).as_bytes()) {
        drop(f);
        let _ = fs::remove_file(&path);
        return Err(e);
    }
    Ok(Some(path))
}

/// A record as read back.
#[derive(Debug, PartialEq, Eq)]
struct Record {
    temporary: String,
    dest: String,
    role: Role,
    owner: Identity,
}

fn parse(text: &str) -> Option<Record> {
    let mut lines = text.lines();
    if lines.next()? != HEADER {
        return None;
    }
    let mut field = |key: &str| lines.next()?.strip_prefix(key)?.strip_prefix(' ').map(str::to_owned);
    let temporary = field("temporary")?;
    let dest = field("for")?;
    let role = match field("role")?.as_str() {
        "staging" => Role::Staging,
        "aside" => Role::Aside,
        _ => return None,
    };
    let pid = field("pid")?.parse().ok()?;
    let start = field("start")?.parse().ok()?;
    let owner = Identity { pid, start, boot: field("boot")?, host: field("host")?, pidns: field("pidns")? };
    let plain = |n: &str| !n.is_empty() && !n.contains('/') && n != "." && n != "..";
    (plain(&temporary) && plain(&dest) && lines.next().is_none()).then_some(Record { temporary, dest, role, owner })
}

/// Whether `name` has a temporary's shape: `NAME.XXXXXXXX.tmp`, eight hex digits.
fn temporary_shaped(name: &str) -> bool {
    let Some(stem) = name.strip_suffix(".tmp") else { return false };
    let Some((base, hex)) = stem.rsplit_once('.') else { return false };
    !base.is_empty() && hex.len() == 8 && hex.bytes().all(|b| b.is_ascii_hexdigit())
}

/// Whether `owner` is dead, seen from `me`: `Some(true)` when it is, `Some(false)` when it
/// runs, `None` when it cannot be told from here.
fn owner_dead(owner: &Identity, me: &Identity) -> Option<bool> {
    if owner.host != me.host {
        return None; // another machine sharing the folder
    }
    if owner.boot != me.boot {
        return Some(true); // this machine has rebooted since
    }
    if owner.pidns != me.pidns {
        return None; // another pid namespace (a container): its pids are not ours to look up
    }
    match process_stat(owner.pid).ok()? {
        None => Some(true),
        // A zombie has ended; a pid now another process's (another start) is a reused one.
        Some((state, start)) => Some(start != owner.start || matches!(state, 'Z' | 'X')),
    }
}

fn remove_path(p: &Path) -> io::Result<()> {
    match fs::symlink_metadata(p) {
        Ok(m) if m.is_dir() => fs::remove_dir_all(p),
        Ok(_) => fs::remove_file(p),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Removes (or, for an aside whose output is missing, puts back) the temporaries of dead
/// owners in `folder`, each said in one line on stderr; the first call per folder in a process
/// looks, later ones return at once. Never fails: what cannot be read is left alone.
pub(crate) fn clear_dead(folder: &Path) {
    static SEEN: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);
    let Some((me, uid)) = me() else { return };
    let key = fs::canonicalize(folder).unwrap_or_else(|_| folder.to_path_buf());
    if !SEEN.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert_default().insert(key) {
        return;
    }
    let Ok(entries) = fs::read_dir(folder) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(tmp) = name.to_str().and_then(|n| n.strip_prefix('.')?.strip_suffix(".owner")) else { continue };
        if !temporary_shaped(tmp) {
            continue;
        }
        let record_path = entry.path();
        if let Some(line) = clear_one(folder, &record_path, tmp, me, *uid) {
            eprintln!("{line}");
        }
    }
}

/// What `clear_dead` does with one record (`tmp`: the temporary its name gives), and its line.
fn clear_one(folder: &Path, record_path: &Path, tmp: &str, me: &Identity, uid: u32) -> Option<String> {
    let meta = fs::symlink_metadata(record_path).ok()?;
    if !meta.is_file() || meta.len() > 4096 {
        return None;
    }
    // Another user's record is not ours to act on (and its owner may be hidden from us).
    #[cfg(unix)]
    if std::os::unix::fs::MetadataExt::uid(&meta) != uid {
        return None;
    }
    #[cfg(not(unix))]
    let _ = uid;
    let r = parse(&fs::read_to_string(record_path).ok()?)?;
    if r.temporary != tmp || owner_dead(&r.owner, me) != Some(true) {
        return None;
    }
    let (path, dest) = (folder.join(&r.temporary), folder.join(&r.dest));
    let pid = r.owner.pid;
    let line = match fs::symlink_metadata(&path) {
        Err(_) => None, // the temporary went first: only the record is left
        Ok(m) if r.role == Role::Aside && m.is_dir() && fs::symlink_metadata(&dest).is_err() => {
            if let Err(e) = fs::rename(&path, &dest) {
                return Some(format!(
                    "warning: cannot put back {} from a dead run's {}: {e}",
                    dest.display(),
                    path.display()
                ));
            }
            Some(format!(
                "note: put back {} from a dead run's temporary {} (pid {pid} died replacing it)",
                dest.display(),
                path.display()
            ))
        }
        Ok(_) => match remove_path(&path) {
            Ok(()) => Some(format!("note: removed a dead run's temporary {} (pid {pid})", path.display())),
            // Another run clearing the same folder at once got there first.
            Err(_) if fs::symlink_metadata(&path).is_err() => None,
            Err(e) => {
                return Some(format!("warning: cannot remove a dead run's temporary {}: {e}", path.display()));
            }
        },
    };
    let _ = fs::remove_file(record_path);
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_and_names_its_owner_alive_or_dead() {
        let Some((me, _)) = me() else { return }; // no /proc: no records
        let text = record_text("a.csv.0123abcd.tmp", "a.csv", Role::Aside, me);
        let r = parse(&text).unwrap();
        assert_eq!((r.temporary.as_str(), r.dest.as_str(), r.role), ("a.csv.0123abcd.tmp", "a.csv", Role::Aside));
        assert_eq!(&r.owner, me);
        assert_eq!(owner_dead(me, me), Some(false), "this process runs");
        let reused = Identity { start: me.start + 1, ..me.clone() };
        assert_eq!(owner_dead(&reused, me), Some(true), "its pid, another start: a reused pid");
        let rebooted = Identity { boot: "another".into(), ..me.clone() };
        assert_eq!(owner_dead(&rebooted, me), Some(true));
        let elsewhere = Identity { host: "another".into(), boot: "another".into(), ..me.clone() };
        assert_eq!(owner_dead(&elsewhere, me), None, "another machine's: not ours to judge");
        let contained = Identity { pidns: "pid:[1]".into(), ..me.clone() };
        assert_eq!(owner_dead(&contained, me), None);
        for bad in [
            text.replace(HEADER, "someone's notes"),
            text.replace("role aside", "role other"),
            text.replace("temporary a.csv", "temporary ../a.csv"),
            text.replace("pid ", "pid x"),
            format!("{text}extra\n"),
            text.lines().take(5).collect::<Vec<_>>().join("\n"),
        ] {
            assert_eq!(parse(&bad), None, "{bad}");
        }
        assert!(temporary_shaped("a.csv.0123abcd.tmp") && temporary_shaped("x.ABCDEF01.tmp"));
        assert!(
            !temporary_shaped("a.csv.tmp") && !temporary_shaped(".0123abcd.tmp") && !temporary_shaped("a.0123abcg.tmp")
        );
        assert_eq!(record_of(Path::new("d/a.csv.0123abcd.tmp")), Path::new("d/.a.csv.0123abcd.tmp.owner"));
    }
}
