//! `--shard I/N`: the I-th of N deterministic slices of a bulk job, for job arrays (Slurm
//! `--array=0-9` with `$SLURM_ARRAY_TASK_ID/10`, Kubernetes indexed jobs with
//! `$JOB_COMPLETION_INDEX/N`). I counts from 0. Of n items, shard I takes the contiguous
//! range `I·n/N .. (I+1)·n/N` (integer division), so the shards in order are exactly the whole,
//! and each command's output for a shard is the matching slice of its single-run output: `merge`
//! concatenates them back, byte for byte.
//!
//! Each shard's output also carries its job's identity ([`JobId`]: the command, its options and
//! its inputs' bytes, with I/N): a scene set in its metadata (`shard`, `job`), a table, and a
//! render directory's `index.csv`, in a first line `# shard I/N of job HEX: R rows, digest HEX`
//! ([`Stamp`], which also counts a render's images and digests them).
//! `merge` joins only the N shards of one job, in order, and drops the identity, so the merged
//! output is the single run's.

use std::fmt;
use std::io::{self, Read};
use std::ops::Range;
use std::path::Path;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole job: no `--shard`.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// This shard's items of `n`.
    pub fn range(&self, n: usize) -> Range<usize> {
        let at = |i: usize| (i as u128 * n as u128 / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }

    pub fn is_whole(&self) -> bool {
        self.count == 1
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("--shard '{s}': expected I/N with N ≥ 1 and 0 ≤ I < N (I counts from 0), e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) =
            (i.trim().parse::<usize>().map_err(|_| bad())?, n.trim().parse::<usize>().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

/// A job's identity: a 64-bit digest of the command, its options and the bytes of its inputs,
/// written as 16 hex digits. It tells the shards of one job from another's; it is not a
/// cryptographic hash and resists no forgery.
#[derive(Clone, Debug)]
pub struct JobId(u64);

/// FNV-1a's 64-bit offset basis and prime, applied to 64-bit words.
const BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const PRIME: u64 = 0x0000_0100_0000_01b3;

impl JobId {
    pub fn new(command: &str) -> Self {
        let mut id = Self(BASIS);
        id.bytes(command.as_bytes());
        id
    }

    fn word(&mut self, w: u64) {
        self.0 = (self.0 ^ w).wrapping_mul(PRIME);
    }

    /// Words of `b` (the last one zero-padded), then its length, so fields cannot run together.
    fn bytes(&mut self, b: &[u8]) {
        let mut chunks = b.chunks_exact(8);
        for c in chunks.by_ref() {
            self.word(u64::from_le_bytes(c.try_into().expect("8 bytes")));
        }
        let mut tail = [0u8; 8];
        tail[..chunks.remainder().len()].copy_from_slice(chunks.remainder());
        self.word(u64::from_le_bytes(tail));
        self.word(b.len() as u64);
    }

    /// An option that changes the output, by name and value.
    pub fn option(mut self, name: &str, value: impl fmt::Display) -> Self {
        self.bytes(name.as_bytes());
        self.bytes(value.to_string().as_bytes());
        self
    }

    /// An input file, by its whole content (its name does not matter).
    pub fn input(mut self, path: &Path) -> io::Result<Self> {
        let mut f = std::fs::File::open(path)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: cannot read: {e}", path.display())))?;
        let mut buf = vec![0u8; 1 << 20];
        let mut len = 0u64;
        loop {
            // Whole buffers but the last, so the words do not depend on how reads split the file.
            let mut n = 0;
            while n < buf.len() {
                match f.read(&mut buf[n..])? {
                    0 => break,
                    k => n += k,
                }
            }
            let full = n - n % 8;
            for c in buf[..full].chunks_exact(8) {
                self.word(u64::from_le_bytes(c.try_into().expect("8 bytes")));
            }
            len += n as u64;
            if n < buf.len() {
                let mut tail = [0u8; 8];
                tail[..n - full].copy_from_slice(&buf[full..n]);
                self.word(u64::from_le_bytes(tail));
                self.word(len);
                return Ok(self);
            }
        }
    }

    /// 16 hex digits, after a final mix so that close inputs give unrelated digits.
    pub fn hex(&self) -> String {
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        format!("{:016x}", z ^ (z >> 31))
    }
}

/// What the first line of a shard's table (or render `index.csv`) records: its shard and job,
/// and what its body holds, so that `merge` refuses a shard that lost, gained or changed a
/// row or an image since it was written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stamp {
    pub shard: Shard,
    pub job: String,
    /// Rows after the header line.
    pub rows: usize,
    /// A render shard's images (beside its index).
    pub images: Option<usize>,
    /// [`JobId`] digest of the body (everything after this line) and of each image's name and
    /// bytes, in name order.
    pub digest: String,
}

/// The digest a [`Stamp`] records of `body`, continued over `images` (name, bytes).
pub fn body_digest<'a>(body: &[u8], images: impl IntoIterator<Item = (&'a str, &'a [u8])>) -> String {
    let mut id = JobId::new("body");
    id.bytes(body);
    for (name, bytes) in images {
        id.bytes(name.as_bytes());
        id.bytes(bytes);
    }
    id.hex()
}

impl fmt::Display for Stamp {
    /// `# shard I/N of job HEX: R rows[, K images], digest HEX`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "# shard {} of job {}: {} rows", self.shard, self.job, self.rows)?;
        if let Some(k) = self.images {
            write!(f, ", {k} images")?;
        }
        write!(f, ", digest {}", self.digest)
    }
}

/// The stamp a table's first line records, if it is such a line: `Err` for a shard line that
/// does not say what its body holds (an older writer's, or a damaged one).
pub fn parse_table_line(line: &str) -> Option<Result<Stamp, String>> {
    let rest = line.trim_end().strip_prefix("# shard ")?;
    let parsed = || -> Option<Stamp> {
        let (spec, rest) = rest.split_once(" of job ")?;
        let (job, rest) = rest.split_once(": ")?;
        let mut parts = rest.split(", ");
        let rows = parts.next()?.strip_suffix(" rows")?.parse().ok()?;
        let (mut images, mut next) = (None, parts.next()?);
        if let Some(k) = next.strip_suffix(" images") {
            images = Some(k.parse().ok()?);
            next = parts.next()?;
        }
        let digest = next.strip_prefix("digest ")?.to_owned();
        if parts.next().is_some() || digest.len() != 16 {
            return None;
        }
        Some(Stamp { shard: spec.parse().ok()?, job: job.to_owned(), rows, images, digest })
    };
    Some(parsed().ok_or_else(|| {
        format!("its first line '{}' does not say its row count and digest: a damaged shard, or one from an older feasibleflow (run that shard again)", line.trim_end())
    }))
}

/// A shard's table: the stamp of `body` (the header line and the rows, as they will be
/// written) followed by `body`; `body` alone for a whole run.
pub fn stamped_table(shard: Shard, job: Option<&str>, body: Vec<u8>) -> Vec<u8> {
    let Some(job) = job else { return body };
    let rows = body.iter().filter(|&&b| b == b'\n').count().saturating_sub(1);
    let stamp = Stamp { shard, job: job.to_owned(), rows, images: None, digest: body_digest(&body, []) };
    [format!("{stamp}\n").into_bytes(), body].concat()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_in_order_are_the_whole_and_bad_specs_are_refused() {
        for n in [0, 1, 2, 3, 7, 10, 1001] {
            for count in [1, 2, 3, 4, 11] {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.range(n);
                    assert_eq!(r.start, next, "n {n}, shard {index}/{count}");
                    assert!(r.len() <= n.div_ceil(count));
                    next = r.end;
                }
                assert_eq!(next, n);
            }
        }
        assert_eq!("2/3".parse::<Shard>(), Ok(Shard { index: 2, count: 3 }));
        assert_eq!(Shard { index: 2, count: 3 }.to_string(), "2/3");
        for bad in ["3/3", "0/0", "1", "a/2", "-1/2", "1/2/3", ""] {
            assert!(bad.parse::<Shard>().unwrap_err().contains("expected I/N"), "{bad}");
        }
    }

    #[test]
    fn job_ids_tell_options_and_input_bytes_apart_and_table_lines_read_back() {
        let d = std::env::temp_dir().join(format!("ff-job-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let (a, b) = (d.join("a"), d.join("b"));
        // Longer than the read buffer, so the digest spans several reads.
        let mut bytes: Vec<u8> = (0..(1usize << 20) + 13).map(|i| (i * 7 % 251) as u8).collect();
        std::fs::write(&a, &bytes).unwrap();
        *bytes.last_mut().unwrap() ^= 1;
        std::fs::write(&b, &bytes).unwrap();
        let id = |cmd: &str, seed: u64, f: &Path| JobId::new(cmd).option("seed", seed).input(f).unwrap().hex();
        let base = id("label", 1, &a);
        assert_eq!(base.len(), 16);
        assert_eq!(base, id("label", 1, &a), "deterministic");
        for other in [id("score", 1, &a), id("label", 2, &a), id("label", 1, &b)] {
            assert_ne!(base, other);
        }
        // Fields do not run together: "ab" + "c" is not "a" + "bc".
        assert_ne!(JobId::new("x").option("ab", "c").hex(), JobId::new("x").option("a", "bc").hex());
        let body = b"a,b\n1,2\n3,4\n".to_vec();
        let table = String::from_utf8(stamped_table(Shard { index: 1, count: 3 }, Some(&base), body.clone())).unwrap();
        let (line, rest) = table.split_once('\n').unwrap();
        let digest = body_digest(&body, []);
        assert_eq!(line, format!("# shard 1/3 of job {base}: 2 rows, digest {digest}"));
        assert_eq!(rest.as_bytes(), body);
        let stamp = Stamp { shard: Shard { index: 1, count: 3 }, job: base.clone(), rows: 2, images: None, digest };
        assert_eq!(parse_table_line(line), Some(Ok(stamp.clone())));
        let with_images = Stamp { images: Some(5), ..stamp };
        assert_eq!(parse_table_line(&with_images.to_string()), Some(Ok(with_images)));
        assert!(matches!(parse_table_line(&format!("# shard 1/3 of job {base}")), Some(Err(_))));
        assert_eq!(parse_table_line("scene,step,x,y,heading"), None);
        assert_ne!(body_digest(b"a", []), body_digest(b"a", [("x.png", &b""[..])]));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
