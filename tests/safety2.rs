//! Nothing silently wrong, part 2 (issue 24): one test per item, numbered as there. Each failed
//! on the code before its fix; every refusal is one `error:` line, exit 1.

use std::path::{Path, PathBuf};

#[macro_use]
mod cli_common;
use cli_common::*;

/// The byte range of the first chunk's compressed records and the sample channel's id, read
/// through the `mcap` crate's own summary reader.
fn first_chunk_and_sample_channel(bytes: &[u8]) -> (std::ops::Range<usize>, u16) {
    let summary = mcap::Summary::read(bytes).unwrap().expect("a summary");
    let c = &summary.chunk_indexes[0];
    let (start, len) = (c.chunk_start_offset as usize, c.chunk_length as usize);
    let id = summary.channels.values().find(|c| c.topic == "/feasibleflow/sample").unwrap().id;
    // The records sit at the chunk's end, after its header (about 40 bytes): the middle third.
    (start + len / 3..start + 2 * len / 3, id)
}

/// Where the summary's Statistics record keeps `channel`'s message count: found as the
/// record's opcode and length followed by the set's total message count.
fn sample_count_offset(bytes: &[u8], channel: u16, messages: u64) -> usize {
    let summary_start = u64::from_le_bytes(bytes[bytes.len() - 8 - 20..][..8].try_into().unwrap()) as usize;
    let at = (summary_start..bytes.len() - 20)
        .find(|&i| bytes[i] == 0x0b && bytes[i + 9..i + 17] == messages.to_le_bytes())
        .expect("the statistics record");
    // opcode, length, message_count, schema, channel, attachment, metadata, chunk counts, two
    // times, then the map's byte length.
    let map = at + 1 + 8 + 8 + 2 + 4 + 4 + 4 + 4 + 8 + 8 + 4;
    let map_len = u32::from_le_bytes(bytes[map - 4..map].try_into().unwrap()) as usize;
    (map..map + map_len)
        .step_by(10)
        .find(|&e| u16::from_le_bytes([bytes[e], bytes[e + 1]]) == channel)
        .map(|e| e + 2)
        .expect("the sample channel's count")
}

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/planner/planner.safetensors")
}

fn label_queries(d: &Path, scenes: u32) -> PathBuf {
    let q = d.join("q.csv");
    let rows: Vec<(u32, u8, f64, f64, f64)> = (0..scenes).map(|s| (s, 1, 2.0, 0.0, 0.0)).collect();
    queries(&q, &rows);
    q
}

// 1. A flipped bit inside a compressed chunk, and a sample count changed in the summary.
#[test]
fn i1_chunk_and_summary_crcs_are_checked_and_every_command_counts_samples_alike() {
    let (d, set) = with_set("i1", 20);
    let q = label_queries(&d, 20);
    let good = std::fs::read(&set).unwrap();
    let (chunk, channel) = first_chunk_and_sample_channel(&good);
    // Any flipped bit of the chunk: the records are compressed, so which field it hits varies.
    let mut flipped = good.clone();
    flipped[(chunk.start + chunk.end) / 2] ^= 0x10;
    let bad = d.join("flipped.mcap");
    std::fs::write(&bad, &flipped).unwrap();
    for a in [
        args!["label", "--scenes", bad, "--queries", q, "--out", d.join("l.csv")],
        args!["score", "--scenes", bad, "--planner", "log", "--out", d.join("s.csv")],
    ] {
        assert_refused(&run(&a), "Chunk CRC failed");
        assert!(!d.join("l.csv").exists() && !d.join("s.csv").exists());
    }
    // The summary says 10 samples of 20: refused by its CRC, and with that CRC zeroed (MCAP's
    // "not computed") by the count of the messages, in every command alike.
    let mut recount = good.clone();
    let at = sample_count_offset(&recount, channel, 60);
    assert_eq!(u64::from_le_bytes(recount[at..at + 8].try_into().unwrap()), 20);
    recount[at..at + 8].copy_from_slice(&10u64.to_le_bytes());
    let miscounted = d.join("miscounted.mcap");
    std::fs::write(&miscounted, &recount).unwrap();
    let score = |set: &Path| run(&args!["score", "--scenes", set, "--planner", "log", "--out", d.join("s.csv")]);
    assert_refused(&score(&miscounted), "summary's CRC");
    let n = recount.len();
    recount[n - 8 - 4..n - 8].copy_from_slice(&0u32.to_le_bytes());
    std::fs::write(&miscounted, &recount).unwrap();
    for o in [
        score(&miscounted),
        run(&args!["label", "--scenes", miscounted, "--queries", label_queries(&d, 10), "--out", d.join("l.csv")]),
        run(&args!["plan", "--model", shipped(), "--scenes", miscounted, "--out", d.join("p.csv")]),
    ] {
        assert_refused(&o, "summary counts 10 samples, its messages 20");
    }
    assert!(!d.join("s.csv").exists() && !d.join("l.csv").exists() && !d.join("p.csv").exists());
    // The untouched set still scores.
    assert!(score(&set).status.success());
}

