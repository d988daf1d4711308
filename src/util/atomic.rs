//! Output files that appear whole or not at all: written to a temporary of this process's own
//! beside `NAME` (`NAME.XXXXXXXX.tmp`, created new), renamed over `NAME` on commit. The
//! temporary is removed on every failure and, through `util::output`, on a signal.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use super::output::{check_regular, create_temporary, untrack};
use super::owner::Role;

/// A buffered file under a temporary name; dropped without `commit`, it is removed.
pub struct AtomicFile {
    tmp: PathBuf,
    dest: PathBuf,
    out: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Creates a fresh temporary beside `dest`; `dest` must not be a directory or any other
    /// existing thing that is not a regular file.
    pub fn create(dest: impl AsRef<Path>) -> io::Result<Self> {
        let dest = dest.as_ref().to_path_buf();
        if std::fs::metadata(&dest).is_ok_and(|m| m.is_dir()) {
            return Err(io::Error::new(
                io::ErrorKind::IsADirectory,
                format!("{}: is a directory; the output is a file", dest.display()),
            ));
        }
        check_regular(&dest)?;
        let (tmp, f) =
            create_temporary(&dest, Role::Staging, |p| File::options().write(true).create_new(true).open(p))?;
        Ok(Self { tmp, dest, out: Some(BufWriter::new(f)) })
    }

    pub fn path(&self) -> &Path {
        &self.dest
    }

    /// Flushes, syncs and renames into place; on failure the temporary is removed.
    pub fn commit(mut self) -> io::Result<()> {
        let out = self.out.take().expect("committed once");
        let (tmp, dest) = (&self.tmp, &self.dest);
        untrack(tmp, || {
            let named = |e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", dest.display()));
            let done = out
                .into_inner()
                .map_err(|e| named(e.into_error()))
                .and_then(|f| f.sync_all().map_err(named))
                .and_then(|()| {
                    std::fs::rename(tmp, dest).map_err(|e| {
                        io::Error::new(e.kind(), format!("cannot rename {} to {}: {e}", tmp.display(), dest.display()))
                    })
                });
            if done.is_err() {
                let _ = std::fs::remove_file(tmp);
            }
            done
        })
    }
}

impl Write for AtomicFile {
    // A failed write (a full disk) names the output it was for.
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let dest = &self.dest;
        self.out
            .as_mut()
            .expect("not committed")
            .write(buf)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", dest.display())))
    }
    fn flush(&mut self) -> io::Result<()> {
        let dest = &self.dest;
        self.out
            .as_mut()
            .expect("not committed")
            .flush()
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", dest.display())))
    }
}

impl io::Seek for AtomicFile {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        self.out.as_mut().expect("not committed").seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Some(out) = self.out.take() {
            drop(out.into_parts());
            let _ = untrack(&self.tmp, || std::fs::remove_file(&self.tmp));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut n: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        n.sort();
        n
    }

    #[test]
    fn uncommitted_file_leaves_nothing_and_committed_file_appears() {
        let dir = std::env::temp_dir().join(format!("ff-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let dest = dir.join("a.txt");
        // Someone's file under the name older versions used as their temporary: never touched.
        std::fs::write(dir.join("a.txt.tmp"), b"theirs").unwrap();
        {
            let mut f = AtomicFile::create(&dest).unwrap();
            f.write_all(b"half").unwrap();
            // One temporary of its own, and (with /proc) its owner record.
            let n = names(&dir);
            let recorded = Path::new("/proc/self/stat").exists();
            assert_eq!(n.len(), 2 + usize::from(recorded), "{n:?}");
            assert!(!recorded || n[0].starts_with(".a.txt.") && n[0].ends_with(".tmp.owner"), "{n:?}");
        }
        assert_eq!(names(&dir), ["a.txt.tmp"]);
        let mut f = AtomicFile::create(&dest).unwrap();
        f.write_all(b"whole").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"whole");
        assert_eq!(std::fs::read(dir.join("a.txt.tmp")).unwrap(), b"theirs");
        assert_eq!(names(&dir), ["a.txt", "a.txt.tmp"]);
        // A commit that cannot rename (the destination became a directory) leaves no temporary.
        let blocked = dir.join("b.txt");
        let mut f = AtomicFile::create(&blocked).unwrap();
        std::fs::create_dir_all(blocked.join("inner")).unwrap();
        f.write_all(b"x").unwrap();
        assert!(f.commit().is_err());
        assert_eq!(names(&dir), ["a.txt", "a.txt.tmp", "b.txt"]);
        // A link is not replaced by a file.
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&dest, dir.join("link.txt")).unwrap();
            let e = AtomicFile::create(dir.join("link.txt")).err().unwrap().to_string();
            assert!(e.contains("is a symbolic link"), "{e}");
            assert!(std::fs::symlink_metadata(dir.join("link.txt")).unwrap().file_type().is_symlink());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// Writes `bytes` to `dest` whole or not at all (an `AtomicFile` created, written, committed).
pub fn write_whole(dest: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = AtomicFile::create(dest)?;
    f.write_all(bytes)?;
    f.commit()
}

/// Writes `dest` whole or not at all with `write` (an `AtomicFile` created, written, committed).
pub fn write_with(dest: &Path, write: impl FnOnce(&mut AtomicFile) -> io::Result<()>) -> io::Result<()> {
    let mut f = AtomicFile::create(dest)?;
    write(&mut f)?;
    f.commit()
}