// 16. A scene set through a pipe or a FIFO was called "truncated".
#[test]
fn i16_a_scene_set_must_be_a_seekable_file() {
    let (d, set) = with_set("i16", 3);
    let fifo = d.join("set.fifo");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let o = run(&args!["score", "--scenes", fifo, "--planner", "log"]);
    assert_refused(&o, "a scene set must be a seekable file");
    let piped = bin()
        .args(args!["score", "--scenes", "/dev/stdin", "--planner", "log"])
        .stdin(std::fs::File::open(&set).map(|_| std::process::Stdio::piped()).unwrap())
        .output()
        .unwrap();
    assert_refused(&piped, "a scene set must be a seekable file");
}

fn train_args(set: &Path, out: &Path, seed: u64, extra: &[&str]) -> Vec<String> {
    let mut a = args![
        "train",
        "--scenes",
        set,
        "--out",
        out,
        "--preset",
        "tiny",
        "--seed",
        seed.to_string(),
        "--set",
        "train.epochs=1"
    ];
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

/// Polls until `cond` holds (at most a minute).
fn wait_for(cond: impl Fn() -> bool) {
    let t = std::time::Instant::now();
    while !cond() {
        assert!(t.elapsed().as_secs() < 60, "timed out");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

// 2. A run directory has one owner: a second writer is refused at once, and what a dead run
// left before its first checkpoint is recognised and replaced.
#[test]
fn i2_one_writer_per_run_and_a_dead_runs_leftovers_are_replaced() {
    let (d, set) = with_set("i2", 128);
    let out = d.join("run");
    let first = bin().args(train_args(&set, &out, 1, &[])).spawn().unwrap();
    wait_for(|| out.is_dir());
    let second = run(&train_args(&set, &out, 2, &[]));
    let first = first.wait_with_output().unwrap();
    let (won, lost, seed) = match first.status.success() {
        true => (first, second, 1),
        false => (second, first, 2),
    };
    assert!(won.status.success(), "{}", stderr(&won));
    assert_refused(&lost, "another process is writing this run now");
    let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(config.lines().any(|l| l.trim() == format!("seed = {seed}")), "the winner's config: {config}");

    // SIGKILL after config.toml, before the first checkpoint.
    let dead = d.join("dead");
    let mut child = bin().args(train_args(&set, &dead, 3, &[])).spawn().unwrap();
    wait_for(|| dead.join("scenes.digest").exists());
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!dead.join("checkpoint.safetensors").exists(), "killed before its first checkpoint");
    let o = run(&train_args(&set, &dead, 3, &["--resume"]));
    assert_refused(&o, "start it again without --resume");
    let o = run(&train_args(&set, &dead, 3, &[]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("stopped before its first checkpoint left"), "{}", stderr(&o));
    assert!(dead.join("checkpoint.safetensors").exists());
    // A directory holding anything else is still refused, and kept.
    let other = d.join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("config.toml"), "x").unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    assert_refused(&run(&train_args(&set, &other, 3, &[])), "is not empty");
    assert_eq!(listing(&other), ["config.toml", "notes.txt"]);
}

// 3. A weights-only export copied in as the checkpoint is not resumable; nor is a checkpoint
// whose step is not a number (item 25).
#[test]
fn i3_resume_refuses_a_weights_only_file_and_a_bad_step() {
    let (d, set) = with_set("i3", 32);
    let out = d.join("run");
    let o = run(&train_args(&set, &out, 1, &["--set", "train.epochs=2", "--stop-after", "1"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = out.join("checkpoint.safetensors");
    let full = std::fs::read(&ckpt).unwrap();
    let w = d.join("w.safetensors");
    let o = run(&args!["export", "--model", out, "--out", w]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::copy(&w, &ckpt).unwrap();
    let resume = || run(&args!["train", "--scenes", set, "--out", out, "--resume"]);
    assert_refused(&resume(), "a weights-only file");
    assert_eq!(std::fs::read(&ckpt).unwrap(), std::fs::read(&w).unwrap(), "left as it was");
    // The step's first digit made a letter, the header's length unchanged.
    let mut bad = full.clone();
    let key = b"\"step\":\"";
    let at = bad.windows(key.len()).position(|w| w == key).unwrap() + key.len();
    bad[at] = b'x';
    std::fs::write(&ckpt, &bad).unwrap();
    assert_refused(&resume(), "is not a whole number");
    std::fs::write(&ckpt, &full).unwrap();
    let o = resume();
    assert!(o.status.success(), "{}", stderr(&o));
}

// 21. `train` made missing parents of --out; every other output refuses them.
#[test]
fn i21_train_refuses_a_missing_parent_folder() {
    let (d, set) = with_set("i21", 32);
    let out = d.join("no/such/run");
    assert_refused(&run(&train_args(&set, &out, 1, &[])), "does not exist");
    assert!(!d.join("no").exists());
}

// 4. `merge` checked shard headers, not contents.
#[test]
fn i4_merge_checks_each_shards_row_count_and_digest() {
    let (d, set) = with_set("i4", 6);
    let q = label_queries(&d, 6);
    let shard = |i: usize| {
        let out = d.join(format!("l{i}.csv"));
        let o = run(&args!["label", "--scenes", set, "--queries", q, "--shard", format!("{i}/2"), "--out", out]);
        assert!(o.status.success(), "{}", stderr(&o));
        out
    };
    let (a, b) = (shard(0), shard(1));
    let merge = |inputs: &[&Path]| {
        let mut a = args!["merge", "--out", d.join("m.csv")];
        a.extend(inputs.iter().map(|p| p.display().to_string()));
        run(&a)
    };
    let good = std::fs::read_to_string(&b).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    assert!(lines[0].contains(": 3 rows, digest "), "{}", lines[0]);
    for (what, text) in [
        ("a deleted row", format!("{}\n", [&lines[..3], &lines[4..]].concat().join("\n"))),
        ("a header-only shard", format!("{}\n{}\n", lines[0], lines[1])),
        ("an appended row", format!("{good}5,1,2,0,0,9.0,4\n")),
        ("a changed value", good.replacen(",2\n", ",3\n", 1)),
    ] {
        assert_ne!(text, good, "{what}");
        std::fs::write(&b, &text).unwrap();
        assert_refused(&merge(&[&a, &b]), "changed since");
        assert!(!d.join("m.csv").exists(), "{what}");
    }
    std::fs::write(&b, &good).unwrap();
    assert!(merge(&[&a, &b]).status.success());

    // A render shard missing one image, or with one changed.
    let render = |i: usize| {
        let out = d.join(format!("r{i}"));
        let o = run(&args![
            "render",
            "--scenes",
            set,
            "--resolution",
            "16",
            "--steps",
            "1-2",
            "--shard",
            format!("{i}/2"),
            "--out",
            out
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        out
    };
    let (r0, r1) = (render(0), render(1));
    let out = d.join("merged");
    let merge_dirs = || run(&args!["merge", "--out", out, r0, r1]);
    let png = r1.join(pngs(&r1).pop().unwrap());
    let bytes = std::fs::read(&png).unwrap();
    std::fs::remove_file(&png).unwrap();
    assert_refused(&merge_dirs(), "changed since");
    let mut changed = bytes.clone();
    *changed.last_mut().unwrap() ^= 1;
    std::fs::write(&png, &changed).unwrap();
    assert_refused(&merge_dirs(), "changed since");
    assert!(!out.exists());
    std::fs::write(&png, &bytes).unwrap();
    let o = merge_dirs();
    assert!(o.status.success(), "{}", stderr(&o));
}

fn cr_fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad").join(name)
}

fn samples_in(set: &Path) -> usize {
    feasibleflow::scene::SceneReader::open(set).unwrap().len()
}

/// `set` rewritten through the `mcap` crate with every sample's token made `token`: a set this
/// crate's own writer refuses to make.
fn with_one_token(set: &Path, out: &Path, token: &str) {
    rewrite(set, out, |v| v["token"] = token.into());
}

/// `set` rewritten through the `mcap` crate, each sample's JSON changed by `edit`.
fn rewrite(set: &Path, out: &Path, mut edit: impl FnMut(&mut serde_json::Value)) {
    let bytes = std::fs::read(set).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(out).unwrap())).unwrap();
    let mut channels = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let mut data = m.data.into_owned();
        if m.channel.topic == "/feasibleflow/sample" {
            let mut v: serde_json::Value = serde_json::from_slice(&data).unwrap();
            edit(&mut v);
            data = serde_json::to_vec(&v).unwrap();
        }
        let id = *channels.entry(m.channel.topic.clone()).or_insert_with(|| {
            let s = m.channel.schema.as_ref().unwrap();
            let schema = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(schema, &m.channel.topic, &m.channel.message_encoding, &Default::default()).unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
}

// 5. A symlink loop in an import folder imported one file 41 times; 6. duplicate tokens were
// written (a file given twice, a file and its folder, a duplicated obstacle id) and read.
#[test]
fn i5_i6_each_real_file_once_and_tokens_unique_on_write_and_read() {
    let d = workdir("i5");
    let folder = d.join("cr");
    std::fs::create_dir(&folder).unwrap();
    let file = folder.join("minimal_2020a.xml");
    std::fs::copy(cr_fixture("minimal_2020a.xml"), &file).unwrap();
    std::os::unix::fs::symlink(".", folder.join("loop")).unwrap();
    let out = d.join("s.mcap");
    for a in [
        args!["import", "commonroad", folder, "--out", out],
        args!["import", "commonroad", file, file, "--out", out],
        args!["import", "commonroad", file, folder, "--out", out],
    ] {
        let o = run(&a);
        assert!(o.status.success(), "{a:?}: {}", stderr(&o));
        assert_eq!(samples_in(&out), 4, "{a:?}: the one file's four samples");
        assert!(stderr(&o).contains("each file is imported once"), "{}", stderr(&o));
    }
    // Two vehicles with one id give two samples with one token.
    let twice = d.join("twice.xml");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&twice, text.replace("<dynamicObstacle id=\"201\">", "<dynamicObstacle id=\"200\">")).unwrap();
    let o = run(&args!["import", "commonroad", twice, "--out", d.join("t.mcap")]);
    assert_refused(&o, "tokens are unique within a set");
    assert!(!d.join("t.mcap").exists());
    // A set whose samples share one token, made by another writer, is refused on reading.
    let (d2, set) = with_set("i6", 4);
    let same = d2.join("same.mcap");
    with_one_token(&set, &same, "one");
    assert_refused(&run(&args!["score", "--scenes", same, "--planner", "log"]), "tokens are unique within a set");
    let o = run(&train_args(&same, &d2.join("run"), 1, &[]));
    assert_refused(&o, "tokens are unique within a set");
}

// 17. `import commonroad /dev/zero` said "no such file or folder".
#[test]
fn i17_a_device_is_named_as_such() {
    let d = workdir("i17");
    let o = run(&args!["import", "commonroad", "/dev/zero", "--out", d.join("s.mcap")]);
    assert_refused(&o, "not a regular file or folder");
}

// 7. One corrupt velocity passed every import check ("speed ok") and gave a 999 m/s ego.
#[test]
fn i7_one_implausible_state_is_refused_naming_its_obstacle_and_time() {
    let d = workdir("i7");
    let text = std::fs::read_to_string(cr_fixture("minimal_2020a.xml")).unwrap();
    let state = "<time><exact>3</exact></time>\n        <velocity><exact>12</exact></velocity>";
    assert!(text.contains(state));
    let bad = d.join("bad.xml");
    std::fs::write(&bad, text.replacen(state, &state.replace("<exact>12<", "<exact>999<"), 1)).unwrap();
    let out = d.join("s.mcap");
    let o = run(&args!["import", "commonroad", bad, "--out", out]);
    assert_refused(&o, "states check: obstacle 200 at t = 0.30 s: recorded speed 999.0 m/s");
    assert!(!out.exists());
    let o = run(&args!["import", "commonroad", bad, "--out", out, "--lenient"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let marked = feasibleflow::scene::io::read_all(&out).unwrap();
    assert!(marked.iter().all(|s| s.source.as_ref().unwrap().failed_checks.contains(&"states".to_owned())));
    // The file as it was passes.
    let o = run(&args!["import", "commonroad", cr_fixture("minimal_2020a.xml"), "--out", out]);
    assert!(o.status.success() && stderr(&o).contains("states ok"), "{}", stderr(&o));
}

// 9. The drivable check said "0.00% off" where the same summary line said a third of the
// expert poses were off the map: it measured footprint centres on the whole map, the summary
// footprint corners on each sample's map.
#[test]
fn i9_the_drivable_check_measures_what_the_summary_reports() {
    let d = workdir("i9");
    // Car 200 driven 0.85 m nearer the right edge: its centre stays on lanelet 100, the right
    // corners of a Pacifica there leave the road.
    let text = std::fs::read_to_string(cr_fixture("minimal_2020a.xml")).unwrap();
    let edge = d.join("edge.xml");
    std::fs::write(&edge, text.replace("<y>1.7500</y>", "<y>0.9000</y>")).unwrap();
    let out = d.join("s.mcap");
    let o = run(&args!["import", "commonroad", edge, "--out", out, "--lenient"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let line = stderr(&o).lines().find(|l| l.starts_with("edge:")).unwrap().to_owned();
    let share = |after: &str| line.split(after).nth(1).unwrap().split('%').next().unwrap().parse::<f64>().unwrap();
    let (summary, check) = (share("expert poses off drivable "), share("drivable FAILED ("));
    assert!(summary > 25.0, "{line}");
    assert!((summary - check).abs() < 0.1, "one measure: {line}");
    let o = run(&args!["import", "commonroad", edge, "--out", out]);
    assert_refused(&o, "drivable check:");
}

// 8. A drivable vertex at 1e308 made every clearance 0 and DAC 0, rc 0.
#[test]
fn i8_scene_set_coordinates_are_bounded_on_read() {
    let (d, set) = with_set("i8", 3);
    let far = d.join("far.mcap");
    let mut first = true;
    rewrite(&set, &far, |v| {
        if std::mem::take(&mut first) {
            v["map"]["drivable"][0]["exterior"][0][0] = 1e308.into();
        }
    });
    let q = label_queries(&d, 3);
    for a in [
        args!["score", "--scenes", far, "--planner", "log", "--out", d.join("s.csv")],
        args!["label", "--scenes", far, "--queries", q, "--out", d.join("l.csv")],
    ] {
        assert_refused(&run(&a), "a vertex of the drivable region outside the bounds of a scene set");
    }
    assert!(!d.join("s.csv").exists() && !d.join("l.csv").exists());
}

// 10. A closed or full stdout made score, eval, info and bench panic (rc 101), and score and
// eval then never wrote --out.
#[test]
fn i10_a_closed_stdout_ends_quietly_and_a_full_one_is_one_line() {
    let (d, set) = with_set("i10", 3);
    let closed = |a: Vec<String>| {
        let mut child =
            bin().args(a).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
        drop(child.stdout.take());
        child.wait_with_output().unwrap()
    };
    for a in [args!["info"], args!["score", "--scenes", set, "--planner", "log", "--out", d.join("a.csv")]] {
        let o = closed(a.clone());
        assert!(!stderr(&o).contains("panicked"), "{a:?}: {}", stderr(&o));
        assert_eq!(o.status.code(), Some(141), "{a:?}: {}", stderr(&o));
    }
    assert!(d.join("a.csv").exists(), "--out written before the table");
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let o = bin()
        .args(args!["score", "--scenes", set, "--planner", "log", "--out", d.join("b.csv")])
        .stdout(full)
        .output()
        .unwrap();
    assert_refused(&o, "stdout: No space left on device");
    assert!(d.join("b.csv").exists());
}

// 12. FEASIBLEFLOW_PROGRESS_SECONDS=1e20 panicked in every command; nan, -1, abc were ignored.
#[test]
fn i12_a_bad_progress_interval_is_refused_in_one_line() {
    let (d, set) = with_set("i12", 2);
    for bad in ["1e20", "nan", "-1", "abc", "0", ""] {
        let o = bin()
            .args(args!["score", "--scenes", set, "--planner", "log"])
            .env("FEASIBLEFLOW_PROGRESS_SECONDS", bad)
            .output()
            .unwrap();
        assert_refused(&o, &format!("FEASIBLEFLOW_PROGRESS_SECONDS='{bad}'"));
    }
    let o = bin()
        .args(args!["gen", "--scenes", "2", "--out", d.join("g.mcap")])
        .env("FEASIBLEFLOW_PROGRESS_SECONDS", "0.5")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

// 11. `model.hidden=1000000` aborted allocating 4 TB; `model.flow_layers=100000` ran for minutes.
#[test]
fn i11_model_sizes_are_bounded_naming_the_key() {
    let (d, set) = with_set("i11", 32);
    for (set_, key) in [
        ("model.hidden=1000000", "model.hidden = 1000000: at most"),
        ("model.flow_layers=100000", "model.flow_layers = 100000: at most"),
    ] {
        let t = std::time::Instant::now();
        let o = run(&train_args(&set, &d.join("run"), 1, &["--set", set_]));
        assert_refused(&o, key);
        assert!(t.elapsed().as_secs() < 30, "refused before any work");
        assert!(!d.join("run").exists());
    }
    for p in feasibleflow::model::config::PRESETS {
        let c = feasibleflow::model::config::Config::from_options(Some(p), None, &[], None, None);
        assert!(c.is_ok(), "preset {p} within the bounds: {:?}", c.err());
    }
}

// 11, the machine's memory. Sizes within their bounds still multiply: these ask for hundreds of
// gigabytes of activations on the native executor, which ended in an allocation failure (or
// the kernel's OOM killer) instead of a line naming the keys.
#[test]
fn i11_a_model_beyond_the_machines_memory_is_refused_naming_the_keys() {
    use feasibleflow::model::{Config, Planner, memory};
    let sets: Vec<String> = [
        "model.codec_hidden=2048",
        "model.modes=64",
        "train.batch=256",
        "train.queries_per_step=1728",
        "train.decoder_queries=1728",
    ]
    .map(String::from)
    .to_vec();
    let Some(available) = feasibleflow::util::process::available_memory_bytes() else {
        eprintln!("i11: skipped: /proc/meminfo has no MemAvailable here, and the program skips its check too");
        return;
    };
    let cfg = Config::from_options(Some("cpu"), None, &sets, None, None).unwrap();
    let mut layout = feasibleflow::nn::ParamLayout::new();
    let planner = Planner::new(&cfg, &mut layout, &mut feasibleflow::util::Rng::new(0));
    let need = memory::training_bytes(&planner, layout.len());
    if need < 2 * available {
        eprintln!("i11: skipped: this machine has {available} bytes available, the test's model needs {need}");
        return;
    }
    let (d, set) = with_set("i11-memory", 340);
    let out = d.join("run");
    let mut a = args!["train", "--executor", "cpu", "--preset", "cpu", "--scenes", set, "--out", out];
    for s in &sets {
        a.extend(args!["--set", s]);
    }
    let t = std::time::Instant::now();
    let o = run(&a);
    assert_refused(
        &o,
        "config: model.codec_hidden=2048, model.modes=64, train.batch=256, train.queries_per_step=1728, train.decoder_queries=1728 need at least ",
    );
    let e = stderr(&o);
    assert!(e.contains(&format!("need at least {}", feasibleflow::util::process::human_bytes(need))), "{e}");
    assert!(e.contains(" GB available; choose smaller sizes"), "{e}");
    assert!(t.elapsed().as_secs() < 30, "refused before allocating: {:?}", t.elapsed());
    assert!(!out.exists(), "the run's directory is not left behind");
}

// 20. `gen --threads 1000000` took 63 s for 5 scenes.
#[test]
fn i20_gen_caps_its_threads() {
    let d = workdir("i20");
    let t = std::time::Instant::now();
    let o = run(&args!["gen", "--scenes", "5", "--threads", "1000000", "--out", d.join("s.mcap")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(t.elapsed().as_secs_f64() < 10.0, "{:?}", t.elapsed());
}

// 22. `posttrain` took a scene set other than the m2 run's without a word; 26. `export --out
// RUN/config.toml` replaced the run's config.
#[test]
fn i22_i26_posttrain_checks_the_source_set_and_no_output_replaces_a_runs_own_file() {
    let (d, set) = with_set("i22", 32);
    let m2 = d.join("m2");
    let o = run(&train_args(&set, &m2, 1, &["--variant", "m2"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let other = d.join("other.mcap");
    let o = run(&args!["gen", "--scenes", "32", "--seed", "9", "--out", other]);
    assert!(o.status.success());
    let o = run(&args!["posttrain", "--model", m2, "--scenes", other, "--out", d.join("m3")]);
    assert_refused(&o, "is not the set");
    assert!(!d.join("m3").exists());
    let config = std::fs::read(m2.join("config.toml")).unwrap();
    for a in [
        args!["export", "--model", m2, "--out", m2.join("config.toml")],
        args!["plan", "--model", m2, "--scenes", set, "--out", m2.join("metrics.csv")],
    ] {
        assert_refused(&run(&a), "one of a run directory's own files");
    }
    assert_eq!(std::fs::read(m2.join("config.toml")).unwrap(), config);
    let o = run(&args!["export", "--model", m2, "--out", m2.join("weights.safetensors")]);
    assert!(o.status.success(), "{}", stderr(&o));
}

// 23. `--time-step` changed nothing on files whose times are in seconds, yet was recorded;
// `timeStepSize="1e-9"` turned every check to "not measured" and imported.
#[test]
fn i23_time_step_only_where_it_applies_and_within_bounds() {
    let d = workdir("i23");
    let out = d.join("s.mcap");
    let o = run(&args!["import", "commonroad", cr_fixture("minimal_2018a.xml"), "--time-step", "0.2", "--out", out]);
    assert_refused(&o, "this file's times are in seconds: it would change nothing");
    let text = std::fs::read_to_string(cr_fixture("minimal_2020a.xml")).unwrap();
    let tiny = d.join("tiny.xml");
    std::fs::write(&tiny, text.replace("timeStepSize=\"0.1\"", "timeStepSize=\"1e-9\"")).unwrap();
    assert_refused(
        &run(&args!["import", "commonroad", tiny, "--out", out]),
        "timeStepSize must be between 0.001 and 1 s",
    );
    assert!(!out.exists());
}

// 27. States with times out of order or repeated were accepted without a word.
#[test]
fn i27_states_out_of_time_order_or_repeated_are_refused() {
    let d = workdir("i27");
    let text = std::fs::read_to_string(cr_fixture("minimal_2020a.xml")).unwrap();
    let out = d.join("s.mcap");
    for (from, to, expect) in [
        ("<time><exact>2</exact></time>", "<time><exact>1</exact></time>", "obstacle 200 has two states at time 1"),
        ("<time><exact>3</exact></time>", "<time><exact>1</exact></time>", "its state at time 1 comes after time 2"),
    ] {
        let bad = d.join("bad.xml");
        std::fs::write(&bad, text.replacen(from, to, 1)).unwrap();
        assert_refused(&run(&args!["import", "commonroad", bad, "--out", out]), expect);
    }
}

// 25. Settings silently changed: `train.val_scenes` clamped, `--cross-term 0` ran one batch
// (a bad step in a checkpoint: `i3`).
#[test]
fn i25_a_clamped_or_empty_setting_is_said() {
    let (d, set) = with_set("i25", 32);
    let out = d.join("run");
    let o = run(&train_args(&set, &out, 1, &["--set", "train.val_scenes=100"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o)
            .contains("note: train.val_scenes = 100, but at most a fifth of the set's 32 scenes are held out: 6 are"),
        "{}",
        stderr(&o)
    );
    let o = run(&args!["eval", "--model", out, "--scenes", set, "--cross-term", "0"]);
    assert_refused(&o, "--cross-term 0");
}

// 14. Legal names of 243-255 bytes were refused: the temporary's suffix made them too long.
#[test]
fn i14_a_name_of_255_bytes_is_written() {
    let d = workdir("i14");
    let out = d.join(format!("{}.mcap", "a".repeat(250)));
    assert_eq!(out.file_name().unwrap().len(), 255);
    let o = run(&args!["gen", "--scenes", "2", "--out", out]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(listing(&d).len(), 1, "the output alone, no temporary");
}

// 15. SIGQUIT, SIGUSR1, SIGALRM during `render` left its `NAME.XXXXXXXX.tmp/`.
#[test]
fn i15_every_terminating_signal_removes_the_temporaries() {
    let (d, set) = with_set("i15", 40);
    for sig in ["QUIT", "USR1", "ALRM"] {
        let out = d.join(format!("r-{sig}"));
        let child = bin()
            .args(args!["render", "--scenes", set, "--out", out])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        wait_for(|| listing(&d).iter().any(|n| n.ends_with(".tmp")));
        let kill =
            std::process::Command::new("kill").arg(format!("-{sig}")).arg(child.id().to_string()).status().unwrap();
        assert!(kill.success());
        let o = child.wait_with_output().unwrap();
        assert!(stderr(&o).contains(&format!("interrupted by SIG{sig}")), "{}", stderr(&o));
        let left: Vec<String> = listing(&d).into_iter().filter(|n| n.contains(".tmp")).collect();
        assert!(left.is_empty(), "SIG{sig} left {left:?}");
        assert!(!out.exists());
    }
}

/// An owner record as docs and `util::owner` give it, for the temporary `tmp` of `dest`.
#[cfg(target_os = "linux")]
fn owner_record(tmp: &str, dest: &str, role: &str, pid: u32, start: u64) -> String {
    let read = |p: &str| std::fs::read_to_string(p).unwrap().trim().to_owned();
    let pidns = std::fs::read_link("/proc/self/ns/pid").unwrap().to_str().unwrap().to_owned();
    format!(
        "feasibleflow temporary\ntemporary {tmp}\nfor {dest}\nrole {role}\npid {pid}\nstart {start}\nboot {}\nhost {}\npidns {pidns}\n",
        read("/proc/sys/kernel/random/boot_id"),
        read("/proc/sys/kernel/hostname")
    )
}

// 15, later runs: a run killed outright (SIGKILL: no handler runs) left its `NAME.XXXXXXXX.tmp`
// for good, and no later run could tell it from a user's file of that shape. Each temporary now
// has an owner record; a later run writing into the folder removes those of dead owners (a
// process gone, or a pid reused by a process started later), saying so, puts back an output a
// dead run had moved aside, and leaves everything else alone.
#[cfg(target_os = "linux")]
#[test]
fn i15_a_dead_runs_temporaries_are_removed_and_nothing_else() {
    let (d, set) = with_set("i15-dead", 40);
    let render = |extra: &[&str]| {
        let mut a = args!["render", "--scenes", set, "--out", d.join("r")];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    // A real dead run: `render` killed outright while it writes its staging directory.
    let mut child = bin().args(render(&[])).stderr(std::process::Stdio::null()).spawn().unwrap();
    wait_for(|| listing(&d).iter().any(|n| n.starts_with("r.") && n.ends_with(".tmp")));
    child.kill().unwrap();
    child.wait().unwrap();
    let killed: Vec<String> = listing(&d).into_iter().filter(|n| n.starts_with("r.") && n.ends_with(".tmp")).collect();
    assert_eq!(killed.len(), 1, "{:?}", listing(&d));
    assert!(d.join(format!(".{}.owner", killed[0])).is_file(), "with its owner record");

    let own = std::process::id();
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    let start: u64 = stat[stat.rfind(')').unwrap() + 1..].split_whitespace().nth(19).unwrap().parse().unwrap();
    // pid_max itself is never a process's id.
    let gone: u32 = std::fs::read_to_string("/proc/sys/kernel/pid_max").unwrap().trim().parse().unwrap();
    let temporary = |name: &str, dir: bool| {
        if dir {
            std::fs::create_dir(d.join(name)).unwrap();
            std::fs::write(d.join(name).join("a.png"), b"png").unwrap();
        } else {
            std::fs::write(d.join(name), b"half").unwrap();
        }
    };
    let record = |tmp: &str, text: String| std::fs::write(d.join(format!(".{tmp}.owner")), text).unwrap();
    // Dead owners: a pid that does not exist; this process's pid with another start time.
    temporary("g.mcap.0badf00d.tmp", false);
    record("g.mcap.0badf00d.tmp", owner_record("g.mcap.0badf00d.tmp", "g.mcap", "staging", gone, 5));
    temporary("h.1badf00d.tmp", true);
    record("h.1badf00d.tmp", owner_record("h.1badf00d.tmp", "h", "staging", own, start + 1));
    // A run that died between the two renames of its commit: its previous output put back.
    temporary("prev.4badf00d.tmp", true);
    record("prev.4badf00d.tmp", owner_record("prev.4badf00d.tmp", "prev", "aside", gone, 5));
    // Left alone: a live owner's (this test's), look-alikes without a record, a bad record.
    temporary("l.mcap.2badf00d.tmp", false);
    record("l.mcap.2badf00d.tmp", owner_record("l.mcap.2badf00d.tmp", "l.mcap", "staging", own, start));
    temporary("x.12345678.tmp", false);
    temporary("y.abcdef01.tmp", true);
    temporary("z.3badf00d.tmp", false);
    record("z.3badf00d.tmp", "feasibleflow temporary\nsomeone's notes\n".into());
    let o = run(&render(&["--limit", "1"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    let removed = |name: &str, pid: u32| {
        let line = format!("note: removed a dead run's temporary {} (pid {pid})", d.join(name).display());
        assert!(e.lines().any(|l| l == line), "{line} in:\n{e}");
    };
    removed(&killed[0], child.id());
    removed("g.mcap.0badf00d.tmp", gone);
    removed("h.1badf00d.tmp", own);
    let back = format!(
        "note: put back {} from a dead run's temporary {}",
        d.join("prev").display(),
        d.join("prev.4badf00d.tmp").display()
    );
    assert!(e.contains(&back), "{back} in:\n{e}");
    assert_eq!(e.lines().filter(|l| l.starts_with("note:")).count(), 4, "{e}");
    let mut expect = vec![
        ".l.mcap.2badf00d.tmp.owner",
        ".z.3badf00d.tmp.owner",
        "l.mcap.2badf00d.tmp",
        "prev",
        "prev/a.png",
        "r",
        "set.mcap",
        "x.12345678.tmp",
        "y.abcdef01.tmp",
        "y.abcdef01.tmp/a.png",
        "z.3badf00d.tmp",
    ];
    let top: Vec<String> = listing(&d).into_iter().filter(|n| !n.starts_with("r/")).collect();
    expect.sort();
    assert_eq!(top, expect);
    assert_eq!(std::fs::read(d.join("x.12345678.tmp")).unwrap(), b"half");
    // Once cleared, a later run has nothing to say.
    let o = run(&render(&["--limit", "1"]));
    assert!(o.status.success() && !stderr(&o).contains("note:"), "{}", stderr(&o));
}

// 13. An output path with a trailing slash failed only after all the work.
#[test]
fn i13_a_trailing_slash_on_a_file_output_is_refused_first() {
    let (d, set) = with_set("i13", 2);
    let o = run(&args!["score", "--scenes", set, "--planner", "log", "--out", format!("{}/s.csv/", d.display())]);
    assert_refused(&o, "ends in '/', which names a directory");
    assert!(!String::from_utf8_lossy(&o.stdout).contains("PDM score"), "refused before the work");
}

// 13, a mount point: `render --out /proc` said the folder was not empty and to pass --force
// (with which it then failed on the mount point), and `--out /` was taken for a folder that
// holds the input. Neither can be replaced by a rename; both are refused as mount points,
// before the work, with or without --force.
#[test]
fn i13_a_mount_point_output_is_refused_first_as_such() {
    use std::os::unix::fs::MetadataExt;
    let (d, set) = with_set("i13-mount", 2);
    let dev = |p: &str| std::fs::metadata(p).map(|m| m.dev()).ok();
    for out in ["/proc", "/"] {
        // `/` always is one; /proc is one wherever procfs is mounted (not in a bare chroot).
        if out != "/" && (dev(out).is_none() || dev(out) == dev("/")) {
            eprintln!("i13: skipped {out}: not a mount point on this machine");
            continue;
        }
        for force in [false, true] {
            let mut a = args!["render", "--scenes", set, "--out", out];
            if force {
                a.push("--force".into());
            }
            let o = run(&a);
            assert_refused(&o, &format!("{out}: is a mount point; an output cannot replace it"));
            assert!(!stderr(&o).contains("rendered"), "refused before the work: {}", stderr(&o));
        }
    }
    assert_eq!(listing(&d), ["set.mcap"], "nothing written beside the set");
}

// 19. /dev/zero or /dev/urandom as a table, config or model was read until memory ran out;
// a 50 MB CSV line peaked at 836 MB.
#[test]
fn i19_every_input_read_is_bounded() {
    let (d, set) = with_set("i19", 2);
    for a in [
        args!["label", "--scenes", set, "--queries", "/dev/zero", "--out", d.join("l.csv")],
        args!["score", "--scenes", set, "--trajectories", "/dev/urandom"],
        args!["train", "--scenes", set, "--out", d.join("run"), "--config", "/dev/zero"],
        args!["plan", "--model", "/dev/zero", "--scenes", set, "--out", d.join("p.csv")],
    ] {
        assert_refused(&run(&a), "not a regular file");
    }
    let long = d.join("long.csv");
    std::fs::write(&long, format!("scene,step,x,y,heading\n0,1,{},0,0\n", "1".repeat(1 << 20))).unwrap();
    let o = run(&args!["score", "--scenes", set, "--trajectories", long]);
    assert_refused(&o, "long.csv:2: a line longer than 65536 bytes");
}

// 18. `render` on a full disk named no path. (A file-size limit gives the same failed write as a
// full disk, without a file system to fill.)
#[test]
fn i18_a_failed_write_names_its_output() {
    let (d, set) = with_set("i18", 2);
    let script = format!(
        "trap '' XFSZ; ulimit -f 4; exec {} render --scenes {} --out {}",
        env!("CARGO_BIN_EXE_feasibleflow"),
        set.display(),
        d.join("r").display()
    );
    let o = std::process::Command::new("sh").arg("-c").arg(script).output().unwrap();
    assert_refused(&o, "_s1.png: File too large");
    assert!(!d.join("r").exists() && !listing(&d).iter().any(|n| n.contains(".tmp")));
}

// 24. `--lenient` wrote a set that `score` then refused, without a word at import.
#[test]
fn i24_import_says_when_score_will_refuse_the_set() {
    let d = workdir("i24");
    let out = d.join("s.mcap");
    let o = run(&args!["import", "commonroad", cr_fixture("bad/off_map.xml"), "--lenient", "--out", out]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "warning: 4 samples (fixture-2020a/v200/t1.0 first) have no route centreline: score, eval and train refuse"
        ),
        "{}",
        stderr(&o)
    );
    assert_refused(&run(&args!["score", "--scenes", out, "--planner", "log"]), "the route has no centreline");
    let o = run(&args!["import", "commonroad", cr_fixture("minimal_2020a.xml"), "--out", out]);
    assert!(o.status.success() && !stderr(&o).contains("warning"), "{}", stderr(&o));
}
